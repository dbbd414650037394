#include "common/files.h"

#include <fcntl.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "common/error.h"

namespace d3vo {
namespace fs = std::filesystem;

std::string Printable(const std::string& text, size_t max_length) {
  std::string out;
  for (const char c : text.substr(0, max_length)) {
    const unsigned char u = static_cast<unsigned char>(c);
    if (u >= 0x20 && u < 0x7f) {
      out += c;
    } else {
      char hex[8];
      std::snprintf(hex, sizeof(hex), "\\x%02x", u);
      out += hex;
    }
  }
  if (text.size() > max_length) out += "...";
  return out;
}

namespace {
// "does not exist", or why it cannot be looked at (a symlink loop, no permission).
std::string Missing(const std::string& path, const std::error_code& ec) {
  return ec ? "cannot be reached (" + ec.message() + ")" : "does not exist";
}
}  // namespace

void RequireDirectory(const std::string& path, const std::string& what) {
  std::error_code ec;
  D3VO_CHECK_AS(IoError, fs::exists(path, ec), what << " " << path << " " << Missing(path, ec));
  D3VO_CHECK_AS(IoError, fs::is_directory(path, ec), what << " " << path << " is not a folder");
}

void RequireFile(const std::string& path, const std::string& what) {
  std::error_code ec;
  D3VO_CHECK_AS(IoError, fs::exists(path, ec), what << " " << path << " " << Missing(path, ec));
  D3VO_CHECK_AS(IoError, fs::is_regular_file(path, ec), what << " " << path << " is not a file");
}

std::vector<std::string> ListFiles(const std::string& dir, const std::string& suffix) {
  RequireDirectory(dir, "folder");
  std::vector<std::string> files;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    const std::string name = entry.path().filename().string();
    if (entry.is_regular_file() && name.size() >= suffix.size() &&
        name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0 && name[0] != '.') {
      files.push_back(entry.path().string());
    }
  }
  D3VO_CHECK_AS(IoError, !ec, "cannot list folder " << dir << ": " << ec.message());
  std::sort(files.begin(), files.end());
  return files;
}

void CreateDirectories(const std::string& dir) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  D3VO_CHECK_AS(IoError, !ec && fs::is_directory(dir), "cannot create folder " << dir << ": " << ec.message());
  D3VO_CHECK_AS(IoError, access(dir.c_str(), W_OK) == 0, "folder " << dir << " is not writable");
}

std::string ReadTextFile(const std::string& path) {
  RequireFile(path, "file");
  std::ifstream in(path, std::ios::binary);
  D3VO_CHECK_AS(IoError, in.good(), "cannot open " << path << ": " << std::strerror(errno));
  std::ostringstream buffer;
  buffer << in.rdbuf();
  D3VO_CHECK_AS(IoError, !in.bad(), "cannot read " << path);
  return buffer.str();
}

std::vector<TextLine> ReadTextLines(const std::string& path) {
  std::istringstream in(ReadTextFile(path));
  std::vector<TextLine> lines;
  std::string text;
  int number = 0;
  while (std::getline(in, text)) {
    ++number;
    if (!text.empty() && text.back() == '\r') text.pop_back();
    lines.push_back({number, text});
  }
  return lines;
}

std::string Trim(const std::string& text) {
  const size_t begin = text.find_first_not_of(" \t\r\n");
  if (begin == std::string::npos) return "";
  const size_t end = text.find_last_not_of(" \t\r\n");
  return text.substr(begin, end - begin + 1);
}

std::vector<std::string> SplitFields(const std::string& text, char delimiter) {
  std::vector<std::string> fields;
  if (delimiter == '\0') {
    std::istringstream in(text);
    std::string field;
    while (in >> field) fields.push_back(field);
    return fields;
  }
  size_t start = 0;
  while (true) {
    const size_t pos = text.find(delimiter, start);
    fields.push_back(Trim(text.substr(start, pos == std::string::npos ? std::string::npos : pos - start)));
    if (pos == std::string::npos) break;
    start = pos + 1;
  }
  return fields;
}

double ParseDouble(const std::string& field, const std::string& path, int line, const std::string& what) {
  const char* begin = field.c_str();
  char* end = nullptr;
  errno = 0;
  const double value = std::strtod(begin, &end);
  D3VO_CHECK_AS(DataError, !field.empty() && end == begin + field.size() && errno != ERANGE && std::isfinite(value),
                path << " line " << line << ": " << what << " '" << Printable(field) << "' is not a finite number");
  return value;
}

