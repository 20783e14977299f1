// Integration test: runs the real mtenv binary ($MTMARL_BINARY_DIR/bin/mtenv).
#include <sys/wait.h>

#include <algorithm>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/str_split.h"
#include "common/file_util.h"
#include "envs/registry/registry.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "nlohmann/json.hpp"

namespace mtmarl::envs {
namespace {

using nlohmann::json;
using ::testing::HasSubstr;

struct CmdRun {
  int code = -1;
  std::string out, err;
};

class MtenvTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const char* bin = std::getenv("MTMARL_BINARY_DIR");
    ASSERT_NE(bin, nullptr) << "MTMARL_BINARY_DIR not set (run through ctest)";
    binary_ = std::string(bin) + "/bin/mtenv";
    auto dir = MakeTempDir("mtenv_cli_test");
    ASSERT_TRUE(dir.ok()) << dir.status();
    dir_ = *dir;
  }
  void TearDown() override {
    if (!dir_.empty()) (void)RemoveAll(dir_);
  }

  CmdRun Mtenv(const std::string& args) {
    const std::string out = dir_ + "/out.txt", err = dir_ + "/err.txt";
    const std::string cmd = binary_ + " " + args + " >" + out + " 2>" + err;
    const int status = std::system(cmd.c_str());
    CmdRun r;
    r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    r.out = ReadFile(out).value_or("");
    r.err = ReadFile(err).value_or("");
    return r;
  }

  std::string Write(const std::string& name, const std::string& text) {
    const std::string path = dir_ + "/" + name;
    std::ofstream(path) << text;
    return path;
  }

  std::string binary_, dir_;
};

TEST_F(MtenvTest, ListShowsEveryTask) {
  CmdRun r = Mtenv("list");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("lbf/8x8-2p-2f"));
  EXPECT_THAT(r.out, HasSubstr(std::to_string(AllTasks().size()) + " tasks"));
  CmdRun j = Mtenv("list --env lbf --split test --format json");
  ASSERT_EQ(j.code, 0) << j.err;
  json tasks = json::parse(j.out);
  ASSERT_EQ(tasks.size(), 4u);
  for (const json& t : tasks) {
    EXPECT_EQ(t["family"], "lbf");
    EXPECT_EQ(t["split"], "test");
  }
  CmdRun bad = Mtenv("list --env nosuch");
  EXPECT_EQ(bad.code, 2);
  EXPECT_THAT(bad.err, HasSubstr("unknown family"));
}

TEST_F(MtenvTest, DescribeAndReset) {
  CmdRun d = Mtenv("describe lbf/10x10-3p-3f");
  ASSERT_EQ(d.code, 0) << d.err;
  json desc = json::parse(d.out);
  EXPECT_EQ(desc["spec"]["obs_dim"], 18);
  EXPECT_EQ(desc["config"]["grid_size"], 10);
  CmdRun a = Mtenv("reset lbf/10x10-3p-3f --seed 7");
  CmdRun b = Mtenv("reset lbf/10x10-3p-3f --seed 7");
  CmdRun c = Mtenv("reset lbf/10x10-3p-3f --seed 8");
  ASSERT_EQ(a.code, 0) << a.err;
  EXPECT_EQ(a.out, b.out);
  EXPECT_NE(a.out, c.out);
  json s = json::parse(a.out);
  EXPECT_EQ(s["family"], "lbf");
  EXPECT_EQ(s["task"], "lbf/10x10-3p-3f");
  EXPECT_EQ(s["state"]["agents"].size(), 3u);
}

TEST_F(MtenvTest, StepPrintsOneLinePerStep) {
  const json scenario = {
      {"family", "lbf"},
      {"config", {{"grid_size", 5}}},
      {"state",
       {{"agents",
         {{{"row", 1}, {"col", 2}, {"level", 1}},
          {{"row", 2}, {"col", 1}, {"level", 1}}}},
        {"foods", {{{"row", 2}, {"col", 2}, {"level", 2}}}}}}};
  const std::string path = Write("s.json", scenario.dump());
  CmdRun r = Mtenv("step " + path + " --actions \"0,0;5,5\"");
  ASSERT_EQ(r.code, 0) << r.err;
  std::vector<std::string> lines =
      absl::StrSplit(r.out, '\n', absl::SkipEmpty());
  ASSERT_EQ(lines.size(), 2u);
  json first = json::parse(lines[0]), second = json::parse(lines[1]);
  for (const char* key : {"scenario", "observations", "masks", "rewards",
                          "team_reward", "terminated", "truncated"}) {
    EXPECT_TRUE(first.contains(key)) << key;
  }
  EXPECT_EQ(first["terminated"], false);
  EXPECT_EQ(second["terminated"], true);
  EXPECT_FLOAT_EQ(second["team_reward"].get<float>(), 1.f);
  EXPECT_EQ(second["scenario"]["state"]["foods"][0]["eaten"], true);
  EXPECT_EQ(first["observations"].size(), 2u);
  EXPECT_EQ(first["observations"][0].size(), 9u);
}

