#include "common/error.h"

#include <cstring>

namespace d3vo::internal {

std::string SourceLocation(const char* file, int line) {
  // Keep the path from the first project folder on, so messages do not depend on the build machine.
  std::string path = file;
  for (const char* folder : {"common/", "train/", "infer/", "vo/", "tools/", "tests/"}) {
    const size_t pos = path.rfind(std::string("/") + folder);
    if (pos != std::string::npos) {
      path = path.substr(pos + 1);
      break;
    }
  }
  return "[" + path + ":" + std::to_string(line) + "] ";
}

}  // namespace d3vo::internal
