// Rendering speed of the synthetic renderer, one thread: stereo frames per second (images and
// exact depth of both cameras), velodyne scans, and writing a frame in the kitti-raw layout.
//
//   build/tools/synth/synth_bench [--benchmark_filter=Road]
#include <benchmark/benchmark.h>

#include <filesystem>
#include <memory>

#include "common/malloc_tuning.h"
#include "tools/synth/layout_writer.h"
#include "tools/synth/sequence.h"

namespace d3vo {
namespace {

SynthOptions Options(SynthScene scene, const std::string& phenomena, int width, int height) {
  SynthOptions o;
  o.scene = scene;
  o.frames = 2000;
  o.width = width, o.height = height;
  o.phenomena = Phenomena::Preset(phenomena);
  return o;
}

// One sequence per configuration, built once (texture synthesis is not what is timed).
const SyntheticSequence& Sequence(SynthScene scene, const std::string& phenomena, int width, int height) {
  static std::map<std::string, std::unique_ptr<SyntheticSequence>> cache;
  const std::string key = EnumName(scene) + phenomena + std::to_string(width) + "x" + std::to_string(height);
  auto& seq = cache[key];
  if (!seq) seq = std::make_unique<SyntheticSequence>(Options(scene, phenomena, width, height), 1);
  return *seq;
}

void RenderFrames(benchmark::State& state, SynthScene scene, const std::string& phenomena, int width,
                  int height) {
  const SyntheticSequence& seq = Sequence(scene, phenomena, width, height);
  size_t frame = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(seq.Render(frame));
    frame = (frame + 7) % seq.NumFrames();  // Walk the whole route.
  }
  state.SetItemsProcessed(state.iterations());  // items/s = stereo frames per second.
}

void BM_RoadClean512x256(benchmark::State& s) { RenderFrames(s, SynthScene::kRoad, "none", 512, 256); }
void BM_RoadMild512x256(benchmark::State& s) { RenderFrames(s, SynthScene::kRoad, "mild", 512, 256); }
void BM_RoadClean640x192(benchmark::State& s) { RenderFrames(s, SynthScene::kRoad, "none", 640, 192); }
void BM_RoomClean752x480(benchmark::State& s) { RenderFrames(s, SynthScene::kRoom, "none", 752, 480); }
void BM_RoomMild752x480(benchmark::State& s) { RenderFrames(s, SynthScene::kRoom, "mild", 752, 480); }
BENCHMARK(BM_RoadClean512x256)->Unit(benchmark::kMillisecond)->MinTime(3.0);
BENCHMARK(BM_RoadMild512x256)->Unit(benchmark::kMillisecond)->MinTime(3.0);
BENCHMARK(BM_RoadClean640x192)->Unit(benchmark::kMillisecond)->MinTime(3.0);
BENCHMARK(BM_RoomClean752x480)->Unit(benchmark::kMillisecond)->MinTime(3.0);
BENCHMARK(BM_RoomMild752x480)->Unit(benchmark::kMillisecond)->MinTime(3.0);

void BM_VelodyneScan(benchmark::State& state) {
  const SyntheticSequence& seq = Sequence(SynthScene::kRoad, "none", 512, 256);
  const std::string folder = (std::filesystem::temp_directory_path() / "d3vo_synth_bench").string();
  const LayoutWriter writer(seq, folder);
  size_t frame = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(writer.Scan(frame));
    frame = (frame + 7) % seq.NumFrames();
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_VelodyneScan)->Unit(benchmark::kMillisecond)->MinTime(3.0);

// Encoding and writing one frame's files (two PNG images, PFM + PNG depth of both cameras).
void BM_WriteFrameKittiRaw512x256(benchmark::State& state) {
  SynthOptions o = Options(SynthScene::kRoad, "none", 512, 256);
  o.velodyne = false;  // Scans are timed on their own above.
  const SyntheticSequence seq(o, 1);
  const std::string folder = (std::filesystem::temp_directory_path() / "d3vo_synth_bench").string();
  std::filesystem::remove_all(folder);
  const LayoutWriter writer(seq, folder);
  writer.WriteSequenceFiles();
  const SyntheticFrame frame = seq.Render(10);
  for (auto _ : state) writer.WriteFrame(frame);
  state.SetItemsProcessed(state.iterations());
  std::filesystem::remove_all(folder);
}
BENCHMARK(BM_WriteFrameKittiRaw512x256)->Unit(benchmark::kMillisecond)->MinTime(2.0);

}  // namespace
}  // namespace d3vo

int main(int argc, char** argv) {
  d3vo::KeepLargeAllocationsMapped();  // As in the d3vo binary.
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  return 0;
}
