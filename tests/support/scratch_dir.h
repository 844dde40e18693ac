#pragma once
// A fresh, empty folder for one test, removed afterwards: the tests that write files share it.
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <string>
#include <system_error>

#include <gtest/gtest.h>

namespace bf::test {

/// `<temp>/<prefix>_<pid>_<suite>_<test>` (the '/' of parameterised names made '_'), created
/// empty when constructed inside a test and removed when destroyed; with `keepOnFailure` it
/// is kept if the test failed, to look at.
class ScratchDir {
 public:
  explicit ScratchDir(const std::string& prefix, bool keepOnFailure = false)
      : keepOnFailure_(keepOnFailure) {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    std::string name = prefix + "_" + std::to_string(::getpid());
    if (info != nullptr) name += std::string("_") + info->test_suite_name() + "_" + info->name();
    std::replace(name.begin(), name.end(), '/', '_');
    path_ = std::filesystem::temp_directory_path() / name;
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
    std::filesystem::create_directories(path_);
  }
  ~ScratchDir() {
    if (keepOnFailure_ && ::testing::Test::HasFailure()) return;
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  ScratchDir(const ScratchDir&) = delete;
  ScratchDir& operator=(const ScratchDir&) = delete;

  /// The folder.
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
  bool keepOnFailure_;
};

}  // namespace bf::test
