// treecage: one program, one subcommand per job. Thin: parse, call the library,
// report.

#include <cstdlib>
#include <iostream>

#if defined(__linux__)
#include <unistd.h>
#endif

#include "cli.hpp"

namespace {

// OpenMP threads that finish a stage first spin for milliseconds by default (libgomp's active
// wait), taking the core from the thread still working and from the next stage: on a busy
// 2-core machine a 2-thread bake ran 10× slower than with passive waiting (docs/simulation.md,
// "Threads"). libgomp reads OMP_WAIT_POLICY once, when it loads, so the program restarts itself
// with it set unless the user chose a policy.
void prefer_passive_openmp_waiting(char** argv) {
#if defined(__linux__)
    if (std::getenv("OMP_WAIT_POLICY") != nullptr) return;
    if (::setenv("OMP_WAIT_POLICY", "passive", 0) != 0) return;
    ::execv("/proc/self/exe", argv);
    // Could not restart (no /proc): go on with the default policy.
#else
    (void)argv;
#endif
}

}  // namespace

int main(int argc, char** argv) {
    using namespace treecage::cli;
    prefer_passive_openmp_waiting(argv);
    CLI::App app{"treecage: cage-based procedural animation of trees", "treecage"};
    app.require_subcommand(1);
    std::vector<Command> commands;
    add_generate_command(app, commands);
    add_info_command(app, commands);
    add_deform_command(app, commands);
    add_wind_command(app, commands);
    add_grow_command(app, commands);
    add_view_command(app, commands);
    add_render_command(app, commands);

    try {
        app.parse(argc, argv);
    } catch (const CLI::CallForHelp& help) {
        return app.exit(help);
    } catch (const CLI::CallForAllHelp& help) {
        return app.exit(help);
    } catch (const CLI::ParseError& error) {
        // Unknown options and bad values name the option (CLI11's message) and exit
        // with 2.
        std::string where = "treecage";
        for (const CLI::App* sub : app.get_subcommands())
            where += " " + sub->get_name();
        if (app.get_subcommands().empty() && argc > 1 && argv[1][0] != '-') {
            // A word that is no command: name it and the commands there are.
            std::string names;
            for (const Command& command : commands)
                names += (names.empty() ? "" : ", ") + command.app->get_name();
            std::cerr << "treecage: error: unknown command '" << argv[1]
                      << "' (the commands: " << names << ")\nRun 'treecage --help' for more.\n";
            return exit_usage;
        }
        std::cerr << where << ": error: " << error.what() << "\nRun '" << where
                  << " --help' for the options.\n";
        return exit_usage;
    }
    for (const Command& command : commands)
        if (command.app->parsed()) return command.run();
    return exit_usage;
}
