// File: envs/core/toy_env_for_test.h
//
// Test-only toy family "toy" for the core tests: N agents, A actions,
// episodes whose length is drawn from the env's Rng in [2, 6]. Observation
// blocks: "self" (1 x 2: step_count, agent index + 1), "others" (N-1 x 1:
// other agent's last action + 1, pad -1). Reward of agent i = last action of
// i; the episode terminates at the drawn length or truncates at time_limit.
#ifndef MTMARL_ENVS_CORE_TOY_ENV_FOR_TEST_H_
#define MTMARL_ENVS_CORE_TOY_ENV_FOR_TEST_H_

#include <memory>
#include <string>
#include <vector>

#include "common/rng.h"
#include "envs/core/env.h"
#include "envs/core/task.h"

namespace mtmarl::envs::toy {

class ToyEnv : public Env {
 public:
  ToyEnv(int n, int a, int time_limit) {
    spec_.family = "toy";
    spec_.num_agents = n;
    spec_.num_actions = a;
    spec_.time_limit = time_limit;
    spec_.obs_dim = 2 + (n - 1);
    spec_.blocks = {{"self", 1, 2, {0.f, 0.f}}, {"others", n - 1, 1, {-1.f}}};
    last_.assign(n, 0);
  }
  const EnvSpec& spec() const override { return spec_; }
  void Seed(uint64_t seed, uint64_t instance) override {
    rng_.Seed(seed, instance);
  }
  void Reset() override {
    step_ = 0;
    length_ = static_cast<int>(rng_.UniformInt(2, 6));
    std::fill(last_.begin(), last_.end(), 0);
    done_ = false;
    ++episode_;
  }
  void Step(absl::Span<const int32_t> actions, absl::Span<float> rewards,
            StepResult* result) override {
    if (done_) {
      std::fill(rewards.begin(), rewards.end(), 0.f);
      *result = last_result_;
      result->team_reward = 0.f;
      return;
    }
    float team = 0.f;
    for (int i = 0; i < spec_.num_agents; ++i) {
      last_[i] = actions[i];
      rewards[i] = static_cast<float>(actions[i]);
      team += rewards[i];
    }
    ++step_;
    result->team_reward = team;
    result->terminated = step_ >= length_;
    result->truncated = !result->terminated && step_ >= spec_.time_limit;
    done_ = result->terminated || result->truncated;
    last_result_ = *result;
  }
  void WriteObservations(absl::Span<float> out) const override {
    const int n = spec_.num_agents;
    for (int i = 0; i < n; ++i) {
      float* o = out.data() + i * spec_.obs_dim;
      o[0] = static_cast<float>(step_);
      o[1] = static_cast<float>(i + 1);
      int k = 2;
      for (int j = 0; j < n; ++j) {
        if (j != i) o[k++] = static_cast<float>(last_[j] + 1);
      }
    }
  }
  void WriteActionMasks(absl::Span<uint8_t> out) const override {
    for (int i = 0; i < spec_.num_agents; ++i) {
      for (int a = 0; a < spec_.num_actions; ++a) {
        // Action a is legal for agent i unless a == i + 1 (some illegal ones).
        out[i * spec_.num_actions + a] = (a != i + 1) ? 1 : 0;
      }
    }
  }
  int step_count() const override { return step_; }
  EpisodeInfo episode_info() const override {
    EpisodeInfo info;
    info.deliveries = episode_;
    return info;
  }
  nlohmann::json ToJson() const override { return {{"step", step_}}; }
  absl::Status FromJson(const nlohmann::json&) override {
    return absl::UnimplementedError("toy");
  }
  std::string Render() const override { return "toy\n"; }
  std::unique_ptr<Env> Clone() const override {
    return std::make_unique<ToyEnv>(*this);
  }

  int episode_length() const { return length_; }

 private:
  EnvSpec spec_;
  Rng rng_;
  int step_ = 0;
  int length_ = 0;
  int episode_ = 0;
  bool done_ = false;
  StepResult last_result_;
  std::vector<int> last_;
};

inline Task MakeToyTask(const std::string& scenario, int n, int a,
                        int time_limit = 100) {
  Task t;
  t.name = "toy/" + scenario;
  t.family = "toy";
  t.scenario = scenario;
  t.spec = ToyEnv(n, a, time_limit).spec();
  t.make_env = [n, a, time_limit](uint64_t seed,
                                  uint64_t instance) -> std::unique_ptr<Env> {
    auto env = std::make_unique<ToyEnv>(n, a, time_limit);
    env->Seed(seed, instance);
    env->Reset();
    return env;
  };
  return t;
}

}  // namespace mtmarl::envs::toy

#endif  // MTMARL_ENVS_CORE_TOY_ENV_FOR_TEST_H_
