#pragma once
// A baked animation: every frame's mesh positions and normals, and the cage controls and cage
// vertex positions that produced them (the glTF export's cage-basis encoding uses the controls).
// The file form is documented in docs/baked-clip-format.md: a fixed header (magic, version,
// counts, fps, checksum) and little-endian float32 arrays. Files are written atomically and
// every field is checked when read.

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "treecage/model/result.hpp"

namespace treecage {

/// What a clip shows.
enum class ClipKind : std::uint32_t {
    wind = 0,    ///< the full tree in the wind: positions = deform(controls)
    growth = 1,  ///< seedling to full tree: positions = growth maps ∘ deform(controls)
};

/// How long a bake took, by stage (measured, not stored in files).
struct BakeTimings {
    double setup_seconds = 0.0;   ///< rig, binding, spring model, growth schedule
    double sim_seconds = 0.0;     ///< spring steps (warm-up included)
    double deform_seconds = 0.0;  ///< controls → cage positions → mesh positions and normals
    double growth_seconds = 0.0;  ///< growth maps and the growth job
    double total_seconds = 0.0;   ///< everything, copying into the clip included
};

/// Frames × (positions, normals, controls, cage positions), frame-major, float32.
struct BakedClip {
    ClipKind kind = ClipKind::wind;
    double fps = 30.0;        ///< frames per second
    double start_time = 0.0;  ///< simulated time of frame 0 [s]; frame f is at start + f/fps
    std::uint64_t frame_count = 0;
    std::uint64_t vertex_count = 0;   ///< #V, mesh vertices
    std::uint64_t control_count = 0;  ///< #K, cage vertices
    std::vector<float> positions;     ///< frame_count × #V × 3
    std::vector<float> normals;       ///< frame_count × #V × 3, or empty (baked without normals)
    std::vector<float> controls;      ///< frame_count × #K × 3 (the binding's controls)
    std::vector<float> cage_positions;  ///< frame_count × #K × 3 (deformed, before growth)
    BakeTimings timings;                ///< not stored in files

    bool has_normals() const { return !normals.empty(); }
    std::span<const float> frame_positions(std::size_t frame) const {
        return std::span<const float>(positions).subspan(frame * 3 * vertex_count,
                                                         3 * vertex_count);
    }
    std::span<const float> frame_normals(std::size_t frame) const {
        return std::span<const float>(normals).subspan(frame * 3 * vertex_count, 3 * vertex_count);
    }
    std::span<const float> frame_controls(std::size_t frame) const {
        return std::span<const float>(controls).subspan(frame * 3 * control_count,
                                                        3 * control_count);
    }
    std::span<const float> frame_cage_positions(std::size_t frame) const {
        return std::span<const float>(cage_positions)
            .subspan(frame * 3 * control_count, 3 * control_count);
    }
};

/// Bytes the arrays of a clip with these counts take (in memory and in a file, header aside);
/// UINT64_MAX when that does not fit in 64 bits.
std::uint64_t baked_clip_bytes(std::uint64_t frames, std::uint64_t vertices, std::uint64_t controls,
                               bool normals);

/// Checks a clip's counts against its arrays, its fps and its values (finite); `where`
/// prefixes the message.
Status validate_baked_clip(const BakedClip& clip, const std::string& where);

/// Writes the clip to `path` atomically (a temporary file renamed over it): the file appears
/// whole or not at all. Errors name the path: an invalid clip, a folder that does not exist,
/// a full disk.
Status write_baked_clip(const BakedClip& clip, const std::string& path);

/// Reads a clip written by write_baked_clip() and checks everything: magic, version, header
/// size, kind, flags, counts (against the file's size before anything is allocated), fps,
/// the checksum, and that every value is finite and every normal unit length. Errors name the
/// path and what is wrong.
Result<BakedClip> read_baked_clip(const std::string& path);

}  // namespace treecage
