#include "ragruss/h5/h5.h"

#include <hdf5.h>
#include <zlib.h>

#include <cerrno>

#include "ragruss/core/error.h"
#include "ragruss/core/write_error.h"
#include "ragruss/h5/handle.h"

namespace fs = std::filesystem;

namespace ragruss::h5 {

namespace {

// IEEE binary16, little endian: built once, as HDF5 has no predefined half type before 1.14.4.
hid_t half_type() {
  static const hid_t t = [] {
    hid_t h = H5Tcopy(H5T_IEEE_F32LE);
    H5Tset_fields(h, 15, 10, 5, 0, 10);
    H5Tset_size(h, 2);
    H5Tset_ebias(h, 15);
    return h;
  }();
  return t;
}

hid_t native_type(DType t) {
  switch (t) {
    case DType::f16:
      return half_type();
    case DType::u8:
      return H5T_NATIVE_UINT8;
    case DType::i8:
      return H5T_NATIVE_INT8;
    case DType::i32:
      return H5T_NATIVE_INT32;
    case DType::i64:
      return H5T_NATIVE_INT64;
    case DType::f32:
      return H5T_NATIVE_FLOAT;
    case DType::f64:
      return H5T_NATIVE_DOUBLE;
  }
  return H5T_NATIVE_UINT8;
}

// The DType of a stored type, or false when it is none of ours.
bool stored_dtype(hid_t type, DType& out) {
  const H5T_class_t cls = H5Tget_class(type);
  const std::size_t size = H5Tget_size(type);
  if (cls == H5T_INTEGER) {
    const bool is_signed = H5Tget_sign(type) == H5T_SGN_2;
    if (size == 1) {
      out = is_signed ? DType::i8 : DType::u8;
      return true;
    }
    if (is_signed && size == 4) {
      out = DType::i32;
      return true;
    }
    if (is_signed && size == 8) {
      out = DType::i64;
      return true;
    }
  } else if (cls == H5T_FLOAT) {
    if (size == 2) {
      out = DType::f16;
      return true;
    }
    if (size == 4) {
      out = DType::f32;
      return true;
    }
    if (size == 8) {
      out = DType::f64;
      return true;
    }
  }
  return false;
}

Handle string_type() {
  hid_t t = H5Tcopy(H5T_C_S1);
  H5Tset_size(t, H5T_VARIABLE);
  H5Tset_cset(t, H5T_CSET_UTF8);
  return Handle(t, H5Tclose);
}

// Object creation properties without timestamps: files are byte-identical across runs.
Handle untimed(hid_t cls) {
  hid_t p = H5Pcreate(cls);
  H5Pset_obj_track_times(p, false);
  return Handle(p, H5Pclose);
}

std::string where_of(const fs::path& file, const std::string& name) { return file.string() + ": " + name; }

void write_attr(hid_t obj, const std::string& where, const std::string& name, hid_t file_type, hid_t mem_type,
                const std::vector<hsize_t>& dims, const void* data) {
  if (H5Aexists(obj, name.c_str()) > 0) H5Adelete(obj, name.c_str());
  Handle space(
      dims.empty() ? H5Screate(H5S_SCALAR) : H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr),
      H5Sclose);
  Handle attr(H5Acreate2(obj, name.c_str(), file_type, space.get(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  RAGRUSS_CHECK(attr.ok(), where << ": cannot create attribute " << name);
  checked_write([&] { return H5Awrite(attr.get(), mem_type, data); },
                [&] { return where + ": cannot write attribute " + name; });
}

void write_attr_strings(hid_t obj, const std::string& where, const std::string& name,
                        const std::vector<std::string>& values, bool scalar) {
  std::vector<const char*> ptrs;
  for (const auto& v : values) ptrs.push_back(v.c_str());
  Handle t = string_type();
  std::vector<hsize_t> dims;
  if (!scalar) dims.push_back(values.size());
  write_attr(obj, where, name, t.get(), t.get(), dims, ptrs.data());
}

std::vector<std::string> read_attr_strings(hid_t obj, const std::string& where, const std::string& name) {
  RAGRUSS_CHECK(H5Aexists(obj, name.c_str()) > 0, where << ": attribute " << name << " is missing");
  Handle attr(H5Aopen(obj, name.c_str(), H5P_DEFAULT), H5Aclose);
  Handle ftype(H5Aget_type(attr.get()), H5Tclose);
  RAGRUSS_CHECK(H5Tget_class(ftype.get()) == H5T_STRING && H5Tis_variable_str(ftype.get()) > 0,
                where << ": attribute " << name << ": expected variable-length strings");
  Handle space(H5Aget_space(attr.get()), H5Sclose);
  const hssize_t n = H5Sget_simple_extent_npoints(space.get());
  std::vector<char*> ptrs(static_cast<std::size_t>(n), nullptr);
  Handle t = string_type();
  RAGRUSS_CHECK(H5Aread(attr.get(), t.get(), ptrs.data()) >= 0, where << ": cannot read attribute " << name);
  std::vector<std::string> out;
  for (char* p : ptrs) {
    out.emplace_back(p ? p : "");
  }
  H5Dvlen_reclaim(t.get(), space.get(), H5P_DEFAULT, ptrs.data());
  return out;
}

hid_t open_object(hid_t file, const fs::path& path, const std::string& object) {
  hid_t o = H5Oopen(file, object.c_str(), H5P_DEFAULT);
  RAGRUSS_CHECK(o >= 0, path.string() << ": no object " << object);
  return o;
}

}  // namespace

const char* dtype_name(DType t) {
  switch (t) {
    case DType::u8:
      return "uint8";
    case DType::i8:
      return "int8";
    case DType::i32:
      return "int32";
    case DType::i64:
      return "int64";
    case DType::f16:
      return "float16";
    case DType::f32:
      return "float32";
    case DType::f64:
      return "float64";
  }
  return "?";
}

std::size_t dtype_size(DType t) {
  switch (t) {
    case DType::u8:
    case DType::i8:
      return 1;
    case DType::f16:
      return 2;
    case DType::i32:
    case DType::f32:
      return 4;
    case DType::i64:
    case DType::f64:
      return 8;
  }
  return 1;
}

std::vector<std::uint8_t> deflate_chunk(const void* data, std::size_t bytes, int level) {
  uLongf n = compressBound(static_cast<uLong>(bytes));
  std::vector<std::uint8_t> out(n);
  const int rc = compress2(out.data(), &n, static_cast<const Bytef*>(data), static_cast<uLong>(bytes), level);
  RAGRUSS_CHECK(rc == Z_OK, "zlib compress2 failed (" << rc << ")");
  out.resize(n);
  return out;
}

// ---- Dataset -------------------------------------------------------------------------------------

Dataset::Dataset(Dataset&& o) noexcept { *this = std::move(o); }
Dataset& Dataset::operator=(Dataset&& o) noexcept {
  if (this != &o) {
    if (id_ >= 0) H5Dclose(id_);
    id_ = o.id_;
    o.id_ = -1;
    where_ = std::move(o.where_);
    shape_ = std::move(o.shape_);
    dtype_ = o.dtype_;
    one_row_chunks_ = o.one_row_chunks_;
    deflate_level_ = o.deflate_level_;
    other_filters_ = o.other_filters_;
  }
  return *this;
}
Dataset::~Dataset() {
  if (id_ >= 0) H5Dclose(id_);
}

std::uint64_t Dataset::row_elements() const {
  std::uint64_t n = 1;
  for (std::size_t i = 1; i < shape_.size(); ++i) n *= shape_[i];
  return n;
}

namespace {
Handle row_space(const std::vector<std::uint64_t>& shape, std::uint64_t row, std::uint64_t n, hid_t file_space) {
  std::vector<hsize_t> start(shape.size(), 0), count(shape.begin(), shape.end());
  start[0] = row;
  count[0] = n;
  H5Sselect_hyperslab(file_space, H5S_SELECT_SET, start.data(), nullptr, count.data(), nullptr);
  return Handle(H5Screate_simple(static_cast<int>(count.size()), count.data(), nullptr), H5Sclose);
}
}  // namespace

void Dataset::write_rows(std::uint64_t row, std::uint64_t n, const void* data) {
  RAGRUSS_CHECK(!shape_.empty() && row + n <= shape_[0],
                where_ << ": rows [" << row << ", " << row + n << ") exceed " << (shape_.empty() ? 0 : shape_[0]));
  if (n == 0) return;
  Handle fspace(H5Dget_space(id_), H5Sclose);
  Handle mspace = row_space(shape_, row, n, fspace.get());
  checked_write([&] { return H5Dwrite(id_, native_type(dtype_), mspace.get(), fspace.get(), H5P_DEFAULT, data); },
                [&] { return where_ + ": write failed"; });
}

void Dataset::read_rows(std::uint64_t row, std::uint64_t n, void* out) const {
  RAGRUSS_CHECK(!shape_.empty() && row + n <= shape_[0],
                where_ << ": rows [" << row << ", " << row + n << ") exceed " << (shape_.empty() ? 0 : shape_[0]));
  if (n == 0) return;
  Handle fspace(H5Dget_space(id_), H5Sclose);
  Handle mspace = row_space(shape_, row, n, fspace.get());
  RAGRUSS_CHECK(H5Dread(id_, native_type(dtype_), mspace.get(), fspace.get(), H5P_DEFAULT, out) >= 0,
                where_ << ": read failed (corrupt file?)");
}

std::vector<std::uint8_t> Dataset::read_chunk_raw(std::uint64_t row) const {
  RAGRUSS_CHECK(one_row_chunks_, where_ << ": direct chunk reads need one row per chunk");
  RAGRUSS_CHECK(row < shape_[0], where_ << ": row " << row << " out of range " << shape_[0]);
  std::vector<hsize_t> offset(shape_.size(), 0);
  offset[0] = row;
  hsize_t size = 0;
  RAGRUSS_CHECK(H5Dget_chunk_storage_size(id_, offset.data(), &size) >= 0 && size > 0,
                where_ << ": row " << row << " has no stored chunk");
  std::vector<std::uint8_t> out(size);
  std::uint32_t filters = 0;
  RAGRUSS_CHECK(H5Dread_chunk(id_, H5P_DEFAULT, offset.data(), &filters, out.data()) >= 0,
                where_ << ": cannot read chunk of row " << row);
  RAGRUSS_CHECK(filters == 0, where_ << ": row " << row << ": chunk stored with a skipped filter");
  return out;
}

void Dataset::write_chunk_raw(std::uint64_t row, const std::vector<std::uint8_t>& bytes) {
  RAGRUSS_CHECK(one_row_chunks_, where_ << ": direct chunk writes need one row per chunk");
  RAGRUSS_CHECK(row < shape_[0], where_ << ": row " << row << " out of range " << shape_[0]);
  std::vector<hsize_t> offset(shape_.size(), 0);
  offset[0] = row;
  checked_write([&] { return H5Dwrite_chunk(id_, H5P_DEFAULT, 0, offset.data(), bytes.size(), bytes.data()); },
                [&] { return where_ + ": cannot write chunk of row " + std::to_string(row); });
}

void Dataset::set_attribute(const std::string& name, const std::string& value) {
  write_attr_strings(id_, where_, name, {value}, true);
}
void Dataset::set_attribute(const std::string& name, std::int64_t value) {
  write_attr(id_, where_, name, H5T_STD_I64LE, H5T_NATIVE_INT64, {}, &value);
}
void Dataset::set_attribute(const std::string& name, const std::vector<std::string>& values) {
  write_attr_strings(id_, where_, name, values, false);
}

// ---- File ----------------------------------------------------------------------------------------

File File::create(const fs::path& path) {
  silence_errors();
  Handle fcpl = untimed(H5P_FILE_CREATE);
  File f;
  f.path_ = path;
  f.id_ = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, fcpl.get(), H5P_DEFAULT);
  RAGRUSS_CHECK(f.id_ >= 0, path.string() << ": cannot create HDF5 file");
  return f;
}

File File::open(const fs::path& path) {
  silence_errors();
  RAGRUSS_CHECK_FOUND(fs::exists(path), path.string() << ": file not found");
  RAGRUSS_CHECK(H5Fis_hdf5(path.c_str()) > 0, path.string() << ": not an HDF5 file");
  File f;
  f.path_ = path;
  f.id_ = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  RAGRUSS_CHECK(f.id_ >= 0, path.string() << ": cannot open HDF5 file");
  return f;
}

File::File(File&& o) noexcept { *this = std::move(o); }
File& File::operator=(File&& o) noexcept {
  if (this != &o) {
    if (id_ >= 0) H5Fclose(id_);
    id_ = o.id_;
    o.id_ = -1;
    path_ = std::move(o.path_);
  }
  return *this;
}
File::~File() {
  if (id_ >= 0) H5Fclose(id_);
}

void File::close() {
  if (id_ < 0) return;
  const hid_t id = id_;
  id_ = -1;
  checked_write([&] { return H5Fclose(id); },
                [&] { return path_.string() + ": closing the HDF5 file failed (its last writes)"; });
}

void File::create_group(const std::string& name) {
  Handle gcpl = untimed(H5P_GROUP_CREATE);
  Handle g(H5Gcreate2(id_, name.c_str(), H5P_DEFAULT, gcpl.get(), H5P_DEFAULT), H5Gclose);
  RAGRUSS_CHECK(g.ok(), where_of(path_, name) << ": cannot create group");
}

bool File::exists(const std::string& name) const {
  // Checks each path component, since H5Lexists fails on a missing intermediate group.
  std::size_t pos = 0;
  while (true) {
    const std::size_t next = name.find('/', pos + 1);
    const std::string prefix = name.substr(0, next);
    if (!prefix.empty() && prefix != "/" && H5Lexists(id_, prefix.c_str(), H5P_DEFAULT) <= 0) return false;
    if (next == std::string::npos) return true;
    pos = next;
  }
}

Dataset File::create_dataset(const std::string& name, DType dtype, const std::vector<std::uint64_t>& shape,
                             const DatasetOptions& options) {
  const std::string where = where_of(path_, name);
  RAGRUSS_CHECK(!shape.empty(), where << ": datasets need at least one dimension");
  RAGRUSS_CHECK(options.deflate_level >= 0 && options.deflate_level <= 9,
                where << ": deflate level " << options.deflate_level << " is out of range [0, 9]");
  std::vector<hsize_t> dims(shape.begin(), shape.end());
  Handle space(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr), H5Sclose);
  Handle dcpl = untimed(H5P_DATASET_CREATE);
  bool one_row = false;
  // HDF5 refuses chunked layouts for zero-sized dimensions without an unlimited maximum; an empty
  // table is stored contiguous.
  std::uint64_t total = 1;
  for (auto s : shape) total *= s;
  if (!options.chunk.empty() && total > 0) {
    RAGRUSS_CHECK(options.chunk.size() == shape.size(), where << ": chunk rank differs from the data rank");
    std::vector<hsize_t> chunk(options.chunk.size());
    for (std::size_t i = 0; i < chunk.size(); ++i)
      chunk[i] = std::max<hsize_t>(1, std::min<hsize_t>(options.chunk[i], dims[i]));
    H5Pset_chunk(dcpl.get(), static_cast<int>(chunk.size()), chunk.data());
    if (options.deflate_level > 0) H5Pset_deflate(dcpl.get(), static_cast<unsigned>(options.deflate_level));
    one_row = chunk[0] == 1;
    for (std::size_t i = 1; i < chunk.size(); ++i) one_row = one_row && chunk[i] == dims[i];
  } else {
    RAGRUSS_CHECK(options.deflate_level == 0 || total == 0, where << ": compression needs a chunk shape");
  }
  Dataset d;
  d.id_ = H5Dcreate2(id_, name.c_str(), native_type(dtype), space.get(), H5P_DEFAULT, dcpl.get(), H5P_DEFAULT);
  RAGRUSS_CHECK(d.id_ >= 0, where << ": cannot create dataset");
  d.where_ = where;
  d.shape_ = shape;
  d.dtype_ = dtype;
  d.one_row_chunks_ = one_row;
  d.deflate_level_ = (!options.chunk.empty() && total > 0) ? options.deflate_level : 0;
  return d;
}

Dataset File::open_dataset(const std::string& name) const {
  const std::string where = where_of(path_, name);
  RAGRUSS_CHECK(exists(name), where << ": dataset is missing");
  Dataset d;
  d.id_ = H5Dopen2(id_, name.c_str(), H5P_DEFAULT);
  RAGRUSS_CHECK(d.id_ >= 0, where << ": cannot open dataset");
  d.where_ = where;
  Handle type(H5Dget_type(d.id_), H5Tclose);
  RAGRUSS_CHECK(stored_dtype(type.get(), d.dtype_), where << ": unsupported element type");
  Handle space(H5Dget_space(d.id_), H5Sclose);
  const int rank = H5Sget_simple_extent_ndims(space.get());
  RAGRUSS_CHECK(rank >= 1, where << ": expected an array, got a scalar");
  std::vector<hsize_t> dims(static_cast<std::size_t>(rank));
  H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr);
  d.shape_.assign(dims.begin(), dims.end());
  Handle dcpl(H5Dget_create_plist(d.id_), H5Pclose);
  if (H5Pget_layout(dcpl.get()) == H5D_CHUNKED) {
    std::vector<hsize_t> chunk(static_cast<std::size_t>(rank));
    H5Pget_chunk(dcpl.get(), rank, chunk.data());
    bool one_row = chunk[0] == 1;
    for (int i = 1; i < rank; ++i) one_row = one_row && chunk[i] == dims[i];
    d.one_row_chunks_ = one_row;
    const int nfilters = H5Pget_nfilters(dcpl.get());
    for (int i = 0; i < nfilters; ++i) {
      unsigned flags = 0, values[4] = {0, 0, 0, 0};
      std::size_t nvalues = 4;
      const H5Z_filter_t f =
          H5Pget_filter2(dcpl.get(), static_cast<unsigned>(i), &flags, &nvalues, values, 0, nullptr, nullptr);
      if (f == H5Z_FILTER_DEFLATE)
        d.deflate_level_ = nvalues > 0 ? static_cast<int>(values[0]) : 6;
      else
        d.other_filters_ = true;
    }
  }
  return d;
}

