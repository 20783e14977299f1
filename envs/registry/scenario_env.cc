#include "envs/registry/scenario_env.h"

#include <algorithm>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "common/logging.h"
#include "common/status_macros.h"
#include "envs/core/json_util.h"
#include "envs/registry/registry.h"

#ifdef MTMARL_HAVE_LBF
#include "envs/lbf/lbf.h"
#endif
#ifdef MTMARL_HAVE_RWARE
#include "envs/rware/rware_env.h"
#endif
#ifdef MTMARL_HAVE_CONNECTOR
#include "envs/connector/connector_env.h"
#endif
#ifdef MTMARL_HAVE_SMAX
#include "envs/smax/smax_env.h"
#endif

namespace mtmarl::envs {

absl::StatusOr<std::unique_ptr<Env>> CreateEnvFromScenario(
    const nlohmann::json& scenario) {
  if (!scenario.is_object()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "scenario: expected object, got ", json_util::Describe(scenario)));
  }
  std::string family;
  RETURN_IF_ERROR(json_util::GetString(scenario, "", "family", &family));
#ifdef MTMARL_HAVE_LBF
  if (family == "lbf") {
    ASSIGN_OR_RETURN(std::unique_ptr<lbf::LbfEnv> env,
                     lbf::LbfEnv::CreateFromScenario(scenario));
    return std::unique_ptr<Env>(std::move(env));
  }
#endif
#ifdef MTMARL_HAVE_RWARE
  if (family == "rware") {
    ASSIGN_OR_RETURN(std::unique_ptr<RwareEnv> env,
                     RwareEnv::CreateFromJson(scenario));
    return std::unique_ptr<Env>(std::move(env));
  }
#endif
#ifdef MTMARL_HAVE_CONNECTOR
  if (family == "connector") {
    ASSIGN_OR_RETURN(std::unique_ptr<ConnectorEnv> env,
                     ConnectorEnv::CreateFromJson(scenario));
    return std::unique_ptr<Env>(std::move(env));
  }
#endif
#ifdef MTMARL_HAVE_SMAX
  if (family == "smax") {
    // SMAX's reader resizes its env to the scenario's config (absent: the
    // SmaxConfig defaults of the env it starts from).
    ASSIGN_OR_RETURN(std::unique_ptr<SmaxEnv> env,
                     SmaxEnv::Create(SmaxConfig()));
    RETURN_IF_ERROR(env->FromJson(scenario));
    return std::unique_ptr<Env>(std::move(env));
  }
#endif
  return absl::InvalidArgumentError(
      absl::StrCat("field 'family': unknown or unbuilt family '", family,
                   "' (known: ", absl::StrJoin(Families(), ", "), ")"));
}

void WriteUpstreamDiscounts(const Env& env, absl::Span<float> out) {
  std::fill(out.begin(), out.end(), 1.f);
#ifdef MTMARL_HAVE_LBF
  if (const auto* e = dynamic_cast<const lbf::LbfEnv*>(&env)) {
    if (e->done()) std::fill(out.begin(), out.end(), 0.f);
    return;
  }
#endif
#ifdef MTMARL_HAVE_RWARE
  if (const auto* e = dynamic_cast<const RwareEnv*>(&env)) {
    std::fill(out.begin(), out.end(), e->upstream_discount());
    return;
  }
#endif
#ifdef MTMARL_HAVE_CONNECTOR
  if (const auto* e = dynamic_cast<const ConnectorEnv*>(&env)) {
    e->WriteDiscounts(out);
    return;
  }
#endif
#ifdef MTMARL_HAVE_SMAX
  if (const auto* e = dynamic_cast<const SmaxEnv*>(&env)) {
    for (int i = 0; i < e->num_allies(); ++i)
      out[i] = (e->done() || !e->alive(i)) ? 0.f : 1.f;
    return;
  }
#endif
}

#ifdef MTMARL_HAVE_SMAX
namespace {
const SmaxEnv* AsSmax(const Env& env) {
  return dynamic_cast<const SmaxEnv*>(&env);
}
}  // namespace

int NumEnemies(const Env& env) {
  const SmaxEnv* e = AsSmax(env);
  return e == nullptr ? 0 : e->num_enemies();
}

int NumEnemyActions(const Env& env) {
  const SmaxEnv* e = AsSmax(env);
  return e == nullptr ? 0 : kSmaxNumMoveActions + e->num_allies();
}

int EnemyObservationDim(const Env& env) {
  const SmaxEnv* e = AsSmax(env);
  return e == nullptr
             ? 0
             : kSmaxUnitFeatures * (e->num_units() - 1) + kSmaxOwnFeatures;
}

void WriteEnemyObservations(const Env& env, absl::Span<float> out) {
  const SmaxEnv* e = AsSmax(env);
  if (e == nullptr) return;
  const int dim = EnemyObservationDim(env);
  for (int k = 0; k < e->num_enemies(); ++k) {
    e->WriteUnitObservation(e->num_allies() + k, out.subspan(k * dim, dim));
  }
}

void StepWithEnemyActions(Env& env, absl::Span<const int32_t> actions,
                          absl::Span<int32_t> enemy_actions,
                          absl::Span<float> rewards, StepResult* result) {
  auto* e = dynamic_cast<SmaxEnv*>(&env);
  MT_CHECK(e != nullptr);
  const int m = e->num_enemies();
  MT_CHECK(static_cast<int>(enemy_actions.size()) == m);
  if (!e->done() && std::count(enemy_actions.begin(), enemy_actions.end(),
                               kHeuristicEnemyAction) > 0) {
    std::vector<int32_t> heuristic(m);
    e->ComputeHeuristicEnemyActions(absl::MakeSpan(heuristic));
    for (int k = 0; k < m; ++k) {
      if (enemy_actions[k] == kHeuristicEnemyAction)
        enemy_actions[k] = heuristic[k];
    }
  }
  e->StepWithEnemyActions(actions, enemy_actions, rewards, result);
}
#else
int NumEnemies(const Env&) { return 0; }
int NumEnemyActions(const Env&) { return 0; }
int EnemyObservationDim(const Env&) { return 0; }
void WriteEnemyObservations(const Env&, absl::Span<float>) {}
void StepWithEnemyActions(Env&, absl::Span<const int32_t>, absl::Span<int32_t>,
                          absl::Span<float>, StepResult*) {
  MT_CHECK(false) << "no env family with an enemy side is built";
}
#endif

}  // namespace mtmarl::envs
