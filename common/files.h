// File-system helpers shared by the readers and writers: listing, text lines with line numbers,
// number parsing with file/line context, and atomic writes.
#pragma once

#include <string>
#include <vector>

namespace d3vo {

// `text` for a message: bytes outside printable ASCII as \xNN, cut after `max_length` bytes (so
// binary garbage from a file is never echoed to the terminal).
std::string Printable(const std::string& text, size_t max_length = 60);

// Throws IoError "<what> <path> does not exist" (or "cannot be reached (<reason>)", e.g. a symlink
// loop) / "is not a folder".
void RequireDirectory(const std::string& path, const std::string& what);
// Throws IoError "<what> <path> does not exist" / "is not a file".
void RequireFile(const std::string& path, const std::string& what);

// Regular files in `dir` whose name ends with `suffix` (e.g. ".png"), sorted by name.
// Throws IoError when `dir` is not a folder.
std::vector<std::string> ListFiles(const std::string& dir, const std::string& suffix);

// Creates `dir` and its parents. Throws IoError when it cannot be created or written.
void CreateDirectories(const std::string& dir);

// One line of a text file, with its 1-based line number.
struct TextLine {
  int number = 0;
  std::string text;
};
// All lines of a text file (trailing '\r' removed). Throws IoError when it cannot be read.
std::vector<TextLine> ReadTextLines(const std::string& path);
// Whole file as a string. Throws IoError when it cannot be read.
std::string ReadTextFile(const std::string& path);

// Splits on whitespace (or on `delimiter` when given, trimming each field).
std::vector<std::string> SplitFields(const std::string& text, char delimiter = '\0');
std::string Trim(const std::string& text);

// Parses a whole field as a finite number; throws DataError "<path> line <n>: <what> '<field>' is not a number".
double ParseDouble(const std::string& field, const std::string& path, int line, const std::string& what);
long long ParseInteger(const std::string& field, const std::string& path, int line, const std::string& what);

// Writes `contents` through a temporary file and a rename, so a reader never sees a half-written
// file and an existing file is replaced only when the write succeeded. Throws IoError.
void WriteFileAtomically(const std::string& path, const std::string& contents);
// Removes the temporary files that WriteFileAtomically(path, ...) left behind in processes that were
// killed mid-write (those of live processes stay). Returns how many were removed.
int RemoveStaleTemporaries(const std::string& path);

// A file written line by line as work finishes: each line reaches the kernel in one write() before
// AppendLine returns, so a killed process leaves whole lines only. A failed or short write (disk
// full, I/O error) cuts the file back to its last whole line and throws IoError naming the file.
class LineFile {
 public:
  LineFile() = default;
  // Creates or truncates `path`. Throws IoError.
  explicit LineFile(const std::string& path);
  ~LineFile();
  LineFile(LineFile&& other) noexcept;
  LineFile& operator=(LineFile&& other) noexcept;
  LineFile(const LineFile&) = delete;
  LineFile& operator=(const LineFile&) = delete;

  // Appends `text` (one or more whole lines, ending in '\n').
  void AppendLine(const std::string& text);
  const std::string& path() const { return path_; }
  bool is_open() const { return fd_ >= 0; }

 private:
  int fd_ = -1;
  long long size_ = 0;
  std::string path_;
};

// True when `path` (resolved through symbolic links, which need not all exist) lies strictly
// inside `root` (also resolved): never `root` itself, never outside it.
bool IsStrictlyInside(const std::string& path, const std::string& root);

}  // namespace d3vo
