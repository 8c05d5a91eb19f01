// treecage: one program, one subcommand per job. Thin: parse, call the library,
// report.

#include <iostream>

#include "cli.hpp"

int main(int argc, char** argv) {
    using namespace treecage::cli;
    CLI::App app{"treecage: cage-based procedural animation of trees", "treecage"};
    app.require_subcommand(1);
    std::vector<Command> commands;
    add_generate_command(app, commands);
    add_info_command(app, commands);
    add_deform_command(app, commands);
    add_wind_command(app, commands);
    add_grow_command(app, commands);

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
        std::cerr << where << ": error: " << error.what() << "\nRun '" << where
                  << " --help' for the options.\n";
        return exit_usage;
    }
    for (const Command& command : commands)
        if (command.app->parsed()) return command.run();
    return exit_usage;
}
