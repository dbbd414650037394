// Front-end speed, one thread: coarse tracking of a frame against a keyframe with 2000 points
// (8-pixel pattern each), coarse to fine, at 512x256 and 640x480; and pixel selection.
//
//   build/vo/vo_bench
#include <benchmark/benchmark.h>
#include <malloc.h>

#include <climits>
#include <memory>

#include "tools/synth/sequence.h"
#include "vo/coarse_tracker.h"
#include "vo/pixel_selector.h"

namespace d3vo {
namespace {

struct Setup {
  std::unique_ptr<SyntheticSequence> seq;
  std::shared_ptr<Frame> ref;
  std::unique_ptr<Frame> cur;
  std::vector<TrackPoint> points;
  SE3 truth;
};

const Setup& Get(int width, int height) {
  static std::map<int, std::unique_ptr<Setup>> cache;
  auto& s = cache[width * 10000 + height];
  if (s) return *s;
  s = std::make_unique<Setup>();
  SynthOptions o;
  o.scene = "road";
  o.frames = 20;
  o.width = width, o.height = height;
  o.phenomena = Phenomena::Preset("none");
  s->seq = std::make_unique<SyntheticSequence>(o, 3);
  const std::vector<PinholeCamera> cams = CameraPyramid(s->seq->rig().left(), height >= 480 ? 5 : 4);
  const SyntheticFrame a = s->seq->Render(10, false), b = s->seq->Render(11, false);
  s->ref = std::make_shared<Frame>(0, a.time, a.left_grey, cams);
  s->cur = std::make_unique<Frame>(1, b.time, b.left_grey, cams);
  PixelSelectorOptions po;
  po.target_points = 2000;
  for (const SelectedPixel& p : SelectPixels(*s->ref, po)) {
    const float z = a.left_depth.at(static_cast<int>(p.uv.x()), static_cast<int>(p.uv.y()));
    if (z > 0) s->points.push_back({p.uv, 1.0 / z});
  }
  s->truth = b.world_from_left.inverse() * a.world_from_left;
  return *s;
}

void Track(benchmark::State& state, int width, int height) {
  const Setup& s = Get(width, height);
  CoarseTracker tracker(TrackerOptions{});
  tracker.SetReference(s.ref, s.points);
  // Constant-velocity-like start: the truth perturbed by 5 cm and 0.3 degrees.
  Vec6 delta;
  delta << 0.03, -0.02, 0.03, 0.003, -0.002, 0.002;
  const SE3 start = SE3::Exp(delta) * s.truth;
  int iterations = 0;
  for (auto _ : state) {
    const TrackResult r = tracker.Track(*s.cur, {start});
    iterations += r.iterations;
    benchmark::DoNotOptimize(r);
  }
  state.counters["points"] = static_cast<double>(s.points.size());
  state.counters["lm_iterations"] = static_cast<double>(iterations) / state.iterations();
}
void BM_Track512x256(benchmark::State& s) { Track(s, 512, 256); }
void BM_Track640x480(benchmark::State& s) { Track(s, 640, 480); }
BENCHMARK(BM_Track512x256)->Unit(benchmark::kMillisecond)->MinTime(2.0);
BENCHMARK(BM_Track640x480)->Unit(benchmark::kMillisecond)->MinTime(2.0);

void BM_SetReference640x480(benchmark::State& state) {
  const Setup& s = Get(640, 480);
  CoarseTracker tracker(TrackerOptions{});
  for (auto _ : state) tracker.SetReference(s.ref, s.points);
}
BENCHMARK(BM_SetReference640x480)->Unit(benchmark::kMillisecond)->MinTime(1.0);

void BM_SelectPixels640x480(benchmark::State& state) {
  const Setup& s = Get(640, 480);
  PixelSelectorOptions po;
  for (auto _ : state) benchmark::DoNotOptimize(SelectPixels(*s.ref, po));
}
BENCHMARK(BM_SelectPixels640x480)->Unit(benchmark::kMillisecond)->MinTime(1.0);

void BM_Frame640x480(benchmark::State& state) {
  const Setup& s = Get(640, 480);
  for (auto _ : state)
    benchmark::DoNotOptimize(
        Frame(2, 0.0, s.ref->image(),
              {s.ref->camera(0), s.ref->camera(1), s.ref->camera(2), s.ref->camera(3), s.ref->camera(4)}));
}
BENCHMARK(BM_Frame640x480)->Unit(benchmark::kMillisecond)->MinTime(1.0);

}  // namespace
}  // namespace d3vo

int main(int argc, char** argv) {
  mallopt(M_MMAP_THRESHOLD, 1 << 30);
  mallopt(M_TRIM_THRESHOLD, INT_MAX);
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  return 0;
}
