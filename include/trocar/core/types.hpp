// Scalar and frame conventions shared by every trocar module: the Field of an interlaced
// frame, scalar concepts and the fixed-size Eigen aliases used in public APIs.
#pragma once

#include <Eigen/Core>
#include <concepts>
#include <cstdint>
#include <string_view>
#include <type_traits>

namespace trocar {

/// A floating-point scalar that trocar's numeric templates accept.
template <class T>
concept Scalar = std::same_as<T, float> || std::same_as<T, double>;

/// A pixel type that trocar's per-pixel code accepts (possibly const-qualified).
template <class T>
concept PixelType =
    std::same_as<std::remove_const_t<T>, std::uint8_t> ||
    std::same_as<std::remove_const_t<T>, std::uint16_t> || std::same_as < std::remove_const_t<T>,
float > ;

/// One of the two fields of an interlaced frame. Row 0 belongs to the even field; which field
/// a camera exposed first is reported by the camera, never assumed.
enum class Field : std::uint8_t { Even = 0, Odd = 1 };

/// The other field.
constexpr Field other(Field f) noexcept {
  return f == Field::Even ? Field::Odd : Field::Even;
}

/// The field a frame row belongs to.
constexpr Field field_of_row(int row) noexcept {
  return (row & 1) == 0 ? Field::Even : Field::Odd;
}

/// 0 for the even field, 1 for the odd one: the first row of the field.
constexpr int first_row(Field f) noexcept {
  return static_cast<int>(f);
}

constexpr std::string_view to_string(Field f) noexcept {
  return f == Field::Even ? "even" : "odd";
}

template <Scalar S>
using Vec2 = Eigen::Matrix<S, 2, 1>;
template <Scalar S>
using Vec3 = Eigen::Matrix<S, 3, 1>;
template <Scalar S>
using Vec4 = Eigen::Matrix<S, 4, 1>;
template <Scalar S>
using Vec6 = Eigen::Matrix<S, 6, 1>;
template <Scalar S>
using Mat2 = Eigen::Matrix<S, 2, 2>;
template <Scalar S>
using Mat3 = Eigen::Matrix<S, 3, 3>;
template <Scalar S>
using Mat4 = Eigen::Matrix<S, 4, 4>;
template <Scalar S>
using Mat6 = Eigen::Matrix<S, 6, 6>;

/// Integer pixel rectangle: columns [x, x + width), rows [y, y + height).
struct Rect {
  int x{0};
  int y{0};
  int width{0};
  int height{0};

  [[nodiscard]] constexpr bool empty() const noexcept { return width <= 0 || height <= 0; }
  [[nodiscard]] constexpr int right() const noexcept { return x + width; }
  [[nodiscard]] constexpr int bottom() const noexcept { return y + height; }
  [[nodiscard]] constexpr bool contains(int u, int v) const noexcept {
    return u >= x && u < x + width && v >= y && v < y + height;
  }
  /// The overlap of two rectangles (empty when they do not meet).
  [[nodiscard]] constexpr Rect intersect(const Rect& o) const noexcept {
    const int x0 = x > o.x ? x : o.x;
    const int y0 = y > o.y ? y : o.y;
    const int x1 = right() < o.right() ? right() : o.right();
    const int y1 = bottom() < o.bottom() ? bottom() : o.bottom();
    if (x1 <= x0 || y1 <= y0) return Rect{x0, y0, 0, 0};
    return Rect{x0, y0, x1 - x0, y1 - y0};
  }
  /// True when `o` lies wholly inside this rectangle.
  [[nodiscard]] constexpr bool contains(const Rect& o) const noexcept {
    return o.x >= x && o.y >= y && o.right() <= right() && o.bottom() <= bottom();
  }
  friend constexpr bool operator==(const Rect&, const Rect&) noexcept = default;
};

}  // namespace trocar
