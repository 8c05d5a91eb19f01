// libFuzzer harness: load_tree() on a .glb or .gltf file (the input's first four bytes decide:
// "glTF" is a binary container, anything else JSON). The whole import runs: tinygltf, our
// accessor checks, the hierarchy from extras or skin, inference, validate(). A tree that loads
// must pass validate().

#include <cstring>

#include "fuzz_support.hpp"
#include "treecage/engine/tree_io.hpp"
#include "treecage/model/validate.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    using namespace treecage;
    const bool binary = size >= 4 && std::memcmp(data, "glTF", 4) == 0;
    const std::string path = fuzz::write_input(binary ? "tree.glb" : "tree.gltf", data, size);
    Result<ImportedTree> tree = load_tree(path);
    if (tree) fuzz::require(validate(tree->model, "fuzz").ok());
    return 0;
}
