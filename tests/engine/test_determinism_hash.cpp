// Determinism of a whole bake: a wind clip of a small tree gives the same bits with 1 and 2
// threads and on every run, and its positions hash to a pinned value, so that a change of
// compiler (gcc or clang), optimisation level or build type that changes one bit is caught.
//
// The hash is FNV-1a 64 (offset basis 0xcbf29ce484222325, prime 0x100000001b3) over the bytes
// of the clip's positions array, every float32 as its 4 IEEE-754 bytes in little-endian order,
// frame-major, x y z per vertex. The pin holds for any compiler because the build disables
// FMA contraction (-ffp-contract=off, cmake/TreecageCompileOptions.cmake) and nothing uses
// -ffast-math. It does depend on the instruction set of the binding's MVC float kernel, which
// is chosen at run time (AVX2+FMA, else SSE2; docs/mean-value-coordinates.md): the pin is the
// AVX2+FMA one, and on a CPU without AVX2+FMA only the thread and run equalities are checked.

#include <gtest/gtest.h>

#include <bit>
#include <cstdint>
#include <cstring>
#include <span>

#include "treecage/engine/generator.hpp"
#include "treecage/engine/timeline.hpp"

namespace treecage {
namespace {

static_assert(std::endian::native == std::endian::little, "the hash is defined on LE bytes");

constexpr std::uint64_t fnv_offset_basis = 0xcbf29ce484222325ull;
constexpr std::uint64_t fnv_prime = 0x100000001b3ull;

std::uint64_t fnv1a64(std::span<const float> values) {
    std::uint64_t h = fnv_offset_basis;
    for (float v : values) {
        const std::uint32_t bits = std::bit_cast<std::uint32_t>(v);
        for (int byte = 0; byte < 4; ++byte)
            h = (h ^ ((bits >> (8 * byte)) & 0xffu)) * fnv_prime;
    }
    return h;
}

// The positions hash of the clip below, baked on x86-64 with the AVX2+FMA kernel. Measured with
// gcc 12 (Release, RelWithDebInfo -O1 + ASan/UBSan) and clang 14 (-O1 + ASan/UBSan).
constexpr std::uint64_t pinned_positions_hash = 0x04381e6280d60db9;

bool cpu_has_avx2_fma() {
#if defined(__x86_64__) || defined(__i386__)
    return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
#else
    return false;
#endif
}

TreeModel small_birch() {
    GenerateOptions options;
    options.detail = 0.25f;
    return generate_tree(preset_parameters("birch").value(), options).value();
}

// One second of a storm at 30 fps after a one-second warm-up: 30 frames.
BakedClip bake(const TreeModel& tree, int threads) {
    WindClipSettings settings;
    settings.duration_seconds = 1.0;
    settings.fps = 30.0;
    settings.warmup_seconds = 1.0;
    settings.wind = WindSettings::storm();
    settings.seed = 7;
    settings.threads = threads;
    Result<BakedClip> clip = bake_wind_clip(tree, settings);
    EXPECT_TRUE(clip.ok()) << (clip ? "" : clip.error().message);
    return std::move(clip).value();
}

bool same_bits(std::span<const float> a, std::span<const float> b) {
    return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size_bytes()) == 0;
}

TEST(DeterminismHash, FnvOfKnownBytes) {
    // FNV-1a 64 of the empty input is the offset basis; of 1.0f (bytes 00 00 80 3f) computed by
    // hand from the definition.
    EXPECT_EQ(fnv1a64({}), fnv_offset_basis);
    std::uint64_t h = fnv_offset_basis;
    for (unsigned byte : {0x00u, 0x00u, 0x80u, 0x3fu})
        h = (h ^ byte) * fnv_prime;
    const float one = 1.0f;
    EXPECT_EQ(fnv1a64({&one, 1}), h);
}

TEST(DeterminismHash, BakedClipIsTheSameOnOneAndTwoThreadsAndEveryRun) {
    const TreeModel tree = small_birch();
    const BakedClip one = bake(tree, 1);
    const BakedClip two = bake(tree, 2);
    const BakedClip again = bake(tree, 1);
    ASSERT_EQ(one.frame_count, 30u);
    // The clip moves: a clip of the rest pose would hash the same everywhere and prove nothing.
    const std::span<const float> first = one.frame_positions(0), last = one.frame_positions(29);
    EXPECT_FALSE(same_bits(first, last));

    EXPECT_TRUE(same_bits(one.positions, two.positions)) << "1 vs 2 threads";
    EXPECT_TRUE(same_bits(one.normals, two.normals)) << "1 vs 2 threads";
    EXPECT_TRUE(same_bits(one.controls, two.controls)) << "1 vs 2 threads";
    EXPECT_TRUE(same_bits(one.positions, again.positions)) << "two runs";
    EXPECT_TRUE(same_bits(one.normals, again.normals)) << "two runs";

    const std::uint64_t hash = fnv1a64(one.positions);
    RecordProperty("positions_fnv1a64", std::to_string(hash));
    if (!cpu_has_avx2_fma()) GTEST_SKIP() << "the pin is for the AVX2+FMA kernel; hash " << hash;
    EXPECT_EQ(hash, pinned_positions_hash) << std::hex << "positions hash 0x" << hash;
}

}  // namespace
}  // namespace treecage
