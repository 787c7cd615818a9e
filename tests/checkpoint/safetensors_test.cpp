#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cstring>

#include "checkpoint_test_util.h"
#include "ragruss/checkpoint/checkpoint.h"
#include "ragruss/core/rng.h"

namespace fs = std::filesystem;

namespace ragruss::checkpoint {
namespace {

using testing::error_of;
using testing::read_bytes;
using testing::write_raw_safetensors;

// One tensor of every supported dtype, with values that survive the dtype exactly.
TensorMap every_dtype() {
  TensorMap m;
  const auto base = torch::arange(-6, 6, torch::kDouble).reshape({3, 4});
  m["f64"] = base * 0.25;
  m["f32"] = (base * 0.5).to(torch::kFloat);
  m["f16"] = (base * 0.125).to(torch::kHalf);
  m["bf16"] = (base * 2).to(torch::kBFloat16);
  m["i64"] = (base * 1e9).to(torch::kLong);
  m["i32"] = (base * 1000).to(torch::kInt);
  m["i16"] = (base * 100).to(torch::kShort);
  m["i8"] = base.to(torch::kChar);
  m["u8"] = (base + 6).to(torch::kByte);
  m["bool"] = base.gt(0);
  m["scalar"] = torch::tensor(3.5, torch::kFloat);  // 0-d
  m["empty"] = torch::zeros({0, 5}, torch::kFloat);
  return m;
}

void expect_same(const TensorMap& a, const TensorMap& b) {
  ASSERT_EQ(a.size(), b.size());
  for (const auto& [name, t] : a) {
    ASSERT_TRUE(b.count(name)) << name;
    const at::Tensor& u = b.at(name);
    EXPECT_EQ(t.scalar_type(), u.scalar_type()) << name;
    EXPECT_EQ(t.sizes(), u.sizes()) << name;
    EXPECT_TRUE(torch::equal(t, u)) << name;
  }
}

TEST(Safetensors, RoundTripEveryDtype) {
  test::TempDir dir;
  const TensorMap tensors = every_dtype();
  write_safetensors(dir / "a.safetensors", tensors, {{"format", "pt"}, {"note", "ünïcode"}});
  const SafetensorsFile f = read_safetensors(dir / "a.safetensors");
  expect_same(tensors, f.tensors);
  EXPECT_EQ(f.metadata.at("format"), "pt");
  EXPECT_EQ(f.metadata.at("note"), "ünïcode");
}

TEST(Safetensors, WritesNonContiguousTensorsAsTheirValues) {
  test::TempDir dir;
  const auto t = torch::arange(12, torch::kFloat).reshape({3, 4});
  write_safetensors(dir / "a.safetensors", {{"t", t.t()}, {"s", t.slice(1, 1, 3)}});
  const auto f = read_safetensors(dir / "a.safetensors");
  EXPECT_TRUE(torch::equal(f.tensors.at("t"), t.t().contiguous()));
  EXPECT_TRUE(torch::equal(f.tensors.at("s"), t.slice(1, 1, 3).contiguous()));
}

TEST(Safetensors, HeaderIsSpacePaddedToEightBytes) {
  test::TempDir dir;
  write_safetensors(dir / "a.safetensors", {{"abc", torch::ones({3}, torch::kByte)}});
  const std::string bytes = read_bytes(dir / "a.safetensors");
  std::uint64_t n = 0;
  for (int i = 7; i >= 0; --i) n = (n << 8) | static_cast<std::uint8_t>(bytes[i]);
  EXPECT_EQ(n % 8, 0u);
  EXPECT_EQ(bytes.size(), 8 + n + 3);
  const std::string header = bytes.substr(8, n);
  EXPECT_EQ(header.front(), '{');
  EXPECT_NE(header.find_last_not_of(' '), std::string::npos);
  EXPECT_EQ(header[header.find_last_not_of(' ')], '}');
}

TEST(Safetensors, TensorsViewTheMappingAndOutliveTheFileObject) {
  test::TempDir dir;
  const auto values = torch::arange(1000, torch::kFloat);
  write_safetensors(dir / "a.safetensors", {{"x", values}});
  at::Tensor x;
  {
    SafetensorsFile f = read_safetensors(dir / "a.safetensors");
    x = f.tensors.at("x");
  }
  // Even with the file gone, the mapping stays valid while a tensor holds it.
  fs::remove(dir / "a.safetensors");
  EXPECT_TRUE(torch::equal(x, values));
}

TEST(Safetensors, InPlaceChangesNeverReachTheFile) {
  test::TempDir dir;
  write_safetensors(dir / "a.safetensors", {{"x", torch::ones({16}, torch::kFloat)}});
  const std::string before = read_bytes(dir / "a.safetensors");
  {
    auto f = read_safetensors(dir / "a.safetensors");
    f.tensors.at("x").mul_(7);
    EXPECT_EQ(f.tensors.at("x")[0].item<float>(), 7.0f);
  }
  EXPECT_EQ(read_bytes(dir / "a.safetensors"), before);
}

TEST(Safetensors, MisalignedTensorsAreCopiedCorrectly) {
  test::TempDir dir;
  // "a" (1 byte) comes first in key order, so "b" starts at an odd offset.
  const auto b = torch::tensor({1.5f, -2.25f, 1e30f});
  write_safetensors(dir / "a.safetensors", {{"a", torch::ones({1}, torch::kByte)}, {"b", b}});
  const auto f = read_safetensors(dir / "a.safetensors");
  EXPECT_TRUE(torch::equal(f.tensors.at("b"), b));
  EXPECT_EQ(reinterpret_cast<std::uintptr_t>(f.tensors.at("b").data_ptr()) % 4, 0u);
}

TEST(Safetensors, ReadsTheFixture) {
  RAGRUSS_REQUIRE_SHARED(dir, "fixtures/hf_tiny/clip_vision");
  const auto f = read_safetensors(dir / "model.safetensors");
  const at::Tensor& w = f.tensors.at("vision_model.embeddings.patch_embedding.weight");
  EXPECT_EQ(w.sizes(), (std::vector<std::int64_t>{64, 3, 32, 32}));
  EXPECT_EQ(w.scalar_type(), torch::kFloat);
  EXPECT_TRUE(torch::isfinite(w).all().item<bool>());
}

TEST(Safetensors, WriterRejectsBadInput) {
  test::TempDir dir;
  EXPECT_NE(error_of([&] {
              write_safetensors(dir / "a.safetensors", {{"__metadata__", torch::ones({1})}});
            }).find("reserved"),
            std::string::npos);
  EXPECT_NE(error_of([&] {
              write_safetensors(dir / "a.safetensors", {{"c", torch::ones({1}, torch::kComplexFloat)}});
            }).find("cannot be written to safetensors"),
            std::string::npos);
  EXPECT_NE(error_of([&] {
              write_safetensors(dir / "a.safetensors", {{"u", at::Tensor()}});
            }).find("undefined"),
            std::string::npos);
  EXPECT_FALSE(fs::exists(dir / "a.safetensors"));
}

// ---- validation, one case per rule of the reference reader ----------------------------------------

struct BadCase {
  const char* name;
  std::string header;
  std::string buffer;
  std::uint64_t header_len;
  const char* expected;  // substring of the error
};

TEST(Safetensors, RejectsMalformedFiles) {
  const std::string eight(8, '\0');
  const std::string one_f32 = R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}})";
  const std::vector<BadCase> cases = {
      {"header length past the file", one_f32, eight, one_f32.size() + 100, "runs past the end of the file"},
      {"header length over the limit", one_f32, eight, 100'000'001, "exceeds the limit"},
      {"invalid UTF-8", "{\"a\xff\":1}", "", UINT64_MAX, "not valid UTF-8"},
      {"overlong UTF-8", "{\"a\xc0\xaf\":1}", "", UINT64_MAX, "not valid UTF-8"},
      {"invalid JSON", R"({"a": {"dtype": "F32",)", eight, UINT64_MAX, "not valid JSON"},
      {"not an object", "[1, 2]", "", UINT64_MAX, "does not start with '{'"},
      {"missing dtype", R"({"a":{"shape":[2],"data_offsets":[0,8]}})", eight, UINT64_MAX, "missing string 'dtype'"},
      {"missing shape", R"({"a":{"dtype":"F32","data_offsets":[0,8]}})", eight, UINT64_MAX, "missing array 'shape'"},
      {"missing offsets", R"({"a":{"dtype":"F32","shape":[2]}})", eight, UINT64_MAX, "missing 'data_offsets'"},
      {"negative shape", R"({"a":{"dtype":"F32","shape":[-2],"data_offsets":[0,8]}})", eight, UINT64_MAX,
       "non-negative integer"},
      {"unsupported dtype", R"({"a":{"dtype":"U16","shape":[4],"data_offsets":[0,8]}})", eight, UINT64_MAX,
       "unsupported dtype 'U16'"},
      {"span != numel x size", R"({"a":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}})", eight, UINT64_MAX,
       "need 12"},
      {"end before begin", R"({"a":{"dtype":"F32","shape":[0],"data_offsets":[8,0]}})", eight, UINT64_MAX,
       "end before begin"},
      {"overlap",
       R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},"b":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}})",
       eight, UINT64_MAX, "overlap"},
      {"hole",
       R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},"b":{"dtype":"U8","shape":[2],"data_offsets":[6,8]}})",
       eight, UINT64_MAX, "leave a hole"},
      {"not starting at 0", R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}})", eight, UINT64_MAX,
       "leave a hole of 4 bytes"},
      {"offsets out of range", R"({"a":{"dtype":"F32","shape":[4],"data_offsets":[0,16]}})", eight, UINT64_MAX,
       "run past the data buffer"},
      {"truncated data", one_f32, std::string(5, '\0'), UINT64_MAX, "run past the data buffer"},
      {"trailing bytes", one_f32, std::string(12, '\0'), UINT64_MAX, "must end at the file's end"},
      {"numeric metadata", R"({"__metadata__":{"k":1}})", "", UINT64_MAX, "__metadata__.k: expected a string"},
      {"shape overflow", R"({"a":{"dtype":"F64","shape":[4294967296,4294967296],"data_offsets":[0,8]}})", eight,
       UINT64_MAX, "overflows"},
      {"bool byte", R"({"a":{"dtype":"BOOL","shape":[8],"data_offsets":[0,8]}})", std::string(7, '\0') + "\x02",
       UINT64_MAX, "neither 0 nor 1"},
  };
  test::TempDir dir;
  for (const BadCase& c : cases) {
    const fs::path path = dir / "bad.safetensors";
    write_raw_safetensors(path, c.header, c.buffer, c.header_len);
    const std::string message = error_of([&] { read_safetensors(path); });
    EXPECT_NE(message.find(c.expected), std::string::npos) << c.name << ": " << message;
    EXPECT_NE(message.find(path.string()), std::string::npos) << c.name << ": error does not name the file";
  }
}

