// sampler_bench: collection throughput (episodes/s) and sampler throughput
// (sequences/s) on the train tasks of one env (RWARE by default: 8 tasks),
// for B = 480, T = 20 (the paper's batch). See docs/datasets.md.
//
//   sampler_bench [--family rware] [--rollouts 3] [--episodes 16] [--threads K]
//                 [--batches 50] [--tasks K] [--dir DIR] [--keep]
//
// Datasets are collected into DIR (a fresh temp dir by default) in both
// encodings (zstd: decoded-chunk cache; none: mmap) and removed afterwards
// unless --keep. Existing datasets in DIR are reused (collection skipped).
#include <sys/stat.h>

#include <chrono>
#include <cstdio>
#include <string>
#include <thread>
#include <vector>

#include "CLI/CLI.hpp"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_replace.h"
#include "common/file_util.h"
#include "envs/registry/registry.h"
#include "worker/data/collect.h"
#include "worker/data/sampler.h"

namespace {

using Clock = std::chrono::steady_clock;
double Seconds(Clock::time_point a) {
  return std::chrono::duration<double>(Clock::now() - a).count();
}
bool Exists(const std::string& p) {
  struct stat st;
  return ::stat(p.c_str(), &st) == 0;
}

}  // namespace

int main(int argc, char** argv) {
  using namespace mtmarl;
  using namespace mtmarl::data;
  std::string family = "rware", dir;
  int rollouts = 3, episodes = 16, batches = 50, num_tasks = 0;
  int threads =
      static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  bool keep = false;
  CLI::App app{"sampler_bench: dataset collection and sampler throughput"};
  app.add_option("--family", family, "env family")->capture_default_str();
  app.add_option("--rollouts", rollouts, "rollouts per task")
      ->capture_default_str();
  app.add_option("--episodes", episodes, "episodes per rollout")
      ->capture_default_str();
  app.add_option("--threads", threads, "collection threads")
      ->capture_default_str();
  app.add_option("--batches", batches, "timed batches per sampler setting")
      ->capture_default_str();
  app.add_option("--tasks", num_tasks,
                 "use the first K train tasks of the family (0: all)")
      ->capture_default_str();
  app.add_option("--dir", dir, "dataset directory (default: temp)");
  app.add_flag("--keep", keep, "keep the datasets");
  CLI11_PARSE(app, argc, argv);

  std::vector<const envs::Task*> tasks =
      envs::TasksOf(family, envs::Split::kTrain);
  if (tasks.empty()) {
    std::fprintf(stderr,
                 "sampler_bench: no registered train tasks for env '%s'\n",
                 family.c_str());
    return 1;
  }
  if (num_tasks < 0 || num_tasks > static_cast<int>(tasks.size())) {
    std::fprintf(stderr,
                 "sampler_bench: --tasks %d is out of range: env '%s' has %zu "
                 "train tasks (use 0 for all)\n",
                 num_tasks, family.c_str(), tasks.size());
    return 2;
  }
  if (num_tasks > 0) tasks.resize(num_tasks);
  bool temp = false;
  if (dir.empty()) {
    auto d = MakeTempDir("sampler_bench");
    if (!d.ok()) return 1;
    dir = *d;
    temp = true;
  }
  std::printf(
      "env %s: %zu train tasks; %d rollouts x %d episodes per task; %d "
      "threads\n",
      family.c_str(), tasks.size(), rollouts, episodes, threads);

  // 1. Collection.
  std::vector<std::string> zstd_dirs, raw_dirs;
  std::printf("\n%-28s %8s %10s %12s %12s %9s\n", "collect (zstd)", "episodes",
              "timesteps", "episodes/s", "steps/s", "total s");
  double total_eps = 0, total_steps = 0, total_s = 0;
  for (const envs::Task* t : tasks) {
    const std::string base =
        absl::StrCat(dir, "/", absl::StrReplaceAll(t->name, {{"/", "__"}}));
    for (Compressor comp : {Compressor::kZstd, Compressor::kNone}) {
      const std::string out = absl::StrCat(base, ".", CompressorName(comp));
      (comp == Compressor::kZstd ? zstd_dirs : raw_dirs).push_back(out);
      if (Exists(out)) continue;
      CollectConfig c;
      c.task = t->name;
      c.out_dir = out;
      c.seed = 1;
      c.rollouts = rollouts;
      c.episodes_per_rollout = episodes;
      c.threads = threads;
      c.compressor = comp;
      c.reference_episodes = 32;
      c.show_progress = false;
      const auto start = Clock::now();
      auto s = CollectDataset(c);
      if (!s.ok()) {
        std::fprintf(stderr, "sampler_bench: %s\n",
                     s.status().ToString().c_str());
        return 1;
      }
      if (comp != Compressor::kZstd) continue;
      const double total = Seconds(start);
      const double eps = static_cast<double>(s->manifest.episodes);
      const double steps = static_cast<double>(s->manifest.timesteps);
      // Rollout phase only: the reference return's expert episodes excluded.
      const double sec = eps / s->episodes_per_second;
      total_eps += eps, total_steps += steps, total_s += sec;
      std::printf("%-28s %8.0f %10.0f %12.1f %12.0f %9.2f\n", t->name.c_str(),
                  eps, steps, eps / sec, steps / sec, total);
    }
  }
  if (total_s > 0) {
    std::printf("%-28s %8.0f %10.0f %12.1f %12.0f   (rollouts incl. writing)\n",
                "all", total_eps, total_steps, total_eps / total_s,
                total_steps / total_s);
  }

  // 2. Sampler.
  std::printf("\n%-34s %10s %12s %12s\n", "sampler B=480 T=20", "batches",
              "batches/s", "sequences/s");
  for (int encoding = 0; encoding < 2; ++encoding) {
    for (int prefetch : {0, 2}) {
      SamplerConfig c;
      c.batch_size = 480;
      c.seq_len = 20;
      c.seed = 7;
      c.prefetch = prefetch;
      auto s = Sampler::Create(c, encoding == 0 ? zstd_dirs : raw_dirs);
      if (!s.ok()) {
        std::fprintf(stderr, "sampler_bench: %s\n",
                     s.status().ToString().c_str());
        return 1;
      }
      Batch batch;
      for (int i = 0; i < 5; ++i) {  // warm-up: fills the cache / page cache
        if (!(*s)->Next(&batch).ok()) return 1;
      }
      const auto start = Clock::now();
      for (int i = 0; i < batches; ++i) {
        absl::Status st = (*s)->Next(&batch);
        if (!st.ok()) {
          std::fprintf(stderr, "sampler_bench: %s\n", st.ToString().c_str());
          return 1;
        }
      }
      const double sec = Seconds(start);
      const std::string label = absl::StrCat(
          encoding == 0 ? "zstd+cache" : "none+mmap", ", prefetch ", prefetch,
          " [N=", batch.num_agents, " O=", batch.obs_width, "]");
      std::printf("%-34s %10d %12.2f %12.0f\n", label.c_str(), batches,
                  batches / sec, 480.0 * batches / sec);
    }
  }
  if (temp && !keep) (void)RemoveAll(dir);
  return 0;
}
