#include "ragruss/core/rng.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "ragruss/core/parallel.h"

namespace ragruss {
namespace {

std::vector<double> draw_per_item(int threads) {
  std::vector<double> out(64);
  parallel_for(out.size(), threads, [&](std::size_t i, int) {
    Rng rng(42, {i});
    double s = 0;
    for (int k = 0; k < 1000; ++k) s += rng.normal();
    out[i] = s;
  });
  return out;
}

TEST(Rng, PerItemStreamsIndependentOfThreadCount) {
  const auto one = draw_per_item(1);
  EXPECT_EQ(one, draw_per_item(2));
  EXPECT_EQ(one, draw_per_item(7));
  EXPECT_NE(one[0], one[1]);
}

TEST(Rng, SameSeedSameNumbersDifferentSeedDifferent) {
  Rng a(1, {2, 3}), b(1, {2, 3}), c(1, {3, 2}), d(2, {2, 3});
  const auto x = a.next_u64();
  EXPECT_EQ(x, b.next_u64());
  EXPECT_NE(x, c.next_u64());
  EXPECT_NE(x, d.next_u64());
}

TEST(Rng, ChildDoesNotDependOnDrawsOfParent) {
  Rng a(5), b(5);
  for (int i = 0; i < 10; ++i) b.next_u64();
  EXPECT_EQ(a.child(3).next_u64(), b.child(3).next_u64());
}

TEST(Rng, DistributionMoments) {
  Rng rng(7);
  const int n = 200000;
  double su = 0, sn = 0, sn2 = 0;
  for (int i = 0; i < n; ++i) {
    su += rng.uniform();
    const double z = rng.normal();
    sn += z;
    sn2 += z * z;
  }
  EXPECT_NEAR(su / n, 0.5, 0.005);
  EXPECT_NEAR(sn / n, 0.0, 0.01);
  EXPECT_NEAR(sn2 / n, 1.0, 0.01);
  for (int i = 0; i < 1000; ++i) {
    const double v = rng.normal_clipped(10, 2, 2);
    EXPECT_GE(v, 6.0);
    EXPECT_LE(v, 14.0);
    EXPECT_LT(rng.uniform_int(7), 7u);
  }
}

TEST(Parallel, PropagatesFirstException) {
  EXPECT_THROW(parallel_for(100, 2,
                            [](std::size_t i, int) {
                              if (i == 50) throw std::runtime_error("boom");
                            }),
               std::runtime_error);
}

}  // namespace
}  // namespace ragruss
