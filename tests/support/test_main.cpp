#include <gtest/gtest.h>

#include "ragruss/core/progress.h"

int main(int argc, char** argv) {
  ::testing::InitGoogleTest(&argc, argv);
  ragruss::Progress::set_enabled(false);
  return RUN_ALL_TESTS();
}
