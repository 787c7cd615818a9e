// NRRD (.nrrd attached, .nhdr detached): magic NRRD000N, `field: value` lines (`key:=value` pairs and
// `#` comments ignored), a blank line before attached data, or `data file:` naming a detached file.
#include <Eigen/Dense>
#include <cmath>
#include <map>
#include <optional>

#include "io_internal.h"
#include "ragruss/core/error.h"
#include "ragruss/volume/io.h"

namespace fs = std::filesystem;

namespace ragruss::volume {
namespace {

using detail::quote;

struct NrrdHeader {
  std::map<std::string, std::string> fields;  // lower-case field name -> value
  std::uint64_t data_offset = 0;              // attached: first byte after the blank line
  bool attached = false;                      // a blank line ended the header
};

NrrdHeader parse_nrrd_header(detail::InputFile& file) {
  const std::string where = file.path().string();
  std::size_t prefix_bytes = 64 * 1024;
  while (true) {
    const std::string text = file.read_prefix(prefix_bytes);
    const bool whole_file = text.size() >= file.size();
    RAGRUSS_CHECK(text.size() >= 8 && text.compare(0, 7, "NRRD000") == 0 && text[7] >= '1' && text[7] <= '5',
                  where << ": not a NRRD file (expected the magic NRRD0001..NRRD0005, got "
                        << quote(text.substr(0, std::min<std::size_t>(text.size(), 8))) << ")");
    NrrdHeader h;
    detail::HeaderLines lines(text, whole_file);
    bool need_more = false;
    while (true) {
      std::string_view line;
      const auto next = lines.next(line);
      if (next == detail::HeaderLines::Next::end_of_file) return h;  // detached header without a blank line
      if (next == detail::HeaderLines::Next::need_more) {
        need_more = true;
        break;
      }
      const int line_no = lines.line_number();
      if (line_no == 1) continue;  // magic
      if (line.empty()) {
        h.attached = true;
        h.data_offset = lines.offset();
        return h;
      }
      if (line[0] == '#') continue;
      const std::size_t kv = line.find(":=");
      if (kv != std::string_view::npos) continue;  // key/value pairs carry no geometry
      const std::size_t colon = line.find(": ");
      RAGRUSS_CHECK(colon != std::string_view::npos,
                    where << ": line " << line_no << ": expected \"field: value\", got " << quote(line));
      std::string key = detail::trim(line.substr(0, colon));
      for (auto& c : key) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
      RAGRUSS_CHECK(!key.empty(), where << ": line " << line_no << ": empty field name");
      const std::string value = detail::trim(line.substr(colon + 2));
      RAGRUSS_CHECK(h.fields.emplace(key, value).second,
                    where << ": " << key << ": duplicate field (line " << line_no << ")");
    }
    if (need_more) {
      RAGRUSS_CHECK(prefix_bytes < (std::size_t(64) << 20),
                    where << ": no end of the NRRD header in the first " << (prefix_bytes >> 20) << " MiB");
      prefix_bytes *= 4;
    }
  }
}

std::optional<PixelType> nrrd_type(const std::string& t) {
  static const std::map<std::string, PixelType> kTypes = {{"uchar", PixelType::u8},
                                                          {"unsigned char", PixelType::u8},
                                                          {"uint8", PixelType::u8},
                                                          {"uint8_t", PixelType::u8},
                                                          {"short", PixelType::i16},
                                                          {"short int", PixelType::i16},
                                                          {"signed short", PixelType::i16},
                                                          {"signed short int", PixelType::i16},
                                                          {"int16", PixelType::i16},
                                                          {"int16_t", PixelType::i16},
                                                          {"ushort", PixelType::u16},
                                                          {"unsigned short", PixelType::u16},
                                                          {"unsigned short int", PixelType::u16},
                                                          {"uint16", PixelType::u16},
                                                          {"uint16_t", PixelType::u16},
                                                          {"float", PixelType::f32}};
  auto it = kTypes.find(t);
  if (it == kTypes.end()) return std::nullopt;
  return it->second;
}

// "(a,b,c)" -> 3 numbers.
bool parse_vector(std::string_view s, Eigen::Vector3d& out) {
  const std::string t = detail::trim(s);
  if (t.size() < 2 || t.front() != '(' || t.back() != ')') return false;
  std::string inner = t.substr(1, t.size() - 2);
  for (auto& c : inner)
    if (c == ',') c = ' ';
  const auto tokens = detail::split_ws(inner);
  if (tokens.size() != 3) return false;
  for (int i = 0; i < 3; ++i)
    if (!detail::parse_double_token(tokens[i], out[i])) return false;
  return true;
}

// Splits "(..) (..) (..)" into the parenthesised groups.
std::vector<std::string> vector_groups(const std::string& s) {
  std::vector<std::string> out;
  std::size_t i = 0;
  while (i < s.size()) {
    while (i < s.size() && std::isspace(static_cast<unsigned char>(s[i]))) ++i;
    if (i >= s.size()) break;
    if (s[i] != '(') {
      // "none" marks a non-spatial axis.
      std::size_t j = i;
      while (j < s.size() && !std::isspace(static_cast<unsigned char>(s[j]))) ++j;
      out.push_back(s.substr(i, j - i));
      i = j;
      continue;
    }
    const std::size_t close = s.find(')', i);
    if (close == std::string::npos) {
      out.push_back(s.substr(i));
      break;
    }
    out.push_back(s.substr(i, close - i + 1));
    i = close + 1;
  }
  return out;
}

}  // namespace

AnyVolume read_nrrd(const fs::path& path) {
  detail::InputFile file(path);
  const std::string where = path.string();
  const NrrdHeader h = parse_nrrd_header(file);
  auto find = [&](const char* key) -> const std::string* {
    auto it = h.fields.find(key);
    return it == h.fields.end() ? nullptr : &it->second;
  };
  auto require = [&](const char* key) -> const std::string& {
    const std::string* v = find(key);
    RAGRUSS_CHECK(v != nullptr, where << ": " << key << ": required field is missing");
    return *v;
  };
  auto fail = [&](const std::string& key, const std::string& message) {
    RAGRUSS_FAIL(where << ": " << key << ": " << message);
  };

  long long dim = 0;
  if (!detail::parse_int_token(require("dimension"), dim))
    fail("dimension", "expected an integer, got " + quote(require("dimension")));
  if (dim != 3) fail("dimension", "ragruss reads 3-D volumes only, got dimension " + std::to_string(dim));

  const std::string& type_text = require("type");
  const auto type = nrrd_type(type_text);
  if (!type)
    fail("type", "unsupported or unknown type " + quote(type_text) + " (supported: uchar, short, ushort, float)");

  std::array<long long, 3> dims{};
  {
    const auto tokens = detail::split_ws(require("sizes"));
    if (tokens.size() != 3) fail("sizes", "expected 3 sizes, got " + quote(require("sizes")));
    for (int a = 0; a < 3; ++a)
      if (!detail::parse_int_token(tokens[a], dims[a]) || dims[a] < 1)
        fail("sizes", "expected 3 positive integers, got " + quote(require("sizes")));
  }
  const std::uint64_t data_bytes = detail::checked_byte_count(dims, *type, where + ": sizes");

  Geometry g;
  for (int a = 0; a < 3; ++a) g.size[a] = static_cast<int>(dims[a]);
  if (const std::string* sd = find("space dimension")) {
    long long n = 0;
    if (!detail::parse_int_token(*sd, n) || n != 3) fail("space dimension", "expected 3, got " + quote(*sd));
  }
  if (const std::string* dirs = find("space directions")) {
    const auto groups = vector_groups(*dirs);
    if (groups.size() != 3) fail("space directions", "expected 3 vectors \"(x,y,z)\", got " + quote(*dirs));
    for (int a = 0; a < 3; ++a) {
      Eigen::Vector3d v;
      if (!parse_vector(groups[a], v)) fail("space directions", "expected 3 vectors \"(x,y,z)\", got " + quote(*dirs));
      const double len = v.norm();
      if (!(len > 0)) fail("space directions", "axis " + std::to_string(a) + " has zero length (non-positive spacing)");
      g.spacing_mm[a] = len;
      g.direction.col(a) = v / len;
    }
    const double err = (g.direction.transpose() * g.direction - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
    if (!(err <= 1e-4))
      fail("space directions", "axes are not orthogonal (max |D^T D - I| = " + std::to_string(err) + ")");
  } else if (const std::string* sp = find("spacings")) {
    const auto tokens = detail::split_ws(*sp);
    if (tokens.size() != 3) fail("spacings", "expected 3 numbers, got " + quote(*sp));
    for (int a = 0; a < 3; ++a) {
      double s = 0;
      if (!detail::parse_double_token(tokens[a], s)) fail("spacings", "expected 3 numbers, got " + quote(*sp));
      if (!(s > 0)) fail("spacings", "spacing must be positive, got " + quote(*sp));
      g.spacing_mm[a] = s;
    }
  }
  if (const std::string* o = find("space origin")) {
    Eigen::Vector3d v;
    if (!parse_vector(*o, v)) fail("space origin", "expected \"(x,y,z)\", got " + quote(*o));
    g.origin_mm = v;
  }
  try {
    g.validate();
  } catch (const Error& e) {
    RAGRUSS_FAIL(where << ": " << e.what());
  }

  const std::string& encoding = require("encoding");
  bool gzip = false;
  if (encoding == "gzip" || encoding == "gz") {
    gzip = true;
  } else if (encoding != "raw") {
    fail("encoding", "unsupported encoding " + quote(encoding) + " (supported: raw, gzip)");
  }
  bool big_endian = false;
  if (const std::string* e = find("endian")) {
    if (*e == "big")
      big_endian = true;
    else if (*e != "little")
      fail("endian", "expected little or big, got " + quote(*e));
  } else if (pixel_size(*type) > 1) {
    fail("endian", "required field is missing for " + type_text + " data");
  }
  long long line_skip = 0, byte_skip = 0;
  if (const std::string* ls = find("line skip"))
    if (!detail::parse_int_token(*ls, line_skip) || line_skip < 0)
      fail("line skip", "expected a non-negative integer, got " + quote(*ls));
  if (const std::string* bs = find("byte skip"))
    if (!detail::parse_int_token(*bs, byte_skip) || byte_skip < -1)
      fail("byte skip", "expected -1 or a byte count, got " + quote(*bs));
  if (byte_skip == -1 && gzip) fail("byte skip", "-1 (data at the end) cannot be used with gzip encoding");

  // Locate the data.
  const std::string* data_file = find("data file");
  if (!data_file) data_file = find("datafile");
  std::optional<detail::InputFile> detached;
  std::string data_where = where;
  std::uint64_t offset = 0;
  if (data_file) {
    if (data_file->rfind("LIST", 0) == 0 || data_file->find('%') != std::string::npos)
      fail("data file", "file lists and patterns (" + quote(*data_file) + ") are not supported");
    const fs::path data_path = path.parent_path() / *data_file;
    std::error_code ec;
    if (!fs::exists(data_path, ec)) fail("data file", "detached data file " + data_path.string() + " not found");
    detached.emplace(data_path);
    data_where = data_path.string();
  } else {
    if (!h.attached) fail("data file", "required for a header without attached data (no blank line ends the header)");
    offset = h.data_offset;
  }
  detail::InputFile& src = detached ? *detached : file;
  if (line_skip > 0) {
    // Skips whole lines of the data file (rare: text preambles in detached files).
    const std::string pre = src.read_prefix(std::size_t(1) << 20);
    long long skipped = 0;
    std::size_t p = offset;
    while (skipped < line_skip) {
      const std::size_t nl = pre.find('\n', p);
      if (nl == std::string::npos) fail("line skip", "the data has fewer than " + std::to_string(line_skip) + " lines");
      p = nl + 1;
      ++skipped;
    }
    offset = p;
  }
  RAGRUSS_CHECK(offset <= src.size(), data_where << ": truncated data: the data would start at byte " << offset);
  if (byte_skip == -1) {
    RAGRUSS_CHECK(src.size() - offset >= data_bytes, data_where << ": truncated data: sizes " << dims[0] << " "
                                                                << dims[1] << " " << dims[2] << " need " << data_bytes
                                                                << " bytes, the file holds " << src.size() - offset);
    offset = src.size() - data_bytes;
  } else {
    offset += static_cast<std::uint64_t>(byte_skip);
    RAGRUSS_CHECK(offset <= src.size(), data_where << ": truncated data: byte skip " << byte_skip << " passes the end");
  }
  const std::uint64_t available = src.size() - offset;

  AnyVolume out;
  out.type = *type;
  out.geometry = g;
  if (!gzip) {
    RAGRUSS_CHECK(available >= data_bytes, data_where << ": truncated data: sizes " << dims[0] << " " << dims[1] << " "
                                                      << dims[2] << " " << type_text << " need " << data_bytes
                                                      << " bytes, the file holds " << available);
    RAGRUSS_CHECK(available == data_bytes || byte_skip != 0,
                  data_where << ": header/data size mismatch: sizes " << dims[0] << " " << dims[1] << " " << dims[2]
                             << " " << type_text << " need " << data_bytes << " bytes, " << available
                             << " bytes of data follow");
    out.bytes = detail::allocate_bytes(data_bytes, data_where);
    src.read_at(offset, out.bytes.data(), data_bytes, "voxel data");
  } else {
    RAGRUSS_CHECK(data_bytes / detail::kMaxInflateRatio <= available,
                  data_where << ": truncated data: " << available << " gzip bytes cannot hold the " << data_bytes
                             << " bytes the sizes declare");
    std::vector<std::uint8_t> packed = detail::allocate_bytes(available, data_where);
    src.read_at(offset, packed.data(), packed.size(), "gzip voxel data");
    out.bytes = detail::inflate_exact(packed.data(), packed.size(), data_bytes, true, data_where + ": encoding gzip");
  }
  if (big_endian == detail::host_is_little_endian())
    detail::swap_bytes(out.bytes.data(), out.bytes.size(), pixel_size(*type));
  return out;
}

}  // namespace ragruss::volume
