// Wall-clock timing of a scope into a running total (World::lastProfile's parts). Only read by
// people: no result depends on it.
#pragma once

#include <chrono>

namespace bf::detail {

class ScopedTimer {
 public:
  /// Adds the seconds from now until destruction to `total`.
  explicit ScopedTimer(double& total) : total_(total), start_(std::chrono::steady_clock::now()) {}
  ~ScopedTimer() { total_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count(); }
  ScopedTimer(const ScopedTimer&) = delete;
  ScopedTimer& operator=(const ScopedTimer&) = delete;

 private:
  double& total_;
  std::chrono::steady_clock::time_point start_;
};

}  // namespace bf::detail
