// Every bad input the treecage program handles, as docs/error-paths.md tabulates it: each row of
// the document's tables runs the built program and checks the exit code, the message and that no
// output file was left behind. The document is the list; this file only runs it.

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "test_support.hpp"

namespace treecage {
namespace {

const std::string table_path = std::string(TREECAGE_TEST_DATA) + "/../../docs/error-paths.md";

struct Row {
    int line = 0;         // in docs/error-paths.md
    std::string command;  // "treecage generate ..." with $OUT, $IN, $DATA
    std::string input;    // "name: text", or empty
    int exit_code = -1;
    std::string message;  // a fragment of the output, with the same placeholders
};

// The text inside the first pair of backticks, or empty.
std::string code_span(const std::string& cell) {
    const auto open = cell.find('`');
    if (open == std::string::npos) return {};
    const auto close = cell.find('`', open + 1);
    return close == std::string::npos ? std::string{} : cell.substr(open + 1, close - open - 1);
}

std::vector<std::string> cells(const std::string& line) {
    std::vector<std::string> out;
    std::string cell;
    for (std::size_t i = 1; i < line.size(); ++i) {  // past the leading '|'
        if (line[i] == '|') {
            out.push_back(cell);
            cell.clear();
        } else {
            cell.push_back(line[i]);
        }
    }
    return out;
}

// Rows are the table lines whose first cell is a `treecage ...` command.
std::vector<Row> read_table() {
    std::vector<Row> rows;
    std::ifstream in(table_path);
    std::string line;
    for (int number = 1; std::getline(in, line); ++number) {
        if (line.rfind("| `treecage", 0) != 0) continue;
        const std::vector<std::string> c = cells(line);
        Row row;
        row.line = number;
        if (c.size() == 4) {
            row.command = code_span(c[0]);
            row.input = code_span(c[1]);
            row.exit_code = std::atoi(c[2].c_str());
            row.message = code_span(c[3]);
        }
        rows.push_back(row);
    }
    return rows;
}

// What gtest prints for a failing row.
void PrintTo(const Row& row, std::ostream* os) {
    *os << "line " << row.line << ": " << row.command;
}

std::string substitute(std::string text, const std::string& key, const std::string& value) {
    for (auto at = text.find(key); at != std::string::npos; at = text.find(key, at + value.size()))
        text.replace(at, key.size(), value);
    return text;
}

TEST(ErrorPaths, TheTableHasRowsForEveryCommand) {
    const std::vector<Row> rows = read_table();
    ASSERT_GE(rows.size(), 40u) << table_path;
    for (const char* command : {"treecage generate", "treecage info", "treecage deform"}) {
        bool found = false;
        for (const Row& row : rows)
            found = found || row.command.rfind(command, 0) == 0;
        EXPECT_TRUE(found) << command;
    }
    for (const Row& row : rows) {
        EXPECT_FALSE(row.command.empty()) << "line " << row.line << ": 4 cells, command in ``";
        EXPECT_TRUE(row.exit_code == 1 || row.exit_code == 2) << "line " << row.line;
        EXPECT_FALSE(row.message.empty()) << "line " << row.line;
    }
}

class ErrorPath : public ::testing::TestWithParam<Row> {};

TEST_P(ErrorPath, ExitCodeMessageAndNoOutput) {
    const Row& row = GetParam();
    test::ScratchDir out("error-path-out-" + std::to_string(row.line));
    test::ScratchDir in("error-path-in-" + std::to_string(row.line));
    auto expand = [&](std::string text) {
        text = substitute(text, "$OUT", out.path().string());
        text = substitute(text, "$IN", in.path().string());
        return substitute(text, "$DATA", TREECAGE_TEST_DATA);
    };
    if (!row.input.empty()) {
        const auto colon = row.input.find(':');
        ASSERT_NE(colon, std::string::npos) << "line " << row.line << ": input is `name: text`";
        std::string text = row.input.substr(colon + 1);
        if (!text.empty() && text[0] == ' ') text.erase(0, 1);
        std::ofstream(in.file(row.input.substr(0, colon))) << text;
    }
    const std::string command = expand(row.command);
    const test::CommandResult result =
        test::run_command(TREECAGE_CLI + command.substr(std::string("treecage").size()));
    const std::string message = expand(row.message);
    EXPECT_EQ(result.exit_code, row.exit_code) << "line " << row.line << ": " << command << "\n"
                                               << result.output;
    EXPECT_NE(result.output.find(message), std::string::npos)
        << "line " << row.line << ": " << command << "\nexpected: " << message
        << "\ngot: " << result.output;
    // The message goes to the user on one line, prefixed by the command that failed.
    EXPECT_NE(result.output.find("error"), std::string::npos) << result.output;
    std::vector<std::string> left;
    for (const auto& entry : std::filesystem::recursive_directory_iterator(out.path()))
        left.push_back(entry.path().string());
    EXPECT_TRUE(left.empty()) << "line " << row.line << ": " << command << " left "
                              << ::testing::PrintToString(left);
}

INSTANTIATE_TEST_SUITE_P(Table, ErrorPath, ::testing::ValuesIn(read_table()),
                         [](const ::testing::TestParamInfo<Row>& param_info) {
                             return "line_" + std::to_string(param_info.param.line);
                         });

}  // namespace
}  // namespace treecage
