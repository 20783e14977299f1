// env_bench: environment throughput for every registered train task.
//
//   env_bench [--seconds 0.5] [--filter lbf] [--batch 64] [--threads K] [--all]
//             [--only raw|vec1|vec1p|vecK]
//
// Per task, three measurements, each with random legal actions (drawn from
// the mask written every step), observations and masks written every step
// and auto-reset:
//   raw     one Env on one thread (Step + WriteObservations + WriteActionMasks)
//   vec1    VecEnv, B instances, 1 thread, padded family layout (default
//           config: the whole padded batch is rewritten every step)
//   vec1p   the same with VecEnvConfig::buffers_persist (only the real
//           agents' native data is rewritten; the sampler/evaluator loop)
//   vecK    VecEnv, B*K instances, K threads, buffers_persist (reported per
//           core = per thread). The caller draws every instance's actions
//           alone while the workers wait (a central policy), and reads masks
//           the other cores wrote; 'vecK step' leaves that serial part out
//           and is VecEnv::Step's own rate per core.
// Output: a header (CPU, cores, compiler, build), then one fixed-width row per
// task: env-steps/s and agent-steps/s (per core) for each measurement.
//
//   env_bench --digest [--filter lbf] [--all]
//
// prints instead, per task, a 64-bit FNV-1a digest of a fixed trajectory
// (random legal actions, auto-reset): `raw` hashes one Env's observations,
// masks, rewards and end flags over 3000 steps; `vec` hashes the whole padded
// batch of a VecEnv (6 instances, 400 steps), which must come out the same
// with 1 and 2 threads and with and without buffers_persist (exit 1 if not).
// Comparing the digests of two builds checks that an optimisation left every
// trajectory bit-identical; the digests of every task are stored in
// envs/registry/testdata/trajectory_digests.txt and checked by
// trajectory_digest_test (envs/registry/trajectory_digest.h has the code).
#include <time.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <string>
#include <thread>
#include <vector>

#include "CLI/CLI.hpp"
#include "absl/strings/match.h"
#include "absl/strings/str_format.h"
#include "common/rng.h"
#include "envs/core/family_layout.h"
#include "envs/core/vec_env.h"
#include "envs/registry/registry.h"
#include "envs/registry/trajectory_digest.h"