TEST_F(MtenvTest, BadInputFailsWithOneLineAndExit2) {
  const json scenario = {
      {"family", "lbf"},
      {"config", {{"grid_size", 5}}},
      {"state",
       {{"agents",
         {{{"row", 0}, {"col", 0}, {"level", 1}},
          {{"row", 4}, {"col", 4}, {"level", 1}}}},
        {"foods", {{{"row", 2}, {"col", 2}, {"level", 2}}}}}}};
  const std::string path = Write("s.json", scenario.dump());
  // Illegal action: UP from row 0; nothing is printed on stdout.
  CmdRun illegal = Mtenv("step " + path + " --actions \"0,0;1,0\"");
  EXPECT_EQ(illegal.code, 2);
  EXPECT_EQ(illegal.out, "");
  EXPECT_THAT(
      illegal.err,
      HasSubstr("step 2: action 1 of agent 0 is illegal (mask 1,0,1,0,1,0"));
  EXPECT_EQ(std::count(illegal.err.begin(), illegal.err.end(), '\n'), 1);
  CmdRun count = Mtenv("step " + path + " --actions \"0\"");
  EXPECT_EQ(count.code, 2);
  EXPECT_THAT(count.err, HasSubstr("2 agents"));
  CmdRun unknown = Mtenv("describe lbf/8x8-2p-3f");
  EXPECT_EQ(unknown.code, 2);
  EXPECT_THAT(unknown.err, HasSubstr("did you mean lbf/8x8-2p-2f"));
  CmdRun malformed =
      Mtenv("step " + Write("bad.json", "{\"family\": ") + " --actions 0,0");
  EXPECT_EQ(malformed.code, 2);
  EXPECT_THAT(malformed.err, HasSubstr("malformed JSON"));
  json with_field = scenario;
  with_field["state"]["agents"][0]["lvl"] = 3;
  CmdRun field =
      Mtenv("step " + Write("f.json", with_field.dump()) + " --actions 0,0");
  EXPECT_EQ(field.code, 2);
  EXPECT_THAT(field.err, HasSubstr("unknown field 'state.agents[0].lvl'"));
  json out_of_range = scenario;
  out_of_range["state"]["agents"][1]["row"] = 9;
  CmdRun range = Mtenv("render " + Write("r.json", out_of_range.dump()));
  EXPECT_EQ(range.code, 2);
  EXPECT_THAT(
      range.err,
      HasSubstr(
          "field 'state.agents[1].row': expected integer in [0, 4], got 9"));
  CmdRun missing = Mtenv("step " + dir_ + "/nope.json --actions 0,0");
  EXPECT_EQ(missing.code, 2);
  CmdRun flags = Mtenv("reset lbf/8x8-2p-2f");  // --seed is required
  EXPECT_EQ(flags.code, 2);
  CmdRun policy = Mtenv("rollout lbf/8x8-2p-2f --policy quality=2");
  EXPECT_EQ(policy.code, 2);
  EXPECT_THAT(policy.err, HasSubstr("quality=Q"));
}

