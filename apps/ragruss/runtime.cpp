// Thread set-up at start-up: libtorch intra-op threads (1 by default on 2 cores otherwise), OpenMP,
// OpenCV; and a warning when libtorch resolved the slow reference BLAS.
#include <ATen/Parallel.h>
#include <omp.h>

#include <fstream>
#include <opencv2/core/utility.hpp>
#include <string>

#include "cli.h"
#include "ragruss/core/log.h"
#include "ragruss/core/parallel.h"

namespace ragruss::app {

namespace {
void warn_if_reference_blas() {
  std::ifstream maps("/proc/self/maps");
  for (std::string line; std::getline(maps, line);) {
    const auto pos = line.find('/');
    if (pos == std::string::npos) continue;
    const std::string path = line.substr(pos);
    if (path.find("libblas.so") != std::string::npos && path.find("/blas/") != std::string::npos) {
      RAGRUSS_LOG(warn,
                  "libtorch uses the reference BLAS (" << path << "), about 20x slower: install libopenblas0-openmp");
      return;
    }
  }
}
}  // namespace

int configure_threads(int requested) {
  const int n = requested > 0 ? requested : hardware_threads();
  at::set_num_threads(n);
  omp_set_num_threads(n);
  cv::setNumThreads(n);
  warn_if_reference_blas();
  return n;
}

}  // namespace ragruss::app