void File::check_dtype(const Dataset& d, DType expected) const {
  RAGRUSS_CHECK(d.dtype() == expected,
                d.where_ << ": expected " << dtype_name(expected) << ", stored as " << dtype_name(d.dtype()));
}

void File::write_raw(const std::string& name, DType dtype, const std::vector<std::uint64_t>& shape, const void* data,
                     std::size_t count, const DatasetOptions& options) {
  std::uint64_t n = 1;
  for (auto s : shape) n *= s;
  RAGRUSS_ASSERT(n == count);
  Dataset d = create_dataset(name, dtype, shape, options);
  if (n > 0) d.write_rows(0, shape[0], data);
}

void File::write_strings(const std::string& name, const std::vector<std::string>& values) {
  const std::string where = where_of(path_, name);
  std::vector<const char*> ptrs;
  for (const auto& v : values) ptrs.push_back(v.c_str());
  hsize_t dims[1] = {values.size()};
  Handle space(H5Screate_simple(1, dims, nullptr), H5Sclose);
  Handle t = string_type();
  Handle dcpl = untimed(H5P_DATASET_CREATE);
  Handle d(H5Dcreate2(id_, name.c_str(), t.get(), space.get(), H5P_DEFAULT, dcpl.get(), H5P_DEFAULT), H5Dclose);
  RAGRUSS_CHECK(d.ok(), where << ": cannot create dataset");
  if (!values.empty())
    checked_write([&] { return H5Dwrite(d.get(), t.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, ptrs.data()); },
                  [&] { return where + ": write failed"; });
}

