// FNV-1a 64 (bullet_fracture/hash.h) against the published test vectors of its authors' reference
// (Fowler, Noll, Vo: "FNV-1a 64-bit" test suite), and the chaining the state hashes rely on.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <string>

#include "bullet_fracture/hash.h"

namespace {

std::uint64_t ofText(const std::string& s) { return bf::fnv1a(s.data(), s.size()); }

TEST(Hash, Fnv1aMatchesThePublishedVectors) {
  EXPECT_EQ(ofText(""), 0xcbf29ce484222325ull);  // the offset basis itself
  EXPECT_EQ(bf::kFnv1aBasis, 0xcbf29ce484222325ull);
  EXPECT_EQ(ofText("a"), 0xaf63dc4c8601ec8cull);
  EXPECT_EQ(ofText("foobar"), 0x85944171f73967e8ull);
}

TEST(Hash, ChainedCallsHashTheConcatenation) {
  const std::string a = "fracture ", b = "body";
  EXPECT_EQ(bf::fnv1a(b.data(), b.size(), ofText(a)), ofText(a + b));
}

TEST(Hash, WordHashesEightBytesLeastSignificantFirst) {
  const std::uint64_t v = 0x0123456789abcdefull;
  const unsigned char bytes[8] = {0xef, 0xcd, 0xab, 0x89, 0x67, 0x45, 0x23, 0x01};
  EXPECT_EQ(bf::fnv1aWord(v), bf::fnv1a(bytes, sizeof bytes));
  EXPECT_NE(bf::fnv1aWord(v), bf::fnv1aWord(v ^ 1u));  // a one-bit change is seen
}

}  // namespace
