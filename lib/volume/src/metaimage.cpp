// MetaImage (.mha / .mhd): `Key = Value` text lines ending with ElementDataFile, then the voxel block
// (attached, LOCAL) or a data file next to the header. Reads the block with one fread.
#include <Eigen/Dense>
#include <algorithm>
#include <cstdio>
#include <cstring>
#include <map>
#include <optional>
#include <sstream>

#include "io_internal.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/volume/io.h"

namespace fs = std::filesystem;

namespace ragruss::volume {
namespace {

using detail::quote;

struct ElementTypeName {
  const char* met;
  PixelType type;
};
constexpr ElementTypeName kElementTypes[] = {
    {"MET_UCHAR", PixelType::u8},
    {"MET_SHORT", PixelType::i16},
    {"MET_USHORT", PixelType::u16},
    {"MET_FLOAT", PixelType::f32},
};
// Valid MetaImage types that ragruss does not read (named in the error, unlike garbage).
constexpr const char* kUnsupportedElementTypes[] = {"MET_CHAR",  "MET_INT",       "MET_UINT",       "MET_LONG",
                                                    "MET_ULONG", "MET_LONG_LONG", "MET_ULONG_LONG", "MET_DOUBLE"};

const char* met_name(PixelType t) {
  for (const auto& e : kElementTypes)
    if (e.type == t) return e.met;
  RAGRUSS_ASSERT(false);
  return "";
}

struct Header {
  std::map<std::string, std::string> values;  // key -> raw value text
  std::map<std::string, int> lines;           // key -> 1-based line number
  std::uint64_t data_offset = 0;              // attached data start (after ElementDataFile's newline)
};

// The header ends at the ElementDataFile line; the search grows the read prefix until it is found.
Header parse_header(detail::InputFile& file) {
  const std::string where = file.path().string();
  std::size_t prefix_bytes = 64 * 1024;
  while (true) {
    const std::string text = file.read_prefix(prefix_bytes);
    const bool whole_file = text.size() >= file.size();
    Header h;
    detail::HeaderLines lines(text, whole_file);
    bool need_more = false;
    while (true) {
      std::string_view line;
      const auto next = lines.next(line);
      if (next == detail::HeaderLines::Next::end_of_file)
        RAGRUSS_FAIL(where << ": ElementDataFile: required key is missing (the header must end with it)");
      if (next == detail::HeaderLines::Next::need_more) {
        need_more = true;
        break;
      }
      const int line_no = lines.line_number();
      if (detail::trim(line).empty()) continue;
      const std::size_t eq = line.find('=');
      if (eq == std::string_view::npos) {
        const bool binary = std::any_of(line.begin(), line.end(),
                                        [](char c) { return static_cast<unsigned char>(c) < 32 && c != '\t'; });
        RAGRUSS_FAIL(where << ": line " << line_no << ": expected \"Key = Value\", got " << quote(line)
                           << (binary ? " (binary data: is the ElementDataFile key missing?)" : ""));
      }
      const std::string key = detail::trim(line.substr(0, eq));
      const std::string value = detail::trim(line.substr(eq + 1));
      RAGRUSS_CHECK(!key.empty(), where << ": line " << line_no << ": empty key in " << quote(line));
      for (unsigned char c : key)
        RAGRUSS_CHECK(std::isalnum(c) || c == '_', where << ": line " << line_no << ": malformed key " << quote(key));
      RAGRUSS_CHECK(h.values.emplace(key, value).second,
                    where << ": " << key << ": duplicate key (line " << line_no << ")");
      h.lines[key] = line_no;
      if (key == "ElementDataFile") {
        h.data_offset = lines.offset();
        return h;
      }
    }
    if (need_more) {
      // Headers are small; a file without ElementDataFile in its first megabytes is not MetaImage.
      RAGRUSS_CHECK(prefix_bytes < (std::size_t(64) << 20), where << ": ElementDataFile: not found in the first "
                                                                  << (prefix_bytes >> 20) << " MiB of header text");
      prefix_bytes *= 4;
    }
  }
}

class Fields {
 public:
  Fields(const Header& h, std::string file) : h_(h), file_(std::move(file)) {}
  const std::string* find(const char* key) const {
    auto it = h_.values.find(key);
    return it == h_.values.end() ? nullptr : &it->second;
  }
  const std::string& require(const char* key) const {
    const std::string* v = find(key);
    RAGRUSS_CHECK(v != nullptr, file_ << ": " << key << ": required key is missing");
    return *v;
  }
  [[noreturn]] void fail(const std::string& key, const std::string& message) const {
    RAGRUSS_FAIL(file_ << ": " << key << ": " << message);
  }
  std::vector<double> numbers(const char* key, std::size_t count) const {
    const std::string& text = require(key);
    const auto tokens = detail::split_ws(text);
    if (tokens.size() != count) fail(key, "expected " + std::to_string(count) + " numbers, got " + quote(text));
    std::vector<double> out(count);
    for (std::size_t i = 0; i < count; ++i)
      if (!detail::parse_double_token(tokens[i], out[i])) fail(key, "expected finite numbers, got " + quote(text));
    return out;
  }
  long long integer(const char* key) const {
    const std::string& text = require(key);
    long long v = 0;
    if (!detail::parse_int_token(text, v)) fail(key, "expected an integer, got " + quote(text));
    return v;
  }
  bool boolean(const char* key) const {
    const std::string& text = require(key);
    if (text == "True" || text == "true" || text == "1") return true;
    if (text == "False" || text == "false" || text == "0") return false;
    fail(key, "expected True or False, got " + quote(text));
  }
  // The first of `keys` present (MetaIO accepts aliases such as Offset / Origin / Position).
  const char* first_of(std::initializer_list<const char*> keys) const {
    const char* found = nullptr;
    for (const char* k : keys) {
      if (!find(k)) continue;
      // Some writers repeat a value under two aliases; only a disagreement is an error.
      if (found && detail::split_ws(*find(k)) != detail::split_ws(*find(found)))
        fail(k, std::string("disagrees with ") + found + " (" + quote(*find(k)) + " vs " + quote(*find(found)) + ")");
      if (found) continue;
      found = k;
    }
    return found;
  }

