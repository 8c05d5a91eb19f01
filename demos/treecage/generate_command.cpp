// treecage generate: a procedural tree from a preset, written as .glb, .gltf or .obj, and
// optionally a preview picture of it.

#include <iostream>
#include <memory>

#include "cli.hpp"
#include "tree_summary.hpp"
#include "treecage/engine/generator.hpp"
#include "treecage/engine/software_renderer.hpp"

namespace treecage::cli {
namespace {

struct GenerateArguments {
    TreeArguments tree;
    std::string out;
    std::string picture;
};

int run_generate(const CLI::App& command, const GenerateArguments& arguments) {
    Result<LoadedTree> loaded = load_tree_argument(arguments.tree);
    if (!loaded) return report_error(command, loaded.error().message);
    const TreeModel& model = loaded->tree.model;
    // The picture first: if it cannot be made, nothing is written.
    Image preview;
    if (!arguments.picture.empty()) {
        RenderOptions options;
        options.width = 1024;
        options.height = 1024;
        const Camera camera = frame_points(model.mesh.positions, 25.0f, 8.0f, 1.0f);
        Result<Image> image = render_tree(model.mesh, options, camera);
        if (!image) return report_error(command, image.error().message);
        preview = std::move(image).value();
    }
    // The picture before the tree: one file to take back if the tree cannot be written.
    OutputFiles outputs;
    if (!arguments.picture.empty()) {
        if (Status written = write_png(preview, arguments.picture); !written)
            return report_error(command, written.error().message);
        outputs.written(arguments.picture);
    }
    if (Status saved = save_tree(model, arguments.out); !saved)
        return report_error(command, saved.error().message);
    outputs.commit();
    std::cout << "tree:      " << loaded->description << "\n";
    print_tree_summary(std::cout, model);
    std::cout << "wrote:     " << arguments.out << "\n";
    if (!arguments.picture.empty()) std::cout << "picture:   " << arguments.picture << "\n";
    return 0;
}

}  // namespace

void add_generate_command(CLI::App& app, std::vector<Command>& commands) {
    auto arguments = std::make_shared<GenerateArguments>();
    CLI::App* command = app.add_subcommand("generate", "Generate a procedural tree and write it");
    command->add_option("--preset", arguments->tree.source, "Preset name")
        ->check(CLI::IsMember(preset_names()))
        ->default_str(std::string(default_preset_name()));
    arguments->tree.add_generator_options(*command);
    command->add_option("--out", arguments->out, "Output file: .glb, .gltf or .obj")->required();
    command->add_option("--picture", arguments->picture, "Also write a preview picture, .png");
    commands.push_back(
        {command, [command, arguments] { return run_generate(*command, *arguments); }});
}

}  // namespace treecage::cli
