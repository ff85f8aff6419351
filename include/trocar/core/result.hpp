// trocar's one error model: Result<T> holds a value or an Error (a code plus a static message).
// It never allocates, so control-cycle code can return it from noexcept functions.
#pragma once

#include <cassert>
#include <new>
#include <optional>
#include <stdexcept>
#include <string_view>
#include <type_traits>
#include <utility>

namespace trocar {

/// Why an operation failed. Codes are coarse; the message says exactly what was wrong.
enum class Errc {
  kInvalidArgument,   ///< a parameter is out of its documented range
  kEmptyInput,        ///< an empty image, point set or sample list
  kNotFinite,         ///< NaN or infinity in the input or an intermediate result
  kDegenerate,        ///< collinear, coincident, parallel or otherwise degenerate geometry
  kSingular,          ///< a matrix that must be inverted is (numerically) singular
  kInsufficientData,  ///< too few points, motions or samples for the estimate
  kNotConverged,      ///< an iterative method did not converge
  kOutOfRange,        ///< a region, index or value outside what is allowed
  kSafetyStop,        ///< a safety check failed: the caller must stop the robot
  kNotVisible,        ///< the feature or marker is not visible
  kDeviceError,       ///< a hardware device reported a failure
};

/// Short name of an error code, for logs.
constexpr std::string_view to_string(Errc code) noexcept {
  switch (code) {
    case Errc::kInvalidArgument:
      return "invalid argument";
    case Errc::kEmptyInput:
      return "empty input";
    case Errc::kNotFinite:
      return "not finite";
    case Errc::kDegenerate:
      return "degenerate";
    case Errc::kSingular:
      return "singular";
    case Errc::kInsufficientData:
      return "insufficient data";
    case Errc::kNotConverged:
      return "not converged";
    case Errc::kOutOfRange:
      return "out of range";
    case Errc::kSafetyStop:
      return "safety stop";
    case Errc::kNotVisible:
      return "not visible";
    case Errc::kDeviceError:
      return "device error";
  }
  return "unknown";
}

/// An error: a code and a message with static storage duration (a string literal).
struct Error {
  Errc code{Errc::kInvalidArgument};
  const char* message{""};

  friend constexpr bool operator==(const Error& a, const Error& b) noexcept { return a.code == b.code; }
};

/// Thrown only by Result::value() on an error; never by the library's real-time paths.
class BadResultAccess : public std::logic_error {
 public:
  explicit BadResultAccess(const Error& e) : std::logic_error(e.message), error_(e) {}
  [[nodiscard]] const Error& error() const noexcept { return error_; }

 private:
  Error error_;
};

/// Tag type so that `return fail(Errc::kDegenerate, "...")` converts to any Result<T>.
struct Failure {
  Error error;
};

/// Make a failure; converts implicitly into any Result<T>.
[[nodiscard]] constexpr Failure fail(Errc code, const char* message) noexcept {
  return Failure{Error{code, message}};
}

/// A value of type T or an Error. Like std::expected (C++23), with a smaller surface.
template <class T>
class [[nodiscard]] Result {
  static_assert(!std::is_reference_v<T>, "Result<T&> is not supported");

 public:
  using value_type = T;

  // NOLINTNEXTLINE(google-explicit-constructor): implicit so that `return value;` works.
  constexpr Result(const T& v) noexcept(std::is_nothrow_copy_constructible_v<T>) : value_(v) {}
  // NOLINTNEXTLINE(google-explicit-constructor)
  constexpr Result(T&& v) noexcept(std::is_nothrow_move_constructible_v<T>) : value_(std::move(v)) {}
  // NOLINTNEXTLINE(google-explicit-constructor)
  constexpr Result(Failure f) noexcept : error_(f.error) {}
  // NOLINTNEXTLINE(google-explicit-constructor)
  constexpr Result(Error e) noexcept : error_(e) {}

  [[nodiscard]] constexpr bool has_value() const noexcept { return value_.has_value(); }
  constexpr explicit operator bool() const noexcept { return has_value(); }

  /// The value; throws BadResultAccess on an error (use operator* where exceptions are banned).
  constexpr T& value() & {
    if (!has_value()) throw BadResultAccess(error_);
    return *value_;
  }
  constexpr const T& value() const& {
    if (!has_value()) throw BadResultAccess(error_);
    return *value_;
  }
  constexpr T&& value() && {
    if (!has_value()) throw BadResultAccess(error_);
    return std::move(*value_);
  }

  /// Unchecked access; the caller has tested has_value().
  constexpr T& operator*() & noexcept {
    assert(has_value());
    return *value_;
  }
  constexpr const T& operator*() const& noexcept {
    assert(has_value());
    return *value_;
  }
  constexpr T* operator->() noexcept {
    assert(has_value());
    return &*value_;
  }
  constexpr const T* operator->() const noexcept {
    assert(has_value());
    return &*value_;
  }

  template <class U>
  [[nodiscard]] constexpr T value_or(U&& fallback) const& {
    return has_value() ? *value_ : static_cast<T>(std::forward<U>(fallback));
  }

  /// The error; meaningful only when has_value() is false.
  [[nodiscard]] constexpr const Error& error() const noexcept { return error_; }
  [[nodiscard]] constexpr Errc code() const noexcept { return error_.code; }

 private:
  std::optional<T> value_{};
  Error error_{};
};

/// Success or an Error, for operations with no value.
template <>
class [[nodiscard]] Result<void> {
 public:
  constexpr Result() noexcept = default;
  // NOLINTNEXTLINE(google-explicit-constructor)
  constexpr Result(Failure f) noexcept : ok_(false), error_(f.error) {}
  // NOLINTNEXTLINE(google-explicit-constructor)
  constexpr Result(Error e) noexcept : ok_(false), error_(e) {}

  [[nodiscard]] constexpr bool has_value() const noexcept { return ok_; }
  constexpr explicit operator bool() const noexcept { return ok_; }
  constexpr void value() const {
    if (!ok_) throw BadResultAccess(error_);
  }
  [[nodiscard]] constexpr const Error& error() const noexcept { return error_; }
  [[nodiscard]] constexpr Errc code() const noexcept { return error_.code; }

 private:
  bool ok_{true};
  Error error_{};
};

using Status = Result<void>;

/// Success for Result<void>.
[[nodiscard]] constexpr Status ok() noexcept {
  return Status{};
}

}  // namespace trocar

/// Propagate an error: `TROCAR_TRY(view.roi(r));` returns the error from the enclosing function.
#define TROCAR_TRY(expr)                               \
  do {                                                 \
    if (auto trocar_try_r_ = (expr); !trocar_try_r_) { \
      return ::trocar::Failure{trocar_try_r_.error()}; \
    }                                                  \
  } while (false)