 private:
  const Header& h_;
  std::string file_;
};

}  // namespace

AnyVolume read_metaimage(const fs::path& path) {
  detail::InputFile file(path);
  const std::string where = path.string();
  const Header header = parse_header(file);
  const Fields f(header, where);

  if (const std::string* ot = f.find("ObjectType"))
    if (*ot != "Image") f.fail("ObjectType", "expected Image, got " + quote(*ot));
  const long long ndims = f.integer("NDims");
  if (ndims != 3) f.fail("NDims", "ragruss reads 3-D volumes only, got NDims = " + std::to_string(ndims));
  if (const std::string* ch = f.find("ElementNumberOfChannels"))
    if (*ch != "1") f.fail("ElementNumberOfChannels", "only single-channel volumes are supported, got " + quote(*ch));
  if (f.find("BinaryData") && !f.boolean("BinaryData"))
    f.fail("BinaryData", "ASCII voxel data is not supported (BinaryData must be True)");

  // Pixel type.
  const std::string& et = f.require("ElementType");
  std::optional<PixelType> type;
  for (const auto& e : kElementTypes)
    if (et == e.met) type = e.type;
  if (!type) {
    for (const char* u : kUnsupportedElementTypes)
      if (et == u)
        f.fail("ElementType",
               "unsupported element type " + et + " (supported: MET_UCHAR, MET_SHORT, MET_USHORT, MET_FLOAT)");
    f.fail("ElementType",
           "unknown element type " + quote(et) + " (supported: MET_UCHAR, MET_SHORT, MET_USHORT, MET_FLOAT)");
  }

  // Grid.
  std::array<long long, 3> dims{};
  {
    const std::string& text = f.require("DimSize");
    const auto tokens = detail::split_ws(text);
    if (tokens.size() != 3) f.fail("DimSize", "expected 3 sizes, got " + quote(text));
    for (int a = 0; a < 3; ++a)
      if (!detail::parse_int_token(tokens[a], dims[a]) || dims[a] < 1)
        f.fail("DimSize", "expected 3 positive integers, got " + quote(text));
  }
  const std::uint64_t data_bytes = detail::checked_byte_count(dims, *type, where + ": DimSize");

  Geometry g;
  for (int a = 0; a < 3; ++a) g.size[a] = static_cast<int>(dims[a]);
  if (const char* key = f.first_of({"ElementSpacing"})) {
    const auto s = f.numbers(key, 3);
    for (int a = 0; a < 3; ++a) {
      if (!(s[a] > 0)) f.fail(key, "spacing must be positive, got " + quote(f.require(key)));
      g.spacing_mm[a] = s[a];
    }
  }
  if (const char* key = f.first_of({"Offset", "Origin", "Position"})) {
    const auto o = f.numbers(key, 3);
    for (int a = 0; a < 3; ++a) g.origin_mm[a] = o[a];
  }
  if (const char* key = f.first_of({"TransformMatrix", "Rotation", "Orientation"})) {
    const auto m = f.numbers(key, 9);
    // Row r of the header = world direction of index axis r = column r of Geometry::direction.
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) g.direction(c, r) = m[3 * r + c];
    const double err = (g.direction.transpose() * g.direction - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
    if (!(err <= 1e-4)) f.fail(key, "direction is not orthonormal (max |D^T D - I| = " + std::to_string(err) + ")");
  }
  try {
    g.validate();
  } catch (const Error& e) {
    RAGRUSS_FAIL(where << ": " << e.what());
  }

  bool msb = false;
  if (const char* key = f.first_of({"BinaryDataByteOrderMSB", "ElementByteOrderMSB"})) msb = f.boolean(key);
  const bool compressed = f.find("CompressedData") ? f.boolean("CompressedData") : false;
  std::optional<std::uint64_t> compressed_size;
  if (f.find("CompressedDataSize")) {
    const long long n = f.integer("CompressedDataSize");
    if (n <= 0) f.fail("CompressedDataSize", "expected a positive byte count, got " + std::to_string(n));
    compressed_size = static_cast<std::uint64_t>(n);
  }

  // Where the voxel block lives.
  const std::string& data_file = f.require("ElementDataFile");
  std::optional<detail::InputFile> detached;
  std::uint64_t offset = header.data_offset;
  std::string data_where = where;
  if (data_file == "LOCAL") {
    if (f.find("HeaderSize")) f.fail("HeaderSize", "only meaningful for a detached data file");
  } else {
    if (data_file.empty()) f.fail("ElementDataFile", "expected LOCAL or a file name");
    if (data_file == "LIST" || data_file.find('%') != std::string::npos)
      f.fail("ElementDataFile", "file lists and patterns (" + quote(data_file) + ") are not supported");
    const fs::path data_path = path.parent_path() / data_file;
    std::error_code ec;
    if (!fs::exists(data_path, ec))
      f.fail("ElementDataFile", "detached data file " + data_path.string() + " not found");
    detached.emplace(data_path);
    data_where = data_path.string();
    offset = 0;
    if (f.find("HeaderSize")) {
      const long long skip = f.integer("HeaderSize");
      if (skip < -1) f.fail("HeaderSize", "expected -1 (data at the end) or a byte count, got " + std::to_string(skip));
      if (skip == -1) {
        if (compressed) f.fail("HeaderSize", "-1 (data at the end) cannot be used with compressed data");
        if (data_bytes > detached->size())
          RAGRUSS_FAIL(data_where << ": truncated data: the header declares " << data_bytes << " bytes, the file has "
                                  << detached->size());
        offset = detached->size() - data_bytes;
      } else {
        offset = static_cast<std::uint64_t>(skip);
      }
    }
  }
  detail::InputFile& src = detached ? *detached : file;
  RAGRUSS_CHECK(offset <= src.size(), data_where << ": truncated data: voxel data would start at byte " << offset
                                                 << " of a " << src.size() << "-byte file");
  const std::uint64_t available = src.size() - offset;

  AnyVolume out;
  out.type = *type;
  out.geometry = g;
  if (!compressed) {
    if (compressed_size) f.fail("CompressedDataSize", "given for uncompressed data (CompressedData is False)");
    RAGRUSS_CHECK(available >= data_bytes, data_where << ": truncated data: DimSize " << dims[0] << " " << dims[1]
                                                      << " " << dims[2] << " " << et << " needs " << data_bytes
                                                      << " bytes, the file holds " << available);
    RAGRUSS_CHECK(available == data_bytes || f.find("HeaderSize"),
                  data_where << ": header/data size mismatch: DimSize " << dims[0] << " " << dims[1] << " " << dims[2]
                             << " " << et << " needs " << data_bytes << " bytes, " << available
                             << " bytes follow the header");
    out.bytes = detail::allocate_bytes(data_bytes, data_where);
    src.read_at(offset, out.bytes.data(), data_bytes, "voxel data");
  } else {
    const std::uint64_t n = compressed_size ? *compressed_size : available;
    RAGRUSS_CHECK(n <= available, data_where << ": truncated data: CompressedDataSize " << n
                                             << " bytes, the file holds " << available << " after the header");
    if (!f.find("HeaderSize") && n != available)
      RAGRUSS_FAIL(data_where << ": header/data size mismatch: CompressedDataSize " << n << " bytes, " << available
                              << " bytes follow the header");
    RAGRUSS_CHECK(data_bytes / detail::kMaxInflateRatio <= n, data_where << ": CompressedDataSize: " << n
                                                                         << " compressed bytes cannot hold the "
                                                                         << data_bytes << " bytes DimSize declares");
    std::vector<std::uint8_t> packed = detail::allocate_bytes(n, data_where);
    src.read_at(offset, packed.data(), n, "compressed voxel data");
    out.bytes = detail::inflate_exact(packed.data(), packed.size(), data_bytes, false, data_where + ": CompressedData");
  }
  if (msb == detail::host_is_little_endian()) detail::swap_bytes(out.bytes.data(), out.bytes.size(), pixel_size(*type));
  return out;
}

namespace {
std::string number_list(const double* v, int n) {
  std::ostringstream os;
  os.precision(17);
  for (int i = 0; i < n; ++i) os << (i ? " " : "") << v[i];
  return os.str();
}

std::string header_text(const AnyVolume& v, bool compressed, std::size_t compressed_size,
                        const std::string& data_file) {
  const Geometry& g = v.geometry;
  double m[9];
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) m[3 * r + c] = g.direction(c, r);
  std::ostringstream os;
  os << "ObjectType = Image\n"
     << "NDims = 3\n"
     << "BinaryData = True\n"
     << "BinaryDataByteOrderMSB = False\n"
     << "CompressedData = " << (compressed ? "True" : "False") << "\n";
  if (compressed) os << "CompressedDataSize = " << compressed_size << "\n";
  os << "TransformMatrix = " << number_list(m, 9) << "\n"
     << "Offset = " << number_list(g.origin_mm.data(), 3) << "\n"
     << "CenterOfRotation = 0 0 0\n"
     << "ElementSpacing = " << number_list(g.spacing_mm.data(), 3) << "\n"
     << "DimSize = " << g.size[0] << " " << g.size[1] << " " << g.size[2] << "\n"
     << "ElementType = " << met_name(v.type) << "\n"
     << "ElementDataFile = " << data_file << "\n";
  return os.str();
}

// Writes the blocks to `tmp`, the temporary of `final_path` (which the errors name, with errno's
// reason: a full disk is kind environment).
void write_blocks(const fs::path& final_path, const fs::path& tmp,
                  std::initializer_list<std::pair<const void*, std::size_t>> blocks) {
  std::FILE* f = std::fopen(tmp.c_str(), "wb");
  if (f == nullptr) throw_file_error(final_path, "cannot create", errno);
  int err = 0;
  for (const auto& [p, n] : blocks)
    if (err == 0 && n != 0 && std::fwrite(p, 1, n, f) != n) err = errno ? errno : EIO;
  if (std::fclose(f) != 0 && err == 0) err = errno ? errno : EIO;
  if (err != 0) throw_file_error(final_path, "cannot write", err);
}
}  // namespace

