// Mutated files never crash, hang or throw anything but ragruss::Error (declared sizes are checked
// against the file before allocating, so a mutated DimSize cannot ask for terabytes).
#include <gtest/gtest.h>
#include <unistd.h>
#include <zlib.h>

#include <cstring>

#include "ragruss/core/fileio.h"
#include "ragruss/core/rng.h"
#include "ragruss/volume/io.h"
#include "support/test_support.h"
#include "volume_test_util.h"

namespace fs = std::filesystem;

namespace ragruss::volume {
namespace {

// Thousands of tiny files: on tmpfs when there is one (a disk-backed /tmp made this test I/O bound).
class ScratchDir {
 public:
  ScratchDir() {
    std::error_code ec;
    if (fs::is_directory("/dev/shm", ec) && ::access("/dev/shm", W_OK) == 0) {
      path_ = fs::path("/dev/shm") /
              ("ragruss_volume_fuzz_" + std::to_string(::getpid()) + "_" + std::to_string(counter_++));
      fs::create_directories(path_, ec);
      if (!ec) return;
    }
    path_ = fallback_.path();
  }
  ~ScratchDir() {
    std::error_code ec;
    if (path_ != fallback_.path()) fs::remove_all(path_, ec);
  }
  fs::path operator/(const std::string& name) const { return path_ / name; }

 private:
  static inline int counter_ = 0;
  test::TempDir fallback_;
  fs::path path_;
};

struct FuzzStats {
  int ok = 0;
  int rejected = 0;
};

// Characters that make mutations hit the parser's interesting cases (digits, signs, separators).
constexpr char kInteresting[] = "0123456789-+.eE =\n\r\t()xX,#:LOCALTrueFalse\xff";

std::string mutate(const std::string& original, std::size_t header_bytes, Rng& rng) {
  std::string s = original;
  const int edits = 1 + static_cast<int>(rng.uniform_int(4));
  for (int e = 0; e < edits; ++e) {
    // Mostly inside the header, where parsing happens; sometimes in the data.
    const std::size_t span = rng.bernoulli(0.85) ? std::min(header_bytes, s.size()) : s.size();
    if (span == 0) break;
    const std::size_t pos = rng.uniform_int(span);
    const char c = rng.bernoulli(0.5) ? kInteresting[rng.uniform_int(sizeof(kInteresting) - 1)]
                                      : static_cast<char>(rng.uniform_int(256));
    switch (rng.uniform_int(5)) {
      case 0:
      case 1:
        s[pos] = c;
        break;
      case 2:
        s.insert(s.begin() + static_cast<std::ptrdiff_t>(pos), c);
        break;
      case 3:
        s.erase(pos, 1 + rng.uniform_int(3));
        break;
      case 4:
        s.resize(pos);  // truncation
        break;
    }
  }
  return s;
}

void fuzz(const fs::path& path, const std::string& original, std::size_t header_bytes, int iterations,
          std::uint64_t key, FuzzStats& stats) {
  Rng rng(2024, {key});
  for (int it = 0; it < iterations; ++it) {
    const std::string bytes = mutate(original, header_bytes, rng);
    test::write_text(path, bytes);
    try {
      const AnyVolume v = read_volume(path);
      // What parses must be self-consistent.
      ASSERT_EQ(v.bytes.size(), v.geometry.voxel_count() * pixel_size(v.type)) << "iteration " << it;
      ++stats.ok;
    } catch (const Error& e) {
      ASSERT_NE(std::string(e.what()).find(path.filename().string()), std::string::npos)
          << "error does not name the file: " << e.what();
      ++stats.rejected;
    } catch (const std::exception& e) {
      FAIL() << "iteration " << it << ": non-ragruss exception " << typeid(e).name() << ": " << e.what()
             << "\ninput: " << ::testing::PrintToString(bytes);
    }
  }
}

std::string gzip(const std::string& raw) {
  z_stream zs;
  std::memset(&zs, 0, sizeof(zs));
  deflateInit2(&zs, 6, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY);
  std::string out(deflateBound(&zs, raw.size()) + 64, '\0');
  zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(raw.data()));
  zs.avail_in = static_cast<uInt>(raw.size());
  zs.next_out = reinterpret_cast<Bytef*>(out.data());
  zs.avail_out = static_cast<uInt>(out.size());
  deflate(&zs, Z_FINISH);
  out.resize(zs.total_out);
  deflateEnd(&zs);
  return out;
}

TEST(Fuzz, MutatedMetaImageNeverCrashes) {
  ScratchDir dir;
  const auto v = testing::pattern_volume<std::int16_t>(testing::rotated_geometry(5, 4, 3));
  for (bool compress : {false, true}) {
    WriteOptions opt;
    opt.compress = compress;
    write_volume(dir / "seed.mha", v, opt);
    const std::string original = read_text_file(dir / "seed.mha");
    const std::size_t header_bytes = original.find("ElementDataFile = LOCAL\n") + 24;
    FuzzStats s;
    fuzz(dir / "mutant.mha", original, header_bytes, 1500, compress ? 2 : 1, s);
    if (HasFatalFailure()) return;
    EXPECT_GT(s.ok, 0);  // the mutations are not all fatal, so the success path is exercised too
    EXPECT_GT(s.rejected, 500);
  }
}

// Detached header: mutations reach the data file name (missing files, long names, folders).
TEST(Fuzz, MutatedDetachedHeaderNeverCrashes) {
  ScratchDir dir;
  const auto v = testing::pattern_volume<float>(testing::rotated_geometry(4, 3, 2));
  write_volume(dir / "mutant.mhd", v);
  const std::string original = read_text_file(dir / "mutant.mhd");
  FuzzStats s;
  fuzz(dir / "mutant.mhd", original, original.size(), 800, 5, s);
  if (HasFatalFailure()) return;
  EXPECT_GT(s.ok, 0);
  EXPECT_GT(s.rejected, 200);
}

TEST(Fuzz, MutatedNrrdNeverCrashes) {
  ScratchDir dir;
  std::string data;
  for (int n = 0; n < 24; ++n) data += static_cast<char>(n * 11);
  const std::string header =
      "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 4 3 2\nspace directions: (0,0.5,0) (-0.7,0,0) (0,0,2)\n"
      "endian: little\nencoding: ENC\nspace origin: (1.5,-2,30)\n\n";
  for (const std::string enc : {"raw", "gzip"}) {
    std::string h = header;
    h.replace(h.find("ENC"), 3, enc);
    const std::string original = h + (enc == "raw" ? data : gzip(data));
    FuzzStats s;
    fuzz(dir / "mutant.nrrd", original, h.size(), 1000, enc == "raw" ? 3 : 4, s);
    if (HasFatalFailure()) return;
    EXPECT_GT(s.ok, 0);
    EXPECT_GT(s.rejected, 300);
  }
}

}  // namespace
}  // namespace ragruss::volume
