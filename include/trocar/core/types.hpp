// Scalar and frame conventions shared by every trocar module: the Field of an interlaced
// frame, scalar concepts and the fixed-size Eigen aliases used in public APIs.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <concepts>
#include <cstdint>
#include <string_view>
#include <type_traits>

namespace trocar {

namespace scalar_detail {
// Unqualified calls below find std:: functions for built-in types and, by argument-dependent
// lookup, the overloads of a user type's own namespace (ceres::sqrt for ceres::Jet).
using std::atan2;
using std::cos;
using std::sin;
using std::sqrt;

template <class T>
concept RealArithmetic = requires(const T a, const T b, T c) {
  T(1.0);
  { a + b } -> std::convertible_to<T>;
  { a - b } -> std::convertible_to<T>;
  { a* b } -> std::convertible_to<T>;
  { a / b } -> std::convertible_to<T>;
  { -a } -> std::convertible_to<T>;
  { a < b } -> std::convertible_to<bool>;
  c += a;
  { sqrt(a) } -> std::convertible_to<T>;
  { sin(a) } -> std::convertible_to<T>;
  { cos(a) } -> std::convertible_to<T>;
  { atan2(a, b) } -> std::convertible_to<T>;
};

template <class T>
concept RealField = !std::is_integral_v<T> && !std::is_pointer_v<T> && !Eigen::NumTraits<T>::IsInteger &&
                    !Eigen::NumTraits<T>::IsComplex && std::same_as<typename Eigen::NumTraits<T>::Real, T> &&
                    RealArithmetic<T>;
}  // namespace scalar_detail

/// A real scalar that trocar's numeric templates accept: float, double, and any type Eigen knows as
/// a real (non-integer, non-complex) scalar with field arithmetic, ordering and sqrt/sin/cos/atan2
/// found by argument-dependent lookup, e.g. ceres::Jet<T, N>. Core names no Ceres header.
template <class T>
concept Scalar = std::floating_point<T> || scalar_detail::RealField<T>;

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
  /// One past the last column (for rectangles whose corner fits in int; checks use 64 bits).
  [[nodiscard]] constexpr int right() const noexcept { return static_cast<int>(right64()); }
  /// One past the last row.
  [[nodiscard]] constexpr int bottom() const noexcept { return static_cast<int>(bottom64()); }
  [[nodiscard]] constexpr std::int64_t right64() const noexcept { return std::int64_t{x} + width; }
  [[nodiscard]] constexpr std::int64_t bottom64() const noexcept { return std::int64_t{y} + height; }
  [[nodiscard]] constexpr bool contains(int u, int v) const noexcept {
    return u >= x && std::int64_t{u} < right64() && v >= y && std::int64_t{v} < bottom64();
  }
  /// The overlap of two rectangles (empty when they do not meet).
  [[nodiscard]] constexpr Rect intersect(const Rect& o) const noexcept {
    const std::int64_t x0 = x > o.x ? x : o.x;
    const std::int64_t y0 = y > o.y ? y : o.y;
    const std::int64_t x1 = right64() < o.right64() ? right64() : o.right64();
    const std::int64_t y1 = bottom64() < o.bottom64() ? bottom64() : o.bottom64();
    if (x1 <= x0 || y1 <= y0) return Rect{static_cast<int>(x0), static_cast<int>(y0), 0, 0};
    return Rect{static_cast<int>(x0), static_cast<int>(y0), static_cast<int>(x1 - x0),
                static_cast<int>(y1 - y0)};
  }
  /// True when `o` is non-empty and lies wholly inside this rectangle.
  [[nodiscard]] constexpr bool contains(const Rect& o) const noexcept {
    return !o.empty() && o.x >= x && o.y >= y && o.right64() <= right64() && o.bottom64() <= bottom64();
  }
  friend constexpr bool operator==(const Rect&, const Rect&) noexcept = default;
};

}  // namespace trocar
