#include "bullet_fracture/io/mesh_writers.h"

#include <cerrno>
#include <charconv>
#include <cstdint>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>
#include <system_error>
#include <utility>

#include "bullet_fracture/error.h"

namespace bf::io {
namespace {

// Files are built in memory and written with one fwrite: fast for 100k-tet frames and it
// gives one place to check for errors.

[[noreturn]] void cannotWrite(const std::string& path, int err) {
  throw Error(path + ": cannot write: " + std::generic_category().message(err));
}

/// Writes `text` to `file`; errors are reported against `shownPath` (the user's path).
void writeText(const std::string& shownPath, const std::string& file, const std::string& text) {
  // Binary mode: the formats want '\n', not "\r\n", on every platform.
  std::FILE* f = std::fopen(file.c_str(), "wb");
  if (!f) cannotWrite(shownPath, errno != 0 ? errno : EIO);
  errno = 0;
  const std::size_t written = std::fwrite(text.data(), 1, text.size(), f);
  int err = (written != text.size() || std::ferror(f)) ? (errno != 0 ? errno : EIO) : 0;
  // fclose flushes the stdio buffer, so a full disk often shows up only here.
  if (std::fclose(f) != 0 && err == 0) err = errno != 0 ? errno : EIO;
  if (err != 0) cannotWrite(shownPath, err);
}

// std::to_chars is locale-independent (a host app's setlocale cannot turn '.' into ',') and
// its shortest form parses back to the same double.
void appendDouble(std::string& out, double v) {
  // Spelled out because to_chars may give "-nan"; these are the tokens VTK's writer uses.
  if (std::isnan(v)) {
    out += "nan";
    return;
  }
  if (std::isinf(v)) {
    out += std::signbit(v) ? "-inf" : "inf";
    return;
  }
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  out.append(buf, r.ptr);
}

void appendInt(std::string& out, long long v) {
  char buf[24];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  out.append(buf, r.ptr);
}

/// Escapes the five XML special characters for use inside an attribute value.
std::string xmlEscape(const std::string& s) {
  std::string out;
  out.reserve(s.size());
  for (const char c : s) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      case '\'': out += "&apos;"; break;
      default: out += c;
    }
  }
  return out;
}

/// Throws if any index of `elements` is outside 0..n-1: such a file would not load.
template <class Element>
void checkIndices(const std::string& path, const std::vector<Element>& elements, long long n,
                  const char* what) {
  for (std::size_t e = 0; e < elements.size(); ++e)
    for (const auto idx : elements[e])
      if (idx < 0 || idx >= n) {
        std::string msg = path + ": " + what + " ";
        appendInt(msg, static_cast<long long>(e));
        msg += " refers to point ";
        appendInt(msg, idx);
        msg += ", outside 0..";
        appendInt(msg, n - 1);
        throw Error(msg);
      }
}

/// Throws unless `flags` is null or has one entry per face.
void checkFlags(const std::string& path, const std::vector<Tri>& faces,
                const std::vector<std::uint8_t>* flags) {
  if (!flags || flags->size() == faces.size()) return;
  std::string msg = path + ": crack flags: ";
  appendInt(msg, static_cast<long long>(flags->size()));
  msg += " given for ";
  appendInt(msg, static_cast<long long>(faces.size()));
  throw Error(msg + " faces");
}

/// `s` with blanks replaced by '_': an OBJ name or file name must be one token.
std::string blankless(std::string s) {
  for (char& c : s)
    if (c == ' ' || c == '\t' || c == '\n' || c == '\r') c = '_';
  return s;
}

void appendPositions(std::string& out, const Points& positions, const char* prefix) {
  for (Eigen::Index i = 0; i < positions.cols(); ++i) {
    out += prefix;
    for (int a = 0; a < 3; ++a) {
      if (a > 0) out += ' ';
      appendDouble(out, positions(a, i));
    }
    out += '\n';
  }
}

