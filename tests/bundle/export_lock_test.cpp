// Two exports into one bundle folder: the second stops at once (the lock beside the folder), before it
// removes the first one's <out>.partial.
#include <gtest/gtest.h>
#include <unistd.h>

#include "ragruss/bundle/bundle.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "support/test_support.h"

namespace fs = std::filesystem;

namespace ragruss::bundle {
namespace {

TEST(ExportLock, SecondExportIntoTheSameFolderStopsAtOnce) {
  test::TempDir dir;
  ExportRequest r;
  for (fs::path* p : {&r.encoder_dir, &r.retriever_dir, &r.model_dir, &r.dataset_dir}) {
    *p = dir / ("in" + std::to_string(p - &r.encoder_dir));
    fs::create_directories(*p);
  }
  r.features_file = dir / "features.h5";
  test::write_text(r.features_file, "");
  r.out_dir = dir / "bundle";
  test::write_text(dir / "bundle.partial" / "first.bin", "the first export's work");
  {
    const OutputLock first(dir / "bundle.lock", "bundle folder " + r.out_dir.string());
    try {
      run_export(r);
      ADD_FAILURE() << "the second export was not refused";
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), ErrorKind::environment);
      EXPECT_NE(std::string(e.what()).find("bundle folder " + r.out_dir.string() +
                                           ": in use by another ragruss process (PID " + std::to_string(::getpid())),
                std::string::npos)
          << e.what();
    }
    EXPECT_TRUE(fs::exists(dir / "bundle.partial" / "first.bin")) << "the refused export removed the first one's work";
  }
  // Unlocked, the same (bad) request gets past the lock to its first real check.
  const std::string e = test::error_of([&] { run_export(r); });
  EXPECT_EQ(e.find("in use by"), std::string::npos) << e;
  EXPECT_FALSE(fs::exists(dir / "bundle.lock"));
}

}  // namespace
}  // namespace ragruss::bundle
