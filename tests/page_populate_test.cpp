// Mapping a buffer's pages in at once (bullet_fracture/page_populate.h): the contents stay, the
// pages then take no faults when written, and the allocator is a drop-in std::allocator.
#include <gtest/gtest.h>

#include <cstddef>
#include <cstdint>
#include <numeric>
#include <vector>

#include "bullet_fracture/page_populate.h"

#if defined(__linux__)
#include <sys/mman.h>
#include <sys/resource.h>
#include <unistd.h>
#endif

namespace {

TEST(PagePopulate, ContentsAreUnchanged) {
  std::vector<std::uint64_t> v(std::size_t{1} << 17);  // 1 MiB
  std::iota(v.begin(), v.end(), std::uint64_t{7});
  bf::populatePages(v.data(), v.size() * sizeof(std::uint64_t));
  for (std::size_t i = 0; i < v.size(); ++i) ASSERT_EQ(v[i], 7 + i) << "entry " << i;
}

#if defined(__linux__)
long ownMinorFaults() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_minflt;
}

// Minor faults while writing one byte in each page of [p, p + bytes).
long minorFaultsWritingPages(char* p, std::size_t bytes, std::size_t page) {
  const long before = ownMinorFaults();
  for (std::size_t i = 0; i < bytes; i += page) p[i] = 1;
  return ownMinorFaults() - before;
}

TEST(PagePopulate, PopulatedPagesTakeNoFaultsWhenWritten) {
  const auto page = static_cast<std::size_t>(sysconf(_SC_PAGESIZE));
  const std::size_t pages = 1024, bytes = pages * page;
  void* fresh = mmap(nullptr, bytes, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
  void* control = mmap(nullptr, bytes, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
  ASSERT_NE(fresh, MAP_FAILED);
  ASSERT_NE(control, MAP_FAILED);
  // Fresh anonymous memory faults in page by page (the measurement sees faults at all)...
  EXPECT_GE(minorFaultsWritingPages(static_cast<char*>(control), bytes, page), static_cast<long>(pages / 2));
  // ...and after populatePages it does not. A sanitizer's shadow memory (an eighth of the size)
  // may still fault on its first reads, hence a quarter and not zero.
  const bool populated = bf::populatePages(fresh, bytes);
  if (populated) {
    EXPECT_LE(minorFaultsWritingPages(static_cast<char*>(fresh), bytes, page), static_cast<long>(pages / 4));
  }
  munmap(fresh, bytes);
  munmap(control, bytes);
  if (!populated) GTEST_SKIP() << "this kernel has no MADV_POPULATE_WRITE (Linux 5.14)";
}
#endif

TEST(PagePopulate, PopulatedVectorIsAVector) {
  bf::PopulatedVector<double> a;
  for (int i = 0; i < 20000; ++i) a.push_back(0.5 * i);  // past kPopulateMinBytes as it grows
  ASSERT_EQ(a.size(), 20000u);
  EXPECT_GE(a.capacity() * sizeof(double), bf::kPopulateMinBytes);
  bf::PopulatedVector<double> b = a;
  EXPECT_EQ(a, b);
  bf::PopulatedVector<double> c;
  c.swap(b);  // allocators are always equal: storage changes hands
  EXPECT_TRUE(b.empty());
  EXPECT_EQ(c[19999], 0.5 * 19999);
  EXPECT_TRUE(bf::PopulatingAllocator<double>() == bf::PopulatingAllocator<int>());
}

TEST(PagePopulate, ReservePopulatedKeepsTheElementsAndOnlyGrows) {
  std::vector<int> v(1000);
  std::iota(v.begin(), v.end(), 3);
  bf::reservePopulated(v, 100000);  // 400 KB: mapped in, the old elements moved there
  ASSERT_EQ(v.size(), 1000u);
  EXPECT_GE(v.capacity(), 100000u);
  for (std::size_t i = 0; i < v.size(); ++i) ASSERT_EQ(v[i], static_cast<int>(3 + i)) << "entry " << i;
  const int* before = v.data();
  bf::reservePopulated(v, 10);  // room enough already: nothing moves
  EXPECT_EQ(v.data(), before);
}

// reserveWritten: the same growth as reservePopulated, the elements kept, nothing past them.
TEST(PagePopulate, ReserveWrittenKeepsTheElementsAndOnlyGrows) {
  std::vector<int> v(1000);
  std::iota(v.begin(), v.end(), 3);
  bf::reserveWritten(v, 100000);
  ASSERT_EQ(v.size(), 1000u);
  EXPECT_GE(v.capacity(), 100000u);
  for (std::size_t i = 0; i < v.size(); ++i) ASSERT_EQ(v[i], static_cast<int>(3 + i)) << "entry " << i;
  const int* before = v.data();
  bf::reserveWritten(v, 10);  // room enough already: nothing moves
  EXPECT_EQ(v.data(), before);
  EXPECT_EQ(v.size(), 1000u);
}

}  // namespace
