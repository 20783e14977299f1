// File: envs/core/vec_env_test_util.h
//
// Test helper (GoogleTest assertions; include from *_test.cc only): steps a
// VecEnv and, beside it, one raw Env per instance stepped alone with the same
// actions, and checks after every step that the VecEnv's padded batch equals
// the raw envs' native observations, masks and rewards padded by
// FamilyLayout's reference PadObservations / PadActionMasks, and that the
// end flags and team rewards agree, through auto-resets. Without
// buffers_persist the buffers are overwritten with garbage every 7th step
// (the full rewrite must restore all of them). This pins the
// VecEnv's fast paths (envs writing straight into the batch, buffers_persist,
// threads) to the plain Env interface, bit for bit.
//
// Not thread-safe (a test function).
#ifndef MTMARL_ENVS_CORE_VEC_ENV_TEST_UTIL_H_
#define MTMARL_ENVS_CORE_VEC_ENV_TEST_UTIL_H_

#include <algorithm>
#include <cmath>
#include <memory>
#include <vector>

#include "common/rng.h"
#include "envs/core/family_layout.h"
#include "envs/core/vec_env.h"
#include "gtest/gtest.h"

namespace mtmarl::envs::vec_env_test {

// Runs `steps` batch steps of instances `inst` (tasks of `layout`) with
// `threads` threads and buffers_persist = `persist`. Actions: mostly random
// legal ones, sometimes any action of the task (illegal ones included), and
// sometimes out of range (VecEnv turns those into 0). Returns the number of
// episode ends seen (callers assert it is large enough to cover resets).
inline int ExpectVecEnvMatchesRawEnvs(const FamilyLayout& layout,
                                      const std::vector<const Task*>& inst,
                                      int threads, bool persist, int steps) {
  const uint64_t seed = 17;
  VecEnvConfig config;
  config.seed = seed;
  config.num_threads = threads;
  config.buffers_persist = persist;
  auto created = VecEnv::Create(layout, inst, config);
  EXPECT_TRUE(created.ok()) << created.status();
  if (!created.ok()) return 0;
  std::unique_ptr<VecEnv> vec = std::move(created).value();
  const int batch = static_cast<int>(inst.size());
  const int n_max = layout.max_agents(), w = layout.obs_width(),
            a_max = layout.max_actions();
  const size_t no = static_cast<size_t>(n_max) * w,
               nm = static_cast<size_t>(n_max) * a_max;
  std::vector<float> obs(batch * no), rewards(batch * n_max), team(batch);
  std::vector<uint8_t> masks(batch * nm), term(batch), trunc(batch);
  const VecStepBuffers out{absl::MakeSpan(obs),     absl::MakeSpan(masks),
                           absl::MakeSpan(rewards), absl::MakeSpan(team),
                           absl::MakeSpan(term),    absl::MakeSpan(trunc)};
  vec->ResetAll(out);

  // The raw envs, seeded and reset the way ResetAll does it.
  std::vector<std::unique_ptr<Env>> raw;
  std::vector<int> task_index;
  for (int b = 0; b < batch; ++b) {
    raw.push_back(inst[b]->make_env(seed, b));
    raw.back()->Seed(seed, b);
    raw.back()->Reset();
    task_index.push_back(layout.IndexOf(inst[b]));
  }
  std::vector<float> want_obs(no), native_obs, native_rewards;
  std::vector<uint8_t> want_masks(nm), native_masks;
  std::vector<int32_t> actions(batch * n_max), native_actions;
  auto check_rows = [&](int b, int step) {
    const EnvSpec& spec = raw[b]->spec();
    native_obs.assign(static_cast<size_t>(spec.num_agents) * spec.obs_dim, 0);
    native_masks.assign(static_cast<size_t>(spec.num_agents) * spec.num_actions,
                        0);
    raw[b]->WriteObservations(absl::MakeSpan(native_obs));
    raw[b]->WriteActionMasks(absl::MakeSpan(native_masks));
    layout.PadObservations(task_index[b], native_obs, absl::MakeSpan(want_obs));
    layout.PadActionMasks(task_index[b], native_masks,
                          absl::MakeSpan(want_masks));
    for (size_t k = 0; k < no; ++k) {
      // Bit equality: compare as floats but also catch -0 vs +0.
      const float got = obs[b * no + k], want = want_obs[k];
      if (!(got == want && std::signbit(got) == std::signbit(want))) {
        ADD_FAILURE() << "step " << step << " instance " << b << " ("
                      << inst[b]->name << ") obs[" << k / w << "][" << k % w
                      << "] = " << got << ", raw env padded: " << want;
        return false;
      }
    }
    for (size_t k = 0; k < nm; ++k) {
      if (masks[b * nm + k] != want_masks[k]) {
        ADD_FAILURE() << "step " << step << " instance " << b << " ("
                      << inst[b]->name << ") mask[" << k / a_max << "]["
                      << k % a_max << "] = " << int{masks[b * nm + k]}
                      << ", raw env: " << int{want_masks[k]};
        return false;
      }
    }
    return true;
  };
  for (int b = 0; b < batch; ++b) {
    if (!check_rows(b, 0)) return 0;
  }
  Rng rng(99);
  int ends = 0;
  for (int step = 1; step <= steps; ++step) {
    for (int b = 0; b < batch; ++b) {
      const EnvSpec& spec = raw[b]->spec();
      for (int i = 0; i < n_max; ++i) {
        int32_t& a = actions[b * n_max + i];
        const uint8_t* m = masks.data() + b * nm + i * a_max;
        const uint64_t kind = rng.Below(10);
        if (kind == 0) {
          a = static_cast<int32_t>(rng.Below(spec.num_actions));
        } else if (kind == 1) {
          a = rng.Below(2) == 0 ? -1 : a_max + 3;  // out of range
        } else {
          int legal = 0;
          for (int k = 0; k < a_max; ++k) legal += m[k] != 0;
          uint64_t pick = rng.Below(legal);
          for (int k = 0; k < a_max; ++k) {
            if (m[k] != 0 && pick-- == 0) {
              a = k;
              break;
            }
          }
        }
      }
    }
    if (!persist && step % 7 == 0) {
      // The default config rewrites the whole batch: garbage must vanish.
      std::fill(obs.begin(), obs.end(), 7.f);
      std::fill(masks.begin(), masks.end(), uint8_t{9});
      std::fill(rewards.begin(), rewards.end(), 7.f);
    }
    vec->Step(actions, out);
    for (int b = 0; b < batch; ++b) {
      const EnvSpec& spec = raw[b]->spec();
      native_actions.resize(spec.num_agents);
      native_rewards.assign(spec.num_agents, 0.f);
      for (int i = 0; i < spec.num_agents; ++i) {
        const int32_t a = actions[b * n_max + i];
        native_actions[i] = a >= 0 && a < spec.num_actions ? a : 0;
      }
      StepResult r;
      raw[b]->Step(native_actions, absl::MakeSpan(native_rewards), &r);
      for (int i = 0; i < n_max; ++i) {
        const float want = i < spec.num_agents ? native_rewards[i] : 0.f;
        if (rewards[b * n_max + i] != want) {
          ADD_FAILURE() << "step " << step << " instance " << b
                        << " reward of agent " << i << " = "
                        << rewards[b * n_max + i] << ", raw env: " << want;
          return ends;
        }
      }
      if (team[b] != r.team_reward || term[b] != (r.terminated ? 1 : 0) ||
          trunc[b] != (r.truncated ? 1 : 0)) {
        ADD_FAILURE() << "step " << step << " instance " << b
                      << ": team reward / flags differ from the raw env ("
                      << team[b] << " " << int{term[b]} << int{trunc[b]}
                      << " vs " << r.team_reward << " " << r.terminated
                      << r.truncated << ")";
        return ends;
      }
      if (r.terminated || r.truncated) {
        ++ends;
        raw[b]->Reset();
      }
      if (!check_rows(b, step)) return ends;
    }
  }
  return ends;
}

// The per-family check: a padded layout over all of `tasks`, 12 instances
// mixing them, 1 and 3 threads, with and without buffers_persist, `steps`
// batch steps each; every combination must see at least 12 episode ends.
inline void ExpectFamilyVecEnvMatchesRawEnvs(const std::vector<Task>& tasks,
                                             int steps) {
  std::vector<const Task*> family;
  for (const Task& t : tasks) family.push_back(&t);
  auto layout = FamilyLayout::Create(family, true);
  ASSERT_TRUE(layout.ok()) << layout.status();
  std::vector<const Task*> inst;
  for (int b = 0; b < 12; ++b) inst.push_back(family[(b * 7) % family.size()]);
  for (int threads : {1, 3}) {
    for (bool persist : {false, true}) {
      const int ends =
          ExpectVecEnvMatchesRawEnvs(*layout, inst, threads, persist, steps);
      EXPECT_GE(ends, 12) << threads << " threads, persist " << persist;
      if (::testing::Test::HasFailure()) return;
    }
  }
}

}  // namespace mtmarl::envs::vec_env_test

#endif  // MTMARL_ENVS_CORE_VEC_ENV_TEST_UTIL_H_
