#include <gtest/gtest.h>
#include <torch/torch.h>

#include <fstream>

#include "checkpoint_test_util.h"
#include "ragruss/checkpoint/checkpoint.h"
#include "ragruss/checkpoint/pickle.h"
#include "ragruss/core/rng.h"

namespace fs = std::filesystem;

namespace ragruss::checkpoint {
namespace {

using testing::error_of;

// ---- a hand-written protocol-2 pickle, as torch.save emits it --------------------------------------

struct PickleWriter {
  std::string out = "\x80\x02";
  PickleWriter& op(const std::string& bytes) {
    out += bytes;
    return *this;
  }
  PickleWriter& global(const std::string& module, const std::string& name) {
    return op("c" + module + "\n" + name + "\n");
  }
  PickleWriter& str(const std::string& s) {
    out += 'X';
    for (int i = 0; i < 4; ++i) out += static_cast<char>((s.size() >> (8 * i)) & 0xFF);
    out += s;
    return *this;
  }
  PickleWriter& int1(int v) { return op(std::string("K") + static_cast<char>(v)); }
  PickleWriter& put(int i) { return op(std::string("q") + static_cast<char>(i)); }
  PickleWriter& get(int i) { return op(std::string("h") + static_cast<char>(i)); }
};

// OrderedDict{"a": (2, 3) view of storage "0" (6 floats), "b": (3,) view at offset 3 with stride 1,
// "n.c": an int64 tensor inside a nested plain dict, "epoch": 7}.
std::string small_state_dict_pickle() {
  PickleWriter p;
  p.global("collections", "OrderedDict").put(0).op(")R").put(1).op("(");
  p.str("a").global("torch._utils", "_rebuild_tensor_v2").put(2);
  p.op("(").op("(").str("storage").global("torch", "FloatStorage").str("0").str("cpu").int1(6).op("t").put(3).op("Q");
  p.int1(0).int1(2).int1(3).op("\x86").int1(3).int1(1).op("\x86").op("\x89");
  p.get(0).op(")R").op("tR");
  p.str("b").get(2).op("(").get(3).op("Q").int1(3).int1(3).op("\x85").int1(1).op("\x85").op("\x89").get(0).op(")RtR");
  p.str("n").op("}").put(4).str("c").get(2).op("(");
  p.op("(").str("storage").global("torch", "LongStorage").str("1").str("cpu").int1(2).op("tQ");
  p.int1(0).int1(2).op("\x85").int1(1).op("\x85").op("\x89").get(0).op(")RtR").op("s");
  p.str("epoch").int1(7);
  p.op("u.");
  return p.out;
}

at::Tensor as_bytes(const at::Tensor& t) { return t.contiguous().flatten().view(torch::kByte).clone(); }

StorageLoader small_loader() {
  return [](const std::string& key) -> at::Tensor {
    if (key == "0") return as_bytes(torch::arange(6, torch::kFloat));
    if (key == "1") return as_bytes(torch::tensor({std::int64_t{-5}, std::int64_t{1} << 40}));
    RAGRUSS_FAIL("no record data/" << key);
  };
}

TEST(Unpickler, HandWrittenStateDictWithSharedStorage) {
  const TensorMap m = unpickle_state_dict(small_state_dict_pickle(), small_loader(), "test.pkl");
  ASSERT_EQ(m.size(), 3u);
  EXPECT_TRUE(torch::equal(m.at("a"), torch::arange(6, torch::kFloat).reshape({2, 3})));
  EXPECT_TRUE(torch::equal(m.at("b"), torch::arange(3, 6, torch::kFloat)));
  EXPECT_EQ(m.at("a").storage().data(), m.at("b").storage().data()) << "views of one storage must share it";
  EXPECT_TRUE(torch::equal(m.at("n.c"), torch::tensor({std::int64_t{-5}, std::int64_t{1} << 40})));
}

TEST(Unpickler, RejectsDisallowedGlobalsAndBadStructure) {
  const auto reject = [](const std::string& pickle) {
    return error_of([&] { unpickle_state_dict(pickle, small_loader(), "evil.pkl"); });
  };
  PickleWriter sys;
  sys.global("os", "system").str("echo pwned").op("\x85R.");
  const std::string msg = reject(sys.out);
  EXPECT_NE(msg.find("pickle references disallowed global 'os.system'"), std::string::npos) << msg;
  EXPECT_NE(msg.find("evil.pkl"), std::string::npos) << msg;
  PickleWriter bytes;
  bytes.global("torch.storage", "_load_from_bytes").str("x").op("\x85R.");
  EXPECT_NE(reject(bytes.out).find("disallowed global 'torch.storage._load_from_bytes'"), std::string::npos);
  PickleWriter stack_global;
  stack_global.str("builtins").str("eval").op("\x93.");
  EXPECT_NE(reject(stack_global.out).find("disallowed global 'builtins.eval'"), std::string::npos);
  EXPECT_NE(reject(PickleWriter().op("].").out).find("holds a list, not a state dict"), std::string::npos);
  EXPECT_NE(reject(PickleWriter().op("}").out).find("truncated"), std::string::npos);
  EXPECT_NE(reject(PickleWriter().op("}0.").out).find("STOP with 0 values"), std::string::npos);
  EXPECT_NE(reject(PickleWriter().op("h\x05.").out).find("memo key 5 not defined"), std::string::npos);
  EXPECT_NE(reject(PickleWriter().op("\x81.").out).find("unsupported pickle opcode 0x81"), std::string::npos);
  // A self-containing dict cannot make flattening recurse forever.
  EXPECT_NE(reject(PickleWriter().op(std::string("}q\x00X\x01\x00\x00\x00xh\x00s.", 13)).out).find("nested deeper"),
            std::string::npos);
  // A view past the end of its storage.
  PickleWriter past;
  past.op("}").str("a").global("torch._utils", "_rebuild_tensor_v2").op("((").str("storage");
  past.global("torch", "FloatStorage").str("0").str("cpu").int1(6).op("tQ").int1(4).int1(3).op("\x85").int1(1);
  past.op("\x85\x89}tRs.");
  EXPECT_NE(reject(past.out).find("runs past its storage"), std::string::npos) << reject(past.out);
  // A storage whose record is shorter than its declared size.
  PickleWriter big;
  big.op("}").str("a").global("torch._utils", "_rebuild_tensor_v2").op("((").str("storage");
  big.global("torch", "FloatStorage").str("0").str("cpu").int1(7).op("tQ").int1(0).int1(7).op("\x85").int1(1);
  big.op("\x85\x89}tRs.");
  EXPECT_NE(reject(big.out).find("has 24 bytes but 7 elements"), std::string::npos) << reject(big.out);
}

TEST(Unpickler, LimitsBoundStackAndMemo) {
  UnpicklerLimits limits;
  limits.max_stack = 100;
  limits.max_memo = 10;
  std::string deep = "\x80\x02";
  for (int i = 0; i < 200; ++i) deep += "]";
  EXPECT_NE(error_of([&] { unpickle_state_dict(deep + ".", small_loader(), "deep", limits); }).find("stack deeper"),
            std::string::npos);
  std::string memo = "\x80\x02}";
  for (int i = 0; i < 20; ++i) memo += std::string("q") + static_cast<char>(i);
  EXPECT_NE(error_of([&] { unpickle_state_dict(memo + ".", small_loader(), "memo", limits); }).find("memo exceeds"),
            std::string::npos);
}

// Random byte mutations of a valid data.pkl: each either loads or throws ragruss::Error.
TEST(Unpickler, FuzzedPicklesNeverCrash) {
  const std::string original = small_state_dict_pickle();
  const StorageLoader loader = small_loader();
  Rng rng(99, {7});
  int loaded = 0, rejected = 0;
  for (int trial = 0; trial < 5000; ++trial) {
    std::string bytes = original;
    const int edits = 1 + static_cast<int>(rng.uniform_int(4));
    for (int e = 0; e < edits && !bytes.empty(); ++e) {
      const std::size_t pos = rng.uniform_int(bytes.size());
      switch (rng.uniform_int(5)) {
        case 0:
          bytes[pos] = static_cast<char>(rng.uniform_int(256));
          break;
        case 1:
          bytes[pos] = "()tRQqhsu}]ae.KJX\x85\x86\x87\x93\x94"[rng.uniform_int(23)];
          break;
        case 2:
          bytes.erase(pos, 1 + rng.uniform_int(4));
          break;
        case 3:
          bytes.insert(pos, bytes.substr(rng.uniform_int(bytes.size()), 1 + rng.uniform_int(8)));
          break;
        default:
          bytes.resize(rng.uniform_int(bytes.size() + 1));
          break;
      }
    }
    try {
      const TensorMap m = unpickle_state_dict(bytes, loader, "fuzz");
      for (const auto& [n, t] : m) (void)t.sum().item<double>();
      ++loaded;
    } catch (const Error&) {
      ++rejected;
    }
  }
  EXPECT_GT(rejected, 0);
  EXPECT_EQ(loaded + rejected, 5000);
}

// ---- files written by Python torch.save --------------------------------------------------------

// Saves tensors with torch.save and dumps each one's raw bytes, dtype and shape for comparison.
const char* kSaveScript = R"PY(
import collections, json, sys, os
import torch
out = sys.argv[1]
torch.manual_seed(0)
base = torch.randn(4, 6)
inner = collections.OrderedDict()
inner['w16'] = torch.randn(3, 5).half()
inner['wbf'] = torch.randn(5, 3).to(torch.bfloat16)
sd = collections.OrderedDict()
sd['base'] = base
sd['row'] = base[1]                  # view: storage offset 6
sd['col'] = base[:, 2]               # view: stride 6
sd['t'] = base.t()                   # non-contiguous
sd['ids'] = torch.arange(-3, 9, dtype=torch.int64).reshape(3, 4) * (1 << 40)
sd['i32'] = torch.arange(5, dtype=torch.int32)
sd['mask'] = torch.tensor([True, False, True])
sd['f64'] = torch.randn(2, 2, dtype=torch.float64)
sd['scalar'] = torch.tensor(2.5)
sd['empty'] = torch.zeros(0, 4)
sd['param'] = torch.nn.Parameter(torch.randn(2, 3))
sd['inner'] = inner
lin = torch.nn.Sequential(torch.nn.Linear(3, 2), torch.nn.BatchNorm1d(2))
for k, v in lin.state_dict().items():   # an OrderedDict with _metadata, like every HF .bin
    sd['seq.' + k] = v
torch.save(sd, os.path.join(out, 'sd.bin'))
torch.save(lin.state_dict(), os.path.join(out, 'module.bin'))
torch.save(sd, os.path.join(out, 'sd_p4.bin'), pickle_protocol=4)
torch.save({'plain': base}, os.path.join(out, 'legacy.bin'), _use_new_zipfile_serialization=False)
flat = {}
def walk(prefix, d):
    for k, v in d.items():
        if isinstance(v, dict): walk(prefix + k + '.', v)
        else: flat[prefix + k] = v
walk('', sd)
meta = {}
for k, v in flat.items():
    v = v.detach().contiguous()
    meta[k] = {'dtype': str(v.dtype), 'shape': list(v.shape)}
    open(os.path.join(out, k + '.raw'), 'wb').write(v.flatten().view(torch.uint8).numpy().tobytes())
json.dump(meta, open(os.path.join(out, 'meta.json'), 'w'))
)PY";

at::ScalarType dtype_of(const std::string& name) {
  if (name == "torch.float32") return torch::kFloat;
  if (name == "torch.float16") return torch::kHalf;
  if (name == "torch.bfloat16") return torch::kBFloat16;
  if (name == "torch.float64") return torch::kDouble;
  if (name == "torch.int64") return torch::kLong;
  if (name == "torch.int32") return torch::kInt;
  if (name == "torch.bool") return torch::kBool;
  ADD_FAILURE() << "unexpected dtype " << name;
  return torch::kFloat;
}

// Python starts (and imports torch) once for the whole suite: that import dominates the run time.
class TorchSaveFiles : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    if (!test::python_has("torch")) return;
    shared_dir_ = std::make_unique<test::TempDir>();
    const auto r = testing::run_python(*shared_dir_, kSaveScript, "'" + shared_dir_->path().string() + "'");
    setup_ok_ = r.exit_code == 0;
    setup_output_ = r.output;
  }
  static void TearDownTestSuite() { shared_dir_.reset(); }
  void SetUp() override {
    if (!shared_dir_) GTEST_SKIP() << "/usr/bin/python3 with torch not available";
    ASSERT_TRUE(setup_ok_) << setup_output_;
  }
  static const test::TempDir& dir() { return *shared_dir_; }

  static inline std::unique_ptr<test::TempDir> shared_dir_;
  static inline bool setup_ok_ = false;
  static inline std::string setup_output_;
};

