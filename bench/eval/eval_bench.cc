// eval_bench: evaluation throughput (episodes/s) of a randomly initialised
// Sable model on rware/medium-32ag and lbf/17x17-8p-10f, batched (all
// episodes of a task stepped together, the evaluator's protocol) vs one
// episode at a time (the same code with one episode per batch), for the fast
// CPU path (model::SableExecutor) and the net's recurrent API (the path the
// evaluator used before the executor; "reference").
//
// RWARE: a random policy makes agents collide within ~3 steps, and any
// collision ends a Jumanji RWARE episode (docs/envs-rware.md, 'Rules'), so the
// comparison would measure episode set-up. By default the bench therefore
// lowers the FORWARD logit of the policy head by 1e4 on RWARE (--rware-still):
// agents turn, load and wait but never move, nobody collides, and every episode
// runs to its 500-step time limit. The model's work per step is the same as
// for any other weights. --rware-still=false measures the random policy.
//
//   eval_bench [--tasks rware/medium-32ag,lbf/17x17-8p-10f] [--episodes 320]
//              [--single-episodes 4] [--embed 64] [--paths fast,reference]
//              [--torch-threads 1] [--env-threads 1] [--rware-still]
#include <torch/torch.h>

#include <CLI/CLI.hpp>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <thread>

#include "absl/strings/str_split.h"
#include "worker/runtime/allocator.h"
#include "envs/registry/registry.h"
#include "envs/rware/rware_env.h"
#include "worker/algos/algorithm.h"
#include "worker/eval/evaluator.h"
#include "worker/model/sable.h"
#include "worker/train/run_training.h"

namespace {

std::string LoadAverage() {
  std::ifstream f("/proc/loadavg");
  std::string a, b, c;
  f >> a >> b >> c;
  return a + " " + b + " " + c;
}

}  // namespace

int main(int argc, char** argv) {
  // Keep LibTorch's large blocks in the heap (worker/runtime/allocator.h).
  if (absl::Status s = mtmarl::ConfigureAllocator(); !s.ok())
    std::fprintf(stderr, "warning: %s\n", s.ToString().c_str());
  CLI::App app{"eval_bench: batched vs one-at-a-time evaluation"};
  std::string tasks = "rware/medium-32ag,lbf/17x17-8p-10f", device = "cpu";
  std::string paths = "fast,reference";
  int episodes = 320, single = 4, embed = 64, env_threads = 1,
      torch_threads = 1;
  bool rware_still = true;
  app.add_option("--tasks", tasks);
  app.add_option("--episodes", episodes, "batched episodes per task");
  app.add_option("--single-episodes", single,
                 "episodes for the one-at-a-time loop");
  app.add_option("--embed", embed);
  app.add_option("--device", device);
  app.add_option("--paths", paths,
                 "fast (SableExecutor, CPU) and/or reference (net API)");
  app.add_option("--torch-threads", torch_threads);
  app.add_option("--env-threads", env_threads);
  app.add_option("--rware-still", rware_still,
                 "RWARE: never FORWARD, so episodes run to the time limit");
  CLI11_PARSE(app, argc, argv);
  torch::set_num_threads(torch_threads);
  std::printf(
      "# eval_bench: LibTorch %s, %u hw threads, torch threads %d, env "
      "threads %d, embed %d, sampled actions, load average %s\n",
      TORCH_VERSION, std::thread::hardware_concurrency(),
      torch::get_num_threads(), env_threads, embed, LoadAverage().c_str());
  std::printf("%-20s %-9s %7s %8s %9s %9s %10s %9s %8s %s\n", "task", "path",
              "mode", "episodes", "seconds", "cpu_s", "episodes/s", "steps/s",
              "mean_len", "speedup (wall, cpu)");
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
    if (rware_still && (*task)->family == "rware") {
      torch::NoGradGuard no_grad;
      net->policy_head->out->bias[mtmarl::envs::kRwareForward] -= 1e4;
    }
    net->to(torch::Device(device));
    for (absl::string_view path : absl::StrSplit(paths, ',')) {
      double batched_rate = 0, batched_cpu_rate = 0;
      for (int mode = 0; mode < 2; ++mode) {
        mtmarl::eval::EvalOptions o;
        o.episodes = mode == 0 ? episodes : single;
        o.max_parallel = mode == 0 ? 0 : 1;
        o.env_threads = env_threads;
        o.fast_cpu_path = path == "fast";
        const std::clock_t cpu0 = std::clock();
        auto r = mtmarl::eval::EvaluateTask(
            *net, mtmarl::algos::ActionRule::kSamplePolicy, *layout, **task, o);
        if (!r.ok()) {
          std::fprintf(stderr, "%s\n", r.status().ToString().c_str());
          return 1;
        }
        // CPU seconds of the process (all threads): on a shared, loaded
        // machine this is the figure that does not depend on the load.
        const double cpu =
            static_cast<double>(std::clock() - cpu0) / CLOCKS_PER_SEC;
        const double rate = r->episodes / r->seconds;
        const double cpu_rate = r->episodes / cpu;
        if (mode == 0) {
          batched_rate = rate;
          batched_cpu_rate = cpu_rate;
        }
        char speedup[48] = "";
        if (mode == 1) {
          std::snprintf(speedup, sizeof(speedup), "%.1fx (cpu %.1fx)",
                        batched_rate / rate, batched_cpu_rate / cpu_rate);
        }
        std::printf("%-20s %-9s %7s %8d %9.2f %9.2f %10.2f %9.0f %8.1f %s\n",
                    std::string(name).c_str(), std::string(path).c_str(),
                    mode == 0 ? "batched" : "single", r->episodes, r->seconds,
                    cpu, rate, r->mean_length * r->episodes / r->seconds,
                    r->mean_length, speedup);
        std::fflush(stdout);
      }
    }
  }
  std::printf("# load average at the end: %s\n", LoadAverage().c_str());
  return 0;
}
