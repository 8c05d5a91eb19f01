#include "treecage/engine/atomic_file.hpp"

#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>

namespace treecage {

AtomicFile::AtomicFile(std::string target) : target_(std::move(target)) {
    // Unique per process and per object: two writers in one process never share a temp name.
    static std::atomic<int> counter{0};
    temp_ = target_ + ".tmp-" + std::to_string(::getpid()) + "-" + std::to_string(counter++);
}

AtomicFile::~AtomicFile() {
    if (!committed_) {
        std::error_code ignored;
        std::filesystem::remove(temp_, ignored);
    }
}

Status AtomicFile::commit() {
    if (std::rename(temp_.c_str(), target_.c_str()) != 0)
        return Error{target_ + ": cannot write: " + std::strerror(errno)};
    committed_ = true;
    return ok_status();
}

Status write_file_atomically(const std::string& path,
                             const std::function<Status(std::ostream&)>& write) {
    AtomicFile file(path);
    {
        std::ofstream out(file.temp_path(), std::ios::binary | std::ios::trunc);
        if (!out) return Error{path + ": cannot write: " + std::strerror(errno)};
        Status written = write(out);
        if (!written) return written;
        out.flush();
        if (!out) return Error{path + ": write failed (disk full?)"};
    }
    return file.commit();
}

}  // namespace treecage
