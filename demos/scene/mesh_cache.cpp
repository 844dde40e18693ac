#include "scene/mesh_cache.h"

#include <unistd.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "bullet_fracture/error.h"
#include "bullet_fracture/hash.h"
#include "bullet_fracture/io/mesh_readers.h"

#ifndef BF_MESH_CACHE_DIR
#define BF_MESH_CACHE_DIR "mesh_cache"
#endif

namespace bf::scene {

namespace fs = std::filesystem;

namespace {

std::string hex16(std::uint64_t v) {
  char s[17];
  std::snprintf(s, sizeof s, "%016llx", static_cast<unsigned long long>(v));
  return s;
}

}  // namespace

std::string defaultMeshCacheDir() { return BF_MESH_CACHE_DIR; }

std::uint64_t hashText(const std::string& text, std::uint64_t hash) {
  return fnv1a(text.data(), text.size(), hash);
}

std::uint64_t hashFile(const std::string& path, std::uint64_t hash) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(path + ":0: cannot open file");
  std::array<char, 1 << 14> buf{};
  while (in) {
    in.read(buf.data(), static_cast<std::streamsize>(buf.size()));
    hash = fnv1a(buf.data(), static_cast<std::size_t>(in.gcount()), hash);
  }
  return hash;
}

std::string gmshVersion() {
  FILE* p = popen("gmsh --version 2>&1 < /dev/null", "r");
  if (!p) return "";
  std::string out;
  char line[256];
  if (std::fgets(line, sizeof line, p)) out = line;
  pclose(p);
  while (!out.empty() && (out.back() == '\n' || out.back() == '\r')) out.pop_back();
  return out;
}

TetMesh cachedMesh(const std::string& cacheDir, const std::string& stem, std::uint64_t key,
                   const std::function<std::string(const std::string& workDir)>& make,
                   bool* made) {
  const fs::path final = fs::path(cacheDir) / (stem + "-" + hex16(key) + ".msh");
  std::error_code ec;
  if (fs::is_regular_file(final, ec)) {
    if (made) *made = false;
    return io::readGmsh(final.string());
  }
  fs::create_directories(cacheDir, ec);
  if (ec) throw Error(cacheDir + ":0: cannot create the mesh cache folder: " + ec.message());
  // A private folder per process, so two runs meshing the same file at once never share one.
  const fs::path work =
      fs::path(cacheDir) / (stem + "-" + hex16(key) + ".work-" + std::to_string(getpid()));
  fs::remove_all(work, ec);
  fs::create_directories(work, ec);
  if (ec) throw Error(work.string() + ":0: cannot create directory: " + ec.message());
  std::string msh;
  try {
    msh = make(work.string());
  } catch (...) {
    // Keep the folder (its gmsh log is named in the error); the next run starts afresh.
    throw;
  }
  fs::rename(msh, final, ec);  // atomic within one file system; the last writer wins
  if (ec) throw Error(final.string() + ":0: cannot move the new mesh into the cache: " + ec.message());
  fs::remove_all(work, ec);
  if (made) *made = true;
  return io::readGmsh(final.string());
}

TetMesh cachedGeoMesh(const std::string& geoPath, double size, const std::string& cacheDir,
                      bool* made) {
  std::uint64_t key = kFnv1aBasis;
  key = hashFile(geoPath, key);
  std::ostringstream s;
  s.imbue(std::locale::classic());
  s.precision(17);
  s << "size=" << size << ";" << gmshVersion();
  key = hashText(s.str(), key);
  const std::string stem = fs::path(geoPath).stem().string();
  return cachedMesh(cacheDir, stem, key, [&](const std::string& work) {
    io::meshGeoWithGmsh(geoPath, size, work);
    return (fs::path(work) / (stem + ".msh")).string();
  }, made);
}

}  // namespace bf::scene
