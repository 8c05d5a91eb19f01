// libFuzzer harness: OBJ text through parse_obj() in memory, then the whole import of the same
// text as a file, load_tree() (groups or inference, validate()). A parsed mesh must satisfy
// check_imported_mesh(), and a loaded tree validate().

#include "fuzz_support.hpp"
#include "treecage/engine/obj_io.hpp"
#include "treecage/engine/tree_io.hpp"
#include "treecage/model/validate.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    using namespace treecage;
    const std::string_view text(reinterpret_cast<const char*>(data), size);
    Result<ImportedMesh> mesh = parse_obj(text, "fuzz.obj");
    if (!mesh) return 0;  // load_tree() would only fail the same way
    fuzz::require(check_imported_mesh(*mesh, "fuzz.obj").ok());
    Result<ImportedTree> tree = load_tree(fuzz::write_input("tree.obj", data, size));
    if (tree) fuzz::require(validate(tree->model, "fuzz").ok());
    return 0;
}
