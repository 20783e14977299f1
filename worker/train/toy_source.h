// File: worker/train/toy_source.h
//
// Synthetic BatchSources for tests and benchmarks (header-only, no LibTorch):
// a two-agent coordination game with one-step episodes. Observations are the
// one-hot agent id; the joint reward is 1 for (1, 1), 0.5 for (0, 0) and 0
// otherwise. The behaviour policy either acts uniformly at random
// (kRandom: offline RL must find (1, 1) through agent 1 conditioning on agent
// 0's action) or is an expert that copies agent 0's random action (kCopy:
// behaviour cloning must learn the dependency). Optionally pads every
// sequence with zero agents. Deterministic given the seed; resumable.
#ifndef MTMARL_WORKER_TRAIN_TOY_SOURCE_H_
#define MTMARL_WORKER_TRAIN_TOY_SOURCE_H_

#include <cmath>
#include <string>

#include "common/rng.h"
#include "worker/train/trainer.h"

namespace mtmarl::train {

class CoordinationToySource : public BatchSource {
 public:
  enum class Behaviour { kRandom, kCopy };
  CoordinationToySource(Behaviour behaviour, int batch_size, int seq_len,
                        uint64_t seed, int pad_agents = 0)
      : behaviour_(behaviour),
        b_(batch_size),
        t_(seq_len),
        pads_(pad_agents),
        rng_(seed, 42) {}

  static constexpr int kRealAgents = 2;
  static constexpr int kActions = 2;
  int num_agents() const { return kRealAgents + pads_; }
  int obs_width() const { return kRealAgents + pads_; }

  static float Reward(int a0, int a1) {
    if (a0 != a1) return 0.f;
    return a0 == 1 ? 1.f : 0.5f;
  }

  // After `nan_after` batches, observations become NaN (bad-input tests).
  void set_nan_after(int64_t n) { nan_after_ = n; }

  absl::Status Next(data::Batch* batch) override {
    const int n = num_agents(), o = obs_width();
    batch->Resize(b_, t_, n, o, kActions);
    std::fill(batch->obs.begin(), batch->obs.end(), 0.f);
    const bool poison = nan_after_ >= 0 && drawn_ >= nan_after_;
    for (int s = 0; s < b_; ++s) {
      batch->task_index[s] = 0;
      batch->num_valid_agents[s] = kRealAgents;
      for (int t = 0; t < t_; ++t) {
        const int a0 = static_cast<int>(rng_.Below(2));
        const int a1 = behaviour_ == Behaviour::kCopy
                           ? a0
                           : static_cast<int>(rng_.Below(2));
        const float r = Reward(a0, a1);
        batch->terminated[s * t_ + t] = 1;  // one-step episodes
        batch->truncated[s * t_ + t] = 0;
        for (int i = 0; i < n; ++i) {
          const size_t j = (static_cast<size_t>(s) * t_ + t) * n + i;
          const bool real = i < kRealAgents;
          batch->agent_mask[j] = real;
          batch->actions[j] = i == 0 ? a0 : (i == 1 ? a1 : 0);
          batch->rewards[j] = real ? r : 0.f;
          if (real) batch->obs[j * o + i] = poison ? NAN : 1.f;
          batch->legal[j * kActions + 0] = 1;
          batch->legal[j * kActions + 1] = real ? 1 : 0;
        }
      }
    }
    ++drawn_;
    return absl::OkStatus();
  }

  std::string SaveState() const override {
    return rng_.SerializeState() + "|" + std::to_string(drawn_);
  }
  absl::Status RestoreState(const std::string& state) override {
    const size_t bar = state.find('|');
    if (bar == std::string::npos)
      return absl::InvalidArgumentError("bad toy state");
    drawn_ = std::stoll(state.substr(bar + 1));
    return rng_.RestoreState(state.substr(0, bar));
  }

 private:
  Behaviour behaviour_;
  int b_, t_, pads_;
  Rng rng_;
  int64_t drawn_ = 0;
  int64_t nan_after_ = -1;
};

}  // namespace mtmarl::train

#endif  // MTMARL_WORKER_TRAIN_TOY_SOURCE_H_