void appendFieldArrays(std::string& out, const std::string& path, const char* kind,
                       const std::vector<Field>& fields, long long items) {
  for (const Field& f : fields) {
    const long long expected = static_cast<long long>(f.components) * items;
    if (f.components < 1 || static_cast<long long>(f.values.size()) != expected) {
      std::string msg = path + ": " + kind + " field '" + f.name + "' needs ";
      appendInt(msg, f.components);
      msg += " x ";
      appendInt(msg, items);
      msg += " = ";
      appendInt(msg, expected);
      msg += " values (components x items), got ";
      appendInt(msg, static_cast<long long>(f.values.size()));
      throw Error(msg);
    }
    out += "        <DataArray type=\"Float64\" Name=\"" + xmlEscape(f.name) +
           "\" NumberOfComponents=\"";
    appendInt(out, f.components);
    out += "\" format=\"ascii\">\n";
    std::size_t k = 0;
    for (long long i = 0; i < items; ++i) {
      out += "          ";
      for (int c = 0; c < f.components; ++c, ++k) {
        if (c > 0) out += ' ';
        appendDouble(out, f.values[k]);
      }
      out += '\n';
    }
    out += "        </DataArray>\n";
  }
}

}  // namespace

void writeObj(const std::string& path, const Points& positions, const std::vector<Tri>& faces,
              const std::string& group, const std::vector<std::uint8_t>* crackFlags,
              const std::string& mtllib) {
  checkIndices(path, faces, positions.cols(), "face");
  checkFlags(path, faces, crackFlags);
  // A space would split the name into several OBJ groups.
  std::string name = blankless(group.empty() ? std::string("surface") : group);
  std::string out;
  out.reserve(static_cast<std::size_t>(positions.cols()) * 64 + faces.size() * 24 + 256);
  out += "# Bullet Fracture surface: ";
  appendInt(out, positions.cols());
  out += " vertices, ";
  appendInt(out, static_cast<long long>(faces.size()));
  out += " triangles\n";
  if (!mtllib.empty()) out += "mtllib " + blankless(mtllib) + "\n";
  out += "o " + name + "\n";
  if (!crackFlags) out += "g " + name + "\n";
  // Every position is written, referenced or not, so indices match the caller's numbering.
  appendPositions(out, positions, "v ");
  auto appendFaces = [&](int flag) {
    for (std::size_t f = 0; f < faces.size(); ++f) {
      if (crackFlags && ((*crackFlags)[f] != 0 ? 1 : 0) != flag) continue;
      out += 'f';
      for (const auto idx : faces[f]) {
        out += ' ';
        appendInt(out, static_cast<long long>(idx) + 1);
      }
      out += '\n';
    }
  };
  if (!crackFlags) {
    appendFaces(0);
  } else {
    std::size_t cracks = 0;
    for (const std::uint8_t c : *crackFlags) cracks += c != 0 ? 1 : 0;
    if (cracks < faces.size()) {
      out += "g surface\nusemtl surface\n";
      appendFaces(0);
    }
    if (cracks > 0) {
      out += "g crack\nusemtl crack\n";
      appendFaces(1);
    }
  }
  writeText(path, path, out);
}

void writeCrackMtl(const std::string& path) {
  writeText(path, path,
            "# Bullet Fracture materials: original surface and crack faces\n"
            "newmtl surface\nKa 0 0 0\nKd 0.8 0.8 0.8\nKs 0 0 0\nd 1\nillum 1\n\n"
            "newmtl crack\nKa 0 0 0\nKd 0.9 0.35 0.15\nKs 0 0 0\nd 1\nillum 1\n");
}

void writePly(const std::string& path, const Points& positions, const std::vector<Tri>& faces,
              const std::vector<std::uint8_t>* crackFlags) {
  checkIndices(path, faces, positions.cols(), "face");
  checkFlags(path, faces, crackFlags);
  std::string out;
  out.reserve(static_cast<std::size_t>(positions.cols()) * 64 + faces.size() * 26 + 256);
  out += "ply\nformat ascii 1.0\ncomment Bullet Fracture surface\nelement vertex ";
  appendInt(out, positions.cols());
  out += "\nproperty double x\nproperty double y\nproperty double z\nelement face ";
  appendInt(out, static_cast<long long>(faces.size()));
  out += "\nproperty list uchar int vertex_indices\n";
  if (crackFlags) out += "property uchar crack\n";
  out += "end_header\n";
  appendPositions(out, positions, "");
  for (std::size_t f = 0; f < faces.size(); ++f) {
    out += '3';
    for (const auto idx : faces[f]) {
      out += ' ';
      appendInt(out, idx);
    }
    if (crackFlags) out += (*crackFlags)[f] != 0 ? " 1" : " 0";
    out += '\n';
  }
  writeText(path, path, out);
}

