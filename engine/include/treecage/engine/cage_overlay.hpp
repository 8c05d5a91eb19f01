#pragma once
// Cages drawn over a picture: one line set per cage level, coloured by level.

#include <span>
#include <vector>

#include "treecage/deform/cage_rig.hpp"
#include "treecage/engine/software_renderer.hpp"

namespace treecage {

/// The edges of every cage (each edge once) at the given cage vertex positions (#K×3, the rig's
/// flat layout: rest_vertices or a frame's deformed cage positions), one LineSet per level:
/// the root cage amber, level 1 cyan, deeper levels magenta, then lighter shades.
std::vector<LineSet> cage_line_sets(const CageRig& rig, std::span<const float> cage_positions);

}  // namespace treecage
