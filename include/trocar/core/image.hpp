// ImageView<Pixel>: a non-owning, strided view of pixels with row access, regions of interest
// and the even/odd field of an interlaced frame as views (no copy); Image<Pixel> owns one.
#pragma once

#include <algorithm>
#include <cassert>
#include <cstddef>
#include <cstdint>
#include <type_traits>
#include <vector>

#include "trocar/core/result.hpp"
#include "trocar/core/types.hpp"

namespace trocar {

/// Non-owning view of a 2-D pixel array. `Pixel` may be const-qualified for read-only views.
/// Rows are `stride_bytes()` apart; the stride may be larger than a row (padding, a region of
/// interest, or a field, whose stride is twice the frame's).
template <class Pixel>
class ImageView {
  using Byte = std::conditional_t<std::is_const_v<Pixel>, const std::byte, std::byte>;

 public:
  using pixel_type = Pixel;
  using value_type = std::remove_const_t<Pixel>;

  constexpr ImageView() noexcept = default;

  /// Unchecked construction (asserts in debug builds); use create() for untrusted input.
  constexpr ImageView(Pixel* data, int width, int height, std::ptrdiff_t stride_bytes) noexcept
      : data_(data), width_(width), height_(height), stride_(stride_bytes) {
    assert(valid(data, width, height, stride_bytes) == nullptr);
  }
  /// A contiguous view (stride = width * sizeof(Pixel)).
  constexpr ImageView(Pixel* data, int width, int height) noexcept
      : ImageView(data, width, height,
                  static_cast<std::ptrdiff_t>(width) * static_cast<std::ptrdiff_t>(sizeof(Pixel))) {}

  /// Checked construction: a clear error for a null pointer, negative sizes, a stride smaller
  /// than a row or not a multiple of the pixel size.
  [[nodiscard]] static Result<ImageView> create(Pixel* data, int width, int height,
                                                std::ptrdiff_t stride_bytes) noexcept {
    if (const char* why = valid(data, width, height, stride_bytes)) return fail(Errc::kInvalidArgument, why);
    ImageView v;
    v.data_ = data;
    v.width_ = width;
    v.height_ = height;
    v.stride_ = stride_bytes;
    return v;
  }

  /// Read-only view of a mutable one.
  // NOLINTNEXTLINE(google-explicit-constructor)
  constexpr operator ImageView<const Pixel>() const noexcept requires(!std::is_const_v<Pixel>) {
    return ImageView<const Pixel>(data_, width_, height_, stride_);
  }

  [[nodiscard]] constexpr int width() const noexcept { return width_; }
  [[nodiscard]] constexpr int height() const noexcept { return height_; }
  [[nodiscard]] constexpr std::ptrdiff_t stride_bytes() const noexcept { return stride_; }
  [[nodiscard]] constexpr Pixel* data() const noexcept { return data_; }
  [[nodiscard]] constexpr bool empty() const noexcept { return width_ <= 0 || height_ <= 0; }
  [[nodiscard]] constexpr Rect rect() const noexcept { return Rect{0, 0, width_, height_}; }
  [[nodiscard]] constexpr bool is_contiguous() const noexcept {
    return stride_ == static_cast<std::ptrdiff_t>(width_) * static_cast<std::ptrdiff_t>(sizeof(Pixel));
  }

  /// Pointer to the first pixel of row `y` (0 <= y < height()).
  [[nodiscard]] Pixel* row(int y) const noexcept {
    assert(y >= 0 && y < height_);
    return reinterpret_cast<Pixel*>(reinterpret_cast<Byte*>(data_) +
                                    static_cast<std::ptrdiff_t>(y) * stride_);
  }
  /// Pixel at column x, row y.
  [[nodiscard]] Pixel& operator()(int x, int y) const noexcept {
    assert(x >= 0 && x < width_);
    return row(y)[x];
  }

  /// The region `r` as a view; an error when `r` is empty or not inside the image.
  [[nodiscard]] Result<ImageView> roi(const Rect& r) const noexcept {
    if (r.empty()) return fail(Errc::kEmptyInput, "ImageView::roi: empty region");
    if (!rect().contains(r)) return fail(Errc::kOutOfRange, "ImageView::roi: region outside the image");
    return ImageView(row(r.y) + r.x, r.width, r.height, stride_);
  }

