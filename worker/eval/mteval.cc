// mteval: the paper's evaluation of a checkpoint (320 episodes per task).
//
//   mteval --checkpoint CKPT [--tasks lbf/8x8-2p-2f,lbf/12x12-4p-5f]
//          [--episodes 320] [--action auto|sample|greedy] [--seed 0]
//          [--device auto] [--env-threads 1] [--reference TASK=RETURN ...]
//          [--json OUT.json] [--per-episode]
//
// Prints one line per task; --json writes the full report atomically.
// Exit 1 on any error (bad checkpoint, task of another env, ...).
#include <CLI/CLI.hpp>
#include <cstdio>
#include <iostream>

#include "absl/strings/str_split.h"
#include "worker/runtime/allocator.h"
#include "common/file_util.h"
#include "common/provenance.h"
#include "torch/version.h"
#include "worker/eval/evaluator.h"

int main(int argc, char** argv) {
  // Keep LibTorch's large blocks in the heap (worker/runtime/allocator.h).
  if (absl::Status s = mtmarl::ConfigureAllocator(); !s.ok())
    std::fprintf(stderr, "warning: %s\n", s.ToString().c_str());
  CLI::App app{"mteval: evaluate a Sable checkpoint"};
  mtmarl::AddLibraryVersion("LibTorch", TORCH_VERSION);
  app.set_version_flag("--version",
                       [] { return mtmarl::VersionText("mteval"); });
  mtmarl::eval::EvalJobConfig cfg;
  std::string tasks, action = "auto", json_out;
  std::vector<std::string> refs;
  bool per_episode = false;
  app.add_option("--checkpoint", cfg.checkpoint, "checkpoint file (best.pt)")
      ->required();
  app.add_option("--tasks", tasks,
                 "comma-separated task names (default: training tasks)");
  app.add_option("--episodes", cfg.options.episodes,
                 "episodes per task (default 320)");
  app.add_option("--action", action,
                 "auto | sample | greedy (auto: Oryx/BC sample, CQL greedy)");
  app.add_option("--seed", cfg.options.seed, "env and sampling seed");
  app.add_option("--device", cfg.device, "auto | cpu | cuda[:K]");
  app.add_option("--env-threads", cfg.options.env_threads, "VecEnv threads");
  app.add_option("--max-parallel", cfg.options.max_parallel,
                 "episodes stepped together (0 = all of a task)");
  app.add_option("--reference", refs,
                 "TASK=RETURN reference for normalised returns");
  app.add_option("--json", json_out, "write the report as JSON");
  app.add_flag("--per-episode", per_episode,
               "include every episode's return in the JSON");
  CLI11_PARSE(app, argc, argv);
  if (!tasks.empty()) cfg.tasks = absl::StrSplit(tasks, ',', absl::SkipEmpty());
  auto sel = mtmarl::eval::ParseActionSelection(action);
  if (!sel.ok()) {
    std::cerr << "mteval: " << sel.status().message() << "\n";
    return 2;
  }
  cfg.options.selection = *sel;
  for (const std::string& r : refs) {
    std::vector<std::string> kv = absl::StrSplit(r, '=');
    if (kv.size() != 2) {
      std::cerr << "mteval: --reference wants TASK=RETURN, got '" << r << "'\n";
      return 2;
    }
    try {
      cfg.reference_returns[kv[0]] = std::stod(kv[1]);
    } catch (...) {
      std::cerr << "mteval: bad number in --reference '" << r << "'\n";
      return 2;
    }
  }
  auto report = mtmarl::eval::EvaluateCheckpoint(cfg, nullptr);
  if (!report.ok()) {
    std::cerr << "mteval: " << report.status().ToString() << "\n";
    return 1;
  }
  std::printf("%-28s %8s %10s %9s %9s %9s %9s %8s\n", "task", "episodes",
              "mean", "std", "min", "max", "norm", "len");
  for (const auto& t : report->tasks) {
    std::printf("%-28s %8d %10.4f %9.4f %9.4f %9.4f %9.4f %8.1f\n",
                t.task.c_str(), t.episodes, t.mean_return, t.std_return,
                t.min_return, t.max_return, t.normalised_return, t.mean_length);
  }
  if (!json_out.empty()) {
    auto s = mtmarl::WriteFileAtomic(
        json_out, mtmarl::eval::EvalReportToJson(*report, per_episode).dump(2));
    if (!s.ok()) {
      std::cerr << "mteval: " << s.ToString() << "\n";
      return 1;
    }
  }
  return 0;
}
