#include "infer/model_file.h"

#include <ATen/ATen.h>

#include <cmath>
#include <sstream>

#include "common/error.h"
#include "common/files.h"
#include "common/zip_check.h"

namespace d3vo {

// The first line of a library exception's message, short: libtorch's carry backtraces and parser
// dumps, which say nothing to a user and hide the file's name.
std::string BriefReason(const std::exception& e) {
  const auto* torch_error = dynamic_cast<const c10::Error*>(&e);
  std::string text = torch_error != nullptr ? torch_error->what_without_backtrace() : e.what();
  const size_t newline = text.find('\n');
  if (newline != std::string::npos) text = text.substr(0, newline);
  return Printable(text, 160);
}

namespace {
// The name of the first parameter or buffer of `module` holding a NaN or an infinity ("" when all
// are finite).
std::string FirstNonFiniteWeight(const torch::nn::Module& module, const std::string& prefix) {
  at::NoGradGuard no_grad;
  for (const auto& p : module.named_parameters()) {
    if (!at::isfinite(p.value()).all().item<bool>()) return prefix + p.key();
  }
  for (const auto& b : module.named_buffers()) {
    if (b.value().is_floating_point() && !at::isfinite(b.value()).all().item<bool>()) return prefix + b.key();
  }
  return "";
}

// A module's parameters and buffers in the layout torch::nn::Module::save writes (one archive per
// child), floating-point tensors converted to `dtype`.
void SaveModule(const torch::nn::Module& module, at::ScalarType dtype, torch::serialize::OutputArchive& archive) {
  const auto stored = [&](const at::Tensor& t) { return t.is_floating_point() ? t.detach().to(dtype) : t.detach(); };
  for (const auto& p : module.named_parameters(/*recurse=*/false)) archive.write(p.key(), stored(p.value()));
  for (const auto& b : module.named_buffers(/*recurse=*/false)) archive.write(b.key(), stored(b.value()), true);
  for (const auto& c : module.named_children()) {
    torch::serialize::OutputArchive child;
    SaveModule(*c.value(), dtype, child);
    archive.write(c.key(), child);
  }
}

// The inverse for any stored floating-point type: each tensor is copied into the module's own (so a
// float16 file loads into float32 networks). Throws c10::Error for a missing entry, DataError (naming
// the entry) for a shape that does not fit.
void LoadModule(torch::nn::Module& module, torch::serialize::InputArchive& archive, const std::string& path,
                const std::string& prefix = "") {
  at::NoGradGuard no_grad;
  const auto load = [&](const std::string& key, at::Tensor& into, bool buffer) {
    at::Tensor stored;
    archive.read(key, stored, buffer);
    D3VO_CHECK_AS(DataError, stored.sizes() == into.sizes() && stored.is_floating_point() == into.is_floating_point(),
                  path << ": weight " << prefix << key << " is " << stored.sizes() << " " << stored.scalar_type()
                       << "; the network has " << into.sizes() << " " << into.scalar_type());
    into.copy_(stored);
  };
  for (auto& p : module.named_parameters(/*recurse=*/false)) load(p.key(), p.value(), false);
  for (auto& b : module.named_buffers(/*recurse=*/false)) load(b.key(), b.value(), true);
  for (auto& c : module.named_children()) {
    torch::serialize::InputArchive child;
    archive.read(c.key(), child);
    LoadModule(*c.value(), child, path, prefix + c.key() + ".");
  }
}
}  // namespace

std::string FirstNonFiniteWeight(const torch::nn::Module& depth_net, const torch::nn::Module& pose_net) {
  const std::string name = FirstNonFiniteWeight(depth_net, "depth_net.");
  return name.empty() ? FirstNonFiniteWeight(pose_net, "pose_net.") : name;
}

torch::serialize::InputArchive OpenArchive(const std::string& path, const char* what) {
  RequireFile(path, what);
  VerifyZipArchive(path, what);
  torch::serialize::InputArchive archive;
  try {
    archive.load_from(path, at::Device(at::kCPU));
  } catch (const std::exception& e) {
    D3VO_THROW(IoError, path << " is not a readable " << what << " (truncated, or another kind of file): "
                             << BriefReason(e));
  }
  return archive;
}

std::string ReadArchiveString(torch::serialize::InputArchive& archive, const char* key, const std::string& path,
                       const char* what) {
  c10::IValue value;
  bool found = false;
  try {
    found = archive.try_read(key, value) && value.isString();
  } catch (const std::exception& e) {
    D3VO_THROW(DataError, path << ": the " << what << "'s '" << key << "' record is unreadable (" << BriefReason(e)
                               << ")");
  }
  D3VO_CHECK_AS(IoError, found, path << " is not a d3vo " << what << " (no '" << key << "' record)");
  return value.toStringRef();
}

namespace {
Json MetadataFromArchive(torch::serialize::InputArchive& archive, const std::string& model_path) {
  Json metadata;
  try {
    metadata = Json::parse(ReadArchiveString(archive, "metadata", model_path, "model file"));
  } catch (const Json::exception& e) {
    D3VO_THROW(DataError, model_path << ": the model's metadata record is not readable JSON (" << BriefReason(e) << ")");
  }
  D3VO_CHECK_AS(DataError, metadata.is_object(), model_path << ": the model's metadata record is not a JSON object");
  D3VO_CHECK_AS(IoError, metadata.value("format", "") == kModelFormat,
                model_path << " is not a d3vo model file (format '" << metadata.value("format", "") << "')");
  const int version = metadata.value("format_version", 0);
  D3VO_CHECK_AS(
      DataError, version == kModelFormatVersion,
      model_path << " has model format version " << version << "; this d3vo reads version " << kModelFormatVersion);
  return metadata;
}
}  // namespace

Json ReadModelMetadata(const std::string& model_path) {
  torch::serialize::InputArchive archive = OpenArchive(model_path, "model file");
  return MetadataFromArchive(archive, model_path);
}

LoadedModel LoadModel(const std::string& path, const std::string& device) {
  LoadedModel model;
  torch::serialize::InputArchive archive = OpenArchive(path, "model file");
  model.metadata = MetadataFromArchive(archive, path);
  model.depth_net = DepthNet();
  // Files written before the scales were recorded used 0.01 for both.
  const Json scale = model.metadata.value("pose_output_scale", Json::object());
  const auto scale_of = [&](const char* key) {
    const Json value = scale.value(key, Json(kLegacyPoseOutputScale));
    D3VO_CHECK_AS(DataError, value.is_number() && std::isfinite(value.get<double>()) && value.get<double>() > 0,
                  path << ": pose_output_scale." << key << " in the metadata is " << value.dump()
                       << "; a positive number is needed");
    return value.get<double>();
  };
  model.pose_net = PoseNet(scale_of("rotation"), scale_of("translation"));
  try {
    torch::serialize::InputArchive depth, pose;
    archive.read("depth_net", depth);
    archive.read("pose_net", pose);
    LoadModule(*model.depth_net, depth, path);
    LoadModule(*model.pose_net, pose, path);
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    D3VO_THROW(DataError, path << ": the weights do not fit this version's networks (a damaged or foreign model "
                                  "file): "
                               << BriefReason(e));
  }
  const std::string bad = FirstNonFiniteWeight(*model.depth_net, *model.pose_net);
  D3VO_CHECK_AS(DataError, bad.empty(),
                path << " holds NaN or infinite weights (" << bad << "): it would give no depth; export the model "
                     << "again from a checkpoint of a training that did not diverge");
  const at::Device target(device == "cuda" ? at::kCUDA : at::kCPU);
  model.depth_net->to(target);
  model.pose_net->to(target);
  model.depth_net->eval();
  model.pose_net->eval();
  return model;
}

Json WriteModelFile(const std::string& model_path, const DepthNet& depth_net, const PoseNet& pose_net, Json metadata,
                    bool half) {
  D3VO_CHECK(metadata.is_object(), "the model's metadata must be a JSON object");
  const std::string bad = FirstNonFiniteWeight(*depth_net, *pose_net);
  D3VO_CHECK_AS(DataError, bad.empty(),
                model_path << ": the networks hold NaN or infinite weights (" << bad
                           << "): a model from them would give no depth");
  Json written{{"format", kModelFormat}, {"format_version", kModelFormatVersion}};
  for (auto it = metadata.begin(); it != metadata.end(); ++it) {
    if (it.key() != "format" && it.key() != "format_version") written[it.key()] = it.value();
  }
  torch::serialize::OutputArchive out, depth_out, pose_out;
  const at::ScalarType dtype = half ? at::kHalf : at::kFloat;
  SaveModule(*depth_net, dtype, depth_out);
  SaveModule(*pose_net, dtype, pose_out);
  out.write("depth_net", depth_out);
  out.write("pose_net", pose_out);
  out.write("metadata", c10::IValue(DumpJson(written)));
  std::ostringstream bytes;
  out.save_to(bytes);
  WriteFileAtomically(model_path, bytes.str());
  return written;
}

}  // namespace d3vo
