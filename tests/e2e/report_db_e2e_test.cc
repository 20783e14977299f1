// `mtctl report` from a synthetic coordinator database: a real SQLite index is
// filled through the coordinator's own Store (a small LBF task-diversity
// sweep, every job driven through claim → report with synthetic eval values
// from a known formula), then a real mtcoord serves it over 127.0.0.1 and the
// real mtctl writes the report. The test recomputes every expected number by
// hand from the formula and checks table.md, summary.json and the figures.
// Label integration (a few seconds).
#include <cmath>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "absl/strings/str_format.h"
#include "common/file_util.h"
#include "common/sha256.h"
#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/store/store.h"
#include "server/sweep/sweep.h"
#include "tests/e2e/e2e_util.h"

namespace mtmarl::e2e {
namespace {

using ::testing::HasSubstr;
using json = nlohmann::json;

constexpr char kSweep[] = R"(name: report-db
env: lbf
algorithms: [oryx, bc]
seeds: [0, 1, 2]
train_tasks:
  pool: [8x8-2p-2f, 10x10-3p-3f]
  counts: [1, 2]
test_tasks: [12x12-4p-5f, 14x14-3p-3f]
dataset: {rollouts: 2}
eval: {episodes: 320, on: [train, test]}
)";

// The synthetic normalised return of one (algorithm, seed, number of training
// tasks, split, index of the task within its split).
double Synthetic(const std::string& algo, int seed, int n_train,
                 const std::string& split, int index) {
  const double base = algo == "oryx" ? 0.40 : 0.30;
  const double split_term = split == "test" ? -0.05 * index : 0.01 * index;
  return base + 0.1 * n_train + 0.02 * seed + split_term;
}

// Mean and standard error (ddof 1) of per-seed values.
std::pair<double, double> MeanStderr(const std::vector<double>& v) {
  double mean = 0;
  for (double x : v) mean += x;
  mean /= v.size();
  double ss = 0;
  for (double x : v) ss += (x - mean) * (x - mean);
  const double sd = std::sqrt(ss / (v.size() - 1));
  return {mean, sd / std::sqrt(static_cast<double>(v.size()))};
}

class ReportDbE2eTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = MakeIsolatedHome("e2e-report-db");
    ASSERT_FALSE(root_.empty());
    data_ = root_ + "/data";
  }
  void TearDown() override {
    Ctl(data_, {"down", "--grace", "10"});
    (void)RemoveAll(root_);
  }

  // Fills D/coord/index.db (where `mtctl up` points mtcoord) through the
  // Store: every job of kSweep claimed and reported SUCCEEDED; eval jobs
  // report Synthetic() values. Returns the number of eval jobs.
  int FillDatabase() {
    EXPECT_OK(MakeDirs(data_ + "/coord"));
    store::StoreConfig config;
    config.db_path = data_ + "/coord/index.db";
    auto opened = store::Store::Open(config);
    EXPECT_TRUE(opened.ok()) << opened.status();
    if (!opened.ok()) return 0;
    store::Store& store = **opened;
    auto catalog = sweep::RegistryTaskCatalog();
    EXPECT_TRUE(catalog.ok()) << catalog.status();
    auto expanded =
        sweep::ParseAndExpandSweep(kSweep, "report-db.yaml", **catalog);
    EXPECT_TRUE(expanded.ok()) << expanded.status();
    if (!expanded.ok()) return 0;
    EXPECT_TRUE(store.Submit(*expanded, kSweep, "", false, 10).ok());

    v1::WorkerInfo worker;
    worker.set_worker_id("synthetic");
    worker.add_queues("gpu");
    worker.add_queues("cpu");
    int evals = 0;
    for (int guard = 0; guard < 1000; ++guard) {
      auto claimed = store.Claim(worker);
      EXPECT_TRUE(claimed.ok()) << claimed.status();
      if (!claimed.ok() || !claimed->has_value()) break;
      const v1::Assignment& a = **claimed;
      v1::ReportResultRequest report;
      *report.mutable_lease() = a.lease();
      report.set_outcome(v1::ReportResultRequest::SUCCEEDED);
      if (a.kind() == v1::COLLECT || a.kind() == v1::TRAIN) {
        const std::string content = "synthetic " + a.lease().job_id();
        const std::string digest = ArtifactDigest(content);
        EXPECT_OK(store.RecordArtifact(
            digest, content.size(),
            a.kind() == v1::COLLECT ? "dataset" : "checkpoint",
            a.lease().job_id()));
        auto* out = report.add_outputs();
        out->set_name(a.kind() == v1::COLLECT ? "dataset" : "checkpoint");
        out->set_digest(digest);
      } else {
        ++evals;
        const json payload = json::parse(a.payload_json());
        const std::string algo = payload["algorithm"];
        const int seed = payload["seed"];
        const int n_train = static_cast<int>(payload["train_tasks"].size());
        std::map<std::string, int> index_in_split;
        for (const auto& t : payload["tasks"]) {
          const std::string split = t["split"];
          const int index = index_in_split[split]++;
          const double value = Synthetic(algo, seed, n_train, split, index);
          for (const auto& [metric, v] :
               std::vector<std::pair<std::string, double>>{
                   {"normalized_return", value},
                   {"return", 2 * value},
                   {"episodes", 320}}) {
            auto* r = report.add_results();
            r->set_task(t["task"].get<std::string>());
            r->set_split(split);
            r->set_metric(metric);
            r->set_value(v);
            r->set_episodes(320);
          }
        }
      }
      auto done = store.ReportResult(report);
      EXPECT_TRUE(done.ok()) << a.lease().job_id() << ": " << done.status();
      if (!done.ok()) break;
    }
    auto sweep = store.GetSweep("report-db");
    EXPECT_TRUE(sweep.ok()) << sweep.status();
    if (sweep.ok()) {
      EXPECT_EQ(sweep->status(), "succeeded");
    }
    return evals;
  }

  std::string root_, data_;
};

