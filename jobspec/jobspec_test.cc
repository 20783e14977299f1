// The job vocabulary: one parser for sweep cells, worker payloads and
// mttrain files; errors name the key; ablations set their fields.
#include <string>

#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "jobspec/key_error.h"
#include "jobspec/legacy_keys.h"
#include "jobspec/sweep_keys.h"
#include "jobspec/train_config.h"
#include "jobspec/yaml_json.h"

namespace mtmarl {
namespace {

using json = nlohmann::json;
using ::testing::HasSubstr;

json Cell(const std::string& yaml) {
  auto j = jobspec::YamlTextToJson(yaml);
  EXPECT_TRUE(j.ok()) << j.status();
  return j.ok() ? *j : json();
}

TEST(JobSpec, SweepCellParsesWithTheSweepFileNames) {
  ASSERT_OK_AND_ASSIGN(
      train::TrainJobConfig c,
      train::TrainJobConfigFromJson(
          Cell("env: rware\ntrain_tasks: [a, b]\nalgorithm: cql\nseed: 3\n"
               "model: {embed_dim: 64, heads: 2, blocks: 2}\n"
               "train: {updates: 7, lr: 0.0003, value_temp: 5, cql_alpha: 2}\n"
               "dataset: {rollouts: 10, quality: low}\n"
               "test_tasks: [c]\ncollect: {seed: 0}\nkind: train\n"),
          /*for_submit=*/true));
  EXPECT_EQ(c.env, "rware");
  EXPECT_EQ(c.algorithm.kind, algos::AlgorithmKind::kCql);
  EXPECT_EQ(c.train.seed, 3u);
  EXPECT_EQ(c.model.embed_dim, 64);
  EXPECT_EQ(c.model.heads, 2);
  EXPECT_EQ(c.model.blocks, 2);
  EXPECT_EQ(c.train.updates, 7);
  EXPECT_DOUBLE_EQ(c.train.lr, 3e-4);
  EXPECT_DOUBLE_EQ(c.algorithm.value_temp, 5);
  EXPECT_DOUBLE_EQ(c.algorithm.cql_alpha, 2);
  EXPECT_EQ(c.quality, "low");
}

TEST(JobSpec, DefaultsAreThePapers) {
  ASSERT_OK_AND_ASSIGN(
      train::TrainJobConfig c,
      train::TrainJobConfigFromJson(Cell("env: lbf\n"), /*for_submit=*/true));
  EXPECT_EQ(c.model.embed_dim, 512);
  EXPECT_EQ(c.model.heads, 4);
  EXPECT_EQ(c.train.updates, 60000);
  EXPECT_EQ(c.train.batch_size, 480);
  EXPECT_EQ(c.task_sampling, "balanced");
  EXPECT_TRUE(c.mask_padding);
  EXPECT_EQ(c.model.q_head, model::QHeadKind::kHlGauss);
}

TEST(JobSpec, BadShapeNamesTheKey) {
  absl::Status s =
      train::TrainJobConfigFromJson(
          Cell("env: lbf\nmodel: {embed_dim: 30, heads: 4}\n"), true)
          .status();
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(jobspec::KeyErrorPath(s), "model.embed_dim");
  EXPECT_THAT(s.message(), HasSubstr("divisible by heads^2"));
}

TEST(JobSpec, UnknownAndMistypedKeysNameTheirPath) {
  absl::Status typo = train::TrainJobConfigFromJson(
                          Cell("env: lbf\ntrain: {update: 5}\n"), true)
                          .status();
  EXPECT_EQ(jobspec::KeyErrorPath(typo), "train.update");
  absl::Status type =
      train::TrainJobConfigFromJson(Cell("env: lbf\ntrain: {lr: fast}\n"), true)
          .status();
  EXPECT_EQ(jobspec::KeyErrorPath(type), "train.lr");
  absl::Status algo =
      train::TrainJobConfigFromJson(Cell("env: lbf\nalgorithm: ppo\n"), true)
          .status();
  EXPECT_EQ(jobspec::KeyErrorPath(algo), "algorithm");
  absl::Status tau =
      train::TrainJobConfigFromJson(Cell("env: lbf\ntrain: {tau: 0}\n"), true)
          .status();
  EXPECT_EQ(jobspec::KeyErrorPath(tau), "train.tau");
  absl::Status no_out =
      train::TrainJobConfigFromJson(Cell("env: lbf\n")).status();
  EXPECT_EQ(jobspec::KeyErrorPath(no_out), "out_dir");
}

TEST(JobSpec, AblationsSetTheirFields) {
  ASSERT_OK_AND_ASSIGN(
      train::TrainJobConfig c,
      train::TrainJobConfigFromJson(
          Cell("env: lbf\nablations: {hl_gauss: false, shuffle_agents: false, "
               "balanced_batching: false, agent_id: true, "
               "obs_standardisation: true, zero_token_after_pad: true}\n"),
          true));
  EXPECT_EQ(c.model.q_head, model::QHeadKind::kScalar);
  EXPECT_EQ(c.algorithm.permutation, algos::PermutationMode::kNone);
  EXPECT_FALSE(c.mask_padding);
  EXPECT_EQ(c.task_sampling, "one_task");
  EXPECT_TRUE(c.with_agent_id);
  EXPECT_TRUE(c.standardise_obs);
  EXPECT_TRUE(c.model.zero_token_after_pad);

  ASSERT_OK_AND_ASSIGN(
      train::TrainJobConfig p,
      train::TrainJobConfigFromJson(
          Cell("env: lbf\nablations: {task_sampling: proportional}\n"), true));
  EXPECT_EQ(p.task_sampling, "proportional");
  // task_sampling wins over balanced_batching (a sweep cell always holds
  // the latter's default).
  ASSERT_OK_AND_ASSIGN(
      train::TrainJobConfig wins,
      train::TrainJobConfigFromJson(
          Cell("env: lbf\nablations: {balanced_batching: true, "
               "task_sampling: one_task}\n"),
          true));
  EXPECT_EQ(wins.task_sampling, "one_task");
  absl::Status bad =
      train::TrainJobConfigFromJson(
          Cell("env: lbf\nablations: {task_sampling: sometimes}\n"), true)
          .status();
  EXPECT_EQ(jobspec::KeyErrorPath(bad), "ablations.task_sampling");
}

TEST(JobSpec, ToJsonRoundTrips) {
  ASSERT_OK_AND_ASSIGN(
      train::TrainJobConfig c,
      train::TrainJobConfigFromJson(Cell(
          "env: smax\ntrain_tasks: [3m]\nalgorithm: bc\nseed: 2\nout_dir: /x\n"
          "model: {embed_dim: 32, heads: 2}\ntrain: {updates: 9, gamma: 0.9}\n"
          "ablations: {shuffle_agents: false, task_sampling: proportional, "
          "agent_id: true}\ndataset: {quality: high, max_rollouts: 4}\n")));
  ASSERT_OK_AND_ASSIGN(
      train::TrainJobConfig back,
      train::TrainJobConfigFromJson(train::TrainJobConfigToJson(c)));
  EXPECT_EQ(train::TrainJobConfigToJson(back), train::TrainJobConfigToJson(c));
  EXPECT_FALSE(back.mask_padding);
  EXPECT_EQ(back.algorithm.permutation, algos::PermutationMode::kNone);
  EXPECT_EQ(back.task_sampling, "proportional");
  EXPECT_TRUE(back.with_agent_id);
  EXPECT_EQ(back.max_rollouts, 4);
  EXPECT_EQ(back.algorithm.kind, algos::AlgorithmKind::kBc);
  EXPECT_EQ(back.train.seed, 2u);
}

// The sweep table and the parser agree: every key a sweep file may write in
// a training section, at its default (or a valid value), parses.
TEST(JobSpec, EverySweepKeyIsAJobKey) {
  for (const char* section : {"model", "train", "ablations"}) {
    const auto& keys = jobspec::JobSweepKeys(section);
    ASSERT_FALSE(keys.empty()) << section;
    for (const jobspec::KeySpec& k : keys) {
      json value = k.default_value;
      if (value.is_null()) {
        value = k.type == jobspec::ValueType::kBool ? json(true)
                                                    : json(k.choices.at(0));
      }
      json cell = {{"env", "lbf"}, {section, {{k.key, value}}}};
      EXPECT_OK(train::TrainJobConfigFromJson(cell, true).status())
          << section << "." << k.key;
    }
  }
  EXPECT_TRUE(jobspec::JobSweepKeys("resources").empty());
}

// train.execution: "auto" by default and then absent from the JSON (payloads,
// job ids and checkpoints keep their bytes); a set value round-trips; packed
// contradicts zero_token_after_pad; other values are refused.
TEST(JobSpec, ExecutionKey) {
  ASSERT_OK_AND_ASSIGN(
      train::TrainJobConfig c,
      train::TrainJobConfigFromJson(json{{"env", "lbf"}}, true));
  EXPECT_EQ(c.train.execution, "auto");
  EXPECT_FALSE(train::TrainConfigToJson(c.train).contains("execution"));
  EXPECT_FALSE(train::TrainJobConfigToJson(c)["train"].contains("execution"));
  ASSERT_OK_AND_ASSIGN(
      train::TrainJobConfig p,
      train::TrainJobConfigFromJson(
          json{{"env", "lbf"}, {"train", {{"execution", "padded"}}}}, true));
  EXPECT_EQ(p.train.execution, "padded");
  ASSERT_OK_AND_ASSIGN(
      train::TrainJobConfig back,
      train::TrainJobConfigFromJson(train::TrainJobConfigToJson(p), true));
  EXPECT_EQ(back.train.execution, "padded");
  EXPECT_THAT(
      train::TrainJobConfigFromJson(
          json{{"env", "lbf"}, {"train", {{"execution", "dense"}}}}, true)
          .status()
          .message(),
      HasSubstr("train.execution"));
  EXPECT_THAT(train::TrainJobConfigFromJson(
                  json{{"env", "lbf"},
                       {"train", {{"execution", "packed"}}},
                       {"ablations", {{"zero_token_after_pad", true}}}},
                  true)
                  .status()
                  .message(),
              HasSubstr("zero_token_after_pad"));
  // auto with the ablation is accepted and runs padded.
  ASSERT_OK_AND_ASSIGN(
      train::TrainJobConfig z,
      train::TrainJobConfigFromJson(
          json{{"env", "lbf"}, {"ablations", {{"zero_token_after_pad", true}}}},
          true));
  EXPECT_FALSE(
      train::UsesPackedExecution(z.train, z.model.zero_token_after_pad));
}

TEST(JobSpec, OneScalarRule) {
  ASSERT_OK_AND_ASSIGN(
      json j, jobspec::YamlTextToJson("a: yes\nb: no\nc: inf\nd: '5'\ne: 5\n"
                                      "f: 2.5\ng: ~\nh: True\n"));
  EXPECT_EQ(j["a"], true);
  EXPECT_EQ(j["b"], false);
  EXPECT_EQ(j["c"], "inf");  // not a finite number: a numeric key rejects it
  EXPECT_EQ(j["d"], "5");    // quoted
  EXPECT_EQ(j["e"], 5);
  EXPECT_EQ(j["f"], 2.5);
  EXPECT_TRUE(j["g"].is_null());
  EXPECT_EQ(j["h"], true);
  EXPECT_EQ(jobspec::YamlTextToJson("a: [1,").status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(JobSpec, LegacyCheckpointKeysStillLoad) {
  const json old_model = {
      {"embed_dim", 64}, {"num_heads", 2}, {"num_blocks", 3}};
  EXPECT_FALSE(model::ModelConfigFromJson(old_model).ok());
  ASSERT_OK_AND_ASSIGN(
      model::ModelConfig m,
      model::ModelConfigFromJson(jobspec::UpgradeLegacyKeys(old_model)));
  EXPECT_EQ(m.heads, 2);
  EXPECT_EQ(m.blocks, 3);
  ASSERT_OK_AND_ASSIGN(train::TrainConfig t,
                       train::TrainConfigFromJson(jobspec::UpgradeLegacyKeys(
                           {{"num_updates", 11}, {"learning_rate", 0.5}})));
  EXPECT_EQ(t.updates, 11);
  EXPECT_DOUBLE_EQ(t.lr, 0.5);
  ASSERT_OK_AND_ASSIGN(
      algos::AlgoConfig a,
      algos::AlgoConfigFromJson(jobspec::UpgradeLegacyKeys(
          {{"algorithm", "oryx"}, {"value_temperature", 3.0}})));
  EXPECT_DOUBLE_EQ(a.value_temp, 3.0);
}

}  // namespace
}  // namespace mtmarl