TEST_F(TorchSaveFiles, ValuesMatchWhatPythonSaved) {
  const nlohmann::json meta = nlohmann::json::parse(testing::read_bytes(dir() / "meta.json"));
  for (const char* file : {"sd.bin", "sd_p4.bin"}) {
    SCOPED_TRACE(file);
    const TensorMap m = read_torch_zip(dir() / file);
    EXPECT_EQ(m.size(), meta.size());
    for (const auto& [name, info] : meta.items()) {
      ASSERT_TRUE(m.count(name)) << name;
      const at::Tensor& t = m.at(name);
      EXPECT_EQ(t.scalar_type(), dtype_of(info.at("dtype").get<std::string>())) << name;
      EXPECT_EQ(t.sizes().vec(), info.at("shape").get<std::vector<std::int64_t>>()) << name;
      const std::string raw = testing::read_bytes(dir() / (name + ".raw"));
      const at::Tensor bytes = as_bytes(t);
      ASSERT_EQ(static_cast<std::size_t>(bytes.numel()), raw.size()) << name;
      if (!raw.empty()) EXPECT_EQ(std::memcmp(bytes.data_ptr(), raw.data(), raw.size()), 0) << name;
    }
    // Views keep sharing their storage, as in Python.
    EXPECT_EQ(m.at("row").storage().data(), m.at("base").storage().data());
    EXPECT_EQ(m.at("t").storage().data(), m.at("base").storage().data());
    EXPECT_EQ(m.at("col").stride(0), 6);
  }
}

