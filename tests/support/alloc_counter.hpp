// Counts heap allocations made by the current thread, to prove that real-time paths allocate
// nothing after warm-up:
//   trocar::test::AllocationCounter counter;  // starts counting
//   detector.process(frame);
//   EXPECT_EQ(counter.count(), 0u);
#pragma once

#include <cstddef>

namespace trocar::test {

/// Number of operator new / malloc-through-new calls made so far by this thread.
std::size_t thread_allocations() noexcept;

/// Scope that reports the allocations made by this thread since it was constructed.
class AllocationCounter {
 public:
  AllocationCounter() noexcept : start_(thread_allocations()) {}
  [[nodiscard]] std::size_t count() const noexcept { return thread_allocations() - start_; }
  void reset() noexcept { start_ = thread_allocations(); }

 private:
  std::size_t start_;
};

}  // namespace trocar::test