  /// The rows of one field as a view: row k of the result is row 2k (even) or 2k+1 (odd).
  [[nodiscard]] constexpr ImageView field(Field f) const noexcept {
    const int first = first_row(f);
    const int rows = height_ > first ? (height_ - first + 1) / 2 : 0;
    if (rows == 0) return ImageView(data_, width_, 0, 2 * stride_);
    return ImageView(row(first), width_, rows, 2 * stride_);
  }

 private:
  static constexpr const char* valid(Pixel* data, int width, int height, std::ptrdiff_t stride) noexcept {
    if (width < 0 || height < 0) return "ImageView: negative width or height";
    if (width == 0 || height == 0) return nullptr;  // an empty view is valid; users check empty()
    if (data == nullptr) return "ImageView: null data for a non-empty view";
    if (stride < static_cast<std::ptrdiff_t>(width) * static_cast<std::ptrdiff_t>(sizeof(Pixel)))
      return "ImageView: stride smaller than a row";
    if (stride % static_cast<std::ptrdiff_t>(alignof(Pixel)) != 0)
      return "ImageView: stride is not a multiple of the pixel alignment";
    return nullptr;
  }

  Pixel* data_{nullptr};
  int width_{0};
  int height_{0};
  std::ptrdiff_t stride_{0};
};

/// An owning, contiguous image. Resizing to a size not larger than the capacity reallocates
/// nothing, so per-frame workspaces stay allocation-free after the first frame.
template <class Pixel>
class Image {
  static_assert(!std::is_const_v<Pixel>);

 public:
  Image() = default;
  Image(int width, int height, Pixel fill = Pixel{}) { resize(width, height, fill); }

  /// Resize (contents unspecified unless `fill` is given); negative sizes become 0.
  void resize(int width, int height) {
    width_ = width > 0 ? width : 0;
    height_ = height > 0 ? height : 0;
    pixels_.resize(static_cast<std::size_t>(width_) * static_cast<std::size_t>(height_));
  }
  void resize(int width, int height, Pixel fill) {
    resize(width, height);
    std::fill(pixels_.begin(), pixels_.end(), fill);
  }
  void fill(Pixel value) noexcept { std::fill(pixels_.begin(), pixels_.end(), value); }

  [[nodiscard]] int width() const noexcept { return width_; }
  [[nodiscard]] int height() const noexcept { return height_; }
  [[nodiscard]] bool empty() const noexcept { return pixels_.empty(); }
  [[nodiscard]] Pixel* data() noexcept { return pixels_.data(); }
  [[nodiscard]] const Pixel* data() const noexcept { return pixels_.data(); }
  [[nodiscard]] Pixel& operator()(int x, int y) noexcept { return pixels_[index(x, y)]; }
  [[nodiscard]] const Pixel& operator()(int x, int y) const noexcept { return pixels_[index(x, y)]; }

  [[nodiscard]] ImageView<Pixel> view() noexcept { return ImageView<Pixel>(data(), width_, height_); }
  [[nodiscard]] ImageView<const Pixel> view() const noexcept {
    return ImageView<const Pixel>(data(), width_, height_);
  }
  [[nodiscard]] ImageView<const Pixel> cview() const noexcept { return view(); }

 private:
  [[nodiscard]] std::size_t index(int x, int y) const noexcept {
    assert(x >= 0 && x < width_ && y >= 0 && y < height_);
    return static_cast<std::size_t>(y) * static_cast<std::size_t>(width_) + static_cast<std::size_t>(x);
  }

  std::vector<Pixel> pixels_;
  int width_{0};
  int height_{0};
};

/// Copy `src` into `dst` (same size); an error when the sizes differ.
template <class Pixel>
Status copy(ImageView<const Pixel> src, ImageView<Pixel> dst) noexcept {
  if (src.width() != dst.width() || src.height() != dst.height())
    return fail(Errc::kInvalidArgument, "copy: image sizes differ");
  for (int y = 0; y < src.height(); ++y) {
    const Pixel* s = src.row(y);
    Pixel* d = dst.row(y);
    for (int x = 0; x < src.width(); ++x) d[x] = s[x];
  }
  return ok();
}

}  // namespace trocar
