// trocar::Rng: the engine against the standard's check value, golden first draws (computed from
// the algorithm with an independent mt19937_64 written in Python), sampling without replacement
// (distinct, in range, every index equally likely), reseeding and no allocation.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstdint>
#include <trocar/core/random.hpp>
#include <vector>

#include "alloc_counter.hpp"

namespace {

using trocar::Rng;

TEST(Rng, EngineMatchesTheStandardCheckValue) {
  // [rand.predef]: the 10000th output of a default-constructed mt19937_64 (seed 5489).
  Rng rng(5489);
  std::uint64_t x = 0;
  for (int i = 0; i < 10000; ++i) x = rng();
  EXPECT_EQ(x, 9981545732273789042ULL);
}

TEST(Rng, GoldenUniformBelowAndNormal) {
  {
    Rng rng(2026);
    // (x >> 11) * 2^-53 is exact in double: the values must match bit for bit.
    EXPECT_EQ(rng.uniform(), 0.31749613579856173);
    EXPECT_EQ(rng.uniform(), 0.6543572691211842);
    EXPECT_EQ(rng.uniform(), 0.48459684478509735);
    EXPECT_EQ(rng.uniform(), 0.75919808263136);
  }
  {
    Rng rng(2026);
    EXPECT_EQ(rng.below(1000), 901u);
    EXPECT_EQ(rng.below(1000), 720u);
    EXPECT_EQ(rng.below(1000), 641u);
    EXPECT_EQ(rng.below(1000), 106u);
  }
  {
    // Box-Muller goes through log, sqrt, cos and sin, which libm need not round correctly: a few
    // ulp of tolerance, far below any change of algorithm.
    Rng rng(2026);
    const std::array<double, 4> golden{-0.8564890733913147, -1.2494021490435252, 0.0695265997349762,
                                       -1.201682992767362};
    for (double g : golden) EXPECT_NEAR(rng.normal(), g, 4e-15 * std::abs(g) + 1e-300);
  }
}

TEST(Rng, SeedRestartsTheStreamIncludingTheSpareNormal) {
  Rng a(77);
  const double n0 = a.normal();
  const double n1 = a.normal();
  a.normal();  // leaves a spare behind
  a.seed(77);
  EXPECT_EQ(a.normal(), n0);
  EXPECT_EQ(a.normal(), n1);
}

TEST(Rng, SampleWithoutReplacementIsDistinctInRangeAndUniform) {
  Rng rng(5);
  constexpr std::size_t n = 10;
  constexpr std::size_t k = 3;
  constexpr int trials = 30000;
  std::array<int, n> hits{};
  std::array<std::size_t, k> idx{};
  for (int t = 0; t < trials; ++t) {
    ASSERT_TRUE(rng.sample_without_replacement(n, idx));
    for (std::size_t i = 0; i < k; ++i) {
      ASSERT_LT(idx[i], n);
      for (std::size_t j = 0; j < i; ++j) ASSERT_NE(idx[i], idx[j]);
      ++hits[idx[i]];
    }
  }
  // Each index is in a sample with probability k/n: binomial count, 5 sigma.
  const double p = static_cast<double>(k) / n;
  const double mean = trials * p;
  const double sd = std::sqrt(trials * p * (1 - p));
  for (int h : hits) EXPECT_NEAR(h, mean, 5 * sd);
}

TEST(Rng, SampleOfTheWholePopulationIsAPermutation) {
  Rng rng(9);
  std::array<std::size_t, 6> idx{};
  ASSERT_TRUE(rng.sample_without_replacement(6, idx));
  std::array<bool, 6> seen{};
  for (std::size_t i : idx) seen[i] = true;
  for (bool s : seen) EXPECT_TRUE(s);
}

TEST(Rng, SampleLargerThanPopulationIsAnError) {
  Rng rng(1);
  std::array<std::size_t, 4> idx{};
  const auto s = rng.sample_without_replacement(3, idx);
  ASSERT_FALSE(s);
  EXPECT_EQ(s.code(), trocar::Errc::kInvalidArgument);
  EXPECT_TRUE(rng.sample_without_replacement(4, std::span<std::size_t>(idx).first(0)));
}

TEST(Rng, DrawsAllocateNothing) {
  Rng rng(3);
  std::array<std::size_t, 4> idx{};
  double sink = 0;
  trocar::test::AllocationCounter counter;
  for (int i = 0; i < 1000; ++i) {
    sink += rng.uniform() + rng.normal() + static_cast<double>(rng.below(17));
    (void)rng.sample_without_replacement(100, idx);
  }
  EXPECT_EQ(counter.count(), 0u);
  EXPECT_TRUE(std::isfinite(sink));
}

}  // namespace