void writeVtu(const std::string& path, const Points& positions, const std::vector<Tet>& tets,
              const std::vector<Field>& cellFields, const std::vector<Field>& pointFields) {
  const long long nPoints = positions.cols();
  const long long nCells = static_cast<long long>(tets.size());
  checkIndices(path, tets, nPoints, "tet");
  std::string out;
  std::size_t fieldValues = 0;
  for (const Field& f : cellFields) fieldValues += f.values.size();
  for (const Field& f : pointFields) fieldValues += f.values.size();
  out.reserve(static_cast<std::size_t>(nPoints) * 64 + tets.size() * 48 + fieldValues * 24 +
              1024);
  out +=
      "<?xml version=\"1.0\"?>\n"
      "<VTKFile type=\"UnstructuredGrid\" version=\"0.1\" byte_order=\"LittleEndian\">\n"
      "  <UnstructuredGrid>\n"
      "    <Piece NumberOfPoints=\"";
  appendInt(out, nPoints);
  out += "\" NumberOfCells=\"";
  appendInt(out, nCells);
  out += "\">\n      <PointData>\n";
  appendFieldArrays(out, path, "point", pointFields, nPoints);
  out += "      </PointData>\n      <CellData>\n";
  appendFieldArrays(out, path, "cell", cellFields, nCells);
  out +=
      "      </CellData>\n"
      "      <Points>\n"
      "        <DataArray type=\"Float64\" Name=\"Points\" NumberOfComponents=\"3\" "
      "format=\"ascii\">\n";
  appendPositions(out, positions, "          ");
  out +=
      "        </DataArray>\n"
      "      </Points>\n"
      "      <Cells>\n"
      "        <DataArray type=\"Int64\" Name=\"connectivity\" format=\"ascii\">\n";
  for (const Tet& t : tets) {
    out += "          ";
    for (int k = 0; k < 4; ++k) {
      if (k > 0) out += ' ';
      appendInt(out, t[k]);
    }
    out += '\n';
  }
  out += "        </DataArray>\n        <DataArray type=\"Int64\" Name=\"offsets\" format=\"ascii\">\n";
  for (long long e = 0; e < nCells; ++e) {
    out += e % 16 == 0 ? "          " : " ";
    appendInt(out, 4 * (e + 1));
    if (e % 16 == 15 || e + 1 == nCells) out += '\n';
  }
  out += "        </DataArray>\n        <DataArray type=\"UInt8\" Name=\"types\" format=\"ascii\">\n";
  for (long long e = 0; e < nCells; ++e) {
    out += e % 32 == 0 ? "          10" : " 10";  // 10 = VTK_TETRA
    if (e % 32 == 31 || e + 1 == nCells) out += '\n';
  }
  out +=
      "        </DataArray>\n"
      "      </Cells>\n"
      "    </Piece>\n"
      "  </UnstructuredGrid>\n"
      "</VTKFile>\n";
  writeText(path, path, out);
}

PvdSeries::PvdSeries(std::string path) : path_(std::move(path)) {}

void PvdSeries::add(double time, const std::string& file) {
  // ParaView cannot order a "nan" timestep, so refuse it here rather than write a broken index.
  if (!std::isfinite(time)) {
    std::string msg = path_ + ": dataset '" + file + "' has a time that is not finite (";
    appendDouble(msg, time);
    throw Error(msg + ")");
  }
  entries_.emplace_back(time, file);
}

void PvdSeries::write() const {
  std::string out =
      "<?xml version=\"1.0\"?>\n"
      "<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n"
      "  <Collection>\n";
  for (const auto& [time, file] : entries_) {
    out += "    <DataSet timestep=\"";
    appendDouble(out, time);
    out += "\" group=\"\" part=\"0\" file=\"" + xmlEscape(file) + "\"/>\n";
  }
  out += "  </Collection>\n</VTKFile>\n";
  // Written beside the target and renamed over it, so a crash mid-write leaves the previous
  // complete index rather than a truncated one.
  const std::string tmp = path_ + ".tmp";
  writeText(path_, tmp, out);
  std::error_code ec;
  std::filesystem::rename(tmp, path_, ec);
  if (ec) {
    std::error_code ignored;
    std::filesystem::remove(tmp, ignored);
    throw Error(path_ + ": cannot write: " + ec.message());
  }
}

}  // namespace bf::io
