#pragma once
// Helpers for the checkpoint tests: expected-error checks, hand-made safetensors files, Python calls.
#include <gtest/gtest.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>

#include "ragruss/core/error.h"
#include "support/test_support.h"

namespace ragruss::checkpoint::testing {

using ragruss::test::error_of;

// A safetensors file from raw parts: 8-byte LE `header_len` (default: header.size()), header, buffer.
inline void write_raw_safetensors(const std::filesystem::path& path, const std::string& header,
                                  const std::string& buffer, std::uint64_t header_len = UINT64_MAX) {
  if (header_len == UINT64_MAX) header_len = header.size();
  std::ofstream os(path, std::ios::binary | std::ios::trunc);
  for (int i = 0; i < 8; ++i) os.put(static_cast<char>((header_len >> (8 * i)) & 0xFF));
  os << header << buffer;
}

inline std::string read_bytes(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

// Runs /usr/bin/python3 on a script file written into `dir`; returns the command result.
inline ragruss::test::CommandResult run_python(const ragruss::test::TempDir& dir, const std::string& script,
                                               const std::string& args = "") {
  const auto path = dir / "script.py";
  ragruss::test::write_text(path, script);
  return ragruss::test::run_shell("/usr/bin/python3 '" + path.string() + "' " + args);
}

}  // namespace ragruss::checkpoint::testing