// Issue 20: any valid config (a custom RWARE layout), the step-0 line,
// discounts and step types, --unmasked, SMAX's enemy side. The doc examples
// (scenario_docs_test) show the outputs; these pin the flags' edges.
TEST_F(MtenvTest, StepZeroDiscountsAndStepTypes) {
  CmdRun task0 = Mtenv("reset lbf/8x8-2p-2f --seed 3 --step0");
  ASSERT_EQ(task0.code, 0) << task0.err;
  json first = json::parse(task0.out);
  EXPECT_EQ(first["step_type"], "first");
  EXPECT_EQ(first["step"], 0);
  EXPECT_EQ(first["observations"].size(), 2u);
  EXPECT_EQ(first["masks"][0].size(), 6u);
  EXPECT_EQ(first["discounts"], json({1.0, 1.0}));
  CmdRun plain = Mtenv("reset lbf/8x8-2p-2f --seed 3");
  CmdRun again = Mtenv("reset " + Write("r.json", plain.out));
  ASSERT_EQ(again.code, 0) << again.err;
  EXPECT_EQ(json::parse(again.out), first) << "scenario and task step 0 agree";
  // A custom RWARE layout (no registered task has it) runs to its time
  // limit: truncated, LAST, discount 0 (Jumanji reports a termination).
  const json rware = {
      {"family", "rware"},
      {"config",
       {{"shelf_rows", 1},
        {"shelf_columns", 3},
        {"column_height", 2},
        {"num_agents", 2},
        {"request_queue_size", 4},
        {"time_limit", 2}}},
      {"state",
       {{"step_count", 0},
        {"agents",
         {{{"pos", {3, 4}}, {"dir", 2}}, {{"pos", {0, 0}}, {"dir", 1}}}},
        {"request_queue", {1, 2, 6, 7}}}}};
  CmdRun r = Mtenv("step " + Write("rw.json", rware.dump()) +
                   " --actions \"0,0;0,0\"");
  ASSERT_EQ(r.code, 0) << r.err;
  std::vector<std::string> lines =
      absl::StrSplit(r.out, '\n', absl::SkipEmpty());
  ASSERT_EQ(lines.size(), 2u);
  json mid = json::parse(lines[0]), last = json::parse(lines[1]);
  EXPECT_EQ(mid["step_type"], "mid");
  EXPECT_EQ(mid["discounts"], json({1.0, 1.0}));
  EXPECT_EQ(last["step_type"], "last");
  EXPECT_EQ(last["truncated"], true);
  EXPECT_EQ(last["discounts"], json({0.0, 0.0}));
  EXPECT_EQ(mid["observations"][0].size(), 66u);
  CmdRun no_seed = Mtenv("reset lbf/8x8-2p-2f --step0");
  EXPECT_EQ(no_seed.code, 2);
  EXPECT_THAT(no_seed.err, HasSubstr("--seed is required"));
}

TEST_F(MtenvTest, UnmaskedAndEnemyActionFlags) {
  const json lbf = {{"family", "lbf"},
                    {"config", {{"grid_size", 5}}},
                    {"state",
                     {{"agents",
                       {{{"row", 0}, {"col", 0}, {"level", 1}},
                        {{"row", 4}, {"col", 4}, {"level", 1}}}},
                      {"foods", {{{"row", 2}, {"col", 2}, {"level", 2}}}}}}};
  const std::string path = Write("l.json", lbf.dump());
  // UP from row 0 is masked; unmasked it leaves the agent in place.
  CmdRun up = Mtenv("step " + path + " --actions \"1,0\" --unmasked");
  ASSERT_EQ(up.code, 0) << up.err;
  json line = json::parse(up.out);
  EXPECT_EQ(line["scenario"]["state"]["agents"][0]["row"], 0);
  EXPECT_EQ(line["scenario"]["state"]["agents"][0]["col"], 0);
  CmdRun range = Mtenv("step " + path + " --actions \"6,0\" --unmasked");
  EXPECT_EQ(range.code, 2);
  EXPECT_THAT(range.err, HasSubstr("out of range [0, 5]"));
  CmdRun not_smax =
      Mtenv("step " + path + " --actions \"0,0\" --enemy-actions \"1\"");
  EXPECT_EQ(not_smax.code, 2);
  EXPECT_THAT(not_smax.err, HasSubstr("only SMAX scenarios have enemies"));
  const json smax = {{"family", "smax"},
                     {"task", "smax/3m"},
                     {"config", {{"num_allies", 1}, {"num_enemies", 2}}},
                     {"state",
                      {{"units",
                        {{{"pos", {10.0, 16.0}}, {"health", 45}},
                         {{"pos", {13.0, 16.0}}, {"health", 45}},
                         {{"pos", {20.0, 16.0}}, {"health", 45}}}}}}};
  const std::string s = Write("s.json", smax.dump());
  // "task" is accepted (informative) and must be a registered SMAX task.
  CmdRun with_task = Mtenv("step " + s + " --actions 4");
  EXPECT_EQ(with_task.code, 0) << with_task.err;
  // Enemy 0 attacks the only ally (5 + 0 = ally N-1-0, in range at 3);
  // enemy 1 is left to the heuristic ('h').
  CmdRun e = Mtenv("step " + s + " --actions 4 --enemy-actions \"5,h\"");
  ASSERT_EQ(e.code, 0) << e.err;
  json el = json::parse(e.out);
  ASSERT_EQ(el["enemy_actions"].size(), 2u);
  EXPECT_EQ(el["enemy_actions"][0], 5);
  EXPECT_LT(el["scenario"]["state"]["units"][0]["health"].get<double>(), 45.0);
  EXPECT_EQ(el["enemy_observations"].size(), 2u);
  EXPECT_EQ(el["enemy_observations"][0].size(), 13u * 2 + 10);
  CmdRun stop = Mtenv("step " + s + " --actions 4 --enemy-actions \"4,4\"");
  ASSERT_EQ(stop.code, 0) << stop.err;
  EXPECT_EQ(json::parse(stop.out)["scenario"]["state"]["units"][0]["health"],
            45.0);
  CmdRun bad = Mtenv("step " + s + " --actions 4 --enemy-actions \"7,h\"");
  EXPECT_EQ(bad.code, 2);
  EXPECT_THAT(bad.err, HasSubstr("action 7 of enemy 0 is out of range [0, 5]"));
  CmdRun count = Mtenv("step " + s + " --actions \"4;4\" --enemy-actions 4,4");
  EXPECT_EQ(count.code, 2);
  EXPECT_THAT(count.err, HasSubstr("1 steps given, --actions has 2"));
}