namespace mtmarl::envs {
namespace {

// CPU seconds of the calling thread / of the whole process. Rates are per
// CPU-second, so they are per core and unaffected by time-sharing on a busy
// machine (only the wall-clock column of vecK is not).
double ThreadCpu() {
  timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}
double ProcessCpu() {
  timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}

std::string CpuModel() {
  std::ifstream f("/proc/cpuinfo");
  std::string line;
  while (std::getline(f, line)) {
    if (absl::StartsWith(line, "model name")) {
      const size_t colon = line.find(':');
      if (colon != std::string::npos) return line.substr(colon + 2);
    }
  }
  return "unknown";
}

struct Rate {
  double env_steps_per_s = 0;
  double agent_steps_per_s = 0;
  double wall_agent_steps_per_s = 0;  // total over threads, wall clock
  // Agent-steps per CPU-second of VecEnv::Step alone: the process CPU less
  // the caller's time drawing actions (while it draws, the other threads
  // wait in Step, and that stays counted).
  double step_agent_steps_per_s = 0;
};

Rate BenchRaw(const Task& task, double seconds) {
  RawRig rig(task);
  int64_t steps = 0;
  const double start = ThreadCpu();
  double elapsed = 0;
  while (elapsed < seconds) {
    for (int k = 0; k < 1000; ++k) rig.Step();
    steps += 1000;
    elapsed = ThreadCpu() - start;
  }
  return {steps / elapsed, steps * rig.spec.num_agents / elapsed, 0};
}

Rate BenchVec(const Task& task, int batch, int threads, bool persist,
              double seconds) {
  const int b_total = batch * threads;
  VecRig rig(task, b_total, threads, persist);
  int64_t steps = 0;
  using Clock = std::chrono::steady_clock;
  const double start = ProcessCpu();
  const auto wall_start = Clock::now();
  Clock::duration drawing{0};  // the caller's, running (so wall = CPU)
  double elapsed = 0;
  while (elapsed < seconds * threads) {
    for (int k = 0; k < 20; ++k) {
      const auto t0 = Clock::now();
      rig.DrawActions();
      drawing += Clock::now() - t0;
      rig.vec->Step(rig.actions, rig.out);
    }
    steps += 20;
    elapsed = ProcessCpu() - start;
  }
  const double wall =
      std::chrono::duration<double>(Clock::now() - wall_start).count();
  const double agent_steps =
      static_cast<double>(steps) * b_total * task.spec.num_agents;
  const double step_cpu =
      elapsed - std::chrono::duration<double>(drawing).count();
  return {agent_steps / task.spec.num_agents / elapsed,  // per CPU-second
          agent_steps / elapsed, agent_steps / wall, agent_steps / step_cpu};
}

int DigestMain(bool all, const std::string& filter) {
  std::printf("%s\n", DigestHeaderLine().c_str());
  bool consistent = true;
  for (const Task& t : AllTasks()) {
    if (!all && t.split != Split::kTrain) continue;
    if (!filter.empty() && !absl::StrContains(t.name, filter)) continue;
    const TaskDigest d = ComputeTaskDigest(t);
    consistent = consistent && d.consistent;
    std::printf("%s\n", DigestLine(t.name, d).c_str());
    std::fflush(stdout);
  }
  return consistent ? 0 : 1;
}

std::string Si(double v) {
  if (v >= 1e9) return absl::StrFormat("%.2fG", v / 1e9);
  if (v >= 1e6) return absl::StrFormat("%.2fM", v / 1e6);
  if (v >= 1e3) return absl::StrFormat("%.1fk", v / 1e3);
  return absl::StrFormat("%.0f", v);
}

int Main(int argc, char** argv) {
  CLI::App app{"env_bench: env-steps/s and agent-steps/s per core"};
  double seconds = 0.5;
  std::string filter;
  int batch = 64;
  int threads =
      static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  bool all = false;
  bool digest = false;
  std::string only;
  app.add_option("--seconds", seconds, "Seconds per measurement");
  app.add_flag("--digest", digest,
               "Print trajectory digests instead of timing (see the header)");
  app.add_option("--filter", filter, "Only tasks whose name contains this");
  app.add_option("--batch", batch, "VecEnv instances per thread");
  app.add_option("--threads", threads, "Threads for the vecK measurement");
  app.add_flag("--all", all, "Test tasks too (default: train tasks only)");
  app.add_option("--only", only,
                 "Run one measurement (raw, vec1, vec1p or vecK; the others "
                 "print 0), e.g. under perf")
      ->check(CLI::IsMember({"raw", "vec1", "vec1p", "vecK"}));
  CLI11_PARSE(app, argc, argv);
  if (seconds <= 0 || batch < 1 || threads < 1) {
    std::cerr << "env_bench: error: --seconds, --batch and --threads must be "
                 "positive\n";
    return 2;
  }
  if (digest) return DigestMain(all, filter);
  std::printf(
      "env_bench: random legal actions, obs + masks written every step, "
      "auto-reset\n");
  std::printf("CPU:       %s (%u hardware threads)\n", CpuModel().c_str(),
              std::thread::hardware_concurrency());
  std::printf("Compiler:  %s, %s build\n", __VERSION__,
#ifdef NDEBUG
              "optimised (NDEBUG)"
#else
              "debug (asserts on)"
#endif
  );
  std::printf(
      "Settings:  %.2f s per measurement, VecEnv batch %d per thread, vecK = "
      "%d threads\n",
      seconds, batch, threads);
  std::printf(
      "Rates per core = per CPU-second (thread CPU time for raw, process CPU "
      "time for vec).\n"
      "env = env-steps/s, agt = agent-steps/s; 'vecK wall' = total "
      "agent-steps/s, wall clock;\n"
      "'vecK step' = agent-steps per CPU-second of VecEnv::Step, without the "
      "caller's serial action drawing.\n\n");
  std::printf("%-26s %3s | %9s %9s | %9s %9s | %9s | %9s %9s %10s %10s\n",
              "task", "N", "raw env", "raw agt", "vec1 env", "vec1 agt",
              "vec1p agt", "vecK env", "vecK agt", "vecK wall", "vecK step");
  std::printf("%s\n", std::string(26 + 4 + 3 * 22 + 12 + 22, '-').c_str());
  for (const Task& t : AllTasks()) {
    if (!all && t.split != Split::kTrain) continue;
    if (!filter.empty() && !absl::StrContains(t.name, filter)) continue;
    auto wanted = [&](const char* m) { return only.empty() || only == m; };
    const Rate raw = wanted("raw") ? BenchRaw(t, seconds) : Rate();
    const Rate v1 =
        wanted("vec1") ? BenchVec(t, batch, 1, false, seconds) : Rate();
    const Rate v1p =
        wanted("vec1p") ? BenchVec(t, batch, 1, true, seconds) : Rate();
    const Rate vk =
        wanted("vecK") ? BenchVec(t, batch, threads, true, seconds) : Rate();
    std::printf(
        "%-26s %3d | %9s %9s | %9s %9s | %9s | %9s %9s %10s %10s\n",
        t.name.c_str(), t.spec.num_agents, Si(raw.env_steps_per_s).c_str(),
        Si(raw.agent_steps_per_s).c_str(), Si(v1.env_steps_per_s).c_str(),
        Si(v1.agent_steps_per_s).c_str(), Si(v1p.agent_steps_per_s).c_str(),
        Si(vk.env_steps_per_s).c_str(), Si(vk.agent_steps_per_s).c_str(),
        Si(vk.wall_agent_steps_per_s).c_str(),
        Si(vk.step_agent_steps_per_s).c_str());
    std::fflush(stdout);
  }
  return 0;
}

}  // namespace
}  // namespace mtmarl::envs

int main(int argc, char** argv) { return mtmarl::envs::Main(argc, argv); }
