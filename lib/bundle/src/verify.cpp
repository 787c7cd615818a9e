// Bundle verification: bundle.json (format, version, its own hash) and every file it lists.
#include <nlohmann/json.hpp>

#include "manifest_hash.h"
#include "ragruss/bundle/bundle.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"

namespace fs = std::filesystem;

namespace ragruss::bundle {

namespace detail {

std::string bundle_self_hash(nlohmann::json manifest) {
  manifest.erase(kSelfHashKey);
  return sha256_hex(manifest.dump(2) + "\n");
}

}  // namespace detail

namespace {

using detail::bundle_self_hash;
using detail::kSelfHashKey;

// The base LLM an "adapter" bundle references: each listed file present with its size and SHA-256.
void verify_base_llm(const nlohmann::json& llm) {
  RAGRUSS_CHECK(llm.contains("base") && llm["base"].is_object() && llm["base"].contains("path") &&
                    llm["base"]["path"].is_string() && llm["base"].contains("files") &&
                    llm["base"]["files"].is_object(),
                kManifestFile << ": llm.base: expected {path, files}");
  const fs::path base = llm["base"]["path"].get<std::string>();
  for (const auto& [rel, meta] : llm["base"]["files"].items()) {
    const fs::path p = base / rel;
    const std::string what = "base LLM " + p.string();
    RAGRUSS_CHECK(fs::is_regular_file(p),
                  what << ": missing (the bundle references the base by path; export the bundle again "
                          "or restore the base)");
    RAGRUSS_CHECK(meta.is_object() && meta.contains("size") && meta["size"].is_number_integer() &&
                      meta.contains("sha256") && meta["sha256"].is_string(),
                  kManifestFile << ": llm.base.files." << rel << ": expected {size: integer, sha256: string}");
    RAGRUSS_CHECK(static_cast<std::int64_t>(fs::file_size(p)) == meta["size"].get<std::int64_t>(),
                  what << ": " << fs::file_size(p) << " bytes, " << kManifestFile << " says "
                       << meta["size"].get<std::int64_t>() << " (the base changed after export)");
    RAGRUSS_CHECK(sha256_file(p) == meta["sha256"].get<std::string>(),
                  what << ": SHA-256 differs from " << kManifestFile << "'s (the base changed after export)");
  }
}

}  // namespace

nlohmann::json verify_bundle(const fs::path& dir) {
  return with_context("bundle " + dir.string(), [&] {
    const fs::path mf = dir / kManifestFile;
    RAGRUSS_CHECK_FOUND(fs::exists(mf), kManifestFile << ": no such file (not a bundle of ragruss export)");
    const std::string text = read_text_file(mf);
    nlohmann::json j;
    try {
      j = nlohmann::json::parse(text);
    } catch (const nlohmann::json::exception& e) {
      RAGRUSS_FAIL(kManifestFile << ": malformed JSON (" << e.what() << ")");
    }
    RAGRUSS_CHECK(j.is_object() && j.contains("format") && j["format"].is_string() && j["format"] == kBundleFormat,
                  kManifestFile << ": format: expected " << kBundleFormat);
    RAGRUSS_CHECK(j.contains("format_version") && j["format_version"].is_number_integer(),
                  kManifestFile << ": format_version: expected an integer");
    RAGRUSS_CHECK(j["format_version"].get<std::int64_t>() == kBundleFormatVersion,
                  kManifestFile << ": format_version " << j["format_version"].get<std::int64_t>()
                                << ", this ragruss reads version " << kBundleFormatVersion
                                << " (export the bundle again with this version)");
    RAGRUSS_CHECK(j.contains(kSelfHashKey) && j[kSelfHashKey].is_string() &&
                      j[kSelfHashKey].get<std::string>() == bundle_self_hash(j) && text == j.dump(2) + "\n",
                  kManifestFile << ": changed after export (its content does not match its " << kSelfHashKey << ")");
    RAGRUSS_CHECK(j.contains("files") && j["files"].is_object(), kManifestFile << ": files: expected an object");
    for (const auto& [rel, meta] : j["files"].items()) {
      // Only names inside the bundle: relative, without "..", as export writes them.
      const fs::path name(rel);
      bool inside = !rel.empty() && name.is_relative() && !name.has_root_name();
      for (const auto& part : name) inside = inside && part != "..";
      RAGRUSS_CHECK(inside, kManifestFile << ": files: \"" << rel << "\" is not a file inside the bundle");
      const fs::path p = dir / rel;
      RAGRUSS_CHECK(fs::is_regular_file(p), rel << ": missing (listed in " << kManifestFile << ")");
      RAGRUSS_CHECK(meta.is_object() && meta.contains("size") && meta["size"].is_number_integer() &&
                        meta.contains("sha256") && meta["sha256"].is_string(),
                    kManifestFile << ": files." << rel << ": expected {size: integer, sha256: string}");
      RAGRUSS_CHECK(static_cast<std::int64_t>(fs::file_size(p)) == meta["size"].get<std::int64_t>(),
                    rel << ": " << fs::file_size(p) << " bytes, the manifest says " << meta["size"].get<std::int64_t>()
                        << " (changed after export)");
      RAGRUSS_CHECK(sha256_file(p) == meta["sha256"].get<std::string>(),
                    rel << ": SHA-256 differs from the manifest's (changed after export)");
    }
    for (const auto& e : fs::recursive_directory_iterator(dir)) {
      if (!e.is_regular_file()) continue;
      const std::string rel = fs::relative(e.path(), dir).generic_string();
      RAGRUSS_CHECK(rel == kManifestFile || j["files"].contains(rel),
                    rel << ": not listed in " << kManifestFile << " (added after export)");
    }
    RAGRUSS_CHECK(j.contains("llm") && j["llm"].is_object() && j["llm"].contains("packaging") &&
                      j["llm"]["packaging"].is_string(),
                  kManifestFile << ": llm: expected {packaging}");
    const std::string packaging = j["llm"]["packaging"].get<std::string>();
    RAGRUSS_CHECK(packaging == "merged" || packaging == "adapter",
                  kManifestFile << ": llm.packaging \"" << packaging << "\": expected merged or adapter");
    if (packaging == "adapter") verify_base_llm(j["llm"]);
    return j;
  });
}

}  // namespace ragruss::bundle
