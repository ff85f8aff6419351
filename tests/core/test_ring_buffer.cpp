#include <gtest/gtest.h>

#include <trocar/core/ring_buffer.hpp>

#include "alloc_counter.hpp"

namespace {

TEST(RingBuffer, KeepsTheNewestElementsInOrderAcrossWrapAround) {
  trocar::RingBuffer<int, 4> rb;
  EXPECT_TRUE(rb.empty());
  for (int i = 0; i < 3; ++i) EXPECT_FALSE(rb.push(i));
  EXPECT_EQ(rb.size(), 3u);
  for (int i = 3; i < 11; ++i) rb.push(i);  // wraps around twice
  EXPECT_TRUE(rb.full());
  ASSERT_EQ(rb.size(), 4u);
  for (std::size_t k = 0; k < 4; ++k) EXPECT_EQ(rb[k], 7 + static_cast<int>(k));
  EXPECT_EQ(rb.front(), 7);
  EXPECT_EQ(rb.back(), 10);
  EXPECT_TRUE(rb.push(11));  // reports the drop of the oldest
  EXPECT_EQ(rb.front(), 8);
}

TEST(RingBuffer, PopAndClear) {
  trocar::RingBuffer<double, 3> rb;
  rb.push(1.0);
  rb.push(2.0);
  rb.pop_front();
  EXPECT_EQ(rb.size(), 1u);
  EXPECT_DOUBLE_EQ(rb.front(), 2.0);
  rb.pop_front();
  rb.pop_front();  // no-op on empty
  EXPECT_TRUE(rb.empty());
  for (int i = 0; i < 5; ++i) rb.push(i);
  rb.clear();
  EXPECT_TRUE(rb.empty());
  rb.push(9.0);
  EXPECT_DOUBLE_EQ(rb.back(), 9.0);
}

TEST(RingBuffer, PushNeverAllocates) {
  trocar::RingBuffer<double, 16> rb;
  trocar::test::AllocationCounter counter;
  for (int i = 0; i < 1000; ++i) rb.push(i);
  EXPECT_EQ(counter.count(), 0u);
  // And the counter itself does see allocations.
  auto* p = new int(3);
  EXPECT_EQ(counter.count(), 1u);
  delete p;
}

}  // namespace
