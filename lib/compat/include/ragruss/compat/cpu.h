#pragma once
// CPU features that decide which libtorch kernels are fast. No torch here: vision and llm both ask.

namespace ragruss::compat {

// True when libtorch's bf16 matrix products are fast on this CPU. libtorch (1.13 and 2.x) sends bf16
// matmuls to oneDNN only when the CPU has AVX512-BW/VL/DQ (its mkldnn_bf16_device_check; AVX512-BF16
// and AMX make them faster still); otherwise they run a scalar loop, measured ~30x slower than the
// fp32 GEMM on an AVX2 CPU. Non-x86 CPUs answer false (the conservative choice: bf16 emulated).
inline bool cpu_has_fast_bf16() {
#if defined(__x86_64__) || defined(__i386__)
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512dq");
#else
  return false;
#endif
}

}  // namespace ragruss::compat
