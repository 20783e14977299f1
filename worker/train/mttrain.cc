// mttrain: runs one training job from a YAML/JSON config (see docs/models.md).
//
//   mttrain --config job.yaml [--device auto|cpu|cuda] [--updates N]
//           [--out DIR] [--no-resume] [--quiet]
//
// Metrics are printed as one JSON object per line on stdout; errors go to
// stderr with exit code 1 (2 for a bad command line or config).
#include <CLI/CLI.hpp>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <iostream>

#include "worker/runtime/allocator.h"
#include "common/provenance.h"
#include "nlohmann/json.hpp"
#include "torch/version.h"
#include "worker/train/run_training.h"

namespace {
mtmarl::train::StopToken* g_stop = nullptr;
void OnSignal(int) {
  if (g_stop != nullptr) g_stop->RequestStop();
}
}  // namespace

int main(int argc, char** argv) {
  // Keep LibTorch's large blocks in the heap (worker/runtime/allocator.h).
  if (absl::Status s = mtmarl::ConfigureAllocator(); !s.ok())
    std::fprintf(stderr, "warning: %s\n", s.ToString().c_str());
  CLI::App app{
      "mttrain: train a Sable model (MT Oryx / MT CQL-Sable / MT BC-Sable)"};
  mtmarl::AddLibraryVersion("LibTorch", TORCH_VERSION);
  app.set_version_flag("--version",
                       [] { return mtmarl::VersionText("mttrain"); });
  std::string config_path, device, out_dir;
  int64_t updates = -1;
  bool no_resume = false, quiet = false;
  app.add_option("--config", config_path, "job config, YAML or JSON")
      ->required();
  app.add_option("--device", device,
                 "auto | cpu | cuda[:K] (overrides train.device)");
  app.add_option("--updates", updates, "override train.updates");
  app.add_option("--out", out_dir, "override out_dir");
  app.add_flag("--no-resume", no_resume,
               "ignore an existing out_dir/checkpoint.pt");
  app.add_flag("--quiet", quiet, "print only the final result");
  CLI11_PARSE(app, argc, argv);

  auto config = mtmarl::train::LoadTrainJobConfig(config_path);
  if (!config.ok()) {
    std::cerr << "mttrain: " << config.status().message() << "\n";
    return 2;
  }
  if (!device.empty()) config->train.device = device;
  if (updates >= 0) config->train.updates = updates;
  if (!out_dir.empty()) config->out_dir = out_dir;

  mtmarl::train::StopToken stop;
  g_stop = &stop;
  std::signal(SIGINT, OnSignal);
  std::signal(SIGTERM, OnSignal);
  auto on_metrics = [&](int64_t step, const mtmarl::train::Metrics& m) {
    if (quiet) return;
    nlohmann::json j = {{"step", step}};
    for (const auto& [k, v] : m)
      j[k] = std::isfinite(v) ? nlohmann::json(v) : nlohmann::json();
    std::cout << j.dump() << std::endl;
  };
  mtmarl::train::RunOptions run;
  run.resume = !no_resume;
  auto result = mtmarl::train::RunTraining(*config, on_metrics, stop, run);
  if (!result.ok()) {
    std::cerr << "mttrain: " << result.status().ToString() << "\n";
    return 1;
  }
  nlohmann::json j = {{"result",
                       {{"steps", result->steps},
                        {"stopped", result->stopped},
                        {"best_step", result->best_step},
                        {"best_score", result->best_score},
                        {"best_checkpoint", result->best_checkpoint},
                        {"last_checkpoint", result->last_checkpoint},
                        {"seconds", result->seconds}}}};
  std::cout << j.dump() << std::endl;
  return 0;
}
