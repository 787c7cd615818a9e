#pragma once
// Fast-preset subjects generated once per test binary (shared by the tests of this folder).
#include <cstdint>
#include <vector>

#include "ragruss/phantom/options.h"
#include "ragruss/phantom/phantom.h"

namespace ragruss::phantom::test {

inline constexpr std::uint64_t kSeed = 20240917;
inline constexpr int kSubjects = 6;

const PhantomOptions& fast_options();
// Subjects 0..kSubjects-1 of seed kSeed, with the linear envelope kept.
const std::vector<GeneratedSubject>& fast_subjects();

}  // namespace ragruss::phantom::test
