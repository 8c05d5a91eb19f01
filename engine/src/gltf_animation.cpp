#include "treecage/engine/gltf_animation.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <map>
#include <sstream>
#include <vector>

#include <Eigen/Dense>
#include <glm/common.hpp>
#include <glm/geometric.hpp>
#include <glm/vec3.hpp>

#include "gltf_writer.hpp"

namespace treecage {
namespace {

using nlohmann::json;
using Clock = std::chrono::steady_clock;
using MatrixF = Eigen::MatrixXf;  // column-major
using MatrixD = Eigen::MatrixXd;
using RowMatrixF = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

template <class... Parts>
std::string text(const Parts&... parts) {
    std::ostringstream out;
    (out << ... << parts);
    return out.str();
}

// The cage encoding's SVD works on a frames × frames (or cage × cage) matrix; its eigensolver
// is O(n³). 4096 frames is 136 s at 30 fps.
constexpr std::uint64_t max_cage_frames = 4096;

// Vertices per block of the streaming passes: a block's displacements over all frames
// (3 × 256 × #F floats) stay in L2.
constexpr std::size_t block_vertices = 256;

// Modes whose singular value is below this fraction of the largest are rounding noise.
constexpr double noise_floor = 1e-7;

// a · b, or UINT64_MAX when it does not fit.
std::uint64_t saturating_multiply(std::uint64_t a, std::uint64_t b) {
    if (a != 0 && b > std::numeric_limits<std::uint64_t>::max() / a)
        return std::numeric_limits<std::uint64_t>::max();
    return a * b;
}

std::uint64_t saturating_add(std::uint64_t a, std::uint64_t b) {
    return b > std::numeric_limits<std::uint64_t>::max() - a
               ? std::numeric_limits<std::uint64_t>::max()
               : a + b;
}

// The rest tree's extent along +Y (the tolerance's unit); the largest extent for a tree lying
// flat, 1 for a point.
double tree_height(const Mesh& mesh) {
    glm::vec3 lower = mesh.positions.front(), upper = lower;
    for (const glm::vec3& p : mesh.positions) {
        lower = glm::min(lower, p);
        upper = glm::max(upper, p);
    }
    const glm::dvec3 extent = glm::dvec3(upper) - glm::dvec3(lower);
    if (extent.y > 0.0) return extent.y;
    const double largest = std::max({extent.x, extent.y, extent.z});
    return largest > 0.0 ? largest : 1.0;
}

std::vector<float> flat(const std::vector<glm::vec3>& vectors) {
    std::vector<float> out(3 * vectors.size());
    for (std::size_t i = 0; i < vectors.size(); ++i) {
        out[3 * i] = vectors[i].x;
        out[3 * i + 1] = vectors[i].y;
        out[3 * i + 2] = vectors[i].z;
    }
    return out;
}

float* view_data(tinygltf::Model& gltf, int view) {
    return reinterpret_cast<float*>(gltf.buffers[0].data.data() +
                                    gltf.bufferViews[view].byteOffset);
}

// A float accessor of `count` elements over a new zeroed view; returns the accessor. Its data
// is at view_data(gltf, gltf.accessors[index].bufferView).
int add_float_accessor(tinygltf::Model& gltf, int type, std::size_t count, std::size_t components,
                       int target) {
    const int view = gltf_detail::add_zero_view(gltf, 4 * components * count, target);
    return gltf_detail::add_view_accessor(gltf, view, TINYGLTF_COMPONENT_TYPE_FLOAT, type, count);
}

float* accessor_data(tinygltf::Model& gltf, int accessor) {
    return view_data(gltf, gltf.accessors[accessor].bufferView);
}

unsigned char* accessor_bytes(tinygltf::Model& gltf, int accessor) {
    return reinterpret_cast<unsigned char*>(accessor_data(gltf, accessor));
}

// Bytes from one int16 VEC3 of a quantized target to the next: vertex attributes start on
// 4-byte boundaries, so 6 bytes of data and 2 of padding.
constexpr std::size_t quantized_stride = 8;

// Sets a VEC3 accessor's min and max from its data (the validator checks them exactly).
void set_vec3_bounds(tinygltf::Model& gltf, int accessor) {
    const float* p = accessor_data(gltf, accessor);
    const std::size_t count = gltf.accessors[accessor].count;
    std::array<float, 3> lower = {p[0], p[1], p[2]}, upper = lower;
    for (std::size_t i = 0; i < count; ++i)
        for (int k = 0; k < 3; ++k) {
            lower[k] = std::min(lower[k], p[3 * i + k]);
            upper[k] = std::max(upper[k], p[3 * i + k]);
        }
    gltf.accessors[accessor].minValues = {lower[0], lower[1], lower[2]};
    gltf.accessors[accessor].maxValues = {upper[0], upper[1], upper[2]};
}

// Sets an int16 VEC3 accessor's min and max (raw integers, as the spec wants them for normalized
// accessors) from its data, `quantized_stride` bytes apart.
void set_short_vec3_bounds(tinygltf::Model& gltf, int accessor) {
    const unsigned char* p = accessor_bytes(gltf, accessor);
    const std::size_t count = gltf.accessors[accessor].count;
    std::array<std::int16_t, 3> lower{}, upper{};
    for (std::size_t i = 0; i < count; ++i)
        for (std::size_t k = 0; k < 3; ++k) {
            std::int16_t q;
            std::memcpy(&q, p + quantized_stride * i + 2 * k, 2);
            lower[k] = i == 0 ? q : std::min(lower[k], q);
            upper[k] = i == 0 ? q : std::max(upper[k], q);
        }
    gltf.accessors[accessor].minValues = {double(lower[0]), double(lower[1]), double(lower[2])};
    gltf.accessors[accessor].maxValues = {double(upper[0]), double(upper[1]), double(upper[2])};
}

// What an encoding adds to the document.
struct Encoded {
    std::vector<std::map<std::string, int>> targets;  // per target: POSITION (and NORMAL)
    std::vector<std::string> names;
    std::vector<float> weights;  // keys × targets, key-major (the sampler output)
    std::size_t modes = 0;
    std::size_t candidate_modes = 0;
    std::size_t quantized_targets = 0;  // POSITION as normalized int16
    double max_error = 0.0;
    double max_normal_error = 0.0;
    std::string basis;
};

// ---------------------------------------------------------------------------------------------
// keyframes: target f = frame f − rest; weights: the identity (a tent around each key).

Encoded encode_keyframes(tinygltf::Model& gltf, const TreeModel& model, const BakedClip& clip,
                         bool normals) {
    const std::size_t vertices = clip.vertex_count, frames = clip.frame_count;
    const std::vector<float> rest = flat(model.mesh.positions);
    const std::vector<float> rest_normals = flat(model.mesh.normals);
    Encoded out;
    out.basis = "keyframes";
    out.modes = frames;
    out.candidate_modes = frames;
    std::vector<unsigned char>& data = gltf.buffers[0].data;
    data.reserve(data.size() +
                 frames * (normals ? 2 : 1) * gltf_detail::padded_size(12 * vertices));
    for (std::size_t f = 0; f < frames; ++f) {
        const std::span<const float> positions = clip.frame_positions(f);
        const int position =
            add_float_accessor(gltf, TINYGLTF_TYPE_VEC3, vertices, 3, TINYGLTF_TARGET_ARRAY_BUFFER);
        float* delta = accessor_data(gltf, position);
        double worst = 0.0;
        for (std::size_t v = 0; v < vertices; ++v) {
            double squared = 0.0;
            for (std::size_t k = 3 * v; k < 3 * v + 3; ++k) {
                delta[k] = positions[k] - rest[k];
                const double e = (double(rest[k]) + double(delta[k])) - double(positions[k]);
                squared += e * e;
            }
            worst = std::max(worst, squared);
        }
        out.max_error = std::max(out.max_error, std::sqrt(worst));
        set_vec3_bounds(gltf, position);
        std::map<std::string, int> target = {{"POSITION", position}};
        if (normals) {
            const std::span<const float> frame_normals = clip.frame_normals(f);
            const int normal = add_float_accessor(gltf, TINYGLTF_TYPE_VEC3, vertices, 3,
                                                  TINYGLTF_TARGET_ARRAY_BUFFER);
            float* normal_delta = accessor_data(gltf, normal);
            for (std::size_t v = 0; v < vertices; ++v) {
                glm::dvec3 n(0.0);
                for (int k = 0; k < 3; ++k) {
                    const std::size_t i = 3 * v + static_cast<std::size_t>(k);
                    normal_delta[i] = frame_normals[i] - rest_normals[i];
                    n[k] = double(rest_normals[i]) + double(normal_delta[i]);
                }
                const double length = glm::length(n);
                const glm::dvec3 baked(frame_normals[3 * v], frame_normals[3 * v + 1],
                                       frame_normals[3 * v + 2]);
                out.max_normal_error = std::max(
                    out.max_normal_error, length > 0.0 ? glm::length(n / length - baked) : 2.0);
            }
            target["NORMAL"] = normal;
        }
        out.targets.push_back(std::move(target));
        out.names.push_back(text("frame_", f));
    }
    out.weights.assign(frames * frames, 0.0f);
    for (std::size_t f = 0; f < frames; ++f)
        out.weights[f * frames + f] = 1.0f;
    return out;
}

// ---------------------------------------------------------------------------------------------
// cage: displacement modes. With U (#F × r, orthonormal columns), S (r) and targets T (#V·3 × r),
// frame f ≈ rest + Σ_j S_j U_fj T_j.

// A temporal basis: the left singular vectors and singular values of a displacement matrix.
struct TemporalBasis {
    MatrixD u;                 // #F × n, orthonormal columns
    Eigen::VectorXd s;         // n, descending, > noise
    RowMatrixF control_basis;  // controls basis only: 3K × n (the right singular vectors)
    bool from_controls = false;
};

// Eigen-decomposes a symmetric Gram matrix: descending eigenvectors with eigenvalue above the
// noise floor; singular values = sqrt(eigenvalues).
void decompose_gram(const MatrixD& gram, MatrixD& vectors, Eigen::VectorXd& singular) {
    Eigen::SelfAdjointEigenSolver<MatrixD> solver(gram);
    const Eigen::VectorXd& values = solver.eigenvalues();  // ascending
    const Eigen::Index n = values.size();
    const double largest = n > 0 ? std::max(values(n - 1), 0.0) : 0.0;
    Eigen::Index kept = 0;
    while (kept < n && values(n - 1 - kept) > largest * noise_floor * noise_floor &&
           values(n - 1 - kept) > 0.0)
        ++kept;
    vectors.resize(gram.rows(), kept);
    singular.resize(kept);
    for (Eigen::Index j = 0; j < kept; ++j) {
        vectors.col(j) = solver.eigenvectors().col(n - 1 - j);
        singular(j) = std::sqrt(values(n - 1 - j));
    }
}

// SVD of the #F × 3K controls (their columns that move), through the smaller Gram matrix.
TemporalBasis controls_basis(const BakedClip& clip) {
    const auto frames = static_cast<Eigen::Index>(clip.frame_count);
    const std::size_t coordinates = 3 * clip.control_count;
    std::vector<Eigen::Index> moving;
    for (std::size_t c = 0; c < coordinates; ++c)
        for (std::size_t f = 0; f < clip.frame_count; ++f)
            if (clip.controls[f * coordinates + c] != 0.0f) {
                moving.push_back(static_cast<Eigen::Index>(c));
                break;
            }
    const auto m = static_cast<Eigen::Index>(moving.size());
    MatrixD controls(frames, m);
    for (Eigen::Index f = 0; f < frames; ++f)
        for (Eigen::Index c = 0; c < m; ++c)
            controls(f, c) = clip.controls[static_cast<std::size_t>(f) * coordinates +
                                           static_cast<std::size_t>(moving[c])];
    TemporalBasis basis;
    basis.from_controls = true;
    MatrixD right;  // m × n
    if (m == 0) {
        basis.u.resize(frames, 0);
        right.resize(0, 0);
    } else if (frames <= m) {
        MatrixD gram = MatrixD::Zero(frames, frames);
        gram.selfadjointView<Eigen::Lower>().rankUpdate(controls);
        decompose_gram(gram, basis.u, basis.s);
        right = controls.transpose() * basis.u * basis.s.cwiseInverse().asDiagonal();
    } else {
        MatrixD gram = MatrixD::Zero(m, m);
        gram.selfadjointView<Eigen::Lower>().rankUpdate(controls.transpose());
        decompose_gram(gram, right, basis.s);
        basis.u = controls * right * basis.s.cwiseInverse().asDiagonal();
    }
    basis.control_basis = RowMatrixF::Zero(static_cast<Eigen::Index>(coordinates), basis.s.size());
    for (Eigen::Index c = 0; c < m; ++c)
        basis.control_basis.row(moving[c]) = right.row(c).cast<float>();
    return basis;
}

// One block of vertices in structure-of-arrays rows: x of every vertex, then y, then z.
struct Block {
    std::size_t first = 0;  // first vertex
    std::size_t count = 0;  // vertices
    Eigen::Index row(int axis, std::size_t v) const {
        return static_cast<Eigen::Index>(static_cast<std::size_t>(axis) * count + v);
    }
};

std::vector<Block> blocks_of(std::size_t vertices) {
    std::vector<Block> blocks;
    for (std::size_t first = 0; first < vertices; first += block_vertices)
        blocks.push_back({first, std::min(block_vertices, vertices - first)});
    return blocks;
}

// The block's displacements from `rest` over all frames: 3·count × #F.
void displacement_block(const Block& block, const std::vector<float>& frames_data,
                        std::size_t frames, std::size_t vertices, const std::vector<float>& rest,
                        MatrixF& out) {
    out.resize(static_cast<Eigen::Index>(3 * block.count), static_cast<Eigen::Index>(frames));
    for (std::size_t f = 0; f < frames; ++f) {
        const float* frame = frames_data.data() + f * 3 * vertices + 3 * block.first;
        const float* base = rest.data() + 3 * block.first;
        float* column = out.col(static_cast<Eigen::Index>(f)).data();
        for (std::size_t v = 0; v < block.count; ++v)
            for (int k = 0; k < 3; ++k)
                column[static_cast<std::size_t>(k) * block.count + v] =
                    frame[3 * v + static_cast<std::size_t>(k)] -
                    base[3 * v + static_cast<std::size_t>(k)];
    }
}

// The block's displacements from `rest` at the listed frames: 3·count × frames.size().
void sampled_displacement_block(const Block& block, const BakedClip& clip,
                                const std::vector<Eigen::Index>& frames,
                                const std::vector<float>& rest, MatrixF& out) {
    out.resize(static_cast<Eigen::Index>(3 * block.count),
               static_cast<Eigen::Index>(frames.size()));
    const float* base = rest.data() + 3 * block.first;
    for (std::size_t i = 0; i < frames.size(); ++i) {
        const float* frame = clip.positions.data() +
                             static_cast<std::size_t>(frames[i]) * 3 * clip.vertex_count +
                             3 * block.first;
        float* column = out.col(static_cast<Eigen::Index>(i)).data();
        for (std::size_t v = 0; v < block.count; ++v)
            for (std::size_t k = 0; k < 3; ++k)
                column[k * block.count + v] = frame[3 * v + k] - base[3 * v + k];
    }
}

// SVD of the #F × 3V vertex displacements through their #F × #F Gram matrix (double).
TemporalBasis positions_basis(const BakedClip& clip, const std::vector<float>& rest,
                              const std::vector<Block>& blocks) {
    const auto frames = static_cast<Eigen::Index>(clip.frame_count);
    MatrixD gram = MatrixD::Zero(frames, frames);
    MatrixF block_data;
    MatrixD block_double;
    for (const Block& block : blocks) {
        displacement_block(block, clip.positions, clip.frame_count, clip.vertex_count, rest,
                           block_data);
        block_double = block_data.cast<double>();
        gram.selfadjointView<Eigen::Lower>().rankUpdate(block_double.transpose());
    }
    TemporalBasis basis;
    decompose_gram(gram, basis.u, basis.s);
    return basis;
}

// The first `modes` targets of a block (3·count × modes): from the binding's weights, or
// projected from the displacements (T = Dᵀ U S⁻¹).
void block_targets(const Block& block, const TemporalBasis& basis, const Binding* binding,
                   const MatrixF& displacements, const MatrixF& projection, Eigen::Index modes,
                   std::vector<std::uint32_t>& controls, std::vector<float>& weights,
                   RowMatrixF& rows, MatrixF& out) {
    if (!binding) {
        out.noalias() = displacements * projection.leftCols(modes);
        return;
    }
    // Summed row by row (contiguous in both the row-major control basis and `rows`), then
    // transposed into the column-major layout the products want.
    rows.setZero(static_cast<Eigen::Index>(3 * block.count), modes);
    for (std::size_t v = 0; v < block.count; ++v) {
        const std::size_t n =
            binding->vertex_weights(static_cast<std::uint32_t>(block.first + v), controls, weights);
        for (int axis = 0; axis < 3; ++axis) {
            auto row = rows.row(block.row(axis, v));
            for (std::size_t k = 0; k < n; ++k)
                row += weights[k] *
                       basis.control_basis.row(3 * controls[k] + static_cast<std::uint32_t>(axis))
                           .head(modes);
        }
    }
    out = rows;
}

// Largest squared per-vertex error of a block for every mode count first_checked..modes (the
// entries below are left alone: known to be too few). The first modes are subtracted in one
// product, the rest one at a time, with the error measured after each.
void block_error_curve(const Block& block, const MatrixF& displacements, const MatrixF& targets,
                       const MatrixF& frame_weights /* modes × #F */, Eigen::Index first_checked,
                       MatrixF& residual, std::vector<double>& curve) {
    const Eigen::Index modes = targets.cols();
    const auto n = static_cast<Eigen::Index>(block.count);
    residual = displacements;
    if (first_checked > 0)
        residual.noalias() -=
            targets.leftCols(first_checked) * frame_weights.topRows(first_checked);
    for (Eigen::Index f = 0; f < displacements.cols(); ++f) {
        auto column = residual.col(f);
        for (Eigen::Index j = first_checked; j <= modes; ++j) {
            if (j > first_checked) column -= frame_weights(j - 1, f) * targets.col(j - 1);
            const float worst =
                (column.segment(0, n).array().square() + column.segment(n, n).array().square() +
                 column.segment(2 * n, n).array().square())
                    .maxCoeff();
            curve[static_cast<std::size_t>(j)] =
                std::max(curve[static_cast<std::size_t>(j)], static_cast<double>(worst));
        }
    }
}

struct ModeChoice {
    Eigen::Index modes = 0;
    double error = 0.0;    // its max error [m], as estimated from the float modes
    bool sampled = false;  // measured on a sample of the frames only: a lower bound
};

// The max error over `frames` (indices into the clip; empty: every frame) of every mode count
// first_checked..candidates (+∞ below), and the targets of the first `candidates` modes of every
// block (3·count × candidates each; from every frame, whatever `frames` is).
std::vector<double> error_curve(const BakedClip& clip, const std::vector<float>& rest,
                                const std::vector<Block>& blocks, const TemporalBasis& basis,
                                const Binding* binding, Eigen::Index candidates,
                                Eigen::Index first_checked, const std::vector<Eigen::Index>& frames,
                                std::vector<MatrixF>& targets) {
    const MatrixF projection =
        (basis.u.leftCols(candidates) * basis.s.head(candidates).cwiseInverse().asDiagonal())
            .cast<float>();
    MatrixF frame_weights =
        (basis.s.head(candidates).asDiagonal() * basis.u.leftCols(candidates).transpose())
            .cast<float>();
    if (!frames.empty()) frame_weights = MatrixF(frame_weights(Eigen::all, frames));
    targets.assign(blocks.size(), MatrixF());
    std::vector<double> curve(static_cast<std::size_t>(candidates) + 1, 0.0);
    const auto block_count = static_cast<std::ptrdiff_t>(blocks.size());
#pragma omp parallel
    {
        std::vector<double> local(curve.size(), 0.0);
        MatrixF displacements, sampled, residual;
        RowMatrixF rows;
        std::vector<std::uint32_t> controls(binding ? binding->max_weights_per_vertex() : 0);
        std::vector<float> weights(controls.size());
#pragma omp for schedule(dynamic)
        for (std::ptrdiff_t b = 0; b < block_count; ++b) {
            const Block& block = blocks[static_cast<std::size_t>(b)];
            // The targets from the binding need no displacements; projected ones need them all.
            const bool every_frame = frames.empty() || !binding;
            if (every_frame)
                displacement_block(block, clip.positions, clip.frame_count, clip.vertex_count, rest,
                                   displacements);
            if (!frames.empty()) {
                if (every_frame) {
                    sampled = displacements(Eigen::all, frames);
                } else {
                    sampled_displacement_block(block, clip, frames, rest, sampled);
                }
            }
            MatrixF& block_target = targets[static_cast<std::size_t>(b)];
            block_targets(block, basis, binding, displacements, projection, candidates, controls,
                          weights, rows, block_target);
            block_error_curve(block, frames.empty() ? displacements : sampled, block_target,
                              frame_weights, first_checked, residual, local);
        }
#pragma omp critical
        for (std::size_t j = 0; j < curve.size(); ++j)
            curve[j] = std::max(curve[j], local[j]);
    }
    for (std::size_t j = 0; j < curve.size(); ++j)
        curve[j] = static_cast<Eigen::Index>(j) < first_checked
                       ? std::numeric_limits<double>::infinity()
                       : std::sqrt(curve[j]);
    return curve;
}

// The smallest mode count from `too_few` up whose error over `frames` (empty: all) is within
// `budget` [m], measuring candidate ranges that grow until one holds it; −1 when even all modes
// miss it. `targets` are left with at least that many modes.
Eigen::Index search_modes(const BakedClip& clip, const std::vector<float>& rest,
                          const std::vector<Block>& blocks, const TemporalBasis& basis,
                          const Binding* binding, double budget, Eigen::Index too_few,
                          Eigen::Index window, const std::vector<Eigen::Index>& frames,
                          std::vector<MatrixF>& targets, double& error) {
    const Eigen::Index n = basis.s.size();
    Eigen::Index candidates = std::min(n, too_few + window);
    for (;;) {
        const std::vector<double> curve =
            error_curve(clip, rest, blocks, basis, binding, candidates, too_few, frames, targets);
        for (Eigen::Index r = too_few; r <= candidates; ++r)
            if (curve[static_cast<std::size_t>(r)] <= budget) {
                error = curve[static_cast<std::size_t>(r)];
                return r;
            }
        error = curve.back();
        if (candidates == n) return -1;
        too_few = candidates + 1;
        candidates = std::min(n, candidates + std::max<Eigen::Index>(8, candidates / 2));
    }
}

// Frames the first search looks at: about this many, evenly spread. The max error over them is
// at most the max over every frame, so the mode count they need is a lower bound of the true
// one, found at a fraction of the cost.
constexpr std::size_t sampled_frames = 48;

// Chooses how many modes meet `budget` [m] (the tolerance less what the rounding of the data
// written may add): for a long clip the fewest that meet it on a sample of the frames (a lower
// bound; the export then measures every frame of what it writes and searches on from there if
// it misses), for a short one the fewest that meet it over every frame. Returns modes = −1 when
// even all modes miss it (the basis does not span the motion).
ModeChoice choose_modes(const BakedClip& clip, const std::vector<float>& rest,
                        const std::vector<Block>& blocks, const TemporalBasis& basis,
                        const Binding* binding, double tolerance, double budget,
                        std::vector<MatrixF>& targets) {
    const Eigen::Index n = basis.s.size();
    // Known too few: for the positions basis the residual's Frobenius norm is the tail of S,
    // and spread evenly over every vertex and frame it would already exceed the budget.
    Eigen::Index too_few = 0;
    if (!basis.from_controls && tolerance > 0.0) {
        const double energy = budget * budget * static_cast<double>(clip.frame_count) *
                              static_cast<double>(clip.vertex_count);
        double tail = basis.s.squaredNorm();
        while (too_few < n && tail > energy) {
            tail -= basis.s(too_few) * basis.s(too_few);
            ++too_few;
        }
    }
    double error = 0.0;
    if (tolerance == 0.0) {  // keep every mode; measure only that
        search_modes(clip, rest, blocks, basis, binding, budget, n, 0, {}, targets, error);
        return {n, error};
    }
    if (clip.frame_count > 2 * sampled_frames) {
        std::vector<Eigen::Index> sample;
        const double step =
            static_cast<double>(clip.frame_count - 1) / static_cast<double>(sampled_frames - 1);
        for (std::size_t i = 0; i < sampled_frames; ++i)
            sample.push_back(static_cast<Eigen::Index>(std::lround(step * static_cast<double>(i))));
        const Eigen::Index lower =
            search_modes(clip, rest, blocks, basis, binding, budget, too_few,
                         std::max<Eigen::Index>(too_few / 4, 16), sample, targets, error);
        if (lower < 0) return {-1, error, true};  // missed on some frames: misses on all
        return {std::min(std::max<Eigen::Index>(lower, 1), n), error, true};
    }
    const Eigen::Index r = search_modes(clip, rest, blocks, basis, binding, budget, too_few,
                                        std::max<Eigen::Index>(too_few / 8, 8), {}, targets, error);
    if (r < 0) return {-1, error};
    return {std::min(std::max<Eigen::Index>(r, 1), n), error};
}

Result<Encoded> encode_cage(tinygltf::Model& gltf, const TreeModel& model, const BakedClip& clip,
                            const Binding* binding, bool normals, bool quantize, double tolerance,
                            std::uint64_t max_bytes, const std::string& path) {
    const std::size_t vertices = clip.vertex_count, frames = clip.frame_count;
    const std::vector<float> rest = flat(model.mesh.positions);
    const std::vector<float> rest_normals = flat(model.mesh.normals);
    const std::vector<Block> blocks = blocks_of(vertices);
    // Tolerance 0 keeps every mode in float: exact to float rounding.
    quantize = quantize && tolerance > 0.0;
    // What the truncation may use of the tolerance: 1 % is left for the float rounding of the
    // remapped weights and targets, 10 % for the int16 rounding of quantized targets.
    const double budget = (quantize ? 0.9 : 0.99) * tolerance;

    // The controls basis for wind clips (exact: positions are linear in the controls), the
    // positions basis for growth, and for wind clips whose controls do not span their motion.
    Encoded out;
    TemporalBasis basis;
    std::vector<MatrixF> targets;
    ModeChoice choice{-1, 0.0};
    if (clip.kind == ClipKind::wind &&
        std::min(frames, 3 * clip.control_count) <= max_cage_frames) {
        basis = controls_basis(clip);
        choice = choose_modes(clip, rest, blocks, basis, binding, tolerance, budget, targets);
        out.basis = "controls";
    }
    if (choice.modes < 0) {
        if (frames > max_cage_frames)
            return Error{text(path, ": the cage encoding of a ",
                              clip.kind == ClipKind::growth ? "growth" : "wind",
                              " clip handles at most ", max_cage_frames, " frames; this one has ",
                              frames, " (use the keyframes encoding, or a shorter clip)")};
        basis = positions_basis(clip, rest, blocks);
        choice = choose_modes(clip, rest, blocks, basis, nullptr, tolerance, budget, targets);
        if (choice.modes < 0) choice.modes = basis.s.size();  // all there is: report the error
        out.basis = "positions";
    }
    out.candidate_modes = static_cast<std::size_t>(basis.s.size());
    const std::size_t data_size = gltf.buffers[0].data.size();
    const std::size_t view_count = gltf.bufferViews.size(), accessor_count = gltf.accessors.size();
    auto drop_written = [&] {
        gltf.buffers[0].data.resize(data_size);
        gltf.bufferViews.resize(view_count);
        gltf.accessors.resize(accessor_count);
    };

    // Writes the first `modes` modes as targets and weights, and measures the result.
    auto encode_modes = [&](const Eigen::Index modes) -> Status {
        out.modes = static_cast<std::size_t>(modes);

        // Weights S_j U_fj, remapped into [0, 1]: w' = (w − lo) / (hi − lo) with lo ≤ 0 ≤ hi, the
        // target scaled by (hi − lo); Σ lo_j T_j goes into an offset target of constant weight 1,
        // so that the base stays the rest pose (whose normals must stay unit length) and zero
        // weights are the rest pose.
        std::vector<double> lower(static_cast<std::size_t>(modes)), range(lower.size());
        MatrixD frame_weights(modes, static_cast<Eigen::Index>(frames));
        bool offset = false;
        for (Eigen::Index j = 0; j < modes; ++j) {
            frame_weights.row(j) = basis.s(j) * basis.u.col(j).transpose();
            const double lo = std::min(0.0, frame_weights.row(j).minCoeff());
            const double hi = std::max(0.0, frame_weights.row(j).maxCoeff());
            lower[static_cast<std::size_t>(j)] = lo;
            range[static_cast<std::size_t>(j)] = hi - lo > 0.0 ? hi - lo : 1.0;
            offset = offset || lo < 0.0;
        }
        const std::size_t target_count = static_cast<std::size_t>(modes) + (offset ? 1 : 0);
        const std::size_t still = target_count == 0 ? 1 : 0;  // nothing moves: one zero target
        if (Status s = check_animated_gltf_counts(vertices, model.mesh.indices.size(), frames,
                                                  target_count + still, normals, max_bytes);
            !s)
            return Error{path + ": " + s.error().message};

        // Per target, how its POSITION is stored: normalized int16 (KHR_mesh_quantization) when
        // quantizing and its largest component c ≤ 1 m: q = round(32767 · value / c), decoded as
        // q / 32767, and the scale c folded into the weight (w' · c ≤ 1); float otherwise. The
        // quantisation error is part of the error measured below; if it would take the export past
        // the tolerance, the targets are written again in float.
        const std::size_t target_total = target_count + still;
        const std::size_t first_mode = offset ? 1 : 0;
        std::vector<double> largest(target_total, 0.0);
        if (quantize) {
            const auto block_count = static_cast<std::ptrdiff_t>(blocks.size());
#pragma omp parallel
            {
                std::vector<double> local(target_total, 0.0);
#pragma omp for schedule(static)
                for (std::ptrdiff_t b = 0; b < block_count; ++b) {
                    const MatrixF& t = targets[static_cast<std::size_t>(b)];
                    for (Eigen::Index r = 0; r < t.rows(); ++r) {
                        double sum = 0.0;
                        for (Eigen::Index j = 0; j < modes; ++j) {
                            const auto u = static_cast<std::size_t>(j);
                            sum += lower[u] * t(r, j);
                            local[first_mode + u] =
                                std::max(local[first_mode + u], std::abs(range[u] * t(r, j)));
                        }
                        if (offset) local[0] = std::max(local[0], std::abs(sum));
                    }
                }
#pragma omp critical
                for (std::size_t t = 0; t < target_total; ++t)
                    largest[t] = std::max(largest[t], local[t]);
            }
        }
        const MatrixF projection =
            (basis.u.leftCols(modes) * basis.s.head(modes).cwiseInverse().asDiagonal())
                .cast<float>();

        // Writes the targets and weights (quantized or not) and measures what a client computes
        // from them against the bake.
        auto write = [&](bool quantized) {
            std::vector<double> scale(target_total, 1.0);  // what the stored data is divided by
            std::vector<char> is_short(target_total, 0);
            for (std::size_t t = 0; t < target_total; ++t)
                if (quantized && largest[t] > 0.0 && largest[t] <= 1.0) {
                    is_short[t] = 1;
                    scale[t] = largest[t];
                }
            // Views: offset (if any), then the modes; POSITION then NORMAL per target.
            std::vector<int> position_accessors, normal_accessors;
            for (std::size_t t = 0; t < target_total; ++t) {
                if (is_short[t]) {
                    const int view = gltf_detail::add_zero_view(gltf, quantized_stride * vertices,
                                                                TINYGLTF_TARGET_ARRAY_BUFFER);
                    gltf.bufferViews[static_cast<std::size_t>(view)].byteStride = quantized_stride;
                    const int a = gltf_detail::add_view_accessor(
                        gltf, view, TINYGLTF_COMPONENT_TYPE_SHORT, TINYGLTF_TYPE_VEC3, vertices);
                    gltf.accessors[static_cast<std::size_t>(a)].normalized = true;
                    position_accessors.push_back(a);
                } else {
                    position_accessors.push_back(add_float_accessor(
                        gltf, TINYGLTF_TYPE_VEC3, vertices, 3, TINYGLTF_TARGET_ARRAY_BUFFER));
                }
                if (normals)
                    normal_accessors.push_back(add_float_accessor(
                        gltf, TINYGLTF_TYPE_VEC3, vertices, 3, TINYGLTF_TARGET_ARRAY_BUFFER));
            }

            // The weights as written, and what a client computes from them.
            out.weights.assign(frames * target_total, 0.0f);
            MatrixF written_weights(static_cast<Eigen::Index>(target_count),
                                    static_cast<Eigen::Index>(frames));
            for (std::size_t f = 0; f < frames; ++f) {
                const std::size_t row = f * target_total;
                if (offset) {
                    const float stored = std::min(static_cast<float>(scale[0]), 1.0f);
                    out.weights[row] = stored;
                    written_weights(0, static_cast<Eigen::Index>(f)) = stored;
                }
                for (Eigen::Index j = 0; j < modes; ++j) {
                    const auto u = static_cast<std::size_t>(j);
                    const double w = std::clamp(
                        (frame_weights(j, static_cast<Eigen::Index>(f)) - lower[u]) / range[u], 0.0,
                        1.0);
                    const float stored =
                        std::clamp(static_cast<float>(w * scale[first_mode + u]), 0.0f, 1.0f);
                    out.weights[row + first_mode + u] = stored;
                    written_weights(static_cast<Eigen::Index>(first_mode) + j,
                                    static_cast<Eigen::Index>(f)) = stored;
                }
            }

            // Per block: normal targets (projected onto the modes), the targets written (scaled,
            // the offset summed, maybe quantized), and the error of what was written against the
            // bake.
            std::vector<unsigned char*> position_data, normal_data;
            for (int a : position_accessors)
                position_data.push_back(accessor_bytes(gltf, a));
            for (int a : normal_accessors)
                normal_data.push_back(accessor_bytes(gltf, a));
            double worst_position = 0.0, worst_normal = 0.0;
            const auto block_count = static_cast<std::ptrdiff_t>(blocks.size());
#pragma omp parallel
            {
                double local_position = 0.0, local_normal = 0.0;
                MatrixF displacements, normal_targets;
                MatrixF written, reconstructed;  // in float, as a GPU does
                std::vector<double> values(target_total);
#pragma omp for schedule(dynamic)
                for (std::ptrdiff_t b = 0; b < block_count; ++b) {
                    const Block& block = blocks[static_cast<std::size_t>(b)];
                    const auto rows = static_cast<Eigen::Index>(3 * block.count);
                    const MatrixF& block_target = targets[static_cast<std::size_t>(b)];
                    for (int attribute = 0; attribute < (normals ? 2 : 1); ++attribute) {
                        const bool is_normal = attribute == 1;
                        const std::vector<float>& base = is_normal ? rest_normals : rest;
                        const MatrixF* source = &block_target;
                        if (is_normal) {
                            displacement_block(block, clip.normals, frames, vertices, base,
                                               displacements);
                            normal_targets.noalias() = displacements * projection;
                            source = &normal_targets;
                        }
                        // written: rows × targets, exactly the values a client decodes.
                        written.setZero(rows, static_cast<Eigen::Index>(target_count));
                        std::vector<unsigned char*>& destination =
                            is_normal ? normal_data : position_data;
                        for (std::size_t v = 0; v < block.count; ++v)
                            for (int axis = 0; axis < 3; ++axis) {
                                const Eigen::Index r = block.row(axis, v);
                                double sum = 0.0;
                                for (Eigen::Index j = 0; j < modes; ++j) {
                                    const auto u = static_cast<std::size_t>(j);
                                    const double t = (*source)(r, j);
                                    sum += lower[u] * t;
                                    values[first_mode + u] = range[u] * t;
                                }
                                if (offset) values[0] = sum;
                                const std::size_t vertex = block.first + v;
                                for (std::size_t t = 0; t < target_count; ++t) {
                                    float decoded;
                                    if (!is_normal && is_short[t]) {
                                        const auto q = static_cast<std::int16_t>(
                                            std::clamp(std::lround(32767.0 * values[t] / scale[t]),
                                                       -32767L, 32767L));
                                        std::memcpy(destination[t] + quantized_stride * vertex +
                                                        2 * static_cast<std::size_t>(axis),
                                                    &q, 2);
                                        decoded = static_cast<float>(q) / 32767.0f;
                                    } else {
                                        decoded = static_cast<float>(values[t] / scale[t]);
                                        std::memcpy(destination[t] + 12 * vertex +
                                                        4 * static_cast<std::size_t>(axis),
                                                    &decoded, 4);
                                    }
                                    written(r, static_cast<Eigen::Index>(t)) = decoded;
                                }
                            }
                        if (target_count == 0) {
                            reconstructed.setZero(rows, static_cast<Eigen::Index>(frames));
                        } else {
                            reconstructed.noalias() = written * written_weights;
                        }
                        // Compare base + Σ w·T with the bake, per vertex and frame.
                        const std::vector<float>& bake = is_normal ? clip.normals : clip.positions;
                        for (std::size_t f = 0; f < frames; ++f) {
                            const float* frame = bake.data() + f * 3 * vertices;
                            const auto column = static_cast<Eigen::Index>(f);
                            for (std::size_t v = 0; v < block.count; ++v) {
                                glm::dvec3 got, baked;
                                for (int axis = 0; axis < 3; ++axis) {
                                    const std::size_t at =
                                        3 * (block.first + v) + static_cast<std::size_t>(axis);
                                    got[axis] = double(base[at]) +
                                                reconstructed(block.row(axis, v), column);
                                    baked[axis] = frame[at];
                                }
                                if (!is_normal) {
                                    local_position =
                                        std::max(local_position, glm::length(got - baked));
                                } else {
                                    const double length = glm::length(got);
                                    local_normal = std::max(
                                        local_normal,
                                        length > 0.0 ? glm::length(got / length - baked) : 2.0);
                                }
                            }
                        }
                    }
                }
#pragma omp critical
                {
                    worst_position = std::max(worst_position, local_position);
                    worst_normal = std::max(worst_normal, local_normal);
                }
            }
            out.max_error = worst_position;
            out.max_normal_error = worst_normal;
            out.quantized_targets = 0;
            for (std::size_t t = 0; t < target_total; ++t) {
                if (is_short[t]) {
                    set_short_vec3_bounds(gltf, position_accessors[t]);
                    ++out.quantized_targets;
                } else {
                    set_vec3_bounds(gltf, position_accessors[t]);
                }
            }
            out.targets.clear();
            out.names.clear();
            for (std::size_t t = 0; t < target_total; ++t) {
                std::map<std::string, int> target = {{"POSITION", position_accessors[t]}};
                if (normals) target["NORMAL"] = normal_accessors[t];
                out.targets.push_back(std::move(target));
                out.names.push_back(t < first_mode ? std::string("offset")
                                    : still != 0   ? std::string("still")
                                                   : text("mode_", t - first_mode));
            }
        };
        write(quantize);
        if (quantize && out.max_error > tolerance) {
            // The int16 rounding took it past the tolerance: drop what was written, write floats.
            drop_written();
            write(false);
        }
        return ok_status();
    };
    if (Status s = encode_modes(choice.modes); !s) return s.error();
    if (choice.sampled && out.max_error > tolerance) {
        // The frames between the sampled ones need more modes: search on over every frame.
        drop_written();
        double error = 0.0;
        const Binding* source = out.basis == "positions" ? nullptr : binding;
        Eigen::Index r =
            search_modes(clip, rest, blocks, basis, source, budget, choice.modes,
                         std::max<Eigen::Index>(choice.modes / 8, 4), {}, targets, error);
        if (r < 0) r = basis.s.size();  // all there is: report the error
        r = std::min(std::max<Eigen::Index>(r, 1), basis.s.size());
        if (Status s = encode_modes(r); !s) return s.error();
    }
    if (out.quantized_targets > 0) {
        gltf.extensionsUsed.push_back("KHR_mesh_quantization");
        gltf.extensionsRequired.push_back("KHR_mesh_quantization");
    }
    return out;
}

// Adds the morph targets to every primitive of mesh 0 and the animation of their weights.
void add_animation(tinygltf::Model& gltf, const BakedClip& clip, const Encoded& encoded) {
    tinygltf::Mesh& mesh = gltf.meshes[0];
    for (tinygltf::Primitive& primitive : mesh.primitives)
        primitive.targets = encoded.targets;
    mesh.weights.assign(encoded.targets.size(), 0.0);

    const std::size_t frames = clip.frame_count;
    const int times = add_float_accessor(gltf, TINYGLTF_TYPE_SCALAR, frames, 1, 0);
    float* t = accessor_data(gltf, times);
    for (std::size_t f = 0; f < frames; ++f)
        t[f] = static_cast<float>(static_cast<double>(f) / clip.fps);
    gltf.accessors[times].minValues = {t[0]};
    gltf.accessors[times].maxValues = {t[frames - 1]};
    const int values = add_float_accessor(gltf, TINYGLTF_TYPE_SCALAR, encoded.weights.size(), 1, 0);
    std::memcpy(accessor_data(gltf, values), encoded.weights.data(),
                encoded.weights.size() * sizeof(float));

    tinygltf::AnimationSampler sampler;
    sampler.input = times;
    sampler.output = values;
    sampler.interpolation = "LINEAR";
    tinygltf::AnimationChannel channel;
    channel.sampler = 0;
    channel.target_node = 0;
    channel.target_path = "weights";
    tinygltf::Animation animation;
    animation.name = clip.kind == ClipKind::growth ? "growth" : "wind";
    animation.samplers.push_back(sampler);
    animation.channels.push_back(channel);
    gltf.animations.push_back(std::move(animation));
}

}  // namespace

std::string_view to_string(GltfEncoding encoding) {
    switch (encoding) {
        case GltfEncoding::keyframes:
            return "keyframes";
        case GltfEncoding::cage:
            return "cage";
    }
    return "unknown";
}

Result<GltfEncoding> parse_gltf_encoding(std::string_view name) {
    if (name == "keyframes") return GltfEncoding::keyframes;
    if (name == "cage") return GltfEncoding::cage;
    return Error{text("unknown glTF encoding '", name, "': use keyframes or cage")};
}

Status check_animated_gltf_counts(std::uint64_t vertices, std::uint64_t indices,
                                  std::uint64_t frames, std::uint64_t targets, bool normals,
                                  std::uint64_t max_bytes) {
    constexpr std::uint64_t max_index = 0xffffffffu;
    if (frames == 0) return Error{"the clip has no frames"};
    if (vertices == 0) return Error{"the tree has no vertices"};
    if (vertices > max_index)
        return Error{text("the tree has ", vertices,
                          " vertices; glTF's 32-bit indices address at most ", max_index)};
    if (indices > max_index)
        return Error{text("the tree has ", indices,
                          " triangle indices; one glTF accessor of 32-bit "
                          "indices holds at most ",
                          max_index)};
    // Binary data: the base mesh (POSITION, NORMAL, TEXCOORD_0, _BRANCH_ID, and a skin's
    // JOINTS_0 + WEIGHTS_0 at most: 60 bytes a vertex), the indices, the targets (12 bytes a
    // vertex per attribute) and the animation (times and keys × targets weights).
    const std::uint64_t per_target = saturating_multiply(vertices, normals ? 24 : 12);
    std::uint64_t bytes =
        saturating_add(saturating_multiply(vertices, 60), saturating_multiply(indices, 4));
    bytes = saturating_add(bytes, saturating_multiply(per_target, targets));
    bytes = saturating_add(
        bytes, saturating_multiply(saturating_multiply(frames, 4), saturating_add(targets, 1)));
    if (bytes > max_bytes)
        return Error{
            text("the export needs about ", bytes, " bytes (", targets, " morph targets × ",
                 vertices, " vertices × ", normals ? 24 : 12, " bytes, plus the mesh and ", frames,
                 " keys), more than the limit of ", max_bytes,
                 normals ? "; fewer frames, the cage encoding or no normals would be smaller"
                         : "; fewer frames or the cage encoding would be smaller")};
    return ok_status();
}

Result<GltfAnimationReport> save_animated_gltf(const TreeModel& model, const BakedClip& clip,
                                               const Binding* binding, const std::string& path,
                                               const GltfAnimationOptions& options) {
    const Clock::time_point started = Clock::now();
    if (Status s = gltf_detail::check_gltf_extension(path); !s) return s.error();
    if (clip.frame_count == 0) return Error{path + ": the clip has no frames; nothing to animate"};
    if (model.mesh.positions.empty() || model.branches.empty())
        return Error{path + ": the tree has no mesh or no branches"};
    if (Status s = validate_baked_clip(clip, path + ": clip"); !s) return s.error();
    if (clip.vertex_count != model.mesh.vertex_count())
        return Error{text(path, ": the clip has ", clip.vertex_count, " vertices, the tree ",
                          model.mesh.vertex_count(), " (was it baked from another tree?)")};
    if (options.normals && !clip.has_normals())
        return Error{path +
                     ": the clip was baked without normals; bake with normals, or export "
                     "without normal targets"};
    if (!std::isfinite(options.tolerance) || options.tolerance < 0.0)
        return Error{text(path, ": tolerance ", options.tolerance, " must be finite and ≥ 0")};
    if (options.tree.skin && model.branches.size() > 65535)
        return Error{text(path, ": a skin holds at most 65535 joints; the tree has ",
                          model.branches.size(), " branches")};
    const bool cage = options.encoding == GltfEncoding::cage;
    if (cage && binding && clip.kind == ClipKind::wind &&
        (binding->vertex_count() != clip.vertex_count ||
         binding->control_count() != clip.control_count))
        return Error{text(path, ": the binding has ", binding->vertex_count(), " vertices and ",
                          binding->control_count(), " cage vertices, the clip ", clip.vertex_count,
                          " and ", clip.control_count, " (a binding of another tree or rig?)")};
    if (!cage)
        if (Status s = check_animated_gltf_counts(clip.vertex_count, model.mesh.indices.size(),
                                                  clip.frame_count, clip.frame_count,
                                                  options.normals, options.max_bytes);
            !s)
            return Error{path + ": " + s.error().message};

    const double height = tree_height(model.mesh);
    gltf_detail::TreeDocument document = gltf_detail::build_tree_document(model, options.tree);
    Encoded encoded;
    if (cage) {
        Result<Encoded> made =
            encode_cage(document.gltf, model, clip, binding, options.normals, options.quantize,
                        options.tolerance * height, options.max_bytes, path);
        if (!made) return made.error();
        encoded = std::move(*made);
    } else {
        encoded = encode_keyframes(document.gltf, model, clip, options.normals);
    }
    add_animation(document.gltf, clip, encoded);
    Result<std::uint64_t> bytes = gltf_detail::write_document(path, document, [&](json& root) {
        root["meshes"][0]["extras"]["targetNames"] = encoded.names;
    });
    if (!bytes) return bytes.error();

    GltfAnimationReport report;
    report.encoding = options.encoding;
    report.bytes = *bytes;
    report.frames = clip.frame_count;
    report.targets = encoded.targets.size();
    report.modes = encoded.modes;
    report.candidate_modes = encoded.candidate_modes;
    report.quantized_targets = encoded.quantized_targets;
    report.max_error = encoded.max_error;
    report.height = height;
    report.max_error_relative = encoded.max_error / height;
    report.max_normal_error = encoded.max_normal_error;
    report.duration_seconds = static_cast<double>(clip.frame_count) / clip.fps;
    report.bytes_per_second = static_cast<double>(report.bytes) / report.duration_seconds;
    report.basis = encoded.basis;
    report.seconds = std::chrono::duration<double>(Clock::now() - started).count();
    return report;
}

}  // namespace treecage