std::vector<std::string> File::read_strings(const std::string& name) const {
  const std::string where = where_of(path_, name);
  RAGRUSS_CHECK(exists(name), where << ": dataset is missing");
  Handle d(H5Dopen2(id_, name.c_str(), H5P_DEFAULT), H5Dclose);
  RAGRUSS_CHECK(d.ok(), where << ": cannot open dataset");
  Handle ftype(H5Dget_type(d.get()), H5Tclose);
  RAGRUSS_CHECK(H5Tget_class(ftype.get()) == H5T_STRING && H5Tis_variable_str(ftype.get()) > 0,
                where << ": expected variable-length strings");
  Handle space(H5Dget_space(d.get()), H5Sclose);
  const hssize_t n = H5Sget_simple_extent_npoints(space.get());
  std::vector<char*> ptrs(static_cast<std::size_t>(n), nullptr);
  Handle t = string_type();
  if (n > 0)
    RAGRUSS_CHECK(H5Dread(d.get(), t.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, ptrs.data()) >= 0, where << ": read failed");
  std::vector<std::string> out;
  for (char* p : ptrs) out.emplace_back(p ? p : "");
  if (n > 0) H5Dvlen_reclaim(t.get(), space.get(), H5P_DEFAULT, ptrs.data());
  return out;
}

