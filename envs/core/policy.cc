#include "envs/core/policy.h"

#include <algorithm>
#include <utility>
#include <vector>

namespace mtmarl::envs {
namespace {

// Picks a uniformly random legal action from one agent's mask row.
int32_t RandomLegal(const uint8_t* mask, int num_actions, Rng& rng) {
  int legal = 0;
  for (int a = 0; a < num_actions; ++a) legal += mask[a] != 0;
  if (legal == 0) return 0;  // cannot happen for a conforming env
  int k = static_cast<int>(rng.Below(static_cast<uint64_t>(legal)));
  for (int a = 0; a < num_actions; ++a) {
    if (mask[a] != 0 && k-- == 0) return a;
  }
  return 0;
}

class RandomPolicy : public Policy {
 public:
  void Act(const Env& env, Rng& rng, absl::Span<int32_t> actions) override {
    const EnvSpec& spec = env.spec();
    const size_t size = static_cast<size_t>(spec.num_agents) * spec.num_actions;
    if (mask_.size() != size) mask_.resize(size);  // only when the task changes
    env.WriteActionMasks(absl::MakeSpan(mask_));
    for (int i = 0; i < spec.num_agents; ++i) {
      actions[i] =
          RandomLegal(mask_.data() + static_cast<size_t>(i) * spec.num_actions,
                      spec.num_actions, rng);
    }
  }

 private:
  std::vector<uint8_t> mask_;
};

class QualityPolicy : public Policy {
 public:
  QualityPolicy(std::unique_ptr<Policy> expert, double quality)
      : expert_(std::move(expert)), quality_(std::clamp(quality, 0.0, 1.0)) {}

  void Reset(const Env& env) override {
    if (expert_ != nullptr) expert_->Reset(env);
  }

  void Act(const Env& env, Rng& rng, absl::Span<int32_t> actions) override {
    if (quality_ <= 0.0 || expert_ == nullptr) {
      random_.Act(env, rng, actions);
      return;
    }
    // The expert runs every step (it may keep plans) even when q < 1.
    expert_->Act(env, rng, actions);
    if (quality_ >= 1.0) return;
    const EnvSpec& spec = env.spec();
    const size_t size = static_cast<size_t>(spec.num_agents) * spec.num_actions;
    if (mask_.size() != size) mask_.resize(size);
    env.WriteActionMasks(absl::MakeSpan(mask_));
    for (int i = 0; i < spec.num_agents; ++i) {
      if (!rng.Bernoulli(quality_)) {
        actions[i] = RandomLegal(
            mask_.data() + static_cast<size_t>(i) * spec.num_actions,
            spec.num_actions, rng);
      }
    }
  }

 private:
  std::unique_ptr<Policy> expert_;
  double quality_;
  RandomPolicy random_;
  std::vector<uint8_t> mask_;
};

}  // namespace

std::unique_ptr<Policy> MakeRandomPolicy() {
  return std::make_unique<RandomPolicy>();
}

std::unique_ptr<Policy> MakeQualityPolicy(std::unique_ptr<Policy> expert,
                                          double quality) {
  return std::make_unique<QualityPolicy>(std::move(expert), quality);
}

}  // namespace mtmarl::envs
