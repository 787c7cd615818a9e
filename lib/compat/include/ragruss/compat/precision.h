#pragma once
// Matrix-product precision, shared by the vision encoder and the LLaMA (no torch here):
//   fp32           everything fp32;
//   bf16_native    bf16 weights and matmul operands through libtorch's bf16 kernels (oneDNN: fast
//                  with AVX512/AMX; accelerators);
//   bf16_emulated  the same bf16 roundings on fp32 tensors, products accumulated by the fp32 GEMM,
//                  for CPUs where libtorch's bf16 GEMM is a slow scalar loop.
// Which activations each model rounds is in its header (vision/clip_vision.h, llm/llama.h).
#include <string>

#include "ragruss/core/error.h"

namespace ragruss::compat {

enum class Precision { fp32, bf16_native, bf16_emulated };

// "fp32", "bf16 (native)", "bf16 (emulated: bf16 operands, fp32 products)".
inline std::string precision_name(Precision precision) {
  switch (precision) {
    case Precision::fp32:
      return "fp32";
    case Precision::bf16_native:
      return "bf16 (native)";
    case Precision::bf16_emulated:
      return "bf16 (emulated: bf16 operands, fp32 products)";
  }
  return "?";
}

// The options' precision ("fp32" | "bf16") and bf16_matmul ("auto" | "native" | "emulated"; auto is
// native where `fast_bf16`); a bad string throws Error("<what>: precision ..." / "<what>: bf16_matmul ...").
inline Precision resolve_precision(const std::string& precision, const std::string& bf16_matmul, bool fast_bf16,
                                   const std::string& what) {
  RAGRUSS_CHECK(precision == "fp32" || precision == "bf16",
                what << ": precision \"" << precision << "\" is not one of: fp32, bf16");
  RAGRUSS_CHECK(bf16_matmul == "auto" || bf16_matmul == "native" || bf16_matmul == "emulated",
                what << ": bf16_matmul \"" << bf16_matmul << "\" is not one of: auto, native, emulated");
  if (precision == "fp32") return Precision::fp32;
  if (bf16_matmul == "native") return Precision::bf16_native;
  if (bf16_matmul == "emulated") return Precision::bf16_emulated;
  return fast_bf16 ? Precision::bf16_native : Precision::bf16_emulated;
}

}  // namespace ragruss::compat