void File::set_attribute(const std::string& object, const std::string& name, const std::string& value) {
  Handle o(open_object(id_, path_, object), H5Oclose);
  write_attr_strings(o.get(), where_of(path_, object), name, {value}, true);
}
void File::set_attribute(const std::string& object, const std::string& name, std::int64_t value) {
  Handle o(open_object(id_, path_, object), H5Oclose);
  write_attr(o.get(), where_of(path_, object), name, H5T_STD_I64LE, H5T_NATIVE_INT64, {}, &value);
}
void File::set_attribute(const std::string& object, const std::string& name, const std::vector<std::string>& values) {
  Handle o(open_object(id_, path_, object), H5Oclose);
  write_attr_strings(o.get(), where_of(path_, object), name, values, false);
}

bool File::has_attribute(const std::string& object, const std::string& name) const {
  if (object != "/" && !exists(object)) return false;
  Handle o(open_object(id_, path_, object), H5Oclose);
  return H5Aexists(o.get(), name.c_str()) > 0;
}

std::string File::attribute_string(const std::string& object, const std::string& name) const {
  Handle o(open_object(id_, path_, object), H5Oclose);
  auto v = read_attr_strings(o.get(), where_of(path_, object), name);
  RAGRUSS_CHECK(v.size() == 1, where_of(path_, object) << ": attribute " << name << ": expected one string");
  return v[0];
}

