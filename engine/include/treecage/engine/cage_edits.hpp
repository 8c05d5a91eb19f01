#pragma once
// Scripted cage-vertex edits: the paper's interactive moves written down, so that a deformation
// can be replayed from the command line and saved from the viewer. Format: docs/cage-edits.md.

#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include <glm/vec3.hpp>

#include "treecage/deform/cage_carrier.hpp"
#include "treecage/deform/cage_rig.hpp"
#include "treecage/model/result.hpp"
#include "treecage/model/tree_model.hpp"

namespace treecage {

/// One edit: move some vertices of one cage, to an absolute position or by an offset.
struct CageEdit {
    enum class Kind { position, offset };
    std::uint32_t cage = 0;               ///< index into CageRig::cages
    std::vector<std::uint32_t> vertices;  ///< the cage's own vertex indices, at least one
    Kind kind = Kind::offset;
    glm::vec3 value{0.0f};  ///< metres, world frame
};

/// Parses edits (JSON text) against the rig they will be applied to. A cage is named by index or
/// by the name of the branch it is built around ("trunk"); vertices by "vertex": k,
/// "vertices": [k, ...] or "ring": "top" | "bottom" | slice index along the cage's axis.
/// Errors say which edit and field is wrong: malformed JSON (with its byte offset), a cage or
/// vertex that does not exist, a "position" for more than one vertex, a non-finite number.
/// `where` (the file name) prefixes every message.
Result<std::vector<CageEdit>> parse_cage_edits(std::string_view json_text, const std::string& where,
                                               const CageRig& rig, const TreeModel& model);

/// Reads and parses an edits file; a missing or unreadable file is an error naming it.
Result<std::vector<CageEdit>> read_cage_edits(const std::string& path, const CageRig& rig,
                                              const TreeModel& model);

/// Writes edits as JSON that parse_cage_edits reads back (cages by index, vertices as lists).
std::string cage_edits_json(std::span<const CageEdit> edits);

/// The vertices of ring `slice` of a cage (0 = at the branch's base, segments = at its tip),
/// found from their position along the cage's axis. Empty if the slice does not exist.
std::vector<std::uint32_t> cage_ring_vertices(const CageRig& rig, std::uint32_t cage, int slice);

/// Applies edits in order to the cage offsets that `carrier` turns into cage positions
/// (cage_carrier.hpp: a root cage's offsets are world displacements, a child cage's are in its
/// carried frame). Edit values are world-frame: an "offset" moves the vertices by that vector
/// as they are carried now, a "position" puts the vertex exactly there, given the edits before
/// it. Vertices that a parent edit carries follow it. offsets: #K×3, updated in place.
/// Precondition: the edits were parsed for the carrier's rig.
void apply_cage_edits(std::span<const CageEdit> edits, const CageCarrier& carrier,
                      std::span<float> offsets);

}  // namespace treecage