TEST(Safetensors, RejectsTinyAndMissingFiles) {
  test::TempDir dir;
  test::write_text(dir / "tiny.safetensors", "abc");
  EXPECT_NE(error_of([&] { read_safetensors(dir / "tiny.safetensors"); }).find("truncated"), std::string::npos);
  test::write_text(dir / "empty.safetensors", "");
  EXPECT_NE(error_of([&] { read_safetensors(dir / "empty.safetensors"); }).find("truncated"), std::string::npos);
  EXPECT_NE(error_of([&] { read_safetensors(dir / "none.safetensors"); }).find("no such file"), std::string::npos);
  EXPECT_NE(error_of([&] { read_safetensors(dir.path()); }).find("not a regular file"), std::string::npos);
}

TEST(Safetensors, AcceptsEmptyFileAndPaddedHeaders) {
  test::TempDir dir;
  write_raw_safetensors(dir / "a.safetensors", "{}      ", "");
  EXPECT_TRUE(read_safetensors(dir / "a.safetensors").tensors.empty());
  write_safetensors(dir / "b.safetensors", {});
  EXPECT_TRUE(read_safetensors(dir / "b.safetensors").tensors.empty());
}

// Random byte mutations of a small valid file: each either loads or throws ragruss::Error.
TEST(Safetensors, FuzzedHeadersNeverCrash) {
  test::TempDir dir;
  write_safetensors(dir / "seed.safetensors",
                    {{"a", torch::arange(6, torch::kFloat).reshape({2, 3})},
                     {"b", torch::ones({3}, torch::kBFloat16)},
                     {"c", torch::tensor({1, 0, 1}, torch::kBool)}},
                    {{"format", "pt"}});
  const std::string original = read_bytes(dir / "seed.safetensors");
  Rng rng(1234, {5});
  int loaded = 0, rejected = 0;
  for (int trial = 0; trial < 3000; ++trial) {
    std::string bytes = original;
    const int edits = 1 + static_cast<int>(rng.uniform_int(4));
    for (int e = 0; e < edits; ++e) {
      const std::size_t header_end = std::min<std::size_t>(bytes.size(), 8 + (bytes.size() - 8) * 3 / 4);
      const std::size_t pos = rng.uniform_int(header_end);
      switch (rng.uniform_int(4)) {
        case 0:
          bytes[pos] = static_cast<char>(rng.uniform_int(256));
          break;
        case 1:
          bytes[pos] = "0123456789[]{},:\"-e."[rng.uniform_int(20)];
          break;
        case 2:
          bytes.erase(pos, 1 + rng.uniform_int(3));
          break;
        default:
          bytes.resize(rng.uniform_int(bytes.size() + 1));
          break;
      }
    }
    try {
      const auto f = read_safetensors_bytes(bytes, "mutation " + std::to_string(trial));
      for (const auto& [n, t] : f.tensors) (void)t.sum().item<double>();  // touch every byte
      ++loaded;
    } catch (const Error&) {
      ++rejected;
    }
  }
  EXPECT_GT(rejected, 0);
  EXPECT_EQ(loaded + rejected, 3000);
}

