#include <gtest/gtest.h>

#include <cstdint>
#include <trocar/core/image.hpp>
#include <vector>

namespace {

using trocar::Errc;
using trocar::Field;
using trocar::ImageView;
using trocar::Rect;

// A padded buffer where pixel (x, y) holds 100 * y + x.
struct Padded {
  static constexpr int kW = 7, kH = 9, kStridePixels = 10;
  std::vector<std::uint16_t> buf = std::vector<std::uint16_t>(kStridePixels * kH, 0xFFFF);
  Padded() {
    for (int y = 0; y < kH; ++y)
      for (int x = 0; x < kW; ++x)
        buf[static_cast<std::size_t>(y * kStridePixels + x)] = static_cast<std::uint16_t>(100 * y + x);
  }
  ImageView<std::uint16_t> view() { return {buf.data(), kW, kH, kStridePixels * 2}; }
};

TEST(ImageView, RowAndPixelAccessFollowTheStride) {
  Padded p;
  const auto v = p.view();
  EXPECT_EQ(v.width(), 7);
  EXPECT_EQ(v.height(), 9);
  EXPECT_FALSE(v.is_contiguous());
  for (int y = 0; y < v.height(); ++y)
    for (int x = 0; x < v.width(); ++x) ASSERT_EQ(v(x, y), 100 * y + x);
  EXPECT_EQ(v.row(3)[2], 302);
}

TEST(ImageView, FieldsAreViewsOfAlternateRows) {
  Padded p;
  const auto v = p.view();
  const auto even = v.field(Field::Even);
  const auto odd = v.field(Field::Odd);
  EXPECT_EQ(even.height(), 5);  // rows 0 2 4 6 8
  EXPECT_EQ(odd.height(), 4);   // rows 1 3 5 7
  EXPECT_EQ(even.stride_bytes(), 2 * v.stride_bytes());
  for (int k = 0; k < even.height(); ++k) EXPECT_EQ(even(3, k), 100 * (2 * k) + 3);
  for (int k = 0; k < odd.height(); ++k) EXPECT_EQ(odd(4, k), 100 * (2 * k + 1) + 4);
  // A view, not a copy: writes go through.
  odd(0, 1) = 4242;
  EXPECT_EQ(v(0, 3), 4242);
  EXPECT_EQ(trocar::field_of_row(3), Field::Odd);
  EXPECT_EQ(trocar::other(Field::Odd), Field::Even);
}

TEST(ImageView, SubViewIndexesFromItsOrigin) {
  Padded p;
  const auto v = p.view();
  const auto r = v.roi(Rect{2, 3, 4, 5});
  ASSERT_TRUE(r);
  EXPECT_EQ(r->width(), 4);
  EXPECT_EQ(r->height(), 5);
  for (int y = 0; y < 5; ++y)
    for (int x = 0; x < 4; ++x) ASSERT_EQ((*r)(x, y), 100 * (y + 3) + (x + 2));
  // The field of a sub-view starting on an odd row is the frame's odd field.
  const auto f = r->field(Field::Even);
  EXPECT_EQ(f(0, 1), 100 * 5 + 2);
}

TEST(ImageView, RegionsOutsideOrEmptyAreErrors) {
  Padded p;
  const auto v = p.view();
  EXPECT_EQ(v.roi(Rect{5, 0, 3, 2}).code(), Errc::kOutOfRange);
  EXPECT_EQ(v.roi(Rect{-1, 0, 3, 2}).code(), Errc::kOutOfRange);
  EXPECT_EQ(v.roi(Rect{0, 8, 1, 2}).code(), Errc::kOutOfRange);
  EXPECT_EQ(v.roi(Rect{0, 0, 0, 2}).code(), Errc::kEmptyInput);
  EXPECT_TRUE(v.roi(v.rect()));
}

TEST(ImageView, CheckedCreationRejectsBadGeometry) {
  std::vector<std::uint8_t> buf(100);
  EXPECT_TRUE(ImageView<std::uint8_t>::create(buf.data(), 10, 10, 10));
  EXPECT_EQ(ImageView<std::uint8_t>::create(buf.data(), 10, 10, 9).code(), Errc::kInvalidArgument);
  EXPECT_EQ(ImageView<std::uint8_t>::create(nullptr, 10, 10, 10).code(), Errc::kInvalidArgument);
  EXPECT_EQ(ImageView<std::uint8_t>::create(buf.data(), -1, 10, 10).code(), Errc::kInvalidArgument);
  std::vector<std::uint16_t> buf16(100);
  EXPECT_EQ(ImageView<std::uint16_t>::create(buf16.data(), 4, 4, 9).code(), Errc::kInvalidArgument);
  const auto empty = ImageView<std::uint8_t>::create(nullptr, 0, 0, 0);
  ASSERT_TRUE(empty);
  EXPECT_TRUE(empty->empty());
  EXPECT_EQ(empty->field(Field::Odd).height(), 0);
}

TEST(Image, OwnsPixelsAndConvertsToConstViews) {
  trocar::Image<float> img(5, 4, 1.5f);
  img(4, 3) = 2.0f;
  ImageView<const float> cv = img.view();
  EXPECT_TRUE(cv.is_contiguous());
  EXPECT_FLOAT_EQ(cv(0, 0), 1.5f);
  EXPECT_FLOAT_EQ(cv(4, 3), 2.0f);
  trocar::Image<float> dst(5, 4);
  ASSERT_TRUE(trocar::copy<float>(img.cview(), dst.view()));
  EXPECT_FLOAT_EQ(dst(4, 3), 2.0f);
  trocar::Image<float> wrong(4, 4);
  EXPECT_EQ(trocar::copy<float>(img.cview(), wrong.view()).code(), Errc::kInvalidArgument);
}

TEST(Rect, IntersectionAndContainment) {
  const Rect a{0, 0, 10, 10};
  const Rect b{5, 6, 10, 10};
  EXPECT_EQ(a.intersect(b), (Rect{5, 6, 5, 4}));
  EXPECT_TRUE(a.intersect(Rect{20, 20, 2, 2}).empty());
  EXPECT_TRUE(a.contains(Rect{1, 1, 9, 9}));
  EXPECT_FALSE(a.contains(b));
}

}  // namespace