TEST_F(ReportDbE2eTest, ReportFromSyntheticDatabaseMatchesHandComputedValues) {
  // 2 algorithms x 3 seeds x 2 task counts.
  ASSERT_EQ(FillDatabase(), 12);
  RunResult up = Ctl(data_, {"up", "--cpu-workers", "0", "--gpu-workers", "0"});
  ASSERT_EQ(up.exit_code, 0) << up.err << up.out;

  const std::string out = root_ + "/report";
  RunResult report = Ctl(data_, {"report", "report-db", "--out", out});
  ASSERT_EQ(report.exit_code, 0) << report.err << report.out;

  // Expected per (algo, n, split): per seed the mean over the split's tasks
  // (the first n of the pool for train, the 2 test tasks), then mean ± stderr
  // over the 3 seeds.
  auto expected = [](const std::string& algo, int n, const std::string& split) {
    const int tasks = split == "train" ? n : 2;
    std::vector<double> per_seed;
    for (int seed = 0; seed < 3; ++seed) {
      double sum = 0;
      for (int i = 0; i < tasks; ++i) sum += Synthetic(algo, seed, n, split, i);
      per_seed.push_back(sum / tasks);
    }
    return MeanStderr(per_seed);
  };

  ASSERT_OK_AND_ASSIGN(std::string summary_text,
                       ReadFile(out + "/summary.json"));
  const json summary = json::parse(summary_text);
  // The aggregate table: test split at the largest number of training tasks.
  for (const std::string algo : {"oryx", "bc"}) {
    const auto [mean, stderr_] = expected(algo, 2, "test");
    const json& cell = summary["table"][algo]["lbf"];
    EXPECT_NEAR(cell["mean"].get<double>(), mean, 1e-9) << algo;
    EXPECT_NEAR(cell["stderr"].get<double>(), stderr_, 1e-9) << algo;
    EXPECT_EQ(cell["n"], 3) << algo;
  }
  // Every point of the task-diversity figure, both splits.
  int points = 0;
  for (const auto& series : summary["task_diversity"]["lbf"]) {
    for (const auto& p : series["points"]) {
      const auto [mean, stderr_] =
          expected(series["algo"], p["x"].get<int>(), series["split"]);
      EXPECT_NEAR(p["mean"].get<double>(), mean, 1e-9) << series.dump();
      EXPECT_NEAR(p["stderr"].get<double>(), stderr_, 1e-9) << series.dump();
      EXPECT_EQ(p["n"], 3);
      EXPECT_EQ(p["episodes"], 320);
      ++points;
    }
  }
  EXPECT_EQ(points, 8);  // 2 algorithms x 2 splits x 2 task counts

  // ST -> MT ratio: mean at the largest k (2) / mean at k = 1, averaged over
  // the two algorithms; with only k = 2 the best k >= 2 is the same.
  double ratio = 0;
  for (const std::string algo : {"oryx", "bc"})
    ratio += expected(algo, 2, "test").first / expected(algo, 1, "test").first;
  ratio /= 2;
  const json& st_mt = summary["st_mt_ratio"]["lbf"];
  EXPECT_NEAR(st_mt["headline"].get<double>(), ratio, 1e-9) << st_mt.dump();
  EXPECT_NEAR(st_mt["best_k"].get<double>(), ratio, 1e-9) << st_mt.dump();
  EXPECT_EQ(st_mt["largest_k"], 2);
  EXPECT_EQ(st_mt["seeds_min"], 3);
  EXPECT_EQ(st_mt["episodes"], 320);
  EXPECT_LT(st_mt["ci95_low"].get<double>(), ratio) << st_mt.dump();
  EXPECT_GT(st_mt["ci95_high"].get<double>(), ratio) << st_mt.dump();

  // table.md shows the same numbers, oryx (higher) in bold, bc plain.
  ASSERT_OK_AND_ASSIGN(std::string table, ReadFile(out + "/table.md"));
  const auto [oryx_mean, oryx_se] = expected("oryx", 2, "test");
  const auto [bc_mean, bc_se] = expected("bc", 2, "test");
  EXPECT_THAT(table, HasSubstr(absl::StrFormat("| oryx | **%.3f ± %.3f** |",
                                               oryx_mean, oryx_se)));
  EXPECT_THAT(table, HasSubstr(absl::StrFormat("| bc | %.3f ± %.3f |", bc_mean,
                                               bc_se)));

  // Figures exist, are real PNG/SVG, and state n and episodes.
  ASSERT_OK_AND_ASSIGN(std::string png,
                       ReadFile(out + "/task_diversity_lbf.png"));
  ASSERT_GT(png.size(), 1000u);
  EXPECT_EQ(png.substr(1, 3), "PNG");
  ASSERT_OK_AND_ASSIGN(std::string svg,
                       ReadFile(out + "/task_diversity_lbf.svg"));
  EXPECT_THAT(svg, HasSubstr("<svg"));
  EXPECT_THAT(svg, HasSubstr("n = 3 seeds, 320 episodes per task"));
  ASSERT_OK_AND_ASSIGN(std::string html, ReadFile(out + "/index.html"));
  EXPECT_THAT(html, HasSubstr("task_diversity_lbf.svg"));
}

}  // namespace
}  // namespace mtmarl::e2e