// ---- Python interop (an independent parser: struct + json + numpy) -------------------------------

TEST(SafetensorsPython, PythonParsesOurFiles) {
  if (!test::python_has("numpy")) GTEST_SKIP() << "/usr/bin/python3 with numpy not available";
  test::TempDir dir;
  TensorMap tensors = every_dtype();
  write_safetensors(dir / "ours.safetensors", tensors, {{"format", "pt"}});
  // The script re-derives every value from the bytes and prints "name dtype shape sum-of-values-as-float64".
  const std::string script = R"PY(
import json, struct, sys
import numpy as np
data = open(sys.argv[1], 'rb').read()
n = struct.unpack('<Q', data[:8])[0]
assert n % 8 == 0, 'header not padded to 8'
header = json.loads(data[8:8 + n].decode('utf-8'))
assert header.pop('__metadata__') == {'format': 'pt'}
buf = data[8 + n:]
kinds = {'F64': '<f8', 'F32': '<f4', 'F16': '<f2', 'I64': '<i8', 'I32': '<i4', 'I16': '<i2', 'I8': 'i1', 'U8': 'u1', 'BOOL': '?'}
end = 0
for name, info in sorted(header.items(), key=lambda kv: kv[1]['data_offsets']):
    b, e = info['data_offsets']
    assert b == end, 'not contiguous'
    end = e
    raw = buf[b:e]
    if info['dtype'] == 'BF16':
        a = (np.frombuffer(raw, '<u2').astype('<u4') << 16).view('<f4')
    else:
        a = np.frombuffer(raw, kinds[info['dtype']])
    a = a.reshape(info['shape'])
    print(name, info['dtype'], json.dumps(info['shape'], separators=(',', ':')), repr(float(a.astype(np.float64).sum())))
assert end == len(buf), 'buffer does not end at the file end'
)PY";
  const auto r = testing::run_python(dir, script, "'" + (dir / "ours.safetensors").string() + "'");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  std::istringstream lines(r.output);
  std::string name, dtype, shape;
  double sum = 0;
  int count = 0;
  while (lines >> name >> dtype >> shape >> sum) {
    ASSERT_TRUE(tensors.count(name)) << name;
    const at::Tensor& t = tensors.at(name);
    EXPECT_DOUBLE_EQ(sum, t.to(torch::kDouble).sum().item<double>()) << name;
    EXPECT_EQ(shape, nlohmann::json(t.sizes().vec()).dump()) << name;
    ++count;
  }
  EXPECT_EQ(count, static_cast<int>(tensors.size())) << r.output;
}

