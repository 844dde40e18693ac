#pragma once
// Internal to bullet_fracture_io: a line-at-a-time reader over a whole text file loaded into
// memory, with numbered, tokenised lines and number parsing whose errors name "<path>:<line>: ".

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <string_view>
#include <system_error>
#include <utility>
#include <vector>

#include "bullet_fracture/error.h"

namespace bf::io::detail {

/// Reads a text file line by line: blank lines are skipped, an optional comment character
/// ends a line, each line is trimmed and split on blanks. Errors are bf::Error "<path>:<line>: ".
class LineReader {
 public:
  /// Loads the whole file (one read is much faster than line-wise streams on big meshes).
  /// \param comment a character that starts a comment running to the end of the line, or 0
  LineReader(std::string path, char comment) : path_(std::move(path)), comment_(comment) {
    std::error_code ec;
    // A directory opens as a stream on Linux, with a nonsense size.
    if (std::filesystem::is_directory(path_, ec)) failAt(0, "cannot open file: it is a directory");
    std::ifstream f(path_, std::ios::binary | std::ios::ate);
    if (!f && !std::filesystem::exists(path_, ec)) failAt(0, "cannot open file: no such file");
    if (!f) failAt(0, "cannot open file");
    const std::streamoff size = f.tellg();
    if (size < 0) failAt(0, "cannot read file");
    data_.resize(static_cast<std::size_t>(size));
    f.seekg(0);
    if (size > 0 && !f.read(data_.data(), size)) failAt(0, "cannot read file");
  }

  // Tokens are views into data_, so a copy would dangle.
  LineReader(const LineReader&) = delete;
  LineReader& operator=(const LineReader&) = delete;

  /// Moves to the next non-blank line and splits it; false at the end of the file, where
  /// lineNo() becomes the file's last line number.
  bool next() {
    while (pos_ < data_.size()) {
      const std::size_t end = data_.find('\n', pos_);
      const std::size_t stop = end == std::string::npos ? data_.size() : end;
      unterminated_ = end == std::string::npos;
      std::string_view l(data_.data() + pos_, stop - pos_);
      pos_ = end == std::string::npos ? data_.size() : end + 1;
      ++lineNo_;
      if (comment_ != 0) l = l.substr(0, std::min(l.find(comment_), l.size()));
      split(l);
      if (!tokens_.empty()) return true;
    }
    return false;
  }

  /// Tokens of the current line.
  const std::vector<std::string_view>& tokens() const { return tokens_; }
  /// Number of tokens on the current line.
  std::size_t size() const { return tokens_.size(); }
  /// Whether the current line is a Gmsh section marker ("$Name").
  bool isMarker() const { return tokens_[0][0] == '$'; }
  /// Whether the current line is exactly `marker`.
  bool is(std::string_view marker) const { return tokens_.size() == 1 && tokens_[0] == marker; }
  /// 1-based number of the current line.
  long lineNo() const { return lineNo_; }
  /// The file's path, as given.
  const std::string& path() const { return path_; }

  /// Throws bf::Error "<path>:<line>: what".
  [[noreturn]] void failAt(long line, const std::string& what) const {
    throw Error(path_ + ":" + std::to_string(line) + ": " + what);
  }
  /// Throws naming the current line.
  [[noreturn]] void fail(const std::string& what) const { failAt(lineNo_, what); }

  /// Requires exactly `n` tokens on the current line; `layout` describes them for the message.
  void expectCount(std::size_t n, const std::string& layout) const {
    if (tokens_.size() == n) return;
    // A file cut mid-line ends in a short line with no newline.
    const std::string cut = unterminated_ && tokens_.size() < n ? "truncated file: " : "";
    fail(cut + "expected " + std::to_string(n) + (n == 1 ? " value (" : " values (") + layout +
         "), found " + std::to_string(tokens_.size()));
  }

  /// Token k as an integer; `what` names it in the message.
  std::int64_t integer(std::size_t k, const char* what) const {
    std::string_view t = tokens_[k];
    if (t.size() > 1 && t[0] == '+') t.remove_prefix(1);  // from_chars takes no '+'
    std::int64_t v = 0;
    const auto r = std::from_chars(t.data(), t.data() + t.size(), v);
    if (r.ec == std::errc::result_out_of_range) fail(quoted(k) + " is out of range (" + what + ")");
    if (r.ec != std::errc() || r.ptr != t.data() + t.size())
      fail(quoted(k) + " is not an integer (" + what + ")");
    return v;
  }

  /// Token k as an int in [lo, hi].
  int integerIn(std::size_t k, std::int64_t lo, std::int64_t hi, const char* what) const {
    const std::int64_t v = integer(k, what);
    if (v < lo || v > hi)
      fail(std::string(what) + " " + std::to_string(v) + " is outside " + std::to_string(lo) +
           ".." + std::to_string(hi));
    return static_cast<int>(v);
  }

  /// Token k as a finite double; NaN and infinities are rejected before any comparison.
  double real(std::size_t k, const char* what) const {
    std::string_view t = tokens_[k];
    if (t.size() > 1 && t[0] == '+') t.remove_prefix(1);
    double v = 0.0;
    const auto r = std::from_chars(t.data(), t.data() + t.size(), v);
    if (r.ec == std::errc::result_out_of_range) {
      // from_chars reports overflow and underflow alike; strtod tells them apart.
      const std::string copy(t);
      v = std::strtod(copy.c_str(), nullptr);
    } else if (r.ec != std::errc() || r.ptr != t.data() + t.size()) {
      fail(quoted(k) + " is not a number (" + what + ")");
    }
    if (!std::isfinite(v)) fail(quoted(k) + " is not a finite number (" + what + ")");
    return v;
  }

 private:
  std::string quoted(std::size_t k) const { return "'" + std::string(tokens_[k]) + "'"; }

  void split(std::string_view l) {
    tokens_.clear();
    auto blank = [](char c) {
      return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f';
    };
    std::size_t i = 0;
    while (i < l.size()) {
      while (i < l.size() && blank(l[i])) ++i;
      const std::size_t b = i;
      while (i < l.size() && !blank(l[i])) ++i;
      if (i > b) tokens_.push_back(l.substr(b, i - b));
    }
  }

  std::string path_;
  char comment_;
  std::string data_;
  std::size_t pos_ = 0;
  long lineNo_ = 0;
  bool unterminated_ = false;  // the current line is the last and has no newline
  std::vector<std::string_view> tokens_;
};

}  // namespace bf::io::detail
