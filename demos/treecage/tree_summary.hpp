#pragma once

#include <ostream>

#include "treecage/model/tree_model.hpp"

namespace treecage::cli {

/// Prints branches per order, vertices (bark/leaf), triangles, bounds and height.
void print_tree_summary(std::ostream& out, const TreeModel& model);

}  // namespace treecage::cli
