#pragma once
// The per-frame deformer: cage controls in, mesh positions and normals out. A job in the ozz
// sense: a plain struct of spans that owns nothing, checked by Validate(), executed by Run(),
// never allocating. Bandwidth-bound by design: it streams the binding's packed weights once.

#include <span>

#include "treecage/deform/binding.hpp"
#include "treecage/model/result.hpp"

namespace treecage {

/// Which code deforms a frame. Every choice gives the same bits (tested): the arithmetic is one
/// source, element-wise IEEE operations without FMA; they differ in how the data moves and in how
/// the instructions are encoded.
enum class DeformPath {
    /// AVX-512 (F and VL) when the processor has it (checked once): the AVX2 code in EVEX
    /// encoding, fewer instructions; else AVX2 when it has that; else portable
    best,
    portable,  ///< the baseline build (SSE2 on x86-64)
    /// portable, and each chunk's normals in a pass of their own after its positions (not
    /// interleaved block by block): the plain path the others are tested against
    reference,
    avx2,  ///< AVX2 when the processor has it, even where it has AVX-512; else portable
};

/// How the job writes its outputs. The values are the same bits either way.
enum class OutputStores {
    /// streaming when the frame moves more than a last-level cache holds
    /// (Binding::frame_traffic_bytes() ≥ 32 MiB: the weights evict any earlier output anyway),
    /// cached otherwise, so that a small mesh's outputs are still in the cache for what reads them
    automatic,
    /// past the caches (no read for ownership of the output lines): for outputs read much later,
    /// or copied to the GPU, or larger than the caches
    streaming,
    /// plain stores: for outputs read right after the frame (e.g. by the collision check)
    cached,
};

/// Deforms a bound mesh for one frame.
///
/// positions[v] = rest(v) + Σ_k W_vk · controls[k] (see binding.hpp for the controls).
/// normals[v] = normalize(cof(J)·n_rest(v)), the exact rule for normals under a deformation, with
/// J = I + Σ_k controls[k] ⊗ ∇W_k the Jacobian of the cage map, the weights' gradients taken once
/// per block of 8 vertices at its centroid (or per vertex where they change fast: seam collars,
/// coarse blocks). Unit; the unit rest normal bit for bit where the vertex's controls are zero
/// (at rest); R·n for a rigid motion and cof(A)·n for an affine map of the cages (to the
/// gradients' accuracy). Keeps authored normals (hard edges, two-sided leaves, UV-seam copies,
/// analytic tube normals leaning off the mesh) as they sit. See docs/cages-and-binding.md §6 for
/// the accuracy against finite differences of the deformation.
///
/// Work goes in chunks of 16384 vertices to whichever OpenMP thread is free. The result is
/// bit-identical for any thread count and any DeformPath.
struct DeformJob {
    const Binding* binding = nullptr;  ///< the precomputed weights; not owned
    /// Per-frame input, binding->control_count() × 3 floats: each cage vertex's displacement
    /// from its carried rest position, in the rig's flat cage-vertex layout. All zero = rest.
    std::span<const float> controls;
    std::span<float> positions;  ///< output, #V×3, allocated by the caller
    std::span<float> normals;    ///< output, #V×3, or empty to skip normals
    /// OpenMP threads; 0 = all available (one for a mesh under 32768 vertices, where waking a
    /// team costs more than it saves). Any count gives the same bits.
    int threads = 0;
    /// Which code runs (for tests and benchmarks; the same bits either way).
    DeformPath path = DeformPath::best;
    /// How positions and normals are written (whole 8-vertex blocks of an array that is 16-byte
    /// aligned stream; the rest are plain stores).
    OutputStores stores = OutputStores::automatic;

    /// Checks the job: a binding, spans of the right sizes that do not overlap, finite controls.
    /// The message says which field is wrong and, for a NaN, which cage vertex.
    Status Validate() const;
    /// Validate(), then deform. Allocates nothing; each thread uses about 13 KB of stack (a
    /// run's controls broadcast to vectors).
    Status Run() const;
};

}  // namespace treecage
