// `d3vo eval-depth`: the standard depth metrics of a model (or of maps another tool wrote) against
// ground truth: the KITTI Eigen split from raw velodyne scans, a rendered dataset's exact depth, or a
// folder of depth maps.
// The evaluation is infer/depth_evaluation.h; this file parses the flags and prints.

#include <iostream>
#include <memory>

#include "common/config.h"
#include "common/error.h"
#include "infer/depth_evaluation.h"
#include "tools/command.h"

namespace d3vo {
namespace {

struct EvalDepthCommandOptions {
  DepthEvaluationOptions eval_depth;
  template <class V>
  void VisitFields(V& v) {
    v("eval_depth", eval_depth);
  }
  void Check(const std::string& prefix) const {
    eval_depth.Check(prefix.empty() ? "eval_depth" : prefix + ".eval_depth");
  }
};

int RunEvalDepth(const CommonFlags& flags, const DepthEvaluationInputs& given) {
  RefuseUnusedFlags(flags, "eval-depth", false, true);
  const EvalDepthCommandOptions options = ResolveCommandOptions<EvalDepthCommandOptions>(flags);
  if (PrintOptions(flags, OptionsToJson(options))) return 0;
  DepthEvaluationInputs inputs = given;
  D3VO_CHECK_AS(ConfigError, inputs.model.empty() || inputs.pred.empty(), "give --model or --pred, not both");
  // Neither a model nor predictions (and not only writing the ground truth): the default model.
  if (inputs.model.empty() && inputs.pred.empty() && inputs.write_gt.empty()) {
    D3VO_CHECK_AS(ConfigError, !flags.out.empty(), "d3vo eval-depth needs --out DIR");
    inputs.model = DefaultModel("eval-depth");
  }
  inputs.device = flags.device;
  inputs.out = flags.out;
  inputs.prepare_out = [&] {
    PrepareOutputFolder(flags);
    WriteResolvedConfig(flags, "eval-depth", OptionsToJson(options));
  };
  const DepthEvaluation evaluation = EvaluateDepth(options.eval_depth, inputs);
  if (evaluation.ground_truth_written > 0) {
    std::cout << "eval-depth: wrote the ground truth of " << evaluation.ground_truth_written << " frames to "
              << inputs.write_gt << " (NAME.pfm, float metres, 0 = none)\n";
  }
  if (!evaluation.metrics.is_null()) std::cout << DepthEvaluationReport(evaluation.metrics, flags.out);
  return 0;
}

}  // namespace

Command EvalDepthCommand() {
  auto f = std::make_shared<DepthEvaluationInputs>();
  Command command;
  command.name = "eval-depth";
  command.summary = kEvalDepthSummary;
  command.add_flags = [f](CLI::App* app) {
    app->add_option("data", f->data, "KITTI raw root (with --split) or a dataset folder");
    app->add_option("--split", f->split, "Split file (e.g. splits/eigen/test_files.txt): velodyne ground truth");
    app->add_option("--gt", f->gt, "Folder of ground-truth maps NAME.pfm / NAME.png (KITTI 16-bit)");
    app->add_option("--model", f->model, "Predict with this model file (default: the default model, models/README.md)");
    app->add_option("--pred", f->pred, "Predicted maps NAME.pfm / NAME.png (d3vo infer's depth/ folder or its --out)");
    app->add_option("--write-gt", f->write_gt, "Write the ground truth used, one NAME.pfm per frame");
    app->add_flag("--median-scaling", f->median_scaling, "Scale each prediction by median(truth)/median(prediction)");
    app->add_flag("--skip-missing", f->skip_missing, "Leave out frames without ground truth or image (counted)");
  };
  command.run = [f](const CommonFlags& flags) { return RunEvalDepth(flags, *f); };
  return command;
}

}  // namespace d3vo
