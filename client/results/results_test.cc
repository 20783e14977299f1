#include "client/results/results.h"

#include <cmath>

#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::ctl {
namespace {

using ::mtmarl::testing::StatusIs;
using ::testing::HasSubstr;

const std::vector<std::string> kTest = {"12x12-4p-5f", "14x14-3p-3f",
                                        "17x17-6p-8f", "17x17-8p-10f"};

// value(algo, k, seed, task index) is chosen so per-seed means are easy:
// mean over the 4 test tasks = base + 0.1 * seed.
double Value(const std::string& algo, int k, int seed, int t) {
  const double base = (algo == "oryx" ? 0.5 : 0.3) + (k == 5 ? 0.2 : 0.0);
  const double offsets[4] = {-0.03, 0.01, 0.05, -0.03};  // sums to 0
  return base + 0.1 * seed + offsets[t];
}

std::vector<EvalRow> Rows(bool drop_seed2_of_bc_k1 = false) {
  std::vector<EvalRow> rows;
  for (const std::string algo : {"oryx", "bc"}) {
    for (int k : {1, 5}) {
      for (int seed : {0, 1, 2}) {
        if (drop_seed2_of_bc_k1 && algo == "bc" && k == 1 && seed == 2)
          continue;
        for (int t = 0; t < 4; ++t) {
          EvalRow r;
          r.sweep = "qs";
          r.env = "lbf";
          r.algo = algo;
          r.seed = seed;
          r.task = kTest[t];
          r.split = "test";
          r.normalized = Value(algo, k, seed, t);
          r.mean_return = 2 * r.normalized;
          r.episodes = 320;
          r.job = algo + std::to_string(k) + "s" + std::to_string(seed);
          r.params["train_tasks"] = k;
          r.params["model.embed_dim"] =
              32;  // constant: not a default group-by axis
          rows.push_back(r);
        }
        EvalRow tr;
        tr.sweep = "qs";
        tr.env = "lbf";
        tr.algo = algo;
        tr.seed = seed;
        tr.task = "8x8-2p-2f";
        tr.split = "train";
        tr.normalized = 0.99;
        tr.params["train_tasks"] = k;
        tr.params["model.embed_dim"] = 32;
        rows.push_back(tr);
      }
    }
  }
  return rows;
}

const nlohmann::json& Cell(const Table& t, size_t row, const std::string& col) {
  const int c = t.ColumnIndex(col);
  EXPECT_GE(c, 0) << col;
  return t.rows.at(row).at(c);
}

TEST(ResultsTest, DefaultGroupsByVaryingAxesAndAggregatesSeeds) {
  ASSERT_OK_AND_ASSIGN(Table t, ComputeResults(Rows(), ResultsOptions{}));
  EXPECT_EQ(t.columns, (std::vector<std::string>{
                           "algo", "train_tasks", "tasks", "n", "mean", "std",
                           "stderr", "ci95_low", "ci95_high", "flags"}));
  ASSERT_EQ(t.rows.size(), 4u);  // bc/1, bc/5, oryx/1, oryx/5 (sorted)
  EXPECT_EQ(Cell(t, 0, "algo"), "bc");
  EXPECT_EQ(Cell(t, 0, "train_tasks"), 1);
  EXPECT_EQ(Cell(t, 3, "algo"), "oryx");
  EXPECT_EQ(Cell(t, 3, "train_tasks"), 5);
  // oryx, 5 tasks: per-seed means 0.7, 0.8, 0.9 -> mean 0.8, std 0.1.
  EXPECT_EQ(Cell(t, 3, "n"), 3);
  EXPECT_EQ(Cell(t, 3, "tasks"), 4);
  EXPECT_NEAR(Cell(t, 3, "mean").get<double>(), 0.8, 1e-12);
  EXPECT_NEAR(Cell(t, 3, "std").get<double>(), 0.1, 1e-12);
  EXPECT_NEAR(Cell(t, 3, "stderr").get<double>(), 0.1 / std::sqrt(3.0), 1e-12);
  EXPECT_NEAR(Cell(t, 3, "ci95_high").get<double>(),
              0.8 + 4.302653 * 0.1 / std::sqrt(3.0), 1e-5);
  EXPECT_EQ(Cell(t, 3, "flags"), "");
  // bc, 1 task: 0.3, 0.4, 0.5.
  EXPECT_NEAR(Cell(t, 0, "mean").get<double>(), 0.4, 1e-12);
}

TEST(ResultsTest, MissingSeedIsFlagged) {
  ResultsOptions o;
  o.expected_seeds["qs"] = {0, 1, 2};
  ASSERT_OK_AND_ASSIGN(Table t, ComputeResults(Rows(true), o));
  EXPECT_EQ(Cell(t, 0, "algo"), "bc");
  EXPECT_EQ(Cell(t, 0, "n"), 2);
  EXPECT_EQ(Cell(t, 0, "flags"), "missing seeds 2");
  EXPECT_NEAR(Cell(t, 0, "mean").get<double>(), 0.35, 1e-12);
  EXPECT_EQ(Cell(t, 1, "flags"), "");
  // Without the sweep's seed list, the union of seeds seen is expected.
  ASSERT_OK_AND_ASSIGN(Table u, ComputeResults(Rows(true), ResultsOptions{}));
  EXPECT_EQ(Cell(u, 0, "flags"), "missing seeds 2");
}

TEST(ResultsTest, ByTaskSplitAllAndExplicitGroupBy) {
  ResultsOptions o;
  o.by_task = true;
  o.group_by = {"algo"};
  ASSERT_OK_AND_ASSIGN(Table t, ComputeResults(Rows(), o));
  EXPECT_EQ(t.rows.size(), 8u);  // 2 algos x 4 test tasks
  EXPECT_EQ(Cell(t, 0, "task"), "12x12-4p-5f");
  // bc on 12x12: mean over k in {1,5} and seeds: ((0.3+0.5)/2 + 0.1) - 0.03...
  // per seed the value is the mean of the two cells (k=1, k=5) => 0.4 + 0.1 s -
  // 0.03.
  EXPECT_NEAR(Cell(t, 0, "mean").get<double>(), 0.4 + 0.1 - 0.03, 1e-12);
  EXPECT_EQ(Cell(t, 0, "tasks"), 2);  // two rows (one per k) per seed

  ResultsOptions all;
  all.split = "all";
  ASSERT_OK_AND_ASSIGN(Table a, ComputeResults(Rows(), all));
  EXPECT_EQ(a.rows.size(), 8u);
  EXPECT_GE(a.ColumnIndex("split"), 0);
}

TEST(ResultsTest, WhereFilterAndRaw) {
  ResultsOptions o;
  o.where = "algo == oryx and seed != 0";
  o.raw = true;
  ASSERT_OK_AND_ASSIGN(Table t, ComputeResults(Rows(), o));
  EXPECT_EQ(t.rows.size(), 2u * 2u * 4u);  // k x seeds{1,2} x tasks
  for (size_t r = 0; r < t.rows.size(); ++r) {
    EXPECT_EQ(Cell(t, r, "algo"), "oryx");
    EXPECT_NE(Cell(t, r, "seed"), 0);
  }
  o.where = "alog == oryx";
  EXPECT_THAT(ComputeResults(Rows(), o),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("did you mean 'algo'")));
  o.where = "algo == cql";
  EXPECT_THAT(ComputeResults(Rows(), o), StatusIs(absl::StatusCode::kNotFound));
}

