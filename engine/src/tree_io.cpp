#include "treecage/engine/tree_io.hpp"

#include <algorithm>
#include <cctype>
#include <filesystem>

#include "treecage/model/validate.hpp"

namespace treecage {
namespace {

std::string extension_of(const std::string& path) {
    std::string extension = std::filesystem::path(path).extension().string();
    std::transform(extension.begin(), extension.end(), extension.begin(),
                   [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    return extension;
}

// The sidecar to use when none was named: <stem>.skeleton.json, then <file>.skeleton.json.
std::optional<std::string> default_sidecar(const std::string& path) {
    std::error_code ignored;
    for (const std::string& candidate : {default_skeleton_path(path), path + ".skeleton.json"})
        if (std::filesystem::is_regular_file(candidate, ignored)) return candidate;
    return std::nullopt;
}

}  // namespace

std::string_view to_string(HierarchySource source) {
    switch (source) {
        case HierarchySource::treecage_extras:
            return "treecage extras";
        case HierarchySource::gltf_skin:
            return "glTF skin";
        case HierarchySource::skeleton_file:
            return "skeleton file";
        case HierarchySource::inference:
            return "inference";
    }
    return "inference";
}

Result<ImportedTree> load_tree(const std::string& path, const LoadOptions& options) {
    const std::string extension = extension_of(path);
    if (extension != ".glb" && extension != ".gltf" && extension != ".obj")
        return Error{path + ": unknown file type '" + extension +
                     "'; treecage reads .glb, .gltf and .obj"};
    {
        std::error_code code;
        if (!std::filesystem::exists(path, code)) return Error{path + ": no such file"};
    }

    ImportedTree result;
    ImportReport& report = result.report;
    ImportedMesh mesh;
    std::optional<TreeModel> carried;
    if (extension == ".obj") {
        Result<ImportedMesh> read = read_obj(path);
        if (!read) return read.error();
        mesh = std::move(*read);
    } else {
        Result<GltfContents> read = read_gltf(path);
        if (!read) return read.error();
        report.notes = std::move(read->notes);
        mesh = std::move(read->mesh);
        if (read->hierarchy != GltfContents::Hierarchy::none) {
            report.hierarchy_source = read->hierarchy == GltfContents::Hierarchy::skin
                                          ? HierarchySource::gltf_skin
                                          : HierarchySource::treecage_extras;
            carried = std::move(read->tree);
        }
    }

    // An explicitly named skeleton file wins; the default sidecar only fills in for a mesh
    // that carries no hierarchy.
    std::optional<std::string> skeleton_path = options.skeleton_path;
    if (!skeleton_path && !carried) skeleton_path = default_sidecar(path);
    if (skeleton_path) {
        Result<SkeletonFile> skeleton = read_skeleton_file(*skeleton_path);
        if (!skeleton) return skeleton.error();
        if (carried)
            report.notes.push_back("the file's own " +
                                   std::string(to_string(report.hierarchy_source)) +
                                   " was replaced by " + *skeleton_path);
        Result<TreeModel> applied = apply_skeleton_file(*skeleton, mesh, path, report.notes);
        if (!applied) return applied.error();
        result.model = std::move(*applied);
        report.hierarchy_source = HierarchySource::skeleton_file;
        report.skeleton_path = *skeleton_path;
    } else if (carried) {
        result.model = std::move(*carried);
    } else {
        Result<InferredTree> inferred = infer_hierarchy(mesh, path);
        if (!inferred) return inferred.error();
        result.model = std::move(inferred->model);
        report.hierarchy_source = HierarchySource::inference;
        report.unattached = inferred->report.unattached;
        report.inference = std::move(inferred->report);
    }
    if (Status valid = validate(result.model, path); !valid) return valid.error();
    return result;
}

Status save_tree(const TreeModel& model, const std::string& path) {
    const std::string extension = extension_of(path);
    if (extension == ".glb" || extension == ".gltf") return save_tree_glb(model, path);
    if (extension == ".obj") return save_tree_obj(model, path);
    return Error{path + ": unknown file type '" + extension +
                 "'; treecage writes .glb, .gltf and .obj"};
}

}  // namespace treecage
