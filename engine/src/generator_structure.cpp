// The generator's structure stage: which branches exist, their skeletons, radii and leaves.
// Nothing here knows the detail value, so the tessellation can never change the tree.

#include <algorithm>
#include <cmath>
#include <string>

#include "generator_internal.hpp"

namespace treecage::generator_detail {

// ---------------------------------------------------------------------------------------------
// Deterministic math

double length(Vec3 a) {
    return std::sqrt(dot(a, a));  // IEEE: correctly rounded
}

Vec3 normalize_or(Vec3 a, Vec3 fallback) {
    const double len = length(a);
    return len > 1e-12 ? (1.0 / len) * a : fallback;
}

namespace {

// π/2 in two parts (fdlibm's pio2_1 has 33 significant bits, so k·pio2_1 is exact for
// |k| < 2^20): the reduction x − k·π/2 loses nothing on the angles a tree uses.
constexpr double two_over_pi = 6.36619772367581382433e-01;
constexpr double pio2_1 = 1.57079632673412561417e+00;
constexpr double pio2_1t = 6.07710050650619224932e-11;

// Taylor series on |r| ≤ π/4 in Horner form; truncation error below 1e-17.
double sin_kernel(double r) {
    const double r2 = r * r;
    double p = 1.0 / 355687428096000.0;  // 1/17!
    p = -1.0 / 1307674368000.0 + r2 * p;
    p = 1.0 / 6227020800.0 + r2 * p;
    p = -1.0 / 39916800.0 + r2 * p;
    p = 1.0 / 362880.0 + r2 * p;
    p = -1.0 / 5040.0 + r2 * p;
    p = 1.0 / 120.0 + r2 * p;
    p = -1.0 / 6.0 + r2 * p;
    return r + r * (r2 * p);
}

double cos_kernel(double r) {
    const double r2 = r * r;
    double p = -1.0 / 6402373705728000.0;  // −1/18!
    p = 1.0 / 20922789888000.0 + r2 * p;
    p = -1.0 / 87178291200.0 + r2 * p;
    p = 1.0 / 479001600.0 + r2 * p;
    p = -1.0 / 3628800.0 + r2 * p;
    p = 1.0 / 40320.0 + r2 * p;
    p = -1.0 / 720.0 + r2 * p;
    p = 1.0 / 24.0 + r2 * p;
    p = -0.5 + r2 * p;
    return 1.0 + r2 * p;
}

// x = k·π/2 + r with |r| ≲ π/4; returns r and the quadrant k mod 4.
double reduce_quarter_turns(double x, int& quadrant) {
    const double k = std::floor(x * two_over_pi + 0.5);
    quadrant = static_cast<int>(static_cast<long long>(k) & 3);
    return (x - k * pio2_1) - k * pio2_1t;
}

constexpr double ln2_hi = 6.93147180369123816490e-01;  // low bits zero: e·ln2_hi is exact
constexpr double ln2_lo = 1.90821492927058770002e-10;

}  // namespace

double det_sin(double x) {
    int q = 0;
    const double r = reduce_quarter_turns(x, q);
    switch (q) {
        case 0:
            return sin_kernel(r);
        case 1:
            return cos_kernel(r);
        case 2:
            return -sin_kernel(r);
        default:
            return -cos_kernel(r);
    }
}

double det_cos(double x) {
    int q = 0;
    const double r = reduce_quarter_turns(x, q);
    switch (q) {
        case 0:
            return cos_kernel(r);
        case 1:
            return -sin_kernel(r);
        case 2:
            return -cos_kernel(r);
        default:
            return sin_kernel(r);
    }
}

double det_log(double x) {
    // x = m·2^e with m in [√½, √2): log m = 2·atanh(f), f = (m−1)/(m+1), |f| ≤ 0.172.
    int e = 0;
    double m = std::frexp(x, &e);  // exact
    if (m < 0.70710678118654752440) {
        m *= 2.0;
        --e;
    }
    const double f = (m - 1.0) / (m + 1.0);
    const double f2 = f * f;
    double p = 1.0 / 21.0;
    for (int k = 19; k >= 1; k -= 2)
        p = 1.0 / static_cast<double>(k) + f2 * p;
    const double ed = static_cast<double>(e);
    return ed * ln2_hi + (ed * ln2_lo + 2.0 * f * p);
}

double det_exp(double x) {
    if (x > 709.0) return HUGE_VAL;
    if (x < -745.0) return 0.0;
    // x = k·ln2 + r, |r| ≤ ln2/2; e^r by Taylor to r^17 (error < 1e-19), then ×2^k exactly.
    const double k = std::floor(x * 1.44269504088896340736 + 0.5);
    const double r = (x - k * ln2_hi) - k * ln2_lo;
    double p = 1.0 / 355687428096000.0;
    double factorial = 355687428096000.0;
    for (int n = 17; n >= 1; --n) {
        factorial /= static_cast<double>(n);  // exact: every n! up to 17! is a double
        p = 1.0 / factorial + r * p;
    }
    return std::ldexp(p, static_cast<int>(k));
}

double det_pow(double base, double exponent) {
    return det_exp(exponent * det_log(base));
}

// ---------------------------------------------------------------------------------------------
// PRNG

namespace {
std::uint64_t splitmix_finalize(std::uint64_t z) {
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}
constexpr std::uint64_t golden_gamma = 0x9E3779B97F4A7C15ull;
}  // namespace

std::uint64_t mix64(std::uint64_t a, std::uint64_t b) {
    return splitmix_finalize(a ^ splitmix_finalize(b + golden_gamma));
}

std::uint64_t Rng::next() {
    state_ += golden_gamma;
    return splitmix_finalize(state_);
}

// ---------------------------------------------------------------------------------------------
// Structure

namespace {

// Stream tags: each branch draws its children, its wandering and its leaves from separate
// streams, so adding leaves (or not) cannot change a single branch.
constexpr std::uint64_t children_stream = 0xC41D;
constexpr std::uint64_t wander_stream = 0x3A2D;
constexpr std::uint64_t leaf_stream = 0x1EAF;
constexpr std::uint64_t lean_stream = 0x1EA2;

// Over this fraction of its longest child's length after a node, the parent hands the
// children their share of its cross-section (a branch collar rather than a step).
constexpr double window_per_child_length = 0.05;
// Shoot carried per metre of a branch's own length (the load's unit is metres of shoot).
constexpr double own_load_per_metre = 1.0;
constexpr double min_branch_length = 0.01;  // [m]
// Skeleton points are close enough that the axis turns by at most this much at each [rad].
constexpr double max_turn_per_sample = 0.1;
constexpr std::size_t max_branches = 200000;  // the presets have ~2000

const Vec3 up_axis{0.0, 1.0, 0.0};

/// Plans the branch hierarchy depth-first: counts, lengths, angles, azimuths, node positions
/// and loads. Positions in space come later (grow_skeleton).
class Planner {
public:
    Planner(const TreeParameters& parameters, std::vector<BranchPlan>& out)
        : p_(parameters), out_(out) {}

