#include "ragruss/h5/handle.h"

namespace ragruss::h5 {

namespace {

// HDF5 installs an atexit handler that closes every file still open. A file whose close failed (its
// last flush refused by a full disk) stays in HDF5's table, and closing it again at exit crashes
// libhdf5 1.10 (SIGSEGV in H5F__close_cb) after ragruss has printed its error. Every file ragruss
// opens is closed by its owner, so the handler has nothing to do: switch it off before HDF5 starts
// (the call must precede every other HDF5 call, hence a static initialiser; this file is linked
// wherever silence_errors is, which every HDF5 entry point of ragruss calls first).
[[maybe_unused]] const bool hdf5_atexit_off = [] { return H5dont_atexit() >= 0; }();

}  // namespace

void silence_errors() {
  thread_local bool silenced = false;
  if (!silenced) silenced = H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr) >= 0;
}

}  // namespace ragruss::h5