long long ParseInteger(const std::string& field, const std::string& path, int line, const std::string& what) {
  const char* begin = field.c_str();
  char* end = nullptr;
  errno = 0;
  const long long value = std::strtoll(begin, &end, 10);
  D3VO_CHECK_AS(DataError, !field.empty() && end == begin + field.size() && errno != ERANGE,
                path << " line " << line << ": " << what << " '" << Printable(field) << "' is not an integer");
  return value;
}

namespace {
std::string TemporaryPrefix(const fs::path& target) { return "." + target.filename().string() + ".tmp"; }
}  // namespace

void WriteFileAtomically(const std::string& path, const std::string& contents) {
  const fs::path target(path);
  const fs::path dir = target.has_parent_path() ? target.parent_path() : fs::path(".");
  const fs::path tmp = dir / (TemporaryPrefix(target) + std::to_string(getpid()));
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  D3VO_CHECK_AS(IoError, fd >= 0,
                "cannot write " << path << " (cannot create a file in " << dir.string() << ": " << std::strerror(errno)
                                << ")");
  // Every byte, then fsync: the rename must never publish a file whose data is not on the disk.
  int error = 0;
  for (size_t done = 0; done < contents.size() && error == 0;) {
    const ssize_t n = ::write(fd, contents.data() + done, contents.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      error = n < 0 ? errno : EIO;
    } else {
      done += static_cast<size_t>(n);
    }
  }
  if (error == 0 && ::fsync(fd) != 0 && errno != EINVAL && errno != EROFS) error = errno;
  if (::close(fd) != 0 && error == 0) error = errno;
  std::error_code ignored;
  if (error != 0) {
    fs::remove(tmp, ignored);
    D3VO_THROW(IoError, "cannot write " << path << ": " << std::strerror(error));
  }
  std::error_code ec;
  fs::rename(tmp, target, ec);
  if (ec) {
    fs::remove(tmp, ignored);
    D3VO_THROW(IoError, "cannot write " << path << ": " << ec.message());
  }
}

int RemoveStaleTemporaries(const std::string& path) {
  const fs::path target(path);
  const fs::path dir = target.has_parent_path() ? target.parent_path() : fs::path(".");
  const std::string prefix = TemporaryPrefix(target);
  std::error_code ec;
  int removed = 0;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string name = it->path().filename().string();
    if (name.size() <= prefix.size() || name.compare(0, prefix.size(), prefix) != 0) continue;
    const std::string digits = name.substr(prefix.size());
    if (digits.find_first_not_of("0123456789") != std::string::npos || digits.size() > 9) continue;
    const pid_t pid = static_cast<pid_t>(std::stol(digits));
    // A writer that is still alive (another process on the same folder) keeps its file.
    if (pid == getpid() || (::kill(pid, 0) == 0 || errno == EPERM)) continue;
    std::error_code removal;
    if (fs::remove(it->path(), removal)) ++removed;
  }
  return removed;
}

LineFile::LineFile(const std::string& path) : path_(path) {
  fd_ = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  D3VO_CHECK_AS(IoError, fd_ >= 0, "cannot write " << path << ": " << std::strerror(errno));
}

LineFile::~LineFile() {
  if (fd_ >= 0) ::close(fd_);
}

LineFile::LineFile(LineFile&& other) noexcept { *this = std::move(other); }

LineFile& LineFile::operator=(LineFile&& other) noexcept {
  if (this != &other) {
    if (fd_ >= 0) ::close(fd_);
    fd_ = other.fd_, size_ = other.size_, path_ = std::move(other.path_);
    other.fd_ = -1;
  }
  return *this;
}

void LineFile::AppendLine(const std::string& text) {
  D3VO_CHECK_AS(InternalError, fd_ >= 0, "LineFile is not open");
  size_t written = 0;
  while (written < text.size()) {
    const ssize_t n = ::write(fd_, text.data() + written, text.size() - written);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int error = n < 0 ? errno : ENOSPC;
      if (::ftruncate(fd_, size_) == 0) ::lseek(fd_, size_, SEEK_SET);  // Keep whole lines only.
      D3VO_THROW(IoError, "cannot write " << path_ << ": " << std::strerror(error)
                                          << " (the file holds the lines written before)");
    }
    written += static_cast<size_t>(n);
  }
  size_ += static_cast<long long>(text.size());
}

bool IsStrictlyInside(const std::string& path, const std::string& root) {
  std::error_code ec1, ec2;
  const fs::path p = fs::weakly_canonical(fs::absolute(path), ec1);
  const fs::path r = fs::weakly_canonical(fs::absolute(root), ec2);
  if (ec1 || ec2 || p.empty() || r.empty()) return false;
  const fs::path rel = p.lexically_relative(r);
  if (rel.empty() || rel == ".") return false;
  const std::string first = rel.begin()->string();
  return first != ".." && first != ".";
}

}  // namespace d3vo
