#pragma once
// Videos through the ffmpeg program: raw RGB frames go down a pipe, ffmpeg encodes them (.mp4:
// H.264, yuv420p; .gif: a palette made from the clip; anything else ffmpeg knows by extension).
// ffmpeg writes to a temporary file beside the target, renamed onto it by finish(), so a failed
// or abandoned video leaves no partial file.

#include <cstdio>
#include <memory>
#include <string>

#include "treecage/engine/atomic_file.hpp"
#include "treecage/engine/software_renderer.hpp"
#include "treecage/model/result.hpp"

namespace treecage {

/// True when an `ffmpeg` program is on the PATH.
bool ffmpeg_available();

/// One video being written. Move-only; destroying it unfinished discards the video.
class VideoWriter {
public:
    /// Starts ffmpeg for frames of width × height (even numbers for .mp4) at `fps` (0, 240].
    /// Errors: no ffmpeg on the PATH (the message says how to install it), a bad size or rate.
    static Result<VideoWriter> open(const std::string& path, int width, int height, double fps);

    VideoWriter(VideoWriter&& other) noexcept;
    VideoWriter& operator=(VideoWriter&& other) noexcept;
    ~VideoWriter();

    /// Sends one frame. Errors: a frame of another size, ffmpeg gone (its exit status).
    Status write(const Image& frame);
    /// Closes the pipe, waits for ffmpeg and renames the video onto its path. Errors: ffmpeg
    /// failed (the tail of its log is in the message), no frames were written.
    Status finish();

private:
    VideoWriter() = default;
    void abandon();

    std::unique_ptr<AtomicFile> file_;
    std::string log_path_;
    std::FILE* pipe_ = nullptr;
    int width_ = 0;
    int height_ = 0;
    long frames_ = 0;
};

}  // namespace treecage
