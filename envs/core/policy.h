// File: envs/core/policy.h
//
// Scripted policies: the per-env experts (docs/envs.md, 'Expert returns') and
// the behaviour family with a quality knob used to make mixed-quality datasets.
//
// A Policy may keep per-episode state (e.g. RWARE's plans): call Reset() at
// every episode start. Act() reads the env's state (experts downcast to their
// concrete env type) and draws randomness only from the given Rng, so it is
// deterministic given the seed. Not thread-safe; one Policy per env instance.
#ifndef MTMARL_ENVS_CORE_POLICY_H_
#define MTMARL_ENVS_CORE_POLICY_H_

#include <cstdint>
#include <memory>
#include <vector>

#include "absl/types/span.h"
#include "common/rng.h"
#include "envs/core/env.h"

namespace mtmarl::envs {

class Policy {
 public:
  virtual ~Policy() = default;
  // Called at every episode start, after env.Reset().
  virtual void Reset(const Env& env) {}
  // Writes one action per agent (legal under env.WriteActionMasks).
  virtual void Act(const Env& env, Rng& rng, absl::Span<int32_t> actions) = 0;
};

// Uniform among each agent's legal actions (one rng.Below per agent, in agent
// order).
std::unique_ptr<Policy> MakeRandomPolicy();

// Behaviour policy of quality q in [0, 1]: each agent independently takes the
// expert's action with probability q, else a uniformly random legal action.
// q = 1 is the expert, q = 0 is MakeRandomPolicy() (draw for draw: the expert
// is then not consulted). For 0 < q < 1 the expert acts first, then each agent
// draws rng.Bernoulli(q) and, on failure, a random legal action. Reset() is
// forwarded to the expert.
std::unique_ptr<Policy> MakeQualityPolicy(std::unique_ptr<Policy> expert,
                                          double quality);

}  // namespace mtmarl::envs

#endif  // MTMARL_ENVS_CORE_POLICY_H_
