#pragma once
// HDF5 C-library ids for the modules that call HDF5 directly (h5.cpp, volume's HDF5 volumes): one
// RAII handle that closes each id with its own H5*close, and the one place HDF5's error printing is
// switched off. This header includes <hdf5.h>; ragruss/h5/h5.h does not.
#include <hdf5.h>

namespace ragruss::h5 {

// Owns one HDF5 id (negative = none) and closes it with the matching function.
class Handle {
 public:
  using Closer = herr_t (*)(hid_t);
  Handle() = default;
  Handle(hid_t id, Closer closer) : id_(id), closer_(closer) {}
  ~Handle() { reset(); }
  Handle(Handle&& o) noexcept : id_(o.id_), closer_(o.closer_) { o.id_ = H5I_INVALID_HID; }
  Handle& operator=(Handle&& o) noexcept {
    if (this != &o) {
      reset();
      id_ = o.id_;
      closer_ = o.closer_;
      o.id_ = H5I_INVALID_HID;
    }
    return *this;
  }
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  hid_t get() const { return id_; }
  bool ok() const { return id_ >= 0; }
  void reset() {
    if (id_ >= 0 && closer_) closer_(id_);
    id_ = H5I_INVALID_HID;
  }

 private:
  hid_t id_ = H5I_INVALID_HID;
  Closer closer_ = nullptr;
};

// HDF5 prints its own error stacks by default; ragruss reports ragruss::Error messages instead.
// Debian's libhdf5 is the thread-safe build, whose printing switch is per thread: call this in each
// thread before it opens or creates a file (it is cheap after the first call in a thread).
void silence_errors();

}  // namespace ragruss::h5