TEST(SafetensorsPython, WeReadPythonWrittenFiles) {
  if (!test::python_has("numpy")) GTEST_SKIP() << "/usr/bin/python3 with numpy not available";
  test::TempDir dir;
  // Python packs tensors in a non-key order with a compact header, as other writers may.
  const std::string script = R"PY(
import json, struct, sys
import numpy as np
t = {'z.w': np.arange(24, dtype='<f4').reshape(2, 3, 4) / 8,
     'a.h': (np.arange(10, dtype='<f2') - 5) / 4,
     'm.i': np.arange(-3, 3, dtype='<i8') * 10**12}
header, parts, off = {}, [], 0
for name in ['z.w', 'a.h', 'm.i']:
    raw = t[name].tobytes()
    kind = {'float32': 'F32', 'float16': 'F16', 'int64': 'I64'}[str(t[name].dtype)]
    header[name] = {'dtype': kind, 'shape': list(t[name].shape), 'data_offsets': [off, off + len(raw)]}
    parts.append(raw); off += len(raw)
h = json.dumps(header, separators=(',', ':')).encode()
h += b' ' * (-len(h) % 8)
open(sys.argv[1], 'wb').write(struct.pack('<Q', len(h)) + h + b''.join(parts))
)PY";
  const auto r = testing::run_python(dir, script, "'" + (dir / "py.safetensors").string() + "'");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto f = read_safetensors(dir / "py.safetensors");
  EXPECT_TRUE(torch::equal(f.tensors.at("z.w"), torch::arange(24, torch::kFloat).reshape({2, 3, 4}) / 8));
  EXPECT_TRUE(torch::equal(f.tensors.at("a.h"), ((torch::arange(10, torch::kFloat) - 5) / 4).to(torch::kHalf)));
  EXPECT_TRUE(
      torch::equal(f.tensors.at("m.i"), torch::arange(-3, 3, torch::kLong) * static_cast<std::int64_t>(1000000000000)));
}

}  // namespace
}  // namespace ragruss::checkpoint
