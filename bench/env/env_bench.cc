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
// trajectory bit-identical.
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
#include "envs/common/rng.h"
#include "envs/core/family_layout.h"
#include "envs/core/vec_env.h"
#include "envs/registry/registry.h"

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

// Picks a random legal action per agent row of `masks` (row width a): one
// rng.Below(#legal) per agent, the k-th set bit of the legal-action bitmask
// (none drawn for a row without legal actions: action 0). Rows of at most 8
// actions (every family here) use 256-entry tables for the count and the
// k-th bit, so the pick has no data-dependent branch (the bit-clearing loop
// it replaces cost a misprediction per agent); the actions drawn are the
// same either way.
struct LegalTables {
  uint8_t count[256];
  uint8_t kth[256][8];
  LegalTables() {
    for (int bits = 0; bits < 256; ++bits) {
      int n = 0;
      for (int k = 0; k < 8; ++k) {
        kth[bits][k] = 0;
        if (bits & (1 << k)) kth[bits][n++] = static_cast<uint8_t>(k);
      }
      count[bits] = static_cast<uint8_t>(n);
    }
  }
};
const LegalTables kLegal;

inline void RandomLegal(const uint8_t* masks, int agents, int a, Rng& rng,
                        int32_t* out) {
  if (a <= 8) {
    for (int i = 0; i < agents; ++i) {
      const uint8_t* m = masks + static_cast<size_t>(i) * a;
      unsigned bits = 0;
      for (int k = 0; k < a; ++k) bits |= static_cast<unsigned>(m[k] != 0) << k;
      const int legal = kLegal.count[bits];
      out[i] = legal == 0
                   ? 0
                   : kLegal.kth[bits][rng.Below(static_cast<uint64_t>(legal))];
    }
    return;
  }
  for (int i = 0; i < agents; ++i) {
    const uint8_t* m = masks + static_cast<size_t>(i) * a;
    uint64_t bits = 0;
    int legal = 0;
    for (int k = 0; k < a && k < 64; ++k) {
      const int on = m[k] != 0;
      bits |= static_cast<uint64_t>(on) << k;
      legal += on;
    }
    if (legal == 0) {
      out[i] = 0;
      continue;
    }
    for (uint64_t pick = rng.Below(static_cast<uint64_t>(legal)); pick > 0;
         --pick) {
      bits &= bits - 1;
    }
    out[i] = __builtin_ctzll(bits);
  }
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

// One env of `task` with its caller-owned buffers, stepped with random legal
// actions: what BenchRaw times and DigestRaw checksums.
struct RawRig {
  explicit RawRig(const Task& task)
      : env(task.make_env(1, 0)),
        spec(env->spec()),
        obs(static_cast<size_t>(spec.num_agents) * spec.obs_dim),
        rewards(spec.num_agents),
        masks(static_cast<size_t>(spec.num_agents) * spec.num_actions),
        actions(spec.num_agents) {
    env->WriteObservations(absl::MakeSpan(obs));
    env->WriteActionMasks(absl::MakeSpan(masks));
  }
  // One step (auto-reset), then observations and masks written.
  StepResult Step() {
    RandomLegal(masks.data(), spec.num_agents, spec.num_actions, rng,
                actions.data());
    StepResult r;
    env->Step(actions, absl::MakeSpan(rewards), &r);
    if (r.terminated || r.truncated) env->Reset();
    env->WriteObservations(absl::MakeSpan(obs));
    env->WriteActionMasks(absl::MakeSpan(masks));
    return r;
  }

  std::unique_ptr<Env> env;
  const EnvSpec& spec;
  std::vector<float> obs, rewards;
  std::vector<uint8_t> masks;
  std::vector<int32_t> actions;
  Rng rng{2};
};

// `batch` instances of `task` in a VecEnv over its family's padded layout,
// with the batch buffers: what BenchVec times and DigestVec checksums.
// Not movable (the VecEnv refers to the layout).
struct VecRig {
  VecRig(const Task& task, int batch, int threads, bool persist)
      : task(task),
        layout(*FamilyLayout::Create(TasksOf(task.family), true)),
        n(layout.max_agents()),
        a(layout.max_actions()),
        obs(static_cast<size_t>(batch) * n * layout.obs_width()),
        rewards(static_cast<size_t>(batch) * n),
        team(batch),
        masks(static_cast<size_t>(batch) * n * a),
        term(batch),
        trunc(batch),
        actions(static_cast<size_t>(batch) * n),
        out{absl::MakeSpan(obs),     absl::MakeSpan(masks),
            absl::MakeSpan(rewards), absl::MakeSpan(team),
            absl::MakeSpan(term),    absl::MakeSpan(trunc)} {
    VecEnvConfig config;
    config.seed = 3;
    config.num_threads = threads;
    config.buffers_persist = persist;
    std::vector<const Task*> inst(batch, &task);
    vec = *VecEnv::Create(layout, inst, config);
    vec->ResetAll(out);
  }
  VecRig(const VecRig&) = delete;
  VecRig& operator=(const VecRig&) = delete;

  int batch() const { return static_cast<int>(team.size()); }
  // Draws the actions of one batch step on the calling thread (as a sampler
  // would), for the task's real agents only (absent rows' actions are
  // ignored).
  void DrawActions() {
    for (int b = 0; b < batch(); ++b) {
      const size_t row = static_cast<size_t>(b) * n;
      RandomLegal(masks.data() + row * a, task.spec.num_agents, a, rng,
                  actions.data() + row);
    }
  }
  // One batch step.
  void Step() {
    DrawActions();
    vec->Step(actions, out);
  }

  const Task& task;
  FamilyLayout layout;
  const int n, a;
  std::vector<float> obs, rewards, team;
  std::vector<uint8_t> masks, term, trunc;
  std::vector<int32_t> actions;
  VecStepBuffers out;
  std::unique_ptr<VecEnv> vec;
  Rng rng{4};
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

// FNV-1a over bytes.
struct Digest {
  uint64_t h = 1469598103934665603ull;
  void Add(const void* data, size_t n) {
    const uint8_t* p = static_cast<const uint8_t*>(data);
    for (size_t i = 0; i < n; ++i) {
      h ^= p[i];
      h *= 1099511628211ull;
    }
  }
  template <typename T>
  void Add(const std::vector<T>& v) {
    Add(v.data(), v.size() * sizeof(T));
  }
};

uint64_t DigestRaw(const Task& task, int steps) {
  RawRig rig(task);
  Digest d;
  d.Add(rig.obs);
  d.Add(rig.masks);
  for (int t = 0; t < steps; ++t) {
    const StepResult r = rig.Step();
    const uint8_t flags[2] = {r.terminated, r.truncated};
    d.Add(rig.rewards);
    d.Add(&r.team_reward, sizeof(r.team_reward));
    d.Add(flags, 2);
    d.Add(rig.obs);
    d.Add(rig.masks);
  }
  return d.h;
}

uint64_t DigestVec(const Task& task, int batch, int threads, bool persist,
                   int steps) {
  VecRig rig(task, batch, threads, persist);
  Digest d;
  d.Add(rig.obs);
  d.Add(rig.masks);
  for (int t = 0; t < steps; ++t) {
    rig.Step();
    d.Add(rig.obs);
    d.Add(rig.masks);
    d.Add(rig.rewards);
    d.Add(rig.team);
    d.Add(rig.term);
    d.Add(rig.trunc);
  }
  return d.h;
}

int DigestMain(bool all, const std::string& filter) {
  std::printf("%-26s %16s %16s\n", "task", "raw", "vec");
  bool consistent = true;
  for (const Task& t : AllTasks()) {
    if (!all && t.split != Split::kTrain) continue;
    if (!filter.empty() && !absl::StrContains(t.name, filter)) continue;
    const uint64_t raw = DigestRaw(t, 3000);
    const uint64_t vec = DigestVec(t, 6, 1, false, 400);
    bool same = true;
    for (int threads : {1, 2}) {
      for (bool persist : {false, true}) {
        if (threads == 1 && !persist) continue;
        same = same && DigestVec(t, 6, threads, persist, 400) == vec;
      }
    }
    consistent = consistent && same;
    std::printf("%-26s %016llx %016llx%s\n", t.name.c_str(),
                static_cast<unsigned long long>(raw),
                static_cast<unsigned long long>(vec),
                same ? "" : "  MISMATCH across threads/persist");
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
