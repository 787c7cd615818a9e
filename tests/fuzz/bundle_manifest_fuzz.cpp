// bundle.json: verify_bundle on a folder holding the input as bundle.json beside two small fixed
// files (ask.yaml, vlm/vlm.yaml; the seeds list them with their sizes and SHA-256). A mutated
// manifest almost never keeps a valid bundle_sha256, so each input that is a JSON object is also
// verified a second time rewritten as export writes it, canonical text with its own hash, to reach
// the checks behind the hash (files, packaging, an adapter's base LLM).
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "fuzz_support.h"
#include "ragruss/bundle/bundle.h"
#include "ragruss/core/fileio.h"

namespace fs = std::filesystem;

namespace {

void write(const fs::path& p, const std::string& text) {
  std::ofstream out(p, std::ios::binary | std::ios::trunc);
  out << text;
  if (!out) {
    std::fprintf(stderr, "fuzz: cannot write %s\n", p.c_str());
    std::abort();
  }
}

const fs::path& bundle_dir() {
  static const fs::path dir = [] {
    const fs::path d = ragruss::fuzz::scratch_dir() / "bundle";
    fs::create_directories(d / "vlm");
    write(d / "ask.yaml", "window_frames: 5\n");
    write(d / "vlm" / "vlm.yaml", "projector: mlp2x_gelu\n");
    return d;
  }();
  return dir;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const fs::path& dir = bundle_dir();
  const std::string text(reinterpret_cast<const char*>(data), size);
  write(dir / ragruss::bundle::kManifestFile, text);
  ragruss::fuzz::expect_clean([&] { ragruss::bundle::verify_bundle(dir); });

  nlohmann::json j = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (!j.is_object()) return 0;
  // lib/bundle/src/manifest_hash.h: SHA-256 of dump(2) + "\n" without the key.
  j.erase("bundle_sha256");
  j["bundle_sha256"] = ragruss::sha256_hex(j.dump(2) + "\n");
  write(dir / ragruss::bundle::kManifestFile, j.dump(2) + "\n");
  ragruss::fuzz::expect_clean([&] { ragruss::bundle::verify_bundle(dir); });
  return 0;
}
