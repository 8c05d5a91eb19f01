// treecage generate: a procedural tree from a preset, written as .glb, .gltf or
// .obj.

#include <iostream>
#include <memory>

#include "cli.hpp"
#include "tree_summary.hpp"
#include "treecage/engine/generator.hpp"

namespace treecage::cli {

void add_generate_command(CLI::App& app, std::vector<Command>& commands) {
    struct Arguments {
        TreeArguments tree;
        std::string out;
    };
    auto arguments = std::make_shared<Arguments>();
    CLI::App* command = app.add_subcommand("generate", "Generate a procedural tree and write it");
    command->add_option("--preset", arguments->tree.source, "Preset name")
        ->check(CLI::IsMember(preset_names()))
        ->default_str(std::string(default_preset_name()));
    arguments->tree.add_generator_options(*command);
    command->add_option("--out", arguments->out, "Output file: .glb, .gltf or .obj")->required();

    commands.push_back({command, [command, arguments]() {
                            Result<LoadedTree> loaded = load_tree_argument(arguments->tree);
                            if (!loaded) return report_error(*command, loaded.error().message);
                            const TreeModel& model = loaded->tree.model;
                            Status saved = save_tree(model, arguments->out);
                            if (!saved) return report_error(*command, saved.error().message);
                            std::cout << "tree:      " << loaded->description << "\n";
                            print_tree_summary(std::cout, model);
                            std::cout << "wrote:     " << arguments->out << "\n";
                            return 0;
                        }});
}

}  // namespace treecage::cli