    /// Plans branch `id` (already in `out`) and all below it. False when the tree grows past
    /// max_branches; `overflow_level` then names the level that was being planned.
    bool plan(std::uint32_t id) {
        const std::size_t level_index = static_cast<std::size_t>(out_[id].order - 1);
        if (level_index >= p_.levels.size()) {
            out_[id].twig = true;
            out_[id].load = p_.bud_load + own_load_per_metre * out_[id].length;
            return true;
        }
        const BranchLevel& level = p_.levels[level_index];
        Rng rng(mix64(out_[id].seed, children_stream));
        const double L = out_[id].length;
        const double start = level.span_start, end = level.span_end;
        const double expected = static_cast<double>(level.nodes_per_metre) * L * (end - start);
        const int node_count = static_cast<int>(std::floor(expected + rng.uniform()));

        std::vector<Node> nodes(static_cast<std::size_t>(std::max(node_count, 0)));
        std::vector<double> slot(nodes.size());
        for (std::size_t j = 0; j < nodes.size(); ++j) {
            const double jitter =
                static_cast<double>(level.position_jitter) * (rng.uniform() - 0.5);
            slot[j] = (static_cast<double>(j) + 0.5 + jitter) / static_cast<double>(nodes.size());
            nodes[j].s = L * (start + slot[j] * (end - start));
        }

        std::uint64_t child_counter = 0;
        for (std::size_t j = 0; j < nodes.size(); ++j) {
            double longest = 0.0;
            for (int m = 0; m < level.whorl; ++m) {
                const double u = slot[j];
                BranchPlan child;
                child.order = out_[id].order + 1;
                child.parent = static_cast<std::int32_t>(id);
                child.parent_node = static_cast<int>(j);
                child.seed = mix64(out_[id].seed, ++child_counter);
                const double length_scale = 1.0 - static_cast<double>(level.length_taper) * u;
                child.length = std::max(
                    min_branch_length,
                    L * static_cast<double>(level.length_ratio) * length_scale *
                        (1.0 + static_cast<double>(level.length_jitter) * rng.symmetric()));
                const double angle_deg =
                    static_cast<double>(level.angle_start_deg) +
                    u * static_cast<double>(level.angle_end_deg - level.angle_start_deg) +
                    static_cast<double>(level.angle_jitter_deg) * rng.symmetric();
                child.angle = std::clamp(angle_deg, 0.0, 180.0) * degrees;
                child.azimuth =
                    (static_cast<double>(j) * level.divergence_deg + 360.0 * m / level.whorl +
                     static_cast<double>(level.azimuth_jitter_deg) * rng.symmetric()) *
                    degrees;
                child.segments = level.segments;
                child.tropism_base = level.tropism_base;
                child.tropism_tip = level.tropism_tip;
                child.wander = level.wander;
                longest = std::max(longest, child.length);

                if (out_.size() >= max_branches) {
                    overflow_level = level_index;
                    return false;
                }
                const auto child_id = static_cast<std::uint32_t>(out_.size());
                out_.push_back(std::move(child));
                nodes[j].children.push_back(child_id);
                if (!plan(child_id)) return false;
                nodes[j].children_load += out_[child_id].load;
            }
            const double next = j + 1 < nodes.size() ? nodes[j + 1].s : L;
            nodes[j].window =
                std::min(window_per_child_length * longest, 0.4 * (next - nodes[j].s));
        }

        double own = L;
        double carried = 0.0;
        for (const Node& node : nodes) {
            own -= node.window;
            carried += node.children_load;
        }
        out_[id].load = p_.bud_load + own_load_per_metre * own + carried;
        out_[id].twig = nodes.empty();
        out_[id].nodes = std::move(nodes);
        return true;
    }

