#include "client/results/stats.h"

#include <cmath>

#include "gtest/gtest.h"

namespace mtmarl::ctl {
namespace {

TEST(StudentTTest, QuantilesMatchTables) {
  // Two-sided 95% critical values from standard t tables.
  EXPECT_NEAR(StudentTQuantile(0.975, 1), 12.7062, 1e-3);
  EXPECT_NEAR(StudentTQuantile(0.975, 2), 4.3027, 1e-3);
  EXPECT_NEAR(StudentTQuantile(0.975, 4), 2.7764, 1e-3);
  EXPECT_NEAR(StudentTQuantile(0.975, 9), 2.2622, 1e-3);
  EXPECT_NEAR(StudentTQuantile(0.975, 30), 2.0423, 1e-3);
  EXPECT_NEAR(StudentTQuantile(0.975, 1e6), 1.95996, 1e-3);
  EXPECT_NEAR(StudentTQuantile(0.95, 5), 2.0150, 1e-3);
  EXPECT_NEAR(StudentTQuantile(0.025, 2), -4.3027, 1e-3);
  EXPECT_DOUBLE_EQ(StudentTQuantile(0.5, 3), 0.0);
  EXPECT_TRUE(std::isnan(StudentTQuantile(1.0, 3)));
}

TEST(StudentTTest, CdfIsSymmetricAndMonotone) {
  EXPECT_NEAR(StudentTCdf(0, 3), 0.5, 1e-12);
  EXPECT_NEAR(StudentTCdf(1.5, 3) + StudentTCdf(-1.5, 3), 1.0, 1e-12);
  // df = 1 is the Cauchy distribution: CDF(t) = 1/2 + atan(t)/pi.
  EXPECT_NEAR(StudentTCdf(2.0, 1), 0.5 + std::atan(2.0) / M_PI, 1e-10);
  double prev = 0;
  for (double t = -10; t <= 10; t += 0.5) {
    const double c = StudentTCdf(t, 4);
    EXPECT_GT(c, prev);
    prev = c;
  }
}

TEST(SummarizeTest, ThreeSeeds) {
  const Summary s = Summarize({0.5, 0.7, 0.9});
  EXPECT_EQ(s.n, 3);
  EXPECT_NEAR(s.mean, 0.7, 1e-12);
  EXPECT_NEAR(s.std, 0.2, 1e-12);  // sample std, ddof = 1
  EXPECT_NEAR(s.stderr_, 0.2 / std::sqrt(3.0), 1e-12);
  EXPECT_NEAR(s.ci95_high - s.mean, 4.302653 * 0.2 / std::sqrt(3.0), 1e-5);
  EXPECT_NEAR(s.mean - s.ci95_low, s.ci95_high - s.mean, 1e-12);
  EXPECT_DOUBLE_EQ(s.min, 0.5);
  EXPECT_DOUBLE_EQ(s.max, 0.9);
}

TEST(SummarizeTest, SingleAndEmpty) {
  const Summary one = Summarize({0.42});
  EXPECT_EQ(one.n, 1);
  EXPECT_DOUBLE_EQ(one.mean, 0.42);
  EXPECT_TRUE(std::isnan(one.std));
  EXPECT_TRUE(std::isnan(one.ci95_low));
  const Summary none = Summarize({});
  EXPECT_EQ(none.n, 0);
  EXPECT_TRUE(std::isnan(none.mean));
}

}  // namespace
}  // namespace mtmarl::ctl
