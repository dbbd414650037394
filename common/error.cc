#include "common/error.h"

namespace d3vo {

std::string WithoutLocation(const std::exception& error) {
  const std::string what = error.what();
  if (what.empty() || what[0] != '[') return what;
  const size_t end = what.find("] ");
  return end == std::string::npos ? what : what.substr(end + 2);
}

namespace internal {

std::string SourceLocation(const char* file, int line) {
  // Keep the path from the outermost project folder on ("tests/common/x.cc", "vo/tracker.cc"), so
  // messages do not depend on where the project was built.
  std::string path = file;
  size_t start = std::string::npos;
  for (const char* folder : {"/common/", "/train/", "/infer/", "/vo/", "/tools/", "/tests/"}) {
    const size_t pos = path.rfind(folder);
    if (pos != std::string::npos && (start == std::string::npos || pos < start)) start = pos;
  }
  if (start != std::string::npos) path = path.substr(start + 1);
  return "[" + path + ":" + std::to_string(line) + "] ";
}

}  // namespace internal
}  // namespace d3vo
