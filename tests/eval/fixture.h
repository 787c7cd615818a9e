#pragma once
// Fast-preset phantom subjects written once per test binary into a subjects folder.
#include <filesystem>
#include <vector>

#include "ragruss/volume/subject.h"
#include "ragruss/workflow/workflow.h"

namespace ragruss::eval::test {

inline constexpr int kSubjects = 2;

const workflow::Workflow& carotid();
// <tmp>/subjects/vol_000, vol_001 (ragruss phantom --preset fast --seed 20240917 layout).
const std::filesystem::path& subjects_dir();
// Subject i loaded from subjects_dir().
const volume::Subject& subject(int i);

}  // namespace ragruss::eval::test
