// Front-end speed, one thread: coarse tracking of a frame against a keyframe with 2000 points
// (8-pixel pattern each), coarse to fine, at 512x256 and 640x480; the backend; pixel selection; and
// decoding a camera frame's PNG.
//
//   build/tools/vo_bench
#include <benchmark/benchmark.h>

#include <filesystem>
#include <fstream>
#include <memory>
#include <opencv2/imgcodecs.hpp>

#include "common/image_io.h"
#include "common/malloc_tuning.h"
#include "common/png_decode.h"
#include "tools/synth/sequence.h"
#include "vo/coarse_tracker.h"
#include "vo/pixel_selector.h"
#include "vo/window.h"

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
  o.scene = SynthScene::kRoad;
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

// The backend: one optimization of a 7-keyframe window with 2000 points (DSO's density),
// keyframes two frames apart.
struct WindowSetup {
  std::unique_ptr<SyntheticSequence> seq;
  std::vector<std::shared_ptr<Frame>> frames;
  std::vector<SyntheticFrame> rendered;
};

const WindowSetup& GetWindow(int width, int height) {
  static std::map<int, std::unique_ptr<WindowSetup>> cache;
  auto& s = cache[width * 10000 + height];
  if (s) return *s;
  s = std::make_unique<WindowSetup>();
  SynthOptions o;
  o.frames = 16;
  o.width = width, o.height = height;
  o.phenomena = Phenomena::Preset("none");
  s->seq = std::make_unique<SyntheticSequence>(o, 3);
  const std::vector<PinholeCamera> cams = CameraPyramid(s->seq->rig().left(), 1);
  for (int i = 0; i < 7; ++i) {
    s->rendered.push_back(s->seq->Render(2 * i, false));
    s->frames.push_back(std::make_shared<Frame>(2 * i, s->rendered.back().time, s->rendered.back().left_grey, cams));
  }
  return *s;
}

// A window of 7 keyframes with 2000 points (an even share of each keyframe's selected pixels),
// every keyframe but the first 1 cm / 0.1 degree off.
std::unique_ptr<WindowedBundleAdjustment> MakeWindow(const WindowSetup& s) {
  WindowOptions options;
  options.depth_prior_sigma = 0.02;  // The exact-depth preset (configs/vo_exact_depth.json).
  auto ba = std::make_unique<WindowedBundleAdjustment>(options);
  PixelSelectorOptions po;
  po.target_points = 600;
  const int per_keyframe = 2000 / static_cast<int>(s.frames.size()) + 1;
  const SE3 first_inv = s.rendered[0].world_from_left;
  for (size_t i = 0; i < s.frames.size(); ++i) {
    const SE3 truth = s.rendered[i].world_from_left.inverse() * first_inv;
    const SE3 start = i == 0 ? truth : SE3::Exp((Vec6() << 0.01, 0, 0.005, 0.002, 0, 0).finished()) * truth;
    ba->AddKeyframe(s.frames[i], s.frames[i]->id(), start, 0.0, 0.0);
    std::vector<SelectedPixel> with_depth;
    for (const SelectedPixel& p : SelectPixels(*s.frames[i], po)) {
      if (s.rendered[i].left_depth.at(static_cast<int>(p.uv.x()), static_cast<int>(p.uv.y())) > 0) {
        with_depth.push_back(p);
      }
    }
    const double stride = std::max(1.0, static_cast<double>(with_depth.size()) / per_keyframe);
    for (double k = 0; k < with_depth.size() && ba->num_active_points() < per_keyframe * static_cast<int>(i + 1);
         k += stride) {
      const SelectedPixel& p = with_depth[static_cast<size_t>(k)];
      const float z = s.rendered[i].left_depth.at(static_cast<int>(p.uv.x()), static_cast<int>(p.uv.y()));
      ba->AddPoint(s.frames[i]->id(), p.uv, 1.0 / z, 1.0 / z, &s.rendered[i].left_depth);
    }
  }
  return ba;
}

