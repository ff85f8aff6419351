// RingBuffer<T, N>: a fixed-capacity FIFO that overwrites its oldest element when full.
// Storage is inline (std::array), so pushing never allocates: safe on real-time paths.
#pragma once

#include <array>
#include <cassert>
#include <cstddef>
#include <type_traits>

namespace trocar {

template <class T, std::size_t N>
class RingBuffer {
  static_assert(N > 0, "RingBuffer needs a capacity of at least 1");

 public:
  using value_type = T;

  [[nodiscard]] static constexpr std::size_t capacity() noexcept { return N; }
  [[nodiscard]] constexpr std::size_t size() const noexcept { return size_; }
  [[nodiscard]] constexpr bool empty() const noexcept { return size_ == 0; }
  [[nodiscard]] constexpr bool full() const noexcept { return size_ == N; }

  /// Append; when full, the oldest element is dropped. Returns true when one was dropped.
  constexpr bool push(const T& value) noexcept(std::is_nothrow_copy_assignable_v<T>) {
    data_[(head_ + size_) % N] = value;
    if (size_ < N) {
      ++size_;
      return false;
    }
    head_ = (head_ + 1) % N;
    return true;
  }

  /// Remove the oldest element (no-op when empty).
  constexpr void pop_front() noexcept {
    if (size_ == 0) return;
    head_ = (head_ + 1) % N;
    --size_;
  }

  constexpr void clear() noexcept {
    head_ = 0;
    size_ = 0;
  }

  /// Element i, where 0 is the oldest and size() - 1 the newest.
  [[nodiscard]] constexpr T& operator[](std::size_t i) noexcept {
    assert(i < size_);
    return data_[(head_ + i) % N];
  }
  [[nodiscard]] constexpr const T& operator[](std::size_t i) const noexcept {
    assert(i < size_);
    return data_[(head_ + i) % N];
  }
  [[nodiscard]] constexpr T& front() noexcept { return (*this)[0]; }
  [[nodiscard]] constexpr const T& front() const noexcept { return (*this)[0]; }
  [[nodiscard]] constexpr T& back() noexcept { return (*this)[size_ - 1]; }
  [[nodiscard]] constexpr const T& back() const noexcept { return (*this)[size_ - 1]; }

 private:
  std::array<T, N> data_{};
  std::size_t head_{0};
  std::size_t size_{0};
};

}  // namespace trocar