TEST(ResultsTest, PivotGivesPaperTable) {
  ResultsOptions o;
  ASSERT_TRUE(ParsePivot("rows=train_tasks,cols=algorithm", &o.pivot_rows,
                         &o.pivot_cols)
                  .ok());
  ASSERT_OK_AND_ASSIGN(Table t, ComputeResults(Rows(), o));
  EXPECT_EQ(t.columns, (std::vector<std::string>{
                           "train_tasks", "bc mean", "bc stderr", "bc n",
                           "oryx mean", "oryx stderr", "oryx n", "flags"}));
  ASSERT_EQ(t.rows.size(), 2u);
  EXPECT_NEAR(Cell(t, 1, "oryx mean").get<double>(), 0.8, 1e-12);
  EXPECT_NEAR(Cell(t, 0, "bc mean").get<double>(), 0.4, 1e-12);
  EXPECT_EQ(Cell(t, 0, "bc n"), 3);
  EXPECT_FALSE(ParsePivot("rows=a", &o.pivot_rows, &o.pivot_cols).ok());
  EXPECT_FALSE(ParsePivot("a,b", &o.pivot_rows, &o.pivot_cols).ok());
}

TEST(ResultsTest, BadOptionsAreRejected) {
  ResultsOptions o;
  o.group_by = {"seed"};
  EXPECT_THAT(ComputeResults(Rows(), o),
              StatusIs(absl::StatusCode::kInvalidArgument));
  o.group_by = {"algoritm"};
  EXPECT_THAT(
      ComputeResults(Rows(), o),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("unknown field")));
  ResultsOptions s;
  s.split = "val";
  EXPECT_THAT(ComputeResults(Rows(), s),
              StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(ComputeResults({}, ResultsOptions{}),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("no eval job")));
}

