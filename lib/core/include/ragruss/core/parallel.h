#pragma once
// parallel_for over independent items on a small pool of std::threads. Items are handed out
// dynamically; results must not depend on which thread ran an item (derive randomness from the item
// index with ragruss::Rng). The first exception thrown by any item is rethrown after all threads stop.
#include <cstddef>
#include <functional>

namespace ragruss {

// threads <= 0 means all hardware threads. fn(item, worker) with worker in [0, threads).
void parallel_for(std::size_t count, int threads, const std::function<void(std::size_t item, int worker)>& fn);

// Number of hardware threads (at least 1).
int hardware_threads();

}  // namespace ragruss
