#pragma once
/// \file scoped_timer.h
/// Wall-clock timing of a scope into a running total: the parts of World::lastProfile() and of
/// the Bullet bridge's FractureSystem::lastStep(). Only read by people: no result depends on it.

#include <chrono>

namespace bf {

/// Adds the wall-clock seconds of its lifetime to a running total (`double`, seconds).
class ScopedTimer {
 public:
  /// Starts timing; the seconds until destruction are added to `total`.
  explicit ScopedTimer(double& total) : total_(total), start_(std::chrono::steady_clock::now()) {}
  /// Adds the seconds since construction to the total.
  ~ScopedTimer() { total_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count(); }
  ScopedTimer(const ScopedTimer&) = delete;
  ScopedTimer& operator=(const ScopedTimer&) = delete;

 private:
  double& total_;
  std::chrono::steady_clock::time_point start_;
};

}  // namespace bf
