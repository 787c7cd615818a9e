#pragma once
// Shared by the fuzz targets (tests/fuzz/<name>_fuzz.cpp). Each target defines
// LLVMFuzzerTestOneInput; under RAGRUSS_FUZZ it links libFuzzer, in the normal build
// replay_main.cpp replays its corpus (tests/data/fuzz/<name>/) as a unit test.
//
// The rule every target enforces: a parser of outside data either accepts the bytes or throws
// ragruss::Error. Anything else escaping it (another exception type, a crash, a sanitizer report,
// a huge allocation) is a bug, reported by abort() so that libFuzzer and the replay both fail.
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <string>

#include "ragruss/core/error.h"

namespace ragruss::fuzz {

// A folder private to this process (on /dev/shm when there is one), removed at exit.
const std::filesystem::path& scratch_dir();

// Writes the input to scratch_dir()/name (replacing the previous input) and returns the path.
std::filesystem::path write_input(const std::uint8_t* data, std::size_t size, const std::string& name);

// Whether RAGRUSS_FUZZ_VERBOSE is set: the replay then prints each input's outcome.
bool verbose();

// Runs parse(); ragruss::Error is a clean rejection, any other exception aborts with its message.
template <class F>
void expect_clean(F&& parse) {
  try {
    parse();
    if (verbose()) std::fprintf(stderr, "  accepted\n");
  } catch (const ragruss::Error& e) {
    if (verbose()) std::fprintf(stderr, "  rejected: %s\n", e.what());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fuzz: a parser let a non-ragruss exception escape: %s\n", e.what());
    std::abort();
  } catch (...) {
    std::fprintf(stderr, "fuzz: a parser let an unknown exception escape\n");
    std::abort();
  }
}

}  // namespace ragruss::fuzz
