#pragma once
// Private to the engine: the glTF document of a tree as save_tree_glb() writes it, the helpers
// that append binary data to it, and the writer that serialises it. save_animated_gltf()
// (gltf_animation.cpp) builds the same document and adds morph targets and an animation.

#include <tiny_gltf.h>

#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>

#include <nlohmann/json.hpp>

#include "treecage/engine/gltf_io.hpp"
#include "treecage/model/result.hpp"
#include "treecage/model/tree_model.hpp"

namespace treecage::gltf_detail {

/// A tree's glTF before serialisation: one buffer (buffers[0].data holds all binary data), one
/// mesh "tree" with a primitive per material sharing its vertex attributes, the mesh's node
/// (node 0, named "tree") and the branch nodes.
struct TreeDocument {
    tinygltf::Model gltf;
    /// Asset-level extras, added to the JSON after tinygltf wrote it (tinygltf's Value copies
    /// nested objects at every level while writing: far too slow for a big tree). Null: none.
    nlohmann::json extras;
};

/// Builds the document of save_tree_glb(). Precondition: validate(model) passed.
TreeDocument build_tree_document(const TreeModel& model, const GltfSaveOptions& options);

/// Appends `size` zero bytes to buffer 0 as a new buffer view, 4-byte aligned; `target` is the
/// bufferView.target (0: none, e.g. animation data). Returns the view's index; its bytes start
/// at gltf.buffers[0].data.data() + view.byteOffset (valid until the buffer grows again).
int add_zero_view(tinygltf::Model& gltf, std::size_t size, int target);

/// An accessor of `count` elements over view `view` (offset 0). Returns its index.
int add_view_accessor(tinygltf::Model& gltf, int view, int component_type, int type,
                      std::size_t count);

/// Binary bytes a buffer view of `size` bytes adds, alignment padding included.
constexpr std::uint64_t padded_size(std::uint64_t size) {
    return (size + 3) / 4 * 4;
}

/// The largest a .glb can be: its header stores the length in 32 bits.
constexpr std::uint64_t max_glb_bytes = 0xffffffffu;

/// Checks that `path` ends in .glb or .gltf (case-insensitive); the error names the path.
Status check_gltf_extension(const std::string& path);

/// Serialises `document` to `path`: binary when it ends in .glb, JSON + <stem>.bin beside it
/// when it ends in .gltf. `edit`, when given, changes the JSON before it is written (e.g. mesh
/// extras). Every file is written through AtomicFile: all appear or none. Returns the bytes
/// written (both files for .gltf). Errors name the path: a bad extension, a .glb over 4 GiB, a
/// folder that does not exist, no permission, a full disk. The buffer's data is left in place.
Result<std::uint64_t> write_document(const std::string& path, TreeDocument& document,
                                     const std::function<void(nlohmann::json&)>& edit = {});

}  // namespace treecage::gltf_detail
