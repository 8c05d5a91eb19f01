// libFuzzer harness: skeleton JSON through parse_skeleton_file(), and a skeleton that parses
// applied to a fixed mesh (a generated bark-only birch at low detail, with its vertices grouped
// by branch name) with apply_skeleton_file(). A tree that comes out must pass validate().

#include "fuzz_support.hpp"
#include "treecage/engine/generator.hpp"
#include "treecage/engine/skeleton_file.hpp"
#include "treecage/model/validate.hpp"

namespace {

// The generated tree as an importer would hand it over: arrays, groups named after branches.
treecage::ImportedMesh make_mesh() {
    using namespace treecage;
    GenerateOptions options;
    options.detail = 0.1f;
    options.leaves = false;
    const TreeModel tree = generate_tree(preset_parameters("birch").value(), options).value();
    const Mesh& m = tree.mesh;
    ImportedMesh mesh;
    mesh.positions = m.positions;
    mesh.normals = m.normals;
    mesh.uvs = m.uvs;
    mesh.indices = m.indices;
    mesh.materials = m.materials;
    mesh.groups = m.branch_ids;
    for (const Branch& branch : tree.branches)
        mesh.group_names.push_back(branch.name);
    return mesh;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    using namespace treecage;
    static const ImportedMesh mesh = make_mesh();
    const std::string_view text(reinterpret_cast<const char*>(data), size);
    Result<SkeletonFile> skeleton = parse_skeleton_file(text, "fuzz.skeleton.json");
    if (!skeleton) return 0;
    std::vector<std::string> notes;
    Result<TreeModel> tree = apply_skeleton_file(*skeleton, mesh, "fuzz.skeleton.json", notes);
    if (tree) fuzz::require(validate(*tree, "fuzz").ok());
    return 0;
}
