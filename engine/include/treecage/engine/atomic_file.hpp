#pragma once
// Output files appear whole or not at all: write to a temporary file beside the target, then
// rename it over the target. A failed or abandoned write leaves no partial file.

#include <functional>
#include <ostream>
#include <string>

#include "treecage/model/result.hpp"

namespace treecage {

/// A temporary file next to `target`; commit() renames it onto `target`. If commit() is never
/// called (an error, an exception) the destructor removes the temporary file.
class AtomicFile {
public:
    explicit AtomicFile(std::string target);
    ~AtomicFile();
    AtomicFile(const AtomicFile&) = delete;
    AtomicFile& operator=(const AtomicFile&) = delete;

    const std::string& target() const { return target_; }
    /// Where to write. Its folder is the target's, so the rename cannot cross file systems.
    const std::string& temp_path() const { return temp_; }
    /// Renames the temporary file onto the target; an error names the target and the reason.
    Status commit();

private:
    std::string target_;
    std::string temp_;
    bool committed_ = false;
};

/// Opens a temporary file beside `path`, lets `write` fill it, and renames it onto `path` when
/// both the writer and the stream succeeded. Errors name `path`: a folder that does not exist,
/// no permission, a full disk.
Status write_file_atomically(const std::string& path,
                             const std::function<Status(std::ostream&)>& write);

}  // namespace treecage
