// `d3vo infer --model M.d3vo INPUT --out DIR`: metric depth, right-image depth and uncertainty maps
// for an image, a folder of images or a dataset's left images, with previews.
#include <chrono>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <memory>

#include "common/colour_maps.h"
#include "common/error.h"
#include "common/files.h"
#include "common/image_io.h"
#include "common/interrupt.h"
#include "common/logging.h"
#include "infer/depth_model.h"
#include "infer/image_batches.h"
#include "tools/command.h"

namespace d3vo {
namespace fs = std::filesystem;
namespace {

struct InferOptions {
  int batch = 4;            // Images per network call.
  int loader_threads = 2;   // Threads reading the next images meanwhile.
  bool right_depth = true;  // Also write right_depth/ (the virtual right image's depth).
  bool uncertainty = true;  // Also write uncertainty/.
  bool preview = true;      // preview/NAME.jpg: input, depth and uncertainty side by side.
  // Depth is multiplied by fx_input / fx_training at the networks' size, where the input's fx is
  // known (a dataset's calibration, or `fx` below); off: the maps as the network gives them.
  bool focal_scaling = true;
  double fx = 0;  // fx (pixels) of plain image inputs; 0: unknown (no scaling).
  int png_compression = 1;
  // The networks' input size [width, height] (multiples of 32); empty: the model's training size.
  std::vector<int> input_size;
  // The networks' arithmetic: float | bf16 (bfloat16: faster on CPUs with AMX, depth within 0.5% of
  // float's at the 99th percentile; DepthModel::SetPrecision; an error on CPUs without its kernels).
  Precision precision = Precision::kFloat;

  template <class V>
  void VisitFields(V& v) {
    v("batch", batch);
    v("loader_threads", loader_threads);
    v("right_depth", right_depth);
    v("uncertainty", uncertainty);
    v("preview", preview);
    v("focal_scaling", focal_scaling);
    v("fx", fx);
    v("png_compression", png_compression);
    v("input_size", input_size);
    v("precision", precision);
  }
  void Check(const std::string& prefix) const {
    CheckModelInputSize(prefix, "input_size", input_size);
    CheckRange(prefix, "batch", batch, 1, 256);
    CheckRange(prefix, "loader_threads", loader_threads, 1, 64);
    CheckRange(prefix, "fx", fx, 0.0, 1e7);
    CheckRange(prefix, "png_compression", png_compression, 0, 9);
  }
};

struct InferCommandOptions {
  InferOptions infer;
  template <class V>
  void VisitFields(V& v) {
    v("infer", infer);
  }
  void Check(const std::string& prefix) const { infer.Check(prefix.empty() ? "infer" : prefix + ".infer"); }
};

struct InferFlags {
  std::string model;
  std::string input;
};

// The 99th percentile of a map's positive values (the preview's colour scale for uncertainty).
float Percentile99(const GreyImage& map) {
  std::vector<float> v;
  for (int i = 0; i < map.width() * map.height(); ++i) {
    if (map.data()[i] > 0) v.push_back(map.data()[i]);
  }
  if (v.empty()) return 1.0f;
  std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() * 99 / 100), v.end());
  return v[v.size() * 99 / 100];
}