// A cell whose every seed failed has no row; it is named, with its axes
// and count, instead of vanishing. A cell with one success, or still
// running, is not.
TEST(ResultsTest, CellsWhoseEvalsAllFailedAreNamed) {
  using nlohmann::json;
  const std::vector<EvalJobState> jobs = {
      {json{{"algorithm", "oryx"}, {"seed", 0}}, "FAILED"},
      {json{{"algorithm", "oryx"}, {"seed", 1}}, "UPSTREAM_FAILED"},
      {json{{"algorithm", "bc"}, {"seed", 0}}, "FAILED"},
      {json{{"algorithm", "bc"}, {"seed", 1}}, "SUCCEEDED"},
      {json{{"algorithm", "cql"}, {"seed", 0}}, "RUNNING"},
  };
  const auto lines = CellsWithoutResults("qs", jobs);
  ASSERT_EQ(lines.size(), 1u);
  EXPECT_EQ(lines[0],
            "warning: sweep qs: cell algorithm=oryx has no results: 2 eval "
            "job(s) ended FAILED, UPSTREAM_FAILED or CANCELLED (mtctl jobs "
            "--sweep qs --state failed)");
  EXPECT_TRUE(CellsWithoutResults("qs", {}).empty());
}

// Provenance: rows expose their commit (short, "-dirty" when the tree was
// dirty, "unknown" when not recorded), and a group whose rows come from
// different commits is flagged.
TEST(ResultsTest, CommitsAreFieldsAndAMixedGroupIsFlagged) {
  EvalRow a;
  a.sweep = "qs";
  a.job = "e-1";
  a.algo = "bc";
  a.seed = 0;
  a.task = "t";
  a.split = "test";
  a.normalized = 0.5;
  EXPECT_EQ(*RowField(a, "commit"), "unknown");
  a.provenance = {{"commit", "0123456789abcdef0123"}, {"host", "h1"}};
  EXPECT_EQ(*RowField(a, "commit"), "0123456789ab");
  EXPECT_EQ(*RowField(a, "host"), "h1");
  EvalRow b = a;
  b.job = "e-2";
  b.seed = 1;
  b.provenance = {{"commit", "fedcba9876543210fedc"}, {"dirty", true}};
  EXPECT_EQ(*RowField(b, "commit"), "fedcba987654-dirty");
  auto cells = [](const Table& t) {
    std::string s;
    for (const auto& row : t.rows)
      for (const auto& cell : row)
        s += (cell.is_string() ? cell.get<std::string>() : cell.dump()) + " ";
    return s;
  };
  ResultsOptions o;
  o.group_by = {"algo"};
  ASSERT_OK_AND_ASSIGN(Table mixed, ComputeResults({a, b}, o));
  EXPECT_THAT(cells(mixed),
              HasSubstr("mixed commits 0123456789ab,fedcba987654-dirty"));
  b.provenance = a.provenance;
  ASSERT_OK_AND_ASSIGN(Table same, ComputeResults({a, b}, o));
  EXPECT_THAT(cells(same), ::testing::Not(HasSubstr("mixed commits")));
  // --group-by commit splits them.
  o.group_by = {"commit"};
  ASSERT_OK(ComputeResults({a, b}, o).status());
}

}  // namespace
}  // namespace mtmarl::ctl
