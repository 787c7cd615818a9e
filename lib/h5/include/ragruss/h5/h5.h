#pragma once
// The HDF5 module: a small RAII layer over the HDF5 C library for every HDF5 file ragruss writes
// or reads (frames.h5, a.h5, features.h5, the bundle's database; volume's HDF5 reader uses its
// handles, ragruss/h5/handle.h). HDF5 headers stay out of this header. Every file written here is reproducible byte for
// byte: object timestamps are not stored, and nothing else time-dependent is written.
//
// Errors are ragruss::Error naming the file and the dataset or attribute ("x/frames.h5: stage:
// expected int32, stored as float64").
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

namespace ragruss::h5 {

// f16: IEEE half (h5py reads it as numpy float16); data buffers hold its 16-bit patterns.
enum class DType { u8, i8, i32, i64, f16, f32, f64 };
const char* dtype_name(DType t);  // "uint8", "int8", "int32", "int64", "float16", "float32", "float64"
std::size_t dtype_size(DType t);

template <class T>
constexpr DType dtype_of();
template <>
constexpr DType dtype_of<std::uint8_t>() {
  return DType::u8;
}
template <>
constexpr DType dtype_of<std::int8_t>() {
  return DType::i8;
}
template <>
constexpr DType dtype_of<std::int32_t>() {
  return DType::i32;
}
template <>
constexpr DType dtype_of<std::int64_t>() {
  return DType::i64;
}
template <>
constexpr DType dtype_of<float>() {
  return DType::f32;
}
template <>
constexpr DType dtype_of<double>() {
  return DType::f64;
}

struct DatasetOptions {
  std::vector<std::uint64_t> chunk;  // chunk shape (same rank as the data); empty = contiguous
  int deflate_level = 0;             // zlib level, [0, 9]; 0 = no compression (needs a chunk shape otherwise)
};

class File;

// A dataset whose first axis is the row axis (frames, entries).
class Dataset {
 public:
  Dataset(Dataset&&) noexcept;
  Dataset& operator=(Dataset&&) noexcept;
  ~Dataset();

  const std::vector<std::uint64_t>& shape() const { return shape_; }
  DType dtype() const { return dtype_; }
  std::uint64_t row_elements() const;  // product of shape[1..]

  // Rows [row, row + n): data holds n * row_elements() values of dtype().
  void write_rows(std::uint64_t row, std::uint64_t n, const void* data);
  void read_rows(std::uint64_t row, std::uint64_t n, void* out) const;

  // Direct chunk I/O for datasets chunked one row per chunk: the stored (filtered, e.g. zlib)
  // bytes of row `row`, copied without decompressing. Lets a frame store copy compressed frames
  // from the demonstrations, or write frames compressed on worker threads.
  std::vector<std::uint8_t> read_chunk_raw(std::uint64_t row) const;
  void write_chunk_raw(std::uint64_t row, const std::vector<std::uint8_t>& bytes);
  bool one_row_chunks() const { return one_row_chunks_; }
  int deflate_level() const { return deflate_level_; }                         // 0 when the dataset is not deflated
  bool deflate_only() const { return deflate_level_ > 0 && !other_filters_; }  // exactly one filter: deflate

  void set_attribute(const std::string& name, const std::string& value);
  void set_attribute(const std::string& name, std::int64_t value);
  void set_attribute(const std::string& name, const std::vector<std::string>& values);

 private:
  friend class File;
  Dataset() = default;
  std::int64_t id_ = -1;
  std::string where_;  // "file: name" for messages
  std::vector<std::uint64_t> shape_;
  DType dtype_ = DType::u8;
  bool one_row_chunks_ = false;
  int deflate_level_ = 0;
  bool other_filters_ = false;
};

class File {
 public:
  // Creates (truncates) a file for writing.
  static File create(const std::filesystem::path& path);
  // Opens an existing file read-only; a missing or non-HDF5 file throws Error naming it.
  static File open(const std::filesystem::path& path);
  File(File&&) noexcept;
  File& operator=(File&&) noexcept;
  ~File();

  const std::filesystem::path& path() const { return path_; }
  void close();  // flushes and closes (also done by the destructor, which cannot report errors)

  void create_group(const std::string& name);
  bool exists(const std::string& name) const;  // a dataset or group at this path

  Dataset create_dataset(const std::string& name, DType dtype, const std::vector<std::uint64_t>& shape,
                         const DatasetOptions& options = {});
  Dataset open_dataset(const std::string& name) const;

  // Whole-dataset convenience. write: data.size() must equal the product of shape.
  template <class T>
  void write(const std::string& name, const std::vector<std::uint64_t>& shape, const std::vector<T>& data,
             const DatasetOptions& options = {}) {
    write_raw(name, dtype_of<T>(), shape, data.data(), data.size(), options);
  }
  // read: the stored dtype must be exactly T; `shape` receives the dataset shape when given.
  template <class T>
  std::vector<T> read(const std::string& name, std::vector<std::uint64_t>* shape = nullptr) const {
    Dataset d = open_dataset(name);
    check_dtype(d, dtype_of<T>());
    std::uint64_t n = 1;
    for (auto s : d.shape()) n *= s;
    std::vector<T> out(n);
    if (!d.shape().empty() && d.shape()[0] > 0) d.read_rows(0, d.shape()[0], out.data());
    if (shape) *shape = d.shape();
    return out;
  }
  // A 1-D dataset of variable-length UTF-8 strings (h5py reads it as an array of bytes/str).
  void write_strings(const std::string& name, const std::vector<std::string>& values);
  std::vector<std::string> read_strings(const std::string& name) const;

  // Attributes on the object at `object` ("/" = the file's root group).
  void set_attribute(const std::string& object, const std::string& name, const std::string& value);
  void set_attribute(const std::string& object, const std::string& name, std::int64_t value);
  void set_attribute(const std::string& object, const std::string& name, const std::vector<std::string>& values);
  std::string attribute_string(const std::string& object, const std::string& name) const;
  std::int64_t attribute_int(const std::string& object, const std::string& name) const;
  std::vector<std::string> attribute_strings(const std::string& object, const std::string& name) const;
  bool has_attribute(const std::string& object, const std::string& name) const;

  // Checks the root attributes `format` and `format_version` and throws a clear Error otherwise.
  void require_format(const std::string& format, std::int64_t version) const;

 private:
  File() = default;
  void write_raw(const std::string& name, DType dtype, const std::vector<std::uint64_t>& shape, const void* data,
                 std::size_t count, const DatasetOptions& options);
  void check_dtype(const Dataset& d, DType expected) const;
  std::int64_t id_ = -1;
  std::filesystem::path path_;
};

// zlib-compresses one chunk exactly as HDF5's deflate filter stores it (for write_chunk_raw).
std::vector<std::uint8_t> deflate_chunk(const void* data, std::size_t bytes, int level);

}  // namespace ragruss::h5
