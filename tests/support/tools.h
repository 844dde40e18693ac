#pragma once
// External tools the tests may need (gmsh for meshes from .geo files); a test that lacks one
// is skipped, naming it, rather than failed.
#include <cstdlib>

namespace bf::test {

/// Whether the `gmsh` command is on the PATH.
inline bool haveGmsh() { return std::system("command -v gmsh > /dev/null 2>&1") == 0; }

}  // namespace bf::test
