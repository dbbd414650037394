// The include graph of the source tree: every include points down the layers of
// ../shared/ARCHITECTURE.md's table (README, "Layout of the source"), and no file includes itself
// through others. The checker is tested on constructed graphs first, so that a clean tree means
// something.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <regex>
#include <set>
#include <string>
#include <vector>

namespace d3vo {
namespace {

namespace fs = std::filesystem;
using Graph = std::map<std::string, std::vector<std::string>>;  // File (from the root) -> its project includes.

// What each folder may include ("folder/" prefixes, or single files).
const std::map<std::string, std::vector<std::string>>& AllowedIncludes() {
  static const std::map<std::string, std::vector<std::string>> allowed = {
      {"common/", {"common/"}},
      {"vo/", {"common/", "vo/"}},
      {"infer/", {"common/", "infer/", "vo/predictor.h"}},
      {"train/", {"common/", "infer/", "train/"}},
      {"predictors/", {"common/", "vo/", "infer/", "predictors/"}},
      {"tools/", {"common/", "vo/", "train/", "infer/", "predictors/", "tools/"}},
  };
  return allowed;
}

bool StartsWith(const std::string& s, const std::string& prefix) { return s.compare(0, prefix.size(), prefix) == 0; }

// "file includes target" lines that run up the layers.
std::vector<std::string> UpwardIncludes(const Graph& graph) {
  std::vector<std::string> bad;
  for (const auto& [file, includes] : graph) {
    for (const auto& [folder, allowed] : AllowedIncludes()) {
      if (!StartsWith(file, folder)) continue;
      for (const std::string& target : includes) {
        bool ok = false;
        for (const std::string& a : allowed) ok = ok || (a.back() == '/' ? StartsWith(target, a) : target == a);
        if (!ok) bad.push_back(file + " includes " + target);
      }
    }
  }
  return bad;
}

// One cycle per strongly connected knot found by depth-first search, as "a -> b -> ... -> a".
std::vector<std::string> Cycles(const Graph& graph) {
  std::vector<std::string> cycles;
  std::map<std::string, int> state;  // 0 new, 1 on the path, 2 done.
  std::vector<std::string> path;
  std::function<void(const std::string&)> visit = [&](const std::string& f) {
    state[f] = 1;
    path.push_back(f);
    const auto it = graph.find(f);
    if (it != graph.end()) {
      for (const std::string& t : it->second) {
        if (state[t] == 1) {
          std::string cycle;
          for (auto p = std::find(path.begin(), path.end(), t); p != path.end(); ++p) cycle += *p + " -> ";
          cycles.push_back(cycle + t);
        } else if (state[t] == 0) {
          visit(t);
        }
      }
    }
    path.pop_back();
    state[f] = 2;
  };
  for (const auto& [file, includes] : graph) {
    if (state[file] == 0) visit(file);
  }
  return cycles;
}

Graph ReadTree(const fs::path& root) {
  Graph graph;
  const std::regex include_line(R"re(^\s*#\s*include\s+"([^"]+)")re");
  for (const auto& [folder, allowed] : AllowedIncludes()) {
    for (const auto& entry : fs::recursive_directory_iterator(root / folder)) {
      const std::string ext = entry.path().extension().string();
      if (!entry.is_regular_file() || (ext != ".h" && ext != ".cc")) continue;
      const std::string file = fs::relative(entry.path(), root).generic_string();
      std::vector<std::string>& includes = graph[file];
      std::ifstream in(entry.path());
      std::string line;
      std::smatch m;
      while (std::getline(in, line)) {
        if (std::regex_search(line, m, include_line)) includes.push_back(m[1]);
      }
    }
  }
  return graph;
}

TEST(Layering, TheCheckerFindsUpwardIncludesAndCycles) {
  const Graph graph = {
      {"common/a.h", {"common/b.h"}},
      {"common/b.h", {"common/a.h"}},               // A cycle.
      {"vo/x.h", {"common/a.h", "tools/synth/s.h"}},  // Up into tools.
      {"infer/m.h", {"vo/predictor.h", "vo/system.h"}},  // vo/predictor.h only.
      {"train/t.h", {"common/a.h"}},
  };
  const std::vector<std::string> up = UpwardIncludes(graph);
  ASSERT_EQ(up.size(), 2u);
  EXPECT_EQ(up[0], "infer/m.h includes vo/system.h");
  EXPECT_EQ(up[1], "vo/x.h includes tools/synth/s.h");
  const std::vector<std::string> cycles = Cycles(graph);
  ASSERT_EQ(cycles.size(), 1u);
  EXPECT_EQ(cycles[0], "common/a.h -> common/b.h -> common/a.h");
}

TEST(Layering, TheSourceTreeIncludesDownTheLayersWithoutCycles) {
  const Graph graph = ReadTree(D3VO_SOURCE_DIR);
  ASSERT_GT(graph.size(), 100u) << "the tree was not found at " << D3VO_SOURCE_DIR;
  for (const std::string& line : UpwardIncludes(graph)) ADD_FAILURE() << line;
  for (const std::string& cycle : Cycles(graph)) ADD_FAILURE() << "cycle: " << cycle;
}

}  // namespace
}  // namespace d3vo
