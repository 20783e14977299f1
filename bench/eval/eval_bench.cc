// eval_bench: evaluation throughput (episodes/s) of an embed-64 Sable model on
// rware/medium-32ag and lbf/17x17-8p-10f, batched (all episodes of a task
// stepped together, the evaluator's protocol) vs one episode at a time.
//
//   eval_bench [--tasks rware/medium-32ag,lbf/17x17-8p-10f] [--episodes 320]
//              [--single-episodes 4] [--embed 64] [--device cpu]
#include <torch/torch.h>

#include <CLI/CLI.hpp>
#include <cstdio>
#include <thread>

#include "absl/strings/str_split.h"
#include "envs/registry/registry.h"
#include "worker/algos/algorithm.h"
#include "worker/eval/evaluator.h"
#include "worker/model/sable.h"
#include "worker/train/run_training.h"

int main(int argc, char** argv) {
  CLI::App app{"eval_bench: batched vs one-at-a-time evaluation"};
  std::string tasks = "rware/medium-32ag,lbf/17x17-8p-10f", device = "cpu";
  int episodes = 320, single = 4, embed = 64, env_threads = 1;
  app.add_option("--tasks", tasks);
  app.add_option("--episodes", episodes, "batched episodes per task");
  app.add_option("--single-episodes", single,
                 "episodes for the one-at-a-time loop");
  app.add_option("--embed", embed);
  app.add_option("--device", device);
  app.add_option("--env-threads", env_threads);
  CLI11_PARSE(app, argc, argv);
  std::printf(
      "# eval_bench: LibTorch %s, %u hw threads, torch threads %d, embed %d, "
      "sample\n",
      TORCH_VERSION, std::thread::hardware_concurrency(),
      torch::get_num_threads(), embed);
  std::printf("%-22s %7s %9s %10s %10s %10s %9s\n", "task", "mode", "episodes",
              "seconds", "episodes/s", "steps/s", "speedup");
  for (absl::string_view name : absl::StrSplit(tasks, ',')) {
    auto task = mtmarl::envs::FindTask(name);
    if (!task.ok()) {
      std::fprintf(stderr, "%s\n", task.status().ToString().c_str());
      return 1;
    }
    auto layout = mtmarl::train::FamilyLayoutFor((*task)->family, true);
    if (!layout.ok()) {
      std::fprintf(stderr, "%s\n", layout.status().ToString().c_str());
      return 1;
    }
    mtmarl::model::ModelConfig mc;
    mc.obs_width = layout->obs_width();
    mc.num_actions = layout->max_actions();
    mc.embed_dim = embed;
    mc.value_min = (*task)->value_min;
    mc.value_max = (*task)->value_max;
    mtmarl::model::SableNet net(mc);
    net->Initialize(1);
    net->to(torch::Device(device));
    double batched_rate = 0;
    for (int mode = 0; mode < 2; ++mode) {
      mtmarl::eval::EvalOptions o;
      o.episodes = mode == 0 ? episodes : single;
      o.max_parallel = mode == 0 ? 0 : 1;
      o.env_threads = env_threads;
      auto r = mtmarl::eval::EvaluateTask(
          *net, mtmarl::algos::ActionRule::kSamplePolicy, *layout, **task, o);
      if (!r.ok()) {
        std::fprintf(stderr, "%s\n", r.status().ToString().c_str());
        return 1;
      }
      const double rate = r->episodes / r->seconds;
      if (mode == 0) batched_rate = rate;
      std::printf(
          "%-22s %7s %9d %10.2f %10.2f %10.0f %9s\n", std::string(name).c_str(),
          mode == 0 ? "batched" : "single", r->episodes, r->seconds, rate,
          r->mean_length * r->episodes / r->seconds,
          mode == 0 ? ""
                    : std::to_string(batched_rate / rate).substr(0, 6).c_str());
      std::fflush(stdout);
    }
  }
  return 0;
}