int RunInfer(const CommonFlags& flags, const InferFlags& infer_flags) {
  RefuseUnusedFlags(flags, "infer", false, true);
  const InferCommandOptions options = ResolveCommandOptions<InferCommandOptions>(flags);
  if (PrintOptions(flags, OptionsToJson(options))) return 0;
  InferOptions o = options.infer;
  D3VO_CHECK_AS(ConfigError, !flags.out.empty(), "d3vo infer needs --out DIR");
  const std::string model_path = infer_flags.model.empty() ? DefaultModel("infer") : infer_flags.model;
  std::string description;
  std::vector<DepthInput> inputs = ListDepthInputs(infer_flags.input, &description);
  if (o.fx > 0) {
    for (DepthInput& input : inputs) {
      if (input.fx == 0) input.fx = o.fx;
    }
  }
  DepthModel model(model_path, flags.device);
  if (!o.input_size.empty()) model.SetInputSize(o.input_size[0], o.input_size[1]);
  model.SetPrecision(o.precision);
  // Maps of a head the model was never trained for are noise: not written.
  std::vector<std::string> untrained;
  if (o.right_depth && !model.TrainedRightDepth()) untrained.push_back("right_depth"), o.right_depth = false;
  if (o.uncertainty && !model.TrainedUncertainty()) untrained.push_back("uncertainty"), o.uncertainty = false;
  for (const std::string& head : untrained) {
    D3VO_LOG(Warning) << "infer: no " << head << "/ maps: " << model_path << " was trained without that term (loss_terms."
                      << head << " false)";
  }
  PrepareOutputFolder(flags);
  WriteResolvedConfig(flags, "infer", OptionsToJson(options));
  const fs::path out(flags.out);
  std::vector<std::string> folders = {"depth"};
  if (o.right_depth) folders.push_back("right_depth");
  if (o.uncertainty) folders.push_back("uncertainty");
  if (o.preview) folders.push_back("preview");
  for (const std::string& f : folders) CreateDirectories((out / f).string());
  D3VO_LOG(Info) << "infer: " << description << " with " << model.path() << " (" << model.input_width() << "x"
                 << model.input_height() << ")";

  InstallInterruptHandler();
  double min_scale = 1e300, max_scale = 0;
  size_t written = 0;
  const auto start = std::chrono::steady_clock::now();
  PredictAll(
      model, inputs, o.batch, o.loader_threads, o.focal_scaling,
      [&](size_t i, const RgbImage& image, DepthMaps& maps) {
        const std::string& name = inputs[i].name;
        WriteDepthPng((out / "depth" / (name + ".png")).string(), maps.depth, o.png_compression);
        WritePfm((out / "depth" / (name + ".pfm")).string(), maps.depth);
        if (o.right_depth) WritePfm((out / "right_depth" / (name + ".pfm")).string(), maps.right_depth);
        if (o.uncertainty) WritePfm((out / "uncertainty" / (name + ".pfm")).string(), maps.uncertainty);
        if (o.preview) {
          std::vector<RgbImage> panels = {image, ColourizeDepth(maps.depth)};
          if (model.TrainedUncertainty()) panels.push_back(ColourMap(maps.uncertainty, Percentile99(maps.uncertainty)));
          WriteRgb((out / "preview" / (name + ".jpg")).string(), SideBySide(panels));
        }
        min_scale = std::min(min_scale, maps.focal_scale);
        max_scale = std::max(max_scale, maps.focal_scale);
        ++written;
        ThrowIfInterrupted("infer: interrupted after " + std::to_string(written) + " of " +
                           std::to_string(inputs.size()) + " images (their maps are in " + flags.out + ")");
      },
      "infer");
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const double rate = static_cast<double>(written) / std::max(seconds, 1e-9);
  const Json summary{{"model", model.path()},
                     {"model_input_size", {model.input_width(), model.input_height()}},
                     {"precision", EnumName(model.precision())},
                     {"input", infer_flags.input},
                     {"images", written},
                     {"seconds", seconds},
                     {"images_per_second", rate},
                     {"focal_scale", {min_scale, max_scale}},
                     {"outputs",
                      {{"depth", "depth/NAME.png (KITTI 16-bit: metres x 256) and depth/NAME.pfm (float metres)"},
                       {"right_depth", o.right_depth ? "right_depth/NAME.pfm" : ""},
                       {"uncertainty", o.uncertainty ? "uncertainty/NAME.pfm" : ""},
                       {"preview", !o.preview                     ? ""
                                   : model.TrainedUncertainty() ? "preview/NAME.jpg (input | depth | uncertainty)"
                                                                : "preview/NAME.jpg (input | depth)"}}},
                     {"untrained_heads_not_written", untrained}};
  WriteFileAtomically((out / "infer.json").string(), DumpJson(summary, 2) + "\n");
  std::cout << std::fixed << std::setprecision(2) << "infer: " << written << " images in " << FormatDuration(seconds)
            << " (" << rate << " images/s including reading and writing); focal scale " << std::setprecision(3)
            << min_scale;
  if (max_scale != min_scale) std::cout << ".." << max_scale;
  std::cout << "\n  maps in " << flags.out << "/depth (png + pfm)" << (o.right_depth ? ", right_depth" : "")
            << (o.uncertainty ? ", uncertainty" : "") << (o.preview ? ", preview" : "") << "\n";
  return 0;
}

}  // namespace

Command InferCommand() {
  auto f = std::make_shared<InferFlags>();
  Command command;
  command.name = "infer";
  command.summary = kInferSummary;
  command.add_flags = [f](CLI::App* app) {
    app->add_option("input", f->input, "An image, a folder of images, or a dataset folder")->required();
    app->add_option("--model", f->model, "Model file (d3vo export; default: the default model, models/README.md)");
  };
  command.run = [f](const CommonFlags& flags) { return RunInfer(flags, *f); };
  return command;
}

}  // namespace d3vo