TEST_F(TorchSaveFiles, ModuleStateDictLoadsIntoTheSameModule) {
  const TensorMap m = read_torch_zip(dir() / "module.bin");
  torch::nn::Sequential seq(torch::nn::Linear(3, 2), torch::nn::BatchNorm1d(2));
  EXPECT_TRUE(load_into(*seq, m).ok());
  EXPECT_TRUE(torch::equal(seq->named_parameters()["0.weight"], m.at("0.weight")));
  EXPECT_EQ(m.at("1.num_batches_tracked").scalar_type(), torch::kLong);
}

TEST_F(TorchSaveFiles, LegacyFormatIsRejected) {
  const std::string msg = error_of([&] { read_torch_zip(dir() / "legacy.bin"); });
  EXPECT_NE(msg.find("legacy (non-zip) torch.save format is not supported; re-save with torch.save(..., "
                     "_use_new_zipfile_serialization=True)"),
            std::string::npos)
      << msg;
}

TEST_F(TorchSaveFiles, MaliciousPickleInsideTheZipIsRejected) {
  // The same zip with data.pkl replaced by a pickle that would call os.system in Python.
  const char* script = R"PY(
import os, pickle, sys, zipfile
class Evil:
    def __reduce__(self):
        return (os.system, ('echo pwned',))
src, dst = sys.argv[1], sys.argv[2]
with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, 'w') as zout:
    for item in zin.infolist():
        data = zin.read(item.filename)
        if item.filename.endswith('/data.pkl'):
            data = pickle.dumps({'x': Evil()}, protocol=2)
        zout.writestr(item, data)
)PY";
  const auto r = testing::run_python(
      dir(), script, "'" + (dir() / "module.bin").string() + "' '" + (dir() / "evil.bin").string() + "'");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const std::string msg = error_of([&] { read_torch_zip(dir() / "evil.bin"); });
  EXPECT_NE(msg.find("pickle references disallowed global 'posix.system'"), std::string::npos) << msg;
  EXPECT_NE(msg.find("evil.bin"), std::string::npos) << msg;
}

