#pragma once
// Seeded random streams. A stream is derived from (seed, key...) by hashing, so item i (a subject, a
// scan, a worker shard) draws the same numbers whatever the thread count or the order of work.
// The generator is xoshiro256**; distributions are implemented here (not <random>'s), so results
// are identical across standard libraries.
#include <cstdint>
#include <initializer_list>

namespace ragruss {

class Rng {
 public:
  // A stream for `seed` and a path of keys, e.g. Rng(seed, {subject_index, scan_index}).
  explicit Rng(std::uint64_t seed, std::initializer_list<std::uint64_t> keys = {});

  std::uint64_t next_u64();
  // Uniform in [0, 1).
  double uniform();
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  // Uniform integer in [0, n); n > 0.
  std::uint64_t uniform_int(std::uint64_t n);
  // Standard normal (polar Box-Muller, cached pair).
  double normal();
  double normal(double mean, double sd) { return mean + sd * normal(); }
  // Normal clipped to mean +- k sd (resampled; clamps after 64 tries).
  double normal_clipped(double mean, double sd, double k = 2.0);
  bool bernoulli(double p) { return uniform() < p; }
  // A child stream: deterministic function of this stream's seed path and `key`, independent of
  // how many numbers this stream has drawn.
  Rng child(std::uint64_t key) const;

 private:
  Rng() = default;
  std::uint64_t s_[4] = {0, 0, 0, 0};
  std::uint64_t path_hash_ = 0;
  bool have_spare_ = false;
  double spare_ = 0.0;
};

// SplitMix64 finaliser: a good 64-bit mix, used to derive stream seeds.
std::uint64_t mix64(std::uint64_t x);

}  // namespace ragruss
