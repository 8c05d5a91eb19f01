#include "cli.hpp"

#include <cmath>
#include <filesystem>
#include <iostream>
#include <sstream>

#include "treecage/engine/generator.hpp"

namespace treecage::cli {

int report_error(const CLI::App& command, const std::string& message) {
    std::string where = command.get_name();
    for (const CLI::App* parent = command.get_parent(); parent; parent = parent->get_parent())
        where = parent->get_name() + " " + where;
    std::cerr << where << ": error: " << message << "\n";
    return exit_failure;
}

namespace {

// Parses `text` as a finite number; an empty message means it is one.
std::string parse_finite(const std::string& text, double& value) {
    try {
        std::size_t used = 0;
        value = std::stod(text, &used);
        if (used != text.size()) return "'" + text + "' is not a number";
    } catch (const std::exception&) {
        return "'" + text + "' is not a number";
    }
    if (!std::isfinite(value)) return "'" + text + "' is not a finite number";
    return {};
}

}  // namespace

CLI::Validator finite_in(double min, double max) {
    std::ostringstream description;
    description << "in [" << min << ", " << max << "]";
    return CLI::Validator(
        [min, max](std::string& text) -> std::string {
            double value = 0.0;
            if (std::string wrong = parse_finite(text, value); !wrong.empty()) return wrong;
            if (value < min || value > max) {
                std::ostringstream out;
                out << text << " is outside [" << min << ", " << max << "]";
                return out.str();
            }
            return {};
        },
        description.str());
}

CLI::Validator positive_up_to(double max) {
    std::ostringstream description;
    description << "in (0, " << max << "]";
    return CLI::Validator(
        [max](std::string& text) -> std::string {
            double value = 0.0;
            if (std::string wrong = parse_finite(text, value); !wrong.empty()) return wrong;
            if (value <= 0.0) return text + " is not positive";
            if (value > max) {
                std::ostringstream out;
                out << text << " is more than " << max;
                return out.str();
            }
            return {};
        },
        description.str());
}

OutputFiles::~OutputFiles() {
    for (const std::string& path : paths_) {
        std::error_code ignored;
        std::filesystem::remove(path, ignored);
    }
}

void OutputFiles::written(std::string path) {
    if (!path.empty()) paths_.push_back(std::move(path));
}

void TreeArguments::add_generator_options(CLI::App& command, const std::string& seed_option) {
    command.add_option(seed_option, seed, "Random seed of the procedural tree")
        ->capture_default_str();
    command
        .add_option("--detail", detail,
                    "Mesh detail: 1 = real-time; apple 10.5 / birch 5.5 = over a million vertices")
        ->check(finite_in(0.01, 64.0))
        ->capture_default_str();
    command.add_flag("!--no-leaves", leaves, "Generate the tree without leaves");
    command.add_option("--skeleton", skeleton,
                       "Sidecar skeleton JSON for an imported mesh (docs/skeleton-format.md)");
}

Result<LoadedTree> load_tree_argument(const TreeArguments& arguments) {
    const std::string source =
        arguments.source.empty() ? std::string(default_preset_name()) : arguments.source;
    Result<TreeParameters> preset = preset_parameters(source);
    if (preset.ok()) {
        GenerateOptions options;
        options.seed = arguments.seed;
        options.detail = arguments.detail;
        options.leaves = arguments.leaves;
        Result<TreeModel> model = generate_tree(*preset, options);
        if (!model) return model.error();
        std::ostringstream description;
        description << "preset " << source << " (seed " << arguments.seed << ", detail "
                    << arguments.detail << (arguments.leaves ? "" : ", no leaves") << ")";
        ImportedTree imported;
        imported.model = std::move(model).value();
        return LoadedTree{std::move(imported), description.str(), true};
    }
    if (!std::filesystem::exists(source) && source.find('.') == std::string::npos) {
        std::ostringstream message;
        message << "'" << source << "' is neither a file nor a preset (presets:";
        for (const std::string& name : preset_names())
            message << " " << name;
        message << ")";
        return Error{message.str()};
    }
    LoadOptions options;
    if (!arguments.skeleton.empty()) options.skeleton_path = arguments.skeleton;
    Result<ImportedTree> imported = load_tree(source, options);
    if (!imported) return imported.error();
    return LoadedTree{std::move(imported).value(), source, false};
}

}  // namespace treecage::cli
