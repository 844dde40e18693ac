#pragma once
// The study's cost measure: CPU time of the calling thread (the stepping loop runs on it).

#include <time.h>

namespace bf::study {

/// CPU seconds used so far by the calling thread (CLOCK_THREAD_CPUTIME_ID).
inline double threadCpu() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

}  // namespace bf::study