    std::size_t overflow_level = 0;

private:
    const TreeParameters& p_;
    std::vector<BranchPlan>& out_;
};

/// Random steering directions at `count`+1 evenly spaced stations along a branch,
/// interpolated in between: a smooth crookedness that does not depend on the sampling.
class WanderField {
public:
    WanderField(std::uint64_t seed, int count) : values_(static_cast<std::size_t>(count) + 1) {
        Rng rng(mix64(seed, wander_stream));
        for (Vec3& v : values_) {
            const double x = rng.symmetric(), y = rng.symmetric(), z = rng.symmetric();
            v = {x, y, z};
        }
    }
    Vec3 at(double fraction) const {
        const double x = std::clamp(fraction, 0.0, 1.0) * static_cast<double>(values_.size() - 1);
        const std::size_t j = std::min(static_cast<std::size_t>(x), values_.size() - 2);
        return lerp(values_[j], values_[j + 1], x - static_cast<double>(j));
    }

private:
    std::vector<Vec3> values_;
};

/// Arc lengths of a branch's skeleton points: the base, every node and the end of its window,
/// the tip, and even fillers between windows, at most L/segments apart and close enough that
/// the steering (bounded by its rates) turns the axis by at most max_turn_per_sample at each.
/// No point falls inside a window, so a node's next point is always its window's end.
void place_samples(const BranchPlan& branch, std::vector<Sample>& samples) {
    const double L = branch.length;
    const double max_rate = std::max(std::abs(branch.tropism_base), std::abs(branch.tropism_tip)) +
                            std::sqrt(3.0) * branch.wander;  // |wander field| ≤ √3
    double segment_length = L / static_cast<double>(branch.segments);
    if (max_rate * segment_length > max_turn_per_sample)
        segment_length = max_turn_per_sample / max_rate;
    samples.clear();
    samples.push_back(Sample{});  // s = 0
    auto fill_to = [&](double to) {
        const double from = samples.back().s;
        const double gap = to - from;
        const int pieces = std::max(1, static_cast<int>(std::ceil(gap / segment_length - 1e-9)));
        for (int i = 1; i < pieces; ++i) {
            Sample filler;
            filler.s = from + gap * static_cast<double>(i) / static_cast<double>(pieces);
            samples.push_back(filler);
        }
        Sample last;
        last.s = to;
        samples.push_back(last);
    };
    for (std::size_t k = 0; k < branch.nodes.size(); ++k) {
        const Node& node = branch.nodes[k];
        fill_to(node.s);
        samples.back().node = static_cast<int>(k);
        Sample window_end;
        window_end.s = node.s + node.window;
        samples.push_back(window_end);
    }
    if (samples.back().s < L) fill_to(L);
}

/// Grows branch `id`'s skeleton in space (its parent's already grown) and sets its radii.
void grow_skeleton(Structure& structure, std::uint32_t id, const TreeParameters& p, double rho) {
    BranchPlan& branch = structure.branches[id];
    std::vector<Sample>& samples = branch.samples;
    place_samples(branch, samples);

    // Base point, initial direction and the reference direction for the frame.
    Vec3 base, direction, reference;
    if (branch.parent < 0) {
        Rng rng(mix64(branch.seed, lean_stream));
        const double azimuth = 2.0 * pi * rng.uniform();
        const double lean = static_cast<double>(p.trunk_lean_deg) * degrees;
        direction = {det_sin(lean) * det_cos(azimuth), det_cos(lean),
                     det_sin(lean) * det_sin(azimuth)};
        reference = {1.0, 0.0, 0.0};
    } else {
        const BranchPlan& parent = structure.branches[static_cast<std::size_t>(branch.parent)];
        const Sample& at = parent.samples[static_cast<std::size_t>(
            parent.nodes[static_cast<std::size_t>(branch.parent_node)].sample)];
        const Vec3 binormal = cross(at.tangent, at.normal);
        const Vec3 radial =
            det_cos(branch.azimuth) * at.normal + det_sin(branch.azimuth) * binormal;
        base = at.position + at.radius * radial;
        direction = det_cos(branch.angle) * at.tangent + det_sin(branch.angle) * radial;
        reference = at.tangent;
        if (length(perpendicular_part(reference, direction)) < 1e-6) reference = radial;
    }

    // Turtle: each segment steers the next by tropism (toward ±Y) and wander, per metre.
    const WanderField wander(branch.seed, branch.segments);
    const double L = branch.length;
    std::vector<Vec3> segment_direction(samples.size() - 1);
    samples[0].position = base;
    for (std::size_t i = 0; i + 1 < samples.size(); ++i) {
        const double ds = samples[i + 1].s - samples[i].s;
        segment_direction[i] = direction;
        samples[i + 1].position = samples[i].position + ds * direction;
        const double t = samples[i + 1].s / L;
        const double tropism = branch.tropism_base + t * (branch.tropism_tip - branch.tropism_base);
        const Vec3 steer = tropism * perpendicular_part(up_axis, direction) +
                           branch.wander * perpendicular_part(wander.at(t), direction);
        direction = normalize_or(direction + ds * steer, direction);
    }

    // Frames: tangents are the mean of the adjacent segments; normals are parallel-transported.
    const std::size_t last = samples.size() - 1;
    for (std::size_t i = 0; i <= last; ++i) {
        const Vec3 before = segment_direction[i == 0 ? 0 : i - 1];
        const Vec3 after = segment_direction[std::min(i, last - 1)];
        samples[i].tangent = normalize_or(before + after, after);
        const Vec3 carried = i == 0 ? reference : samples[i - 1].normal;
        const Vec3 fallback =
            normalize_or(cross(samples[i].tangent, {0.0, 0.0, 1.0}), {1.0, 0.0, 0.0});
        samples[i].normal = normalize_or(perpendicular_part(carried, samples[i].tangent), fallback);
    }

    // Loads, tip to base: own shoot outside the windows, each node's children across its window.
    std::vector<double> load(samples.size());
    load[last] = p.bud_load;
    for (std::size_t i = last; i-- > 0;) {
        const int node = samples[i].node;
        load[i] =
            load[i + 1] + (node >= 0 ? branch.nodes[static_cast<std::size_t>(node)].children_load
                                     : own_load_per_metre * (samples[i + 1].s - samples[i].s));
    }
    // The trunk's flare fades out before the first branching, so that it never blurs a node.
    double flare_height = static_cast<double>(p.trunk_flare_height);
    if (!branch.nodes.empty()) flare_height = std::min(flare_height, branch.nodes.front().s);
    const double inverse_exponent = 1.0 / structure.pipe_exponent;
    for (std::size_t i = 0; i <= last; ++i) {
        double radius = det_pow(rho * load[i], inverse_exponent);
        if (branch.parent < 0 && samples[i].s < flare_height) {
            const double fade = 1.0 - samples[i].s / flare_height;
            radius *= 1.0 + static_cast<double>(p.trunk_flare) * fade * fade;
        }
        samples[i].radius = radius;
        if (samples[i].node >= 0)
            branch.nodes[static_cast<std::size_t>(samples[i].node)].sample = static_cast<int>(i);
    }
}

/// Places a twig's leaves: stalks on its surface, phyllotaxis around it, blades hanging by
/// `leaf_droop`. Draws from the twig's own leaf stream only.
void place_leaves(BranchPlan& twig, const TreeParameters& p) {
    Rng rng(mix64(twig.seed, leaf_stream));
    const double L = twig.length;
    const double start = p.leaf_span_start;
    const double expected = static_cast<double>(p.leaves_per_metre) * L * (1.0 - start);
    const int count = static_cast<int>(std::floor(expected + rng.uniform()));
    const double stalk_angle = static_cast<double>(p.leaf_angle_deg) * degrees;
    const double droop = p.leaf_droop;
    std::size_t hint = 0;
    for (int j = 0; j < count; ++j) {
        const double slot = (j + 0.5 + 0.6 * (rng.uniform() - 0.5)) / count;
        const double azimuth =
            (j * static_cast<double>(p.leaf_divergence_deg) + 20.0 * rng.symmetric()) * degrees;
        const Vec3 jitter{rng.symmetric(), rng.symmetric(), rng.symmetric()};
        const double roll = 25.0 * degrees * rng.symmetric();

        const Sample at = sample_at(twig.samples, L * (start + (1.0 - start) * slot), hint);
        const Vec3 binormal = cross(at.tangent, at.normal);
        const Vec3 radial = det_cos(azimuth) * at.normal + det_sin(azimuth) * binormal;
        const Vec3 stalk = det_cos(stalk_angle) * at.tangent + det_sin(stalk_angle) * radial;
        Leaf leaf;
        leaf.stalk_base = at.position + at.radius * radial;
        leaf.blade_base = leaf.stalk_base + static_cast<double>(p.petiole_length) * stalk;
        leaf.along = normalize_or(lerp(stalk, -up_axis, droop) + 0.15 * jitter, stalk);
        const Vec3 up =
            normalize_or(perpendicular_part(up_axis, leaf.along),
                         normalize_or(perpendicular_part(radial, leaf.along), at.normal));
        leaf.up = det_cos(roll) * up + det_sin(roll) * cross(leaf.along, up);
        twig.leaves.push_back(leaf);
    }
}

}  // namespace

Sample sample_at(const std::vector<Sample>& samples, double s, std::size_t& hint) {
    while (hint + 2 < samples.size() && samples[hint + 1].s < s)
        ++hint;
    const Sample& a = samples[hint];
    const Sample& b = samples[hint + 1];
    const double f = std::clamp((s - a.s) / (b.s - a.s), 0.0, 1.0);
    Sample out;
    out.s = s;
    out.position = lerp(a.position, b.position, f);
    out.radius = a.radius + f * (b.radius - a.radius);
    out.tangent = normalize_or(lerp(a.tangent, b.tangent, f), a.tangent);
    out.normal =
        normalize_or(perpendicular_part(lerp(a.normal, b.normal, f), out.tangent), a.normal);
    return out;
}

Result<Structure> grow_structure(const TreeParameters& p, std::uint32_t seed, bool leaves) {
    Structure structure;
    structure.pipe_exponent = p.pipe_exponent;
    std::vector<BranchPlan>& branches = structure.branches;

    BranchPlan trunk;
    trunk.order = 1;
    trunk.seed = mix64(0x7EEC4CE5ull, seed);
    trunk.length = p.trunk_height;
    trunk.segments = p.trunk_segments;
    trunk.tropism_base = trunk.tropism_tip = p.trunk_tropism;
    trunk.wander = p.trunk_wander;
    branches.push_back(std::move(trunk));
    Planner planner(p, branches);
    if (!planner.plan(0)) {
        const std::string level = "levels[" + std::to_string(planner.overflow_level) + "]";
        return Error{"tree parameters: the tree would have more than " +
                     std::to_string(max_branches) + " branches; lower " + level +
                     ".nodes_per_metre, " + level + ".whorl or " + level + ".length_ratio"};
    }

    // Pipe model: cross-section^n ∝ load, scaled so that the trunk's base gets trunk_radius.
    const double rho =
        det_pow(static_cast<double>(p.trunk_radius), structure.pipe_exponent) / branches[0].load;
    for (std::uint32_t id = 0; id < branches.size(); ++id) {
        grow_skeleton(structure, id, p, rho);
        if (leaves && branches[id].twig) place_leaves(branches[id], p);
    }
    return structure;
}

}  // namespace treecage::generator_detail
