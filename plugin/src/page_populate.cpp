#include "bullet_fracture/page_populate.h"

#include <cstdint>

#if defined(__linux__)
#include <sys/mman.h>
#include <unistd.h>
#endif

namespace bf {

bool populatePages(void* data, std::size_t bytes) noexcept {
#if defined(__linux__)
  // MADV_POPULATE_WRITE is 23 in the kernel's ABI; glibc's headers name it from 2.35.
#ifdef MADV_POPULATE_WRITE
  constexpr int kPopulateWrite = MADV_POPULATE_WRITE;
#else
  constexpr int kPopulateWrite = 23;
#endif
  const long pageSize = sysconf(_SC_PAGESIZE);
  if (data == nullptr || pageSize <= 0) return false;
  const auto page = static_cast<std::uintptr_t>(pageSize);
  // The whole pages inside the allocation only: the partial ones at its ends may belong to
  // its neighbours in the heap (mapping them in would be harmless, but they are not ours).
  const auto begin = (reinterpret_cast<std::uintptr_t>(data) + page - 1) & ~(page - 1);
  const auto end = (reinterpret_cast<std::uintptr_t>(data) + bytes) & ~(page - 1);
  return end > begin && madvise(reinterpret_cast<void*>(begin), end - begin, kPopulateWrite) == 0;
#else
  (void)data, (void)bytes;
  return false;
#endif
}

}  // namespace bf
