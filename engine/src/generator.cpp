// The generator's public face: presets, parameter checks, and generate_tree().

#include "treecage/engine/generator.hpp"

#include <cmath>
#include <sstream>

#include "generator_internal.hpp"

namespace treecage {
namespace {

constexpr std::size_t max_levels = 4;
constexpr std::size_t max_vertices = 50'000'000;
constexpr float max_detail = 64.0f;

// An apple tree (the paper's Fig. 4): a short, stout trunk that splits into a few strong limbs
// spreading at 55–70°, which curve up toward their tips; crooked fruiting wood on them.
TreeParameters apple() {
    TreeParameters p;
    p.trunk_height = 2.4f;
    p.trunk_radius = 0.06f;  // a 12 cm trunk: a 3.6 m semi-dwarf apple (docs/simulation.md §8.1)
    p.trunk_flare = 0.35f;
    p.trunk_flare_height = 0.35f;
    p.trunk_lean_deg = 4.0f;
    p.trunk_wander = 0.2f;
    p.trunk_tropism = 0.3f;
    p.trunk_segments = 20;
    p.pipe_exponent = 2.5f;
    p.bud_load = 0.08f;

    BranchLevel limbs;
    limbs.nodes_per_metre = 5.5f;
    limbs.span_start = 0.38f;
    limbs.span_end = 0.92f;
    limbs.position_jitter = 0.5f;
    limbs.azimuth_jitter_deg = 12.0f;
    limbs.length_ratio = 1.1f;
    limbs.length_taper = 0.45f;
    limbs.length_jitter = 0.15f;
    limbs.angle_start_deg = 68.0f;
    limbs.angle_end_deg = 45.0f;
    limbs.angle_jitter_deg = 6.0f;
    limbs.tropism_base = 0.25f;
    limbs.tropism_tip = 0.05f;
    limbs.wander = 0.45f;
    limbs.segments = 16;

    BranchLevel wood;  // order 3
    wood.nodes_per_metre = 5.0f;
    wood.span_start = 0.12f;
    wood.span_end = 0.95f;
    wood.length_ratio = 0.45f;
    wood.length_taper = 0.6f;
    wood.length_jitter = 0.25f;
    wood.angle_start_deg = 55.0f;
    wood.angle_end_deg = 40.0f;
    wood.angle_jitter_deg = 12.0f;
    wood.tropism_base = 0.4f;
    wood.tropism_tip = 0.0f;
    wood.wander = 0.7f;
    wood.segments = 8;

    BranchLevel twigs;  // order 4
    twigs.nodes_per_metre = 14.0f;
    twigs.span_start = 0.1f;
    twigs.span_end = 1.0f;
    twigs.length_ratio = 0.28f;
    twigs.length_taper = 0.5f;
    twigs.length_jitter = 0.3f;
    twigs.angle_start_deg = 50.0f;
    twigs.angle_end_deg = 40.0f;
    twigs.angle_jitter_deg = 15.0f;
    twigs.tropism_base = 0.6f;
    twigs.tropism_tip = 0.3f;
    twigs.wander = 0.9f;
    twigs.segments = 4;
    p.levels = {limbs, wood, twigs};

    p.leaves_per_metre = 35.0f;
    p.leaf_span_start = 0.25f;
    p.leaf_length = 0.075f;
    p.leaf_width = 0.045f;
    p.petiole_length = 0.012f;
    p.leaf_angle_deg = 50.0f;
    p.leaf_droop = 0.35f;
    return p;
}

// A silver birch (the paper's Fig. 5): a tall, slender trunk to the apex, many thin limbs that
// rise and arch over, and long pendulous twigs hanging from them.
TreeParameters birch() {
    TreeParameters p;
    p.trunk_height = 14.0f;
    p.trunk_radius = 0.16f;
    p.trunk_flare = 0.25f;
    p.trunk_flare_height = 0.6f;
    p.trunk_lean_deg = 2.0f;
    p.trunk_wander = 0.05f;
    p.trunk_tropism = 0.15f;
    p.trunk_segments = 32;
    p.pipe_exponent = 2.4f;
    p.bud_load = 0.05f;

    BranchLevel limbs;
    limbs.nodes_per_metre = 3.2f;
    limbs.span_start = 0.28f;
    limbs.span_end = 0.97f;
    limbs.length_ratio = 0.32f;
    limbs.length_taper = 0.75f;
    limbs.length_jitter = 0.2f;
    limbs.angle_start_deg = 55.0f;
    limbs.angle_end_deg = 30.0f;
    limbs.angle_jitter_deg = 8.0f;
    limbs.tropism_base = 0.25f;
    limbs.tropism_tip = -1.0f;
    limbs.wander = 0.25f;
    limbs.segments = 14;

    BranchLevel sprays;  // order 3
    sprays.nodes_per_metre = 3.4f;
    sprays.span_start = 0.15f;
    sprays.span_end = 0.98f;
    sprays.length_ratio = 0.45f;
    sprays.length_taper = 0.5f;
    sprays.length_jitter = 0.25f;
    sprays.angle_start_deg = 55.0f;
    sprays.angle_end_deg = 45.0f;
    sprays.angle_jitter_deg = 10.0f;
    sprays.tropism_base = -0.8f;
    sprays.tropism_tip = -2.0f;
    sprays.wander = 0.4f;
    sprays.segments = 8;

    BranchLevel twigs;  // order 4, pendulous
    twigs.nodes_per_metre = 5.0f;
    twigs.span_start = 0.1f;
    twigs.span_end = 1.0f;
    twigs.length_ratio = 0.55f;
    twigs.length_taper = 0.3f;
    twigs.length_jitter = 0.3f;
    twigs.angle_start_deg = 45.0f;
    twigs.angle_end_deg = 45.0f;
    twigs.angle_jitter_deg = 12.0f;
    twigs.tropism_base = -4.0f;
    twigs.tropism_tip = -6.0f;
    twigs.wander = 0.5f;
    twigs.segments = 4;
    p.levels = {limbs, sprays, twigs};

    p.leaves_per_metre = 9.0f;
    p.leaf_span_start = 0.2f;
    p.leaf_length = 0.05f;
    p.leaf_width = 0.035f;
    p.petiole_length = 0.01f;
    p.leaf_angle_deg = 55.0f;
    p.leaf_droop = 0.7f;
    return p;
}

/// Collects the first thing wrong with the parameters, named as the user would write it.
class Checker {
public:
    bool ok() const { return message_.empty(); }
    const std::string& message() const { return message_; }