void write_metaimage(const fs::path& path, const AnyVolume& volume, const WriteOptions& options) {
  const std::string where = path.string();
  const std::string ext = detail::lower_extension(path);
  RAGRUSS_CHECK(ext == ".mha" || ext == ".mhd", where << ": MetaImage files end in .mha (attached) or .mhd (detached)");
  try {
    volume.geometry.validate();
  } catch (const Error& e) {
    RAGRUSS_FAIL(where << ": cannot write: " << e.what());
  }
  const std::size_t expected = volume.geometry.voxel_count() * pixel_size(volume.type);
  RAGRUSS_CHECK(volume.bytes.size() == expected, where << ": cannot write: " << volume.bytes.size()
                                                       << " bytes of voxels, the geometry needs " << expected);
  RAGRUSS_ASSERT(detail::host_is_little_endian());  // headers declare BinaryDataByteOrderMSB = False

  std::string packed;
  const void* data = volume.bytes.data();
  std::size_t data_size = volume.bytes.size();
  if (options.compress) {
    packed = detail::deflate_zlib(volume.bytes.data(), volume.bytes.size(), options.compression_level);
    data = packed.data();
    data_size = packed.size();
  }
  if (ext == ".mha") {
    const std::string header = header_text(volume, options.compress, data_size, "LOCAL");
    write_atomically(path, [&](const fs::path& tmp) {
      write_blocks(path, tmp, {{header.data(), header.size()}, {data, data_size}});
    });
  } else {
    const std::string data_name = path.stem().string() + (options.compress ? ".zraw" : ".raw");
    const std::string header = header_text(volume, options.compress, data_size, data_name);
    // Data first: a header never points at a missing or half-written data file.
    const fs::path data_path = path.parent_path() / data_name;
    write_atomically(data_path, [&](const fs::path& tmp) { write_blocks(data_path, tmp, {{data, data_size}}); });
    write_file_atomic(path, header);
  }
}

}  // namespace ragruss::volume
