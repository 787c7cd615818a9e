#include "fixture.h"

#include <memory>

#include "ragruss/core/parallel.h"
#include "ragruss/phantom/phantom.h"
#include "support/test_support.h"

namespace ragruss::eval::test {

const workflow::Workflow& carotid() {
  static const workflow::Workflow wf = workflow::Workflow::load_default();
  return wf;
}

const std::filesystem::path& subjects_dir() {
  static const ragruss::test::TempDir dir;
  static const std::filesystem::path path = [] {
    const std::filesystem::path root = dir / "subjects";
    const phantom::PhantomOptions options = phantom::load_options("fast");
    parallel_for(kSubjects, 0, [&](std::size_t i, int) {
      const phantom::GeneratedSubject s = phantom::generate_subject(options, 20240917, i);
      phantom::write_subject(root / s.id, s, options);
    });
    return root;
  }();
  return path;
}

const volume::Subject& subject(int i) {
  static const std::vector<volume::Subject> subjects = [] {
    std::vector<volume::Subject> s;
    for (const auto& d : volume::list_subjects(subjects_dir())) s.push_back(volume::load_subject(d, carotid()));
    return s;
  }();
  return subjects.at(static_cast<std::size_t>(i));
}

}  // namespace ragruss::eval::test
