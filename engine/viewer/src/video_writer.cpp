// ffmpeg as a child process behind popen(): frames in on its stdin, its log in a file beside
// the video (removed afterwards), the video in an AtomicFile's temporary path.

#include "treecage/viewer/video_writer.hpp"

#include <sys/wait.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <csignal>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <sstream>
#include <utility>

namespace treecage {
namespace {

std::string shell_quoted(const std::string& text) {
    std::string quoted = "'";
    for (char c : text) {
        if (c == '\'')
            quoted += "'\\''";
        else
            quoted += c;
    }
    return quoted + "'";
}

std::string lower_extension(const std::string& path) {
    std::string extension = std::filesystem::path(path).extension().string();
    std::transform(extension.begin(), extension.end(), extension.begin(),
                   [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    return extension;
}

// ffmpeg's output options for the container named by the extension, or empty if unknown.
std::string output_options(const std::string& extension) {
    if (extension == ".mp4")
        return "-f mp4 -c:v libx264 -preset veryfast -crf 20 -pix_fmt yuv420p "
               "-movflags +faststart";
    if (extension == ".gif")
        return "-f gif -filter_complex "
               "\"[0:v]split[a][b];[a]palettegen=stats_mode=diff[p];[b][p]paletteuse\"";
    if (extension == ".webm") return "-f webm -c:v libvpx-vp9 -b:v 0 -crf 32";
    if (extension == ".mkv") return "-f matroska -c:v libx264 -preset veryfast -crf 20";
    return {};
}

std::string tail_of_file(const std::string& path, std::size_t characters) {
    std::ifstream in(path);
    std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (text.size() > characters) text = "…" + text.substr(text.size() - characters);
    return text;
}

}  // namespace

bool ffmpeg_available() {
    const char* path = std::getenv("PATH");
    if (path == nullptr) return false;
    std::stringstream folders(path);
    std::string folder;
    std::error_code error;
    while (std::getline(folders, folder, ':')) {
        const std::filesystem::path candidate = std::filesystem::path(folder) / "ffmpeg";
        if (!folder.empty() && std::filesystem::is_regular_file(candidate, error)) return true;
    }
    return false;
}

Result<VideoWriter> VideoWriter::open(const std::string& path, int width, int height, double fps) {
    const std::string extension = lower_extension(path);
    const std::string options = output_options(extension);
    if (options.empty())
        return Error{path + ": unknown video type '" + extension +
                     "' (use .mp4, .gif, .webm or .mkv)"};
    if (width < 2 || height < 2 || width > 8192 || height > 8192)
        return Error{path + ": video size " + std::to_string(width) + "x" + std::to_string(height) +
                     " is outside 2–8192"};
    if (extension != ".gif" && (width % 2 != 0 || height % 2 != 0))
        return Error{path + ": video size " + std::to_string(width) + "x" + std::to_string(height) +
                     " must be even for " + extension};
    if (!(fps > 0.0 && fps <= 240.0)) return Error{path + ": frame rate must be in (0, 240]"};
    if (!ffmpeg_available())
        return Error{path + ": writing a video needs the ffmpeg program, which is not on the " +
                     "PATH (Debian: apt-get install ffmpeg); a single picture (--out frame.png) " +
                     "does not"};
    const std::filesystem::path folder = std::filesystem::path(path).parent_path();
    std::error_code error;
    if (!folder.empty() && !std::filesystem::is_directory(folder, error))
        return Error{path + ": folder " + folder.string() + " does not exist"};

    VideoWriter writer;
    writer.file_ = std::make_unique<AtomicFile>(path);
    writer.log_path_ = writer.file_->temp_path() + ".log";
    writer.width_ = width;
    writer.height_ = height;
    std::ostringstream command;
    command << "ffmpeg -hide_banner -loglevel error -y -f rawvideo -pix_fmt rgb24 -s " << width
            << "x" << height << " -r " << fps << " -i - " << options << " "
            << shell_quoted(writer.file_->temp_path()) << " 2> " << shell_quoted(writer.log_path_);
    // A reader that dies must not kill us with SIGPIPE: write() reports it instead.
    std::signal(SIGPIPE, SIG_IGN);
    writer.pipe_ = popen(command.str().c_str(), "w");
    if (writer.pipe_ == nullptr) return Error{path + ": cannot start ffmpeg"};
    return writer;
}

VideoWriter::VideoWriter(VideoWriter&& other) noexcept
    : file_(std::move(other.file_)),
      log_path_(std::move(other.log_path_)),
      pipe_(std::exchange(other.pipe_, nullptr)),
      width_(other.width_),
      height_(other.height_),
      frames_(other.frames_) {}

VideoWriter& VideoWriter::operator=(VideoWriter&& other) noexcept {
    if (this != &other) {
        abandon();
        file_ = std::move(other.file_);
        log_path_ = std::move(other.log_path_);
        pipe_ = std::exchange(other.pipe_, nullptr);
        width_ = other.width_;
        height_ = other.height_;
        frames_ = other.frames_;
    }
    return *this;
}

VideoWriter::~VideoWriter() {
    abandon();
}

void VideoWriter::abandon() {
    if (pipe_ != nullptr) {
        pclose(pipe_);
        pipe_ = nullptr;
    }
    if (!log_path_.empty()) {
        std::error_code error;
        std::filesystem::remove(log_path_, error);
    }
    file_.reset();  // removes the temporary video
}

Status VideoWriter::write(const Image& frame) {
    if (pipe_ == nullptr) return Error{"video: already finished"};
    if (frame.width != width_ || frame.height != height_ ||
        frame.pixels.size() != 3 * static_cast<std::size_t>(width_) * height_)
        return Error{file_->target() + ": frame of " + std::to_string(frame.width) + "x" +
                     std::to_string(frame.height) + " in a video of " + std::to_string(width_) +
                     "x" + std::to_string(height_)};
    if (std::fwrite(frame.pixels.data(), 1, frame.pixels.size(), pipe_) != frame.pixels.size()) {
        const std::string target = file_->target();
        const std::string log = tail_of_file(log_path_, 600);
        abandon();
        return Error{target + ": ffmpeg stopped reading" + (log.empty() ? "" : ": " + log)};
    }
    ++frames_;
    return ok_status();
}

Status VideoWriter::finish() {
    if (pipe_ == nullptr) return Error{"video: already finished"};
    const std::string target = file_->target();
    if (frames_ == 0) {
        abandon();
        return Error{target + ": no frames to write"};
    }
    const int status = pclose(pipe_);
    pipe_ = nullptr;
    if (status == -1 || !WIFEXITED(status) || WEXITSTATUS(status) != 0) {
        const std::string log = tail_of_file(log_path_, 600);
        abandon();
        return Error{target + ": ffmpeg failed" + (log.empty() ? "" : ": " + log)};
    }
    std::error_code error;
    std::filesystem::remove(log_path_, error);
    log_path_.clear();
    Status committed = file_->commit();
    file_.reset();
    return committed;
}

}  // namespace treecage