TEST_F(MtenvTest, RenderRolloutAndExpertTable) {
  CmdRun reset = Mtenv("reset lbf/8x8-2p-2f --seed 3");
  ASSERT_EQ(reset.code, 0);
  CmdRun ascii = Mtenv("render " + Write("s.json", reset.out));
  ASSERT_EQ(ascii.code, 0) << ascii.err;
  EXPECT_THAT(ascii.out, HasSubstr("LBF 8x8 step 0/100"));
  const std::string gif = dir_ + "/ep.gif";
  CmdRun anim =
      Mtenv("render lbf/8x8-2p-2f --policy expert --seed 3 --gif " + gif);
  ASSERT_EQ(anim.code, 0) << anim.err;
  std::string bytes = ReadFile(gif).value_or("");
  ASSERT_GT(bytes.size(), 100u);
  EXPECT_EQ(bytes.substr(0, 6), "GIF89a");
  CmdRun roll = Mtenv(
      "rollout lbf/8x8-2p-2f --policy random --episodes 6 --seed 1 --format "
      "json");
  ASSERT_EQ(roll.code, 0) << roll.err;
  json r = json::parse(roll.out);
  EXPECT_EQ(r["episodes"], 6);
  EXPECT_LE(r["return"]["max"].get<double>(), 1.0 + 1e-6);
  CmdRun roll2 = Mtenv(
      "rollout lbf/8x8-2p-2f --policy random --episodes 6 --seed 1 --format "
      "json "
      "--threads 2");
  EXPECT_EQ(roll2.out, roll.out) << "results must not depend on --threads";
  CmdRun table = Mtenv("expert-table --episodes 3 --env lbf");
  ASSERT_EQ(table.code, 0) << table.err;
  EXPECT_THAT(table.out, HasSubstr("| lbf/17x17-8p-10f | test | 8 | "));
  EXPECT_THAT(table.out, HasSubstr("| 0.95–1.0 |"));  // the rough target
  // Header (1 line + blank), table header (2), 9 rows.
  EXPECT_EQ(std::count(table.out.begin(), table.out.end(), '\n'), 4 + 9);
  CmdRun smax = Mtenv("expert-table --episodes 2 --env smax --threads 2");
  ASSERT_EQ(smax.code, 0) << smax.err;
  EXPECT_THAT(smax.out, HasSubstr("| smax/3m | train | 3 | "));
  EXPECT_THAT(smax.out, HasSubstr("win "));
  CmdRun bad = Mtenv("expert-table --episodes 2 --env nope");
  EXPECT_EQ(bad.code, 2);
  EXPECT_THAT(bad.err, HasSubstr("expected one of lbf"));
}

}  // namespace
}  // namespace mtmarl::envs
