#pragma once
/// \file error.h
/// The one exception type the core throws for bad input (files, fields, meshes).

#include <stdexcept>
#include <string>

namespace bf {

/// Thrown for invalid user input: a malformed file, a bad setting, a degenerate mesh.
/// what() names the file and line, or the field, that is wrong.
class Error : public std::runtime_error {
 public:
  /// \param message full, human-readable description naming what is wrong
  explicit Error(const std::string& message) : std::runtime_error(message) {}
};

}  // namespace bf
