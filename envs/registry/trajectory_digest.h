// File: envs/registry/trajectory_digest.h
//
// Fixed trajectories of every registered task and their 64-bit FNV-1a
// digests: the regression check behind "trajectories unchanged". One code
// path serves `env_bench --digest` (which prints them) and
// trajectory_digest_test (which compares them with the digests stored in
// envs/registry/testdata/trajectory_digests.txt; docs/envs.md "Trajectory
// digests" says when and how to update that file).
//
// A trajectory draws random legal actions (from the mask written every step)
// and auto-resets:
//   raw  one Env, its observations, masks, rewards, team reward and end flags
//        over kDigestRawSteps steps;
//   vec  the whole padded batch of a VecEnv of kDigestVecBatch instances over
//        kDigestVecSteps steps, which must come out the same with 1 and 2
//        threads and with and without buffers_persist.
//
// RawRig and VecRig (one Env / one VecEnv with their caller-owned buffers,
// stepped with random legal actions) are also what env_bench times, so they
// and RandomLegal are defined here, inline. Not thread-safe: one rig per
// thread.
#ifndef MTMARL_ENVS_REGISTRY_TRAJECTORY_DIGEST_H_
#define MTMARL_ENVS_REGISTRY_TRAJECTORY_DIGEST_H_

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/types/span.h"
#include "common/rng.h"
#include "envs/core/family_layout.h"
#include "envs/core/task.h"
#include "envs/core/vec_env.h"
#include "envs/registry/registry.h"

namespace mtmarl::envs {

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
inline const LegalTables kLegalTables;

inline void RandomLegal(const uint8_t* masks, int agents, int a, Rng& rng,
                        int32_t* out) {
  if (a <= 8) {
    for (int i = 0; i < agents; ++i) {
      const uint8_t* m = masks + static_cast<size_t>(i) * a;
      unsigned bits = 0;
      for (int k = 0; k < a; ++k) bits |= static_cast<unsigned>(m[k] != 0) << k;
      const int legal = kLegalTables.count[bits];
      out[i] =
          legal == 0
              ? 0
              : kLegalTables.kth[bits][rng.Below(static_cast<uint64_t>(legal))];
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

// One env of `task` with its caller-owned buffers, stepped with random legal
// actions.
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
// with the batch buffers. Not movable (the VecEnv refers to the layout).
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

// The fixed trajectory lengths (changing one changes every digest).
inline constexpr int kDigestRawSteps = 3000;
inline constexpr int kDigestVecBatch = 6;
inline constexpr int kDigestVecSteps = 400;

// Digest of `steps` raw steps of one Env of `task`.
uint64_t DigestRaw(const Task& task, int steps);
// Digest of `steps` batch steps of a VecEnv of `batch` instances of `task`.
uint64_t DigestVec(const Task& task, int batch, int threads, bool persist,
                   int steps);

struct TaskDigest {
  uint64_t raw = 0;
  uint64_t vec = 0;  // the 1-thread, non-persistent VecEnv
  // Whether 1 and 2 threads, with and without buffers_persist, all gave `vec`.
  bool consistent = true;
};

// Both digests of `task` at the fixed lengths above. With `variants`, the
// three other VecEnv variants are stepped too and compared (`consistent`);
// without, `consistent` stays true (the test of the stored digests leaves
// them to vec_env_test and conformance_test, for time).
TaskDigest ComputeTaskDigest(const Task& task, bool variants = true);

// The header line and one task's line as `env_bench --digest` prints them
// (no newline): "<task padded to 26> <raw 16 hex> <vec 16 hex>", plus
// "  MISMATCH across threads/persist" when not consistent.
std::string DigestHeaderLine();
std::string DigestLine(absl::string_view task, const TaskDigest& d);

// Parses the text `env_bench --digest` prints (header line, then one line per
// task; blank lines and lines starting with '#' are ignored) into task name ->
// digest. INVALID_ARGUMENT names the line that is not a digest line and a
// task that appears twice.
absl::StatusOr<std::map<std::string, TaskDigest>> ParseDigests(
    absl::string_view text);

}  // namespace mtmarl::envs

#endif  // MTMARL_ENVS_REGISTRY_TRAJECTORY_DIGEST_H_
