#pragma once
// What the treecage subcommands share: how they are registered, how they report
// errors, and how a tree is named on the command line (a preset name or a
// file).

#include <functional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "treecage/engine/tree_io.hpp"
#include "treecage/model/result.hpp"

namespace treecage::cli {

/// Exit codes: 0 success, 1 the work failed (bad file, bad edit), 2 bad command
/// line.
inline constexpr int exit_failure = 1;
inline constexpr int exit_usage = 2;

/// A subcommand: its CLI11 app and what to run once its options are parsed.
struct Command {
    CLI::App* app = nullptr;
    std::function<int()> run;
};

void add_generate_command(CLI::App& app, std::vector<Command>& commands);
void add_info_command(CLI::App& app, std::vector<Command>& commands);
void add_deform_command(CLI::App& app, std::vector<Command>& commands);
void add_wind_command(CLI::App& app, std::vector<Command>& commands);
void add_grow_command(CLI::App& app, std::vector<Command>& commands);
void add_view_command(CLI::App& app, std::vector<Command>& commands);    // view_command.cpp
void add_render_command(CLI::App& app, std::vector<Command>& commands);  // render_command.cpp

/// Prints "treecage <command>: error: <message>" on stderr and returns
/// exit_failure.
int report_error(const CLI::App& command, const std::string& message);

/// Rejects NaN and infinity (CLI11's Range lets NaN through) and values outside
/// [min, max].
CLI::Validator finite_in(double min, double max);

/// Rejects NaN, infinity, zero, negative values and values above `max`: (0, max].
CLI::Validator positive_up_to(double max);

/// Files a command has written so far: if the command fails before commit(), they are removed,
/// so a failed run leaves no output behind (each file itself is written atomically; this makes
/// a command's set of files all-or-nothing too).
class OutputFiles {
public:
    OutputFiles() = default;
    OutputFiles(const OutputFiles&) = delete;
    OutputFiles& operator=(const OutputFiles&) = delete;
    ~OutputFiles();
    /// Records a file the command has just written (empty paths are ignored).
    void written(std::string path);
    /// The command succeeded: keep everything.
    void commit() { paths_.clear(); }

private:
    std::vector<std::string> paths_;
};

/// A tree named on the command line, and where it came from, for summaries:
/// "preset apple (seed 1, detail 1)" or the file's path.
struct LoadedTree {
    ImportedTree tree;
    std::string description;
    bool generated = false;  ///< from a preset, not a file
};

/// Options that say which tree: a preset name or a file, plus the generator's
/// knobs.
struct TreeArguments {
    std::string source;  ///< preset name or path; empty = the default preset
    std::uint32_t seed = 1;
    float detail = 1.0f;
    bool leaves = true;
    std::string skeleton;  ///< optional sidecar skeleton file for imports

    /// Adds --seed, --detail, --no-leaves, --skeleton to a subcommand. Commands whose --seed
    /// is another random seed's (the wind's) name the tree's seed otherwise, e.g. --tree-seed.
    void add_generator_options(CLI::App& command, const std::string& seed_option = "--seed");
};

/// Generates the preset or loads the file named by `arguments.source`.
Result<LoadedTree> load_tree_argument(const TreeArguments& arguments);

}  // namespace treecage::cli
