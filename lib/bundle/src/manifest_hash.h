#pragma once
// bundle.json's hash of itself, shared by export (which writes it) and verify_bundle (which checks it).
#include <nlohmann/json.hpp>
#include <string>

namespace ragruss::bundle::detail {

// bundle.json's key for its own hash: SHA-256 of its canonical text (nlohmann::json's sorted keys,
// dump(2), a final newline) without this key. With the check that the file is that canonical text,
// any changed byte of bundle.json is detected, not only those of the files it lists.
inline constexpr const char* kSelfHashKey = "bundle_sha256";

std::string bundle_self_hash(nlohmann::json manifest);

}  // namespace ragruss::bundle::detail
