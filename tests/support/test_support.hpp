#pragma once
// Fixtures shared by the tests: scratch folders and small hand-built trees with known answers.

#include <filesystem>
#include <string>

#include "treecage/model/tree_model.hpp"

namespace treecage::test {

/// A fresh empty folder under the system temp dir, removed when the object goes.
class ScratchDir {
public:
    explicit ScratchDir(const std::string& name);
    ~ScratchDir();
    const std::filesystem::path& path() const { return path_; }
    std::string file(const std::string& name) const { return (path_ / name).string(); }

private:
    std::filesystem::path path_;
};

/// A tube of `sides` × `rings` vertices around a straight skeleton from `base` to `tip`, with
/// end caps, appended to `model` as a new branch with the given parent and order.
/// Returns the new branch's index.
std::uint32_t add_tube_branch(TreeModel& model, glm::vec3 base, glm::vec3 tip, float base_radius,
                              float tip_radius, std::int32_t parent, float attach_parameter,
                              int sides = 8, int rings = 6);

/// A trunk with two limbs and one twig on the first limb: 4 branches, orders 1–3.
TreeModel small_tree();

/// Result of running a program: its exit code and everything it printed.
struct CommandResult {
    int exit_code = -1;
    std::string output;  ///< stdout and stderr together
};

/// Runs a shell command line and captures its output.
CommandResult run_command(const std::string& command_line);

}  // namespace treecage::test
