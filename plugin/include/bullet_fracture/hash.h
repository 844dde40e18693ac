#pragma once
// FNV-1a, 64 bits: the one byte hash of the project (state hashes for determinism checks, mesh
// cache keys, the implicit solver's coarse-space signature). Not cryptographic.

#include <cstddef>
#include <cstdint>

namespace bf {

/// FNV-1a 64 offset basis: the hash of no bytes.
inline constexpr std::uint64_t kFnv1aBasis = 14695981039346656037ull;

/// FNV-1a 64 prime.
inline constexpr std::uint64_t kFnv1aPrime = 1099511628211ull;

/// FNV-1a 64 of the `n` bytes at `data`, continued from `hash` (chain calls to hash several
/// buffers as one byte string).
inline std::uint64_t fnv1a(const void* data, std::size_t n, std::uint64_t hash = kFnv1aBasis) {
  const auto* bytes = static_cast<const unsigned char*>(data);
  for (std::size_t i = 0; i < n; ++i) {
    hash ^= bytes[i];
    hash *= kFnv1aPrime;
  }
  return hash;
}

/// FNV-1a 64 of a 64-bit value's eight bytes, least significant first (the same on any host),
/// continued from `hash`.
inline std::uint64_t fnv1aWord(std::uint64_t value, std::uint64_t hash = kFnv1aBasis) {
  for (int k = 0; k < 8; ++k) {
    hash ^= (value >> (8 * k)) & 0xffu;
    hash *= kFnv1aPrime;
  }
  return hash;
}

}  // namespace bf
