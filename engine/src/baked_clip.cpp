#include "treecage/engine/baked_clip.hpp"

#include <array>
#include <bit>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>

#include "treecage/engine/atomic_file.hpp"

namespace treecage {
namespace {

// docs/baked-clip-format.md describes this layout; keep the two in step.
constexpr std::array<char, 8> magic = {'T', 'C', 'B', 'A', 'K', 'E', 'D', '\n'};
constexpr std::uint32_t format_version = 1;
constexpr std::uint32_t header_bytes = 72;
constexpr std::uint32_t flag_normals = 1u;
// Limits that keep every size computation far from overflow and reject absurd headers.
constexpr std::uint64_t max_frames = 100'000'000;
constexpr std::uint64_t max_vertices = std::uint64_t{1} << 31;
constexpr std::uint64_t max_controls = std::uint64_t{1} << 26;
constexpr double max_fps = 1000.0;

constexpr std::uint64_t fnv_basis = 0xcbf29ce484222325ull;
constexpr std::uint64_t fnv_prime = 0x100000001b3ull;

// Four interleaved FNV-1a lanes over 32-bit little-endian words (word i feeds lane i mod 4),
// folded together at the end: the format's checksum, four times faster than one lane.
class Checksum {
public:
    void add(std::span<const float> values) {
        for (float v : values) {
            std::uint32_t word;
            std::memcpy(&word, &v, sizeof word);
            lanes_[count_ & 3] = (lanes_[count_ & 3] ^ word) * fnv_prime;
            ++count_;
        }
    }
    std::uint64_t value() const {
        return lanes_[0] ^ std::rotl(lanes_[1], 16) ^ std::rotl(lanes_[2], 32) ^
               std::rotl(lanes_[3], 48);
    }

private:
    std::array<std::uint64_t, 4> lanes_ = {fnv_basis, fnv_basis, fnv_basis, fnv_basis};
    std::uint64_t count_ = 0;
};

template <class T>
void put_le(std::array<unsigned char, header_bytes>& header, std::size_t at, T value) {
    std::uint64_t bits = 0;
    if constexpr (std::is_same_v<T, double>) {
        std::memcpy(&bits, &value, sizeof value);
    } else {
        bits = static_cast<std::uint64_t>(value);
    }
    for (std::size_t i = 0; i < sizeof(T); ++i)
        header[at + i] = static_cast<unsigned char>((bits >> (8 * i)) & 0xffu);
}

template <class T>
T get_le(const std::array<unsigned char, header_bytes>& header, std::size_t at) {
    std::uint64_t bits = 0;
    for (std::size_t i = 0; i < sizeof(T); ++i)
        bits |= static_cast<std::uint64_t>(header[at + i]) << (8 * i);
    if constexpr (std::is_same_v<T, double>) {
        double value;
        std::memcpy(&value, &bits, sizeof value);
        return value;
    } else {
        return static_cast<T>(bits);
    }
}

[[maybe_unused]] std::uint32_t byte_swap(std::uint32_t x) {
    return ((x & 0xffu) << 24) | ((x & 0xff00u) << 8) | ((x >> 8) & 0xff00u) | (x >> 24);
}

bool write_floats(std::ostream& out, std::span<const float> values) {
    if constexpr (std::endian::native == std::endian::little) {
        out.write(reinterpret_cast<const char*>(values.data()),
                  static_cast<std::streamsize>(values.size_bytes()));
    } else {
        std::array<std::uint32_t, 4096> buffer;
        for (std::size_t at = 0; at < values.size(); at += buffer.size()) {
            const std::size_t n = std::min(buffer.size(), values.size() - at);
            for (std::size_t i = 0; i < n; ++i) {
                std::uint32_t word;
                std::memcpy(&word, &values[at + i], sizeof word);
                buffer[i] = byte_swap(word);
            }
            out.write(reinterpret_cast<const char*>(buffer.data()),
                      static_cast<std::streamsize>(n * sizeof(std::uint32_t)));
        }
    }
    return static_cast<bool>(out);
}

bool read_floats(std::istream& in, std::span<float> values) {
    in.read(reinterpret_cast<char*>(values.data()),
            static_cast<std::streamsize>(values.size_bytes()));
    if (!in) return false;
    if constexpr (std::endian::native != std::endian::little) {
        for (float& v : values) {
            std::uint32_t word;
            std::memcpy(&word, &v, sizeof word);
            word = byte_swap(word);
            std::memcpy(&v, &word, sizeof word);
        }
    }
    return true;
}

Status check_finite(std::span<const float> values, const std::string& where, const char* name,
                    std::uint64_t per_frame) {
    for (std::size_t i = 0; i < values.size(); ++i)
        if (!std::isfinite(values[i]))
            return Error{where + ": " + name + " of frame " + std::to_string(i / per_frame) +
                         " has a NaN or infinite value (element " +
                         std::to_string((i % per_frame) / 3) + ")"};
    return ok_status();
}

}  // namespace

std::uint64_t baked_clip_bytes(std::uint64_t frames, std::uint64_t vertices, std::uint64_t controls,
                               bool normals) {
    constexpr std::uint64_t limit = std::numeric_limits<std::uint64_t>::max();
    const std::uint64_t per_vertex = normals ? 24 : 12;  // 3 floats, twice with normals
    if (vertices > limit / per_vertex || controls > limit / 24) return limit;
    const std::uint64_t per_frame_mesh = vertices * per_vertex;
    const std::uint64_t per_frame_cage = controls * 24;  // controls and cage positions
    if (per_frame_mesh > limit - per_frame_cage) return limit;
    const std::uint64_t per_frame = per_frame_mesh + per_frame_cage;
    if (per_frame != 0 && frames > limit / per_frame) return limit;
    return frames * per_frame;
}

Status validate_baked_clip(const BakedClip& clip, const std::string& where) {
    if (clip.kind != ClipKind::wind && clip.kind != ClipKind::growth)
        return Error{where + ": unknown clip kind " +
                     std::to_string(static_cast<std::uint32_t>(clip.kind))};
    if (!std::isfinite(clip.fps) || clip.fps <= 0.0 || clip.fps > max_fps)
        return Error{where + ": fps " + std::to_string(clip.fps) + " is outside (0, 1000]"};
    if (!std::isfinite(clip.start_time)) return Error{where + ": start time is NaN or infinite"};
    if (clip.frame_count == 0 || clip.frame_count > max_frames)
        return Error{where + ": frame count " + std::to_string(clip.frame_count) +
                     " is outside [1, " + std::to_string(max_frames) + "]"};
    if (clip.vertex_count == 0 || clip.vertex_count > max_vertices)
        return Error{where + ": vertex count " + std::to_string(clip.vertex_count) +
                     " is outside [1, 2^31]"};
    if (clip.control_count == 0 || clip.control_count > max_controls)
        return Error{where + ": control count " + std::to_string(clip.control_count) +
                     " is outside [1, 2^26]"};
    const std::uint64_t mesh = clip.frame_count * 3 * clip.vertex_count;
    const std::uint64_t cage = clip.frame_count * 3 * clip.control_count;
    if (clip.positions.size() != mesh)
        return Error{where + ": " + std::to_string(clip.positions.size()) + " position floats, " +
                     "expected frames × vertices × 3 = " + std::to_string(mesh)};
    if (!clip.normals.empty() && clip.normals.size() != mesh)
        return Error{where + ": " + std::to_string(clip.normals.size()) + " normal floats, " +
                     "expected " + std::to_string(mesh) + " or none"};
    if (clip.controls.size() != cage || clip.cage_positions.size() != cage)
        return Error{where + ": " + std::to_string(clip.controls.size()) + " control and " +
                     std::to_string(clip.cage_positions.size()) +
                     " cage position floats, expected frames × controls × 3 = " +
                     std::to_string(cage) + " each"};
    if (Status s = check_finite(clip.positions, where, "positions", 3 * clip.vertex_count); !s)
        return s;
    if (Status s = check_finite(clip.normals, where, "normals", 3 * clip.vertex_count); !s)
        return s;
    if (Status s = check_finite(clip.controls, where, "controls", 3 * clip.control_count); !s)
        return s;
    if (Status s =
            check_finite(clip.cage_positions, where, "cage positions", 3 * clip.control_count);
        !s)
        return s;
    for (std::size_t i = 0; i < clip.normals.size(); i += 3) {
        const double length = std::sqrt(double(clip.normals[i]) * clip.normals[i] +
                                        double(clip.normals[i + 1]) * clip.normals[i + 1] +
                                        double(clip.normals[i + 2]) * clip.normals[i + 2]);
        if (std::abs(length - 1.0) > 1e-3)
            return Error{where + ": normal of vertex " +
                         std::to_string((i / 3) % clip.vertex_count) + " in frame " +
                         std::to_string(i / 3 / clip.vertex_count) + " has length " +
                         std::to_string(length) + ", not 1"};
    }
    return ok_status();
}

Status write_baked_clip(const BakedClip& clip, const std::string& path) {
    if (Status s = validate_baked_clip(clip, path); !s) return s;
    Checksum checksum;
    checksum.add(clip.positions);
    checksum.add(clip.normals);
    checksum.add(clip.controls);
    checksum.add(clip.cage_positions);

    std::array<unsigned char, header_bytes> header{};
    std::memcpy(header.data(), magic.data(), magic.size());
    put_le<std::uint32_t>(header, 8, format_version);
    put_le<std::uint32_t>(header, 12, header_bytes);
    put_le<std::uint32_t>(header, 16, static_cast<std::uint32_t>(clip.kind));
    put_le<std::uint32_t>(header, 20, clip.has_normals() ? flag_normals : 0u);
    put_le<std::uint64_t>(header, 24, clip.frame_count);
    put_le<std::uint64_t>(header, 32, clip.vertex_count);
    put_le<std::uint64_t>(header, 40, clip.control_count);
    put_le<double>(header, 48, clip.fps);
    put_le<double>(header, 56, clip.start_time);
    put_le<std::uint64_t>(header, 64, checksum.value());

    return write_file_atomically(path, [&](std::ostream& out) -> Status {
        out.write(reinterpret_cast<const char*>(header.data()), header.size());
        if (!write_floats(out, clip.positions) || !write_floats(out, clip.normals) ||
            !write_floats(out, clip.controls) || !write_floats(out, clip.cage_positions))
            return Error{path + ": write failed"};
        return ok_status();
    });
}

Result<BakedClip> read_baked_clip(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) return Error{path + ": cannot open for reading"};
    in.seekg(0, std::ios::end);
    const std::streamoff end = in.tellg();
    in.seekg(0, std::ios::beg);
    if (end < 0) return Error{path + ": cannot tell the file's size"};
    const auto file_size = static_cast<std::uint64_t>(end);
    if (file_size < header_bytes)
        return Error{path + ": " + std::to_string(file_size) + " bytes, shorter than the " +
                     std::to_string(header_bytes) + "-byte header"};
    std::array<unsigned char, header_bytes> header{};
    in.read(reinterpret_cast<char*>(header.data()), header.size());
    if (!in) return Error{path + ": cannot read the header"};
    if (std::memcmp(header.data(), magic.data(), magic.size()) != 0)
        return Error{path + ": not a treecage baked clip (bad magic)"};
    const auto version = get_le<std::uint32_t>(header, 8);
    if (version != format_version)
        return Error{path + ": format version " + std::to_string(version) +
                     ", this build reads version " + std::to_string(format_version)};
    const auto size = get_le<std::uint32_t>(header, 12);
    if (size != header_bytes)
        return Error{path + ": header size " + std::to_string(size) + ", expected " +
                     std::to_string(header_bytes)};
    const auto kind = get_le<std::uint32_t>(header, 16);
    if (kind > 1) return Error{path + ": unknown clip kind " + std::to_string(kind)};
    const auto flags = get_le<std::uint32_t>(header, 20);
    if ((flags & ~flag_normals) != 0)
        return Error{path + ": unknown flags " + std::to_string(flags)};
    BakedClip clip;
    clip.kind = static_cast<ClipKind>(kind);
    clip.frame_count = get_le<std::uint64_t>(header, 24);
    clip.vertex_count = get_le<std::uint64_t>(header, 32);
    clip.control_count = get_le<std::uint64_t>(header, 40);
    clip.fps = get_le<double>(header, 48);
    clip.start_time = get_le<double>(header, 56);
    const auto stored_checksum = get_le<std::uint64_t>(header, 64);
    if (clip.frame_count == 0 || clip.frame_count > max_frames)
        return Error{path + ": frame count " + std::to_string(clip.frame_count) +
                     " is outside [1, " + std::to_string(max_frames) + "]"};
    if (clip.vertex_count == 0 || clip.vertex_count > max_vertices)
        return Error{path + ": vertex count " + std::to_string(clip.vertex_count) +
                     " is outside [1, 2^31]"};
    if (clip.control_count == 0 || clip.control_count > max_controls)
        return Error{path + ": control count " + std::to_string(clip.control_count) +
                     " is outside [1, 2^26]"};
    if (!std::isfinite(clip.fps) || clip.fps <= 0.0 || clip.fps > max_fps)
        return Error{path + ": fps " + std::to_string(clip.fps) + " is outside (0, 1000]"};
    if (!std::isfinite(clip.start_time)) return Error{path + ": start time is not finite"};
    const bool normals = (flags & flag_normals) != 0;
    const std::uint64_t payload =
        baked_clip_bytes(clip.frame_count, clip.vertex_count, clip.control_count, normals);
    if (payload == std::numeric_limits<std::uint64_t>::max() || payload != file_size - header_bytes)
        return Error{path + ": the header's counts need " + std::to_string(payload) +
                     " bytes of arrays, the file has " + std::to_string(file_size - header_bytes) +
                     " (truncated or corrupt)"};

    const std::size_t mesh = 3 * clip.frame_count * clip.vertex_count;
    const std::size_t cage = 3 * clip.frame_count * clip.control_count;
    clip.positions.resize(mesh);
    if (normals) clip.normals.resize(mesh);
    clip.controls.resize(cage);
    clip.cage_positions.resize(cage);
    if (!read_floats(in, clip.positions) || !read_floats(in, clip.normals) ||
        !read_floats(in, clip.controls) || !read_floats(in, clip.cage_positions))
        return Error{path + ": read failed"};
    Checksum checksum;
    checksum.add(clip.positions);
    checksum.add(clip.normals);
    checksum.add(clip.controls);
    checksum.add(clip.cage_positions);
    if (checksum.value() != stored_checksum)
        return Error{path + ": checksum mismatch (the file is corrupt)"};
    if (Status s = validate_baked_clip(clip, path); !s) return s.error();
    return clip;
}

}  // namespace treecage