void Backend(benchmark::State& state, int width, int height) {
  const WindowSetup& s = GetWindow(width, height);
  int points = 0, iterations = 0, accepted = 0;
  for (auto _ : state) {
    state.PauseTiming();
    std::unique_ptr<WindowedBundleAdjustment> ba = MakeWindow(s);
    points = ba->num_active_points();
    state.ResumeTiming();
    const WindowSummary summary = ba->Optimize();
    iterations += summary.iterations;
    accepted += summary.accepted;
  }
  state.counters["points"] = points;
  state.counters["iterations"] = static_cast<double>(iterations) / state.iterations();
  state.counters["accepted"] = static_cast<double>(accepted) / state.iterations();
}
// The parts of one iteration: the energy alone, and the normal equations.
void BackendEnergy(benchmark::State& state, int width, int height) {
  const std::unique_ptr<WindowedBundleAdjustment> ba = MakeWindow(GetWindow(width, height));
  for (auto _ : state) benchmark::DoNotOptimize(ba->Energy());
}
void BackendLinearize(benchmark::State& state, int width, int height) {
  const std::unique_ptr<WindowedBundleAdjustment> ba = MakeWindow(GetWindow(width, height));
  MatX h;
  VecX g;
  for (auto _ : state) ba->NormalEquations(&h, &g);
}
void BM_BackendEnergy640x480(benchmark::State& s) { BackendEnergy(s, 640, 480); }
void BM_BackendLinearize640x480(benchmark::State& s) { BackendLinearize(s, 640, 480); }
BENCHMARK(BM_BackendEnergy640x480)->Unit(benchmark::kMillisecond)->MinTime(1.0);
BENCHMARK(BM_BackendLinearize640x480)->Unit(benchmark::kMillisecond)->MinTime(1.0);
void BM_Backend512x256(benchmark::State& s) { Backend(s, 512, 256); }
void BM_Backend640x480(benchmark::State& s) { Backend(s, 640, 480); }
BENCHMARK(BM_Backend512x256)->Unit(benchmark::kMillisecond)->MinTime(2.0);
BENCHMARK(BM_Backend640x480)->Unit(benchmark::kMillisecond)->MinTime(2.0);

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

// Reading a camera frame: a rendered 752x480 room frame as the renderer writes it (8-bit grey PNG),
// decoded by the fast decoder (what ReadGrey uses) and by OpenCV's libpng (the baseline).
const std::vector<uint8_t>& RoomFramePng() {
  static std::vector<uint8_t> bytes;
  if (!bytes.empty()) return bytes;
  SynthOptions o;
  o.scene = SynthScene::kRoom;
  o.frames = 3;
  o.width = 752, o.height = 480;
  const SyntheticSequence seq(o, 2);
  const std::string path = (std::filesystem::temp_directory_path() / "d3vo_vo_bench_frame.png").string();
  WriteGrey(path, seq.Render(1, false).left_grey);
  std::ifstream in(path, std::ios::binary);
  bytes.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  std::filesystem::remove(path);
  return bytes;
}

void BM_DecodePng752x480(benchmark::State& state) {
  const std::vector<uint8_t>& bytes = RoomFramePng();
  DecodedPng png;
  for (auto _ : state) benchmark::DoNotOptimize(DecodePngFast(bytes.data(), bytes.size(), &png));
}
BENCHMARK(BM_DecodePng752x480)->Unit(benchmark::kMillisecond)->MinTime(1.0);

void BM_DecodePngLibpng752x480(benchmark::State& state) {
  const std::vector<uint8_t>& bytes = RoomFramePng();
  for (auto _ : state) benchmark::DoNotOptimize(cv::imdecode(bytes, cv::IMREAD_UNCHANGED));
}
BENCHMARK(BM_DecodePngLibpng752x480)->Unit(benchmark::kMillisecond)->MinTime(1.0);

}  // namespace
}  // namespace d3vo

int main(int argc, char** argv) {
  d3vo::KeepLargeAllocationsMapped();  // As in the d3vo binary.
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  return 0;
}
