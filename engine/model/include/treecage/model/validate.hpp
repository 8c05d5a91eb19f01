#pragma once

#include <string>

#include "treecage/model/result.hpp"
#include "treecage/model/tree_model.hpp"

namespace treecage {

/// Checks a tree for what would break binding or export, and says what is wrong:
/// array sizes that disagree, indices out of range, NaN or infinite coordinates, an empty mesh,
/// vertices with no branch, dangling parents, cycles, a trunk that is not branch 0,
/// branch orders that do not follow their parents, skeletons with fewer than two points.
/// `where` prefixes every message (a file name, a preset).
Status validate(const TreeModel& model, const std::string& where);

}  // namespace treecage
