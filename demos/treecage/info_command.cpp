// treecage info: what a tree file (or preset) holds and how its hierarchy was
// found.

#include <iostream>
#include <memory>

#include "cli.hpp"
#include "tree_summary.hpp"

namespace treecage::cli {
namespace {

// Where the hierarchy came from and, for an inferred one, what inference did.
void print_hierarchy_report(std::ostream& out, const LoadedTree& loaded) {
    if (loaded.generated) {
        out << "hierarchy: from the generator\n";
        return;
    }
    const ImportReport& report = loaded.tree.report;
    out << "hierarchy: " << to_string(report.hierarchy_source);
    if (!report.skeleton_path.empty()) out << " (" << report.skeleton_path << ")";
    out << "\n";
    if (report.inference) {
        const InferenceReport& inference = *report.inference;
        out << "inference: " << inference.components << " connected pieces ("
            << inference.welded_vertices << " vertices welded by position) -> "
            << inference.branches << " branches, " << inference.leaves << " leaves/small parts";
        if (inference.loose_vertices) out << ", " << inference.loose_vertices << " loose vertices";
        out << "\n";
    }
    for (const std::string& note : report.notes)
        out << "note:      " << note << "\n";
    for (const std::string& part : report.unattached)
        out << "unattached: " << part << "\n";
}

}  // namespace

void add_info_command(CLI::App& app, std::vector<Command>& commands) {
    auto arguments = std::make_shared<TreeArguments>();
    CLI::App* command =
        app.add_subcommand("info", "Describe a tree file (.glb, .gltf, .obj) or a preset");
    command->add_option("tree", arguments->source, "File or preset name")->required();
    arguments->add_generator_options(*command);

    commands.push_back({command, [command, arguments]() {
                            Result<LoadedTree> loaded = load_tree_argument(*arguments);
                            if (!loaded) return report_error(*command, loaded.error().message);
                            std::cout << "tree:      " << loaded->description << "\n";
                            print_tree_summary(std::cout, loaded->tree.model);
                            print_hierarchy_report(std::cout, *loaded);
                            return 0;
                        }});
}

}  // namespace treecage::cli
