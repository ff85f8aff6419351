#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <trocar/core/result.hpp>

namespace {

using trocar::Errc;
using trocar::Result;
using trocar::Status;

Result<double> checked_sqrt(double x) noexcept {
  if (!(x >= 0.0)) return trocar::fail(Errc::kInvalidArgument, "checked_sqrt: negative or NaN");
  return std::sqrt(x);
}

Result<double> chained(double x) noexcept {
  TROCAR_TRY(checked_sqrt(x));
  return *checked_sqrt(x) + 1.0;
}

Status always_fails() noexcept {
  return trocar::fail(Errc::kSafetyStop, "stop");
}

TEST(Result, HoldsValueOrError) {
  const auto good = checked_sqrt(4.0);
  ASSERT_TRUE(good);
  EXPECT_DOUBLE_EQ(*good, 2.0);
  EXPECT_DOUBLE_EQ(good.value(), 2.0);

  const auto bad = checked_sqrt(-1.0);
  ASSERT_FALSE(bad);
  EXPECT_EQ(bad.code(), Errc::kInvalidArgument);
  EXPECT_STREQ(bad.error().message, "checked_sqrt: negative or NaN");
  EXPECT_DOUBLE_EQ(bad.value_or(-7.0), -7.0);
  EXPECT_FALSE(checked_sqrt(std::nan("")));
}

TEST(Result, ValueOnErrorThrowsWithTheError) {
  const auto bad = checked_sqrt(-1.0);
  try {
    (void)bad.value();
    FAIL() << "value() of an error must throw";
  } catch (const trocar::BadResultAccess& e) {
    EXPECT_EQ(e.error().code, Errc::kInvalidArgument);
    EXPECT_STREQ(e.what(), "checked_sqrt: negative or NaN");
  }
}

TEST(Result, TryPropagatesTheFirstError) {
  EXPECT_DOUBLE_EQ(*chained(9.0), 4.0);
  const auto r = chained(-2.0);
  ASSERT_FALSE(r);
  EXPECT_EQ(r.code(), Errc::kInvalidArgument);
}

TEST(Result, StatusOkAndFailure) {
  const Status s = trocar::ok();
  EXPECT_TRUE(s);
  const Status f = always_fails();
  EXPECT_FALSE(f);
  EXPECT_EQ(f.code(), Errc::kSafetyStop);
  EXPECT_THROW(f.value(), trocar::BadResultAccess);
  EXPECT_EQ(trocar::to_string(Errc::kSafetyStop), "safety stop");
}

TEST(Result, MoveOnlyValues) {
  Result<std::unique_ptr<int>> r(std::make_unique<int>(5));
  ASSERT_TRUE(r);
  std::unique_ptr<int> p = std::move(r).value();
  EXPECT_EQ(*p, 5);
}

TEST(Result, IsNothrowForNothrowTypes) {
  static_assert(std::is_nothrow_copy_constructible_v<Result<double>>);
  static_assert(noexcept(Result<double>(1.0)));
  static_assert(noexcept(Result<double>(trocar::fail(Errc::kDegenerate, "x"))));
  SUCCEED();
}

}  // namespace