TEST(TorchZip, ReadsTorchPickleSaveOutput) {
  // torch::pickle_save (how C++ writes for Python) wraps typed dicts in restore_type_tag.
  c10::Dict<std::string, at::Tensor> dict;
  dict.insert("w", torch::arange(12, torch::kFloat).reshape({3, 4}));
  dict.insert("h", torch::ones({2}, torch::kHalf));
  dict.insert("ids", torch::tensor({std::int64_t{3}, std::int64_t{-1}}));
  const std::vector<char> bytes = torch::pickle_save(dict);
  test::TempDir dir;
  test::write_text(dir / "cpp.bin", std::string(bytes.begin(), bytes.end()));
  const TensorMap m = read_torch_zip(dir / "cpp.bin");
  ASSERT_EQ(m.size(), 3u);
  for (const auto& item : dict) EXPECT_TRUE(torch::equal(m.at(item.key()), item.value())) << item.key();
}

// Random byte mutations of a whole small zip (headers, directory, records): load or Error, never a crash.
TEST(TorchZip, FuzzedZipsNeverCrash) {
  c10::Dict<std::string, at::Tensor> dict;
  dict.insert("w", torch::arange(6, torch::kFloat).reshape({2, 3}));
  dict.insert("b", torch::ones({2}, torch::kBFloat16));
  const std::vector<char> seed = torch::pickle_save(dict);
  const std::string original(seed.begin(), seed.end());
  test::TempDir dir;
  const fs::path path = dir / "m.bin";
  Rng rng(42, {3});
  int loaded = 0, rejected = 0;
  const int trials = 400;
  for (int trial = 0; trial < trials; ++trial) {
    std::string bytes = original;
    const int edits = 1 + static_cast<int>(rng.uniform_int(3));
    for (int e = 0; e < edits; ++e) {
      const std::size_t pos = rng.uniform_int(bytes.size());
      if (rng.bernoulli(0.8)) {
        bytes[pos] = static_cast<char>(rng.uniform_int(256));
      } else {
        bytes.resize(std::max<std::size_t>(4, pos));
      }
    }
    test::write_text(path, bytes);
    try {
      const TensorMap m = read_torch_zip(path);
      for (const auto& [n, t] : m) (void)t.sum().item<double>();
      ++loaded;
    } catch (const Error&) {
      ++rejected;
    }
  }
  EXPECT_GT(rejected, 0);
  EXPECT_EQ(loaded + rejected, trials);
}

