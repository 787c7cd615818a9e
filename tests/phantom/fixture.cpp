#include "fixture.h"

#include "ragruss/core/parallel.h"

namespace ragruss::phantom::test {

const PhantomOptions& fast_options() {
  static const PhantomOptions o = load_options("fast");
  return o;
}

const std::vector<GeneratedSubject>& fast_subjects() {
  static const std::vector<GeneratedSubject> subjects = [] {
    std::vector<GeneratedSubject> s(kSubjects);
    GenerateOptions g;
    g.keep_envelope = true;
    parallel_for(kSubjects, 0, [&](std::size_t i, int) { s[i] = generate_subject(fast_options(), kSeed, i, g); });
    return s;
  }();
  return subjects;
}

}  // namespace ragruss::phantom::test
