#pragma once
// dtype names shared by the checkpoint readers and writers (one table per format).
#include <c10/core/ScalarType.h>

#include <string>

namespace ragruss::checkpoint::detail {

// safetensors dtype string <-> torch dtype. Unsupported names throw Error naming the tensor.
at::ScalarType dtype_from_safetensors(const std::string& name, const std::string& tensor);
std::string dtype_to_safetensors(at::ScalarType dtype, const std::string& tensor);

}  // namespace ragruss::checkpoint::detail
