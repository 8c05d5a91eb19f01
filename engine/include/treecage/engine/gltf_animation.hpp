#pragma once
// Animated glTF 2.0: a baked clip (wind or growth) as morph targets driven by a `weights`
// animation channel, on top of the tree that save_tree_glb() writes (mesh with bark and leaf
// materials, branches as named nodes, the hierarchy in extras). Two encodings, described in
// docs/gltf-export.md:
//   keyframes  one target per baked frame, tent-shaped weights (at most two non-zero at any
//              time): plays in every viewer, exact at the keys.
//   cage       a few targets from an SVD of the clip's displacements, truncated at a tolerance,
//              POSITION stored as int16 (KHR_mesh_quantization): compact, and within the
//              tolerance of the bake at every key.
// Every target's weights lie in [0, 1] and the static pose (mesh.weights) is the rest tree.

#include <cstdint>
#include <string>
#include <string_view>

#include "treecage/deform/binding.hpp"
#include "treecage/engine/baked_clip.hpp"
#include "treecage/engine/gltf_io.hpp"
#include "treecage/model/result.hpp"
#include "treecage/model/tree_model.hpp"

namespace treecage {

/// How the motion is stored.
enum class GltfEncoding {
    keyframes,  ///< one POSITION + NORMAL target per frame, tent weights
    cage,       ///< SVD modes of the displacements, truncated at GltfAnimationOptions::tolerance
};

/// "keyframes", "cage".
std::string_view to_string(GltfEncoding encoding);

/// Parses "keyframes" or "cage" (exactly, lower case); anything else is an Error that lists
/// the valid names.
Result<GltfEncoding> parse_gltf_encoding(std::string_view text);

struct GltfAnimationOptions {
    GltfEncoding encoding = GltfEncoding::keyframes;
    /// cage: the largest position error allowed at any key, relative to the tree's height (the
    /// rest mesh's extent along +Y). Must be finite and ≥ 0; 0 keeps every mode (exact up to
    /// float rounding). Ignored by keyframes (exact).
    double tolerance = 1e-4;
    /// Morph NORMAL targets as well as POSITION (and the clip must have normals). keyframes:
    /// exact at the keys; cage: the clip's normals projected onto the position modes (float;
    /// more than half the file, and about twice the export time). Without them viewers light
    /// the moving tree with the rest normals.
    bool normals = true;
    /// cage: store each POSITION target as normalized int16 (KHR_mesh_quantization, marked used
    /// and required) when its largest component is ≤ 1 m, the target's scale folded into its
    /// weights: 8 bytes a vertex instead of 12. The int16 rounding counts against the tolerance
    /// (the mode count is chosen for 90 % of it); if what was written still misses the
    /// tolerance, the targets are written in float. Ignored by keyframes, and at tolerance 0.
    bool quantize = true;
    /// The static tree's nodes and extras, as save_tree_glb() writes them.
    GltfSaveOptions tree;
    /// The largest file to write; a larger export is an error found from the counts before
    /// anything big is allocated. A .glb can never exceed 4 GiB (its length field is 32 bits).
    std::uint64_t max_bytes = 0xffffffffu;
};

/// What save_animated_gltf() wrote and how close it is to the bake.
struct GltfAnimationReport {
    GltfEncoding encoding = GltfEncoding::keyframes;
    std::uint64_t bytes = 0;            ///< the file (.glb), or the .gltf and its .bin together
    std::uint64_t frames = 0;           ///< keys of the animation = frames of the clip
    std::size_t targets = 0;            ///< morph targets (cage: modes, plus one offset target)
    std::size_t modes = 0;              ///< cage: SVD modes kept; keyframes: the frame count
    std::size_t candidate_modes = 0;    ///< cage: modes the SVD had to choose from
    std::size_t quantized_targets = 0;  ///< cage: POSITION targets stored as normalized int16
    /// Largest distance between an exported and a baked vertex position at any key [m], as a
    /// glTF client computes it from the data written (base + Σ weight · decoded target).
    double max_error = 0.0;
    double max_error_relative = 0.0;  ///< max_error / height
    /// Largest |normalize(exported normal) − baked normal| at any key (unit vectors; 0 without
    /// normals).
    double max_normal_error = 0.0;
    double height = 0.0;            ///< the rest tree's height [m] (what tolerance scales)
    double duration_seconds = 0.0;  ///< frames / fps: the clip's length
    double bytes_per_second = 0.0;  ///< bytes / duration_seconds
    double seconds = 0.0;           ///< wall time of the export
    /// Where the cage encoding's modes came from: "controls" (SVD of the frames × cage
    /// coordinates controls; targets from the binding, or projected from the positions when no
    /// binding was given) or "positions" (SVD of the frames × vertex coordinates displacements,
    /// through the frames × frames Gram matrix: growth clips, and wind clips whose controls do
    /// not reproduce their positions). "keyframes" for the keyframes encoding.
    std::string basis;
};

/// Checks the sizes an export of these counts would have before anything is allocated:
/// vertex and index counts that 32-bit glTF indices cannot address, and a file larger than
/// `max_bytes` (`targets` morph targets of #V POSITION (and NORMAL) vec3s, plus the base mesh and
/// the weights). The error says which count is too large and by how much.
Status check_animated_gltf_counts(std::uint64_t vertices, std::uint64_t indices,
                                  std::uint64_t frames, std::uint64_t targets, bool normals,
                                  std::uint64_t max_bytes);

/// Writes `model` animated by `clip` as glTF 2.0 to `path` (.glb: binary; .gltf: JSON with a
/// .bin beside it). The animation "wind" or "growth" has one key per frame at f / fps seconds
/// (linear interpolation) and targets the weights of node "tree" (node 0). The base mesh is the
/// rest tree; `mesh.weights` are zero, so a static viewer shows the rest tree.
///
/// `binding`: the binding the wind clip was baked with (build_wind_clip_binding()); with it the
/// cage encoding builds its targets from the cage weights (x = rest + W·controls, exact and
/// fast). May be null: the targets are then projected from the baked positions (still exact for
/// a wind clip, since positions are linear in the controls). Ignored by keyframes and growth.
///
/// Errors, with nothing written: a clip with zero frames, that fails validate_baked_clip(), or
/// whose vertex count differs from the model's, a binding that does not fit the clip, a clip
/// without normals when normals are asked for, a tolerance that is NaN or negative, counts too
/// large for glTF (see check_animated_gltf_counts()), a cage encoding of more than 4096 frames
/// that needs the positions basis, a path that does not end in .glb or .gltf, an unwritable
/// path (the message names it). Files appear whole or not at all. Precondition: validate(model)
/// passed.
Result<GltfAnimationReport> save_animated_gltf(const TreeModel& model, const BakedClip& clip,
                                               const Binding* binding, const std::string& path,
                                               const GltfAnimationOptions& options = {});

}  // namespace treecage