std::vector<std::string> File::attribute_strings(const std::string& object, const std::string& name) const {
  Handle o(open_object(id_, path_, object), H5Oclose);
  return read_attr_strings(o.get(), where_of(path_, object), name);
}

std::int64_t File::attribute_int(const std::string& object, const std::string& name) const {
  const std::string where = where_of(path_, object);
  Handle o(open_object(id_, path_, object), H5Oclose);
  RAGRUSS_CHECK(H5Aexists(o.get(), name.c_str()) > 0, where << ": attribute " << name << " is missing");
  Handle attr(H5Aopen(o.get(), name.c_str(), H5P_DEFAULT), H5Aclose);
  Handle ftype(H5Aget_type(attr.get()), H5Tclose);
  RAGRUSS_CHECK(H5Tget_class(ftype.get()) == H5T_INTEGER, where << ": attribute " << name << ": expected an integer");
  Handle space(H5Aget_space(attr.get()), H5Sclose);
  RAGRUSS_CHECK(H5Sget_simple_extent_npoints(space.get()) == 1,
                where << ": attribute " << name << ": expected one value");
  std::int64_t v = 0;
  RAGRUSS_CHECK(H5Aread(attr.get(), H5T_NATIVE_INT64, &v) >= 0, where << ": cannot read attribute " << name);
  return v;
}

void File::require_format(const std::string& format, std::int64_t version) const {
  RAGRUSS_CHECK(has_attribute("/", "format"),
                path_.string() << ": no format attribute (expected a " << format << " file written by ragruss)");
  const std::string f = attribute_string("/", "format");
  RAGRUSS_CHECK(f == format, path_.string() << ": format is \"" << f << "\", expected \"" << format << "\"");
  const std::int64_t v = attribute_int("/", "format_version");
  RAGRUSS_CHECK(v == version, path_.string() << ": " << format << " version " << v
                                             << " is not supported (this ragruss reads version " << version
                                             << "; regenerate the file)");
}

}  // namespace ragruss::h5