    /// lo ≤ value ≤ hi, or lo < value when `open_low` (and value < hi when `open_high`).
    void range(const std::string& name, double value, double lo, double hi, bool open_low = false,
               bool open_high = false) {
        if (!ok()) return;
        const bool good = std::isfinite(value) && (open_low ? value > lo : value >= lo) &&
                          (open_high ? value < hi : value <= hi);
        if (good) return;
        std::ostringstream out;
        out << "tree parameter " << name << " = " << value << ": must be a finite number in "
            << (open_low ? "(" : "[") << lo << ", " << hi << (open_high ? ")" : "]");
        message_ = out.str();
    }
    void fail(const std::string& text) {
        if (ok()) message_ = text;
    }

private:
    std::string message_;
};

std::string check_parameters(const TreeParameters& p) {
    Checker c;
    c.range("trunk_height", p.trunk_height, 0.0, 200.0, true);
    c.range("trunk_radius", p.trunk_radius, 0.0, 10.0, true);
    c.range("trunk_flare", p.trunk_flare, 0.0, 5.0);
    c.range("trunk_flare_height", p.trunk_flare_height, 0.0, 200.0);
    c.range("trunk_lean_deg", p.trunk_lean_deg, 0.0, 80.0);
    c.range("trunk_wander", p.trunk_wander, 0.0, 100.0);
    c.range("trunk_tropism", p.trunk_tropism, -100.0, 100.0);
    c.range("trunk_segments", p.trunk_segments, 1, 1024);
    c.range("pipe_exponent", p.pipe_exponent, 1.5, 3.5);
    c.range("bud_load", p.bud_load, 0.0, 100.0, true);
    if (p.levels.size() > max_levels)
        c.fail("tree parameter levels has " + std::to_string(p.levels.size()) +
               " entries; at most " + std::to_string(max_levels) + " (orders 2 to 5)");
    for (std::size_t i = 0; i < p.levels.size() && c.ok(); ++i) {
        const BranchLevel& l = p.levels[i];
        const std::string at = "levels[" + std::to_string(i) + "].";
        c.range(at + "nodes_per_metre", l.nodes_per_metre, 0.0, 1000.0);
        c.range(at + "whorl", l.whorl, 1, 32);
        c.range(at + "span_start", l.span_start, 0.0, 1.0, false, true);
        c.range(at + "span_end", l.span_end, l.span_start, 1.0, true);
        c.range(at + "divergence_deg", l.divergence_deg, -360.0, 360.0);
        c.range(at + "azimuth_jitter_deg", l.azimuth_jitter_deg, 0.0, 180.0);
        c.range(at + "position_jitter", l.position_jitter, 0.0, 0.9);
        c.range(at + "length_ratio", l.length_ratio, 0.0, 10.0, true);
        c.range(at + "length_taper", l.length_taper, 0.0, 1.0);
        c.range(at + "length_jitter", l.length_jitter, 0.0, 0.9);
        c.range(at + "angle_start_deg", l.angle_start_deg, 0.0, 180.0);
        c.range(at + "angle_end_deg", l.angle_end_deg, 0.0, 180.0);
        c.range(at + "angle_jitter_deg", l.angle_jitter_deg, 0.0, 90.0);
        c.range(at + "tropism_base", l.tropism_base, -100.0, 100.0);
        c.range(at + "tropism_tip", l.tropism_tip, -100.0, 100.0);
        c.range(at + "wander", l.wander, 0.0, 100.0);
        c.range(at + "segments", l.segments, 1, 1024);
    }
    c.range("leaves_per_metre", p.leaves_per_metre, 0.0, 1000.0);
    c.range("leaf_span_start", p.leaf_span_start, 0.0, 1.0, false, true);
    c.range("leaf_length", p.leaf_length, 0.0, 10.0, true);
    c.range("leaf_width", p.leaf_width, 0.0, 10.0, true);
    c.range("petiole_length", p.petiole_length, 0.0, 10.0);
    c.range("leaf_angle_deg", p.leaf_angle_deg, 0.0, 180.0);
    c.range("leaf_droop", p.leaf_droop, 0.0, 1.0);
    c.range("leaf_divergence_deg", p.leaf_divergence_deg, -360.0, 360.0);
    return c.message();
}

}  // namespace

std::vector<std::string> preset_names() {
    return {"apple", "birch"};
}

std::string_view default_preset_name() {
    return "apple";
}

Result<TreeParameters> preset_parameters(std::string_view name) {
    if (name == "apple") return apple();
    if (name == "birch") return birch();
    std::string valid;
    for (const std::string& preset : preset_names())
        valid += (valid.empty() ? "" : ", ") + preset;
    return Error{"unknown tree preset '" + std::string(name) + "'; the presets are: " + valid};
}

Result<TreeModel> generate_tree(const TreeParameters& parameters, const GenerateOptions& options) {
    if (const std::string problem = check_parameters(parameters); !problem.empty())
        return Error{problem};
    if (!(std::isfinite(options.detail) && options.detail > 0.0f && options.detail <= max_detail)) {
        std::ostringstream out;
        out << "generate option detail = " << options.detail << ": must be a finite number in (0, "
            << max_detail << "]";
        return Error{out.str()};
    }
    Result<generator_detail::Structure> structure =
        generator_detail::grow_structure(parameters, options.seed, options.leaves);
    if (!structure) return structure.error();
    const generator_detail::MeshCounts counts =
        generator_detail::count_mesh(*structure, options.detail);
    if (counts.vertices > max_vertices) {
        std::ostringstream out;
        out << "generate option detail = " << options.detail << ": the mesh would have "
            << counts.vertices << " vertices, more than the limit of " << max_vertices
            << "; lower detail";
        return Error{out.str()};
    }
    return generator_detail::build_model(*structure, parameters, options.detail);
}

}  // namespace treecage
