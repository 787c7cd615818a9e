#pragma once
namespace ragruss {
const char* version_string();  // "0.1.0"
const char* git_hash();        // `git describe --always --dirty` at build time, or "unknown"
}  // namespace ragruss
