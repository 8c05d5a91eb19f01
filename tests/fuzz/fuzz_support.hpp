#pragma once
// What the libFuzzer harnesses share: a private scratch folder per fuzzing process, for the
// parsers that only read files by path.

#include <unistd.h>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <system_error>

namespace treecage::fuzz {

/// A folder of this process's own (several fuzzing jobs may run side by side), made on first
/// use and removed at exit.
inline const std::filesystem::path& scratch_dir() {
    static const std::filesystem::path dir = [] {
        std::filesystem::path path = std::filesystem::temp_directory_path() /
                                     ("treecage-fuzz-" + std::to_string(::getpid()));
        std::filesystem::create_directories(path);
        std::atexit([] {
            std::error_code ignored;
            std::filesystem::remove_all(scratch_dir(), ignored);
        });
        return path;
    }();
    return dir;
}

/// Writes the fuzz input to <scratch>/<name> (replacing what was there) and returns the path.
inline std::string write_input(const std::string& name, const std::uint8_t* data,
                               std::size_t size) {
    const std::string path = (scratch_dir() / name).string();
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
    return path;
}

/// Aborts (a finding) when a parser accepted an input but broke its own contract.
inline void require(bool condition) {
    if (!condition) std::abort();
}

}  // namespace treecage::fuzz
