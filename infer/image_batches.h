// The images an input names, and the model run over such a list in batches with images loaded
// ahead (what `d3vo infer` and the depth evaluation share).
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "common/image.h"
#include "infer/depth_model.h"

namespace d3vo {

// One image to predict: a name for its output files, how to load it (RGB [0, 1]) and its camera's
// fx in its own pixels (0: unknown).
struct DepthInput {
  std::string name;
  std::string path;  // The file, for messages.
  std::function<RgbImage()> load;
  double fx = 0;
};

// The images INPUT names: an image file, a folder of image files (png, jpg, jpeg, ppm, pgm, bmp,
// tif; sorted by name, names = the file names without extension), or a dataset folder the readers
// open (its left images, names = the frame index as 6 digits, fx from its calibration). Throws
// IoError when INPUT is none of these or holds no image.
std::vector<DepthInput> ListDepthInputs(const std::string& input, std::string* description);

// Runs the model over `inputs` in order, `batch` images at a time, with `loader_threads` threads
// loading the next batches meanwhile; calls `sink(i, image, maps)` for every input in order.
// `use_focal` scales the depth for each input's fx (DepthModel::Predict). Errors from loading or
// from `sink` propagate (the sinks already called have written their outputs).
void PredictAll(const DepthModel& model, const std::vector<DepthInput>& inputs, int batch, int loader_threads,
                bool use_focal, const std::function<void(size_t, const RgbImage&, DepthMaps&)>& sink,
                const std::string& progress_name);

}  // namespace d3vo
