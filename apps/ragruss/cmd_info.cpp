// `ragruss info`: what this build is and what it will use (threads, BLAS, libtorch).
#include <ATen/Parallel.h>
#include <ATen/Version.h>

#include <iostream>

#include "cli.h"
#include "ragruss/core/resources.h"
#include "ragruss/core/version.h"

namespace {

void setup(ragruss::app::Command& cmd) {
  cmd.reads_options = false;  // every input is a flag
  cmd.run = [] {
    std::cout << "ragruss " << ragruss::version_string() << " (git " << ragruss::git_hash() << ")\n"
              << "torch intra-op threads: " << at::get_num_threads() << "\n"
              << "workflow: " << ragruss::find_resource("configs/workflow/carotid.yaml").string() << "\n"
              << at::show_config();
  };
}

const ragruss::app::Registration reg{"info", "show version, thread settings, libtorch build and shipped files", setup,
                                     1000};

}  // namespace
