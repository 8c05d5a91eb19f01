// libFuzzer harness: the treecage command line. The input is split at NUL bytes into argv
// words and parsed by the same CLI11 app the program builds (main.cpp's subcommands and its
// error handling). Only the parse runs, not the command: commands write files and a preset at
// detail 64 takes minutes, while the fuzzer is after the option parsing and the validators.
// Every outcome must be one main.cpp handles: parsed (exactly one subcommand), help, or a
// CLI11 parse error; anything else thrown escapes and is a finding.

#include <string>
#include <vector>

#include "cli.hpp"
#include "fuzz_support.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    using namespace treecage::cli;
    std::vector<std::string> words{"treecage"};
    std::string word;
    for (std::size_t i = 0; i < size; ++i) {
        if (data[i] == '\0') {
            words.push_back(std::move(word));
            word.clear();
        } else {
            word.push_back(static_cast<char>(data[i]));
        }
    }
    if (!word.empty()) words.push_back(std::move(word));
    std::vector<char*> argv;
    for (std::string& w : words)
        argv.push_back(w.data());
    argv.push_back(nullptr);

    CLI::App app{"treecage: cage-based procedural animation of trees", "treecage"};
    app.require_subcommand(1);
    std::vector<Command> commands;
    add_generate_command(app, commands);
    add_info_command(app, commands);
    add_deform_command(app, commands);
#ifdef TREECAGE_FUZZ_HAS_WIND_GROW
    add_wind_command(app, commands);
    add_grow_command(app, commands);
#endif
    try {
        app.parse(static_cast<int>(words.size()), argv.data());
    } catch (const CLI::CallForHelp&) {
        return 0;
    } catch (const CLI::CallForAllHelp&) {
        return 0;
    } catch (const CLI::ParseError&) {
        return 0;
    }
    int parsed = 0;
    for (const Command& command : commands)
        parsed += command.app->parsed() ? 1 : 0;
    treecage::fuzz::require(parsed == 1);
    return 0;
}