// A record whose central-directory sizes claim more than the file holds is refused before libtorch's
// reader allocates it (it allocates the claimed size first): here the zip64 marker 0xFFFFFFFF with no
// zip64 field, found by the torch_zip fuzz target (a 4 GiB allocation), and a stored record claiming
// 1 GB.
TEST(TorchZip, RecordSizesBeyondTheFileAreRefusedBeforeReading) {
  const fs::path marker = test::source_dir() / "tests/data/fuzz/torch_zip/zip64_size_marker_oom.pt";
  const std::string msg = error_of([&] { read_torch_zip(marker); });
  EXPECT_NE(msg.find("claims 4294967295 bytes"), std::string::npos) << msg;
  EXPECT_NE(msg.find("zip64_size_marker_oom.pt"), std::string::npos) << msg;
  const std::string good = testing::read_bytes(test::source_dir() / "tests/data/fuzz/torch_zip/state_dict.pt");
  EXPECT_FALSE(read_torch_zip(test::source_dir() / "tests/data/fuzz/torch_zip/state_dict.pt").empty());
  // The first central-directory entry's compressed and uncompressed sizes set to 10^9.
  const std::size_t cd = good.find("PK\x01\x02");
  ASSERT_NE(cd, std::string::npos);
  std::string big = good;
  for (std::size_t field : {cd + 20, cd + 24})
    for (int i = 0; i < 4; ++i) big[field + i] = static_cast<char>((1000000000u >> (8 * i)) & 0xFF);
  test::TempDir dir;
  test::write_text(dir / "big.pt", big);
  const std::string big_msg = error_of([&] { read_torch_zip(dir / "big.pt"); });
  EXPECT_NE(big_msg.find("claims 1000000000 bytes"), std::string::npos) << big_msg;
}

TEST(TorchZip, NonZipAndTruncatedFilesAreRejected) {
  test::TempDir dir;
  test::write_text(dir / "text.bin", "hello world");
  EXPECT_NE(error_of([&] { read_torch_zip(dir / "text.bin"); }).find("no zip signature"), std::string::npos);
  EXPECT_NE(error_of([&] { read_torch_zip(dir / "absent.bin"); }).find("no such file"), std::string::npos);
  RAGRUSS_REQUIRE_SHARED(fixture, "fixtures/hf_tiny/clip_vision/pytorch_model.bin");
  const std::string bytes = testing::read_bytes(fixture);
  for (std::size_t keep : {std::size_t{4}, bytes.size() / 2, bytes.size() - 10}) {
    test::write_text(dir / "cut.bin", bytes.substr(0, keep));
    const std::string msg = error_of([&] { read_torch_zip(dir / "cut.bin"); });
    EXPECT_NE(msg.find("cut.bin"), std::string::npos) << msg;
  }
}

}  // namespace
}  // namespace ragruss::checkpoint
