// boundaryFacesOwned() with its working arrays kept between calls (tet_mesh.h).
#pragma once

#include <cstdint>
#include <vector>

#include "bullet_fracture/tet_mesh.h"

namespace bf::detail {

/// The working arrays of one boundary-face search, reused by the next: a body rebuilds its
/// surface after every fracture pass and extraction, and a megabyte of fresh entries each time
/// faults in page by page.
struct BoundaryFaceScratch {
  struct Entry {
    std::int32_t mid, max;  // the face's second and third smallest nodes
    BoundaryFace face;
  };
  std::vector<std::int32_t> start, fill;  // per smallest node: bucket start, next free entry
  std::vector<Entry> all;                 // every face of every tet, bucketed
};

/// boundaryFacesOwned(tets) into `out` (cleared first), with `scratch`'s arrays.
void boundaryFacesOwned(const std::vector<Tet>& tets, BoundaryFaceScratch& scratch,
                        std::vector<BoundaryFace>& out);

}  // namespace bf::detail
