#pragma once
// The restricted unpickler behind read_torch_zip, exposed for tests and for other containers of the
// same pickle (a bare data.pkl plus storage records). It understands the opcodes torch.save emits
// (protocols 2 to 4) and accepts only these globals: collections.OrderedDict,
// torch._utils._rebuild_tensor / _rebuild_tensor_v2 / _rebuild_parameter / _rebuild_parameter_with_state,
// torch.jit._pickle.restore_type_tag (an identity on its value; torch::pickle_save emits it) and the typed storages
// torch.{Float,Half,BFloat16,Double,Long,Int,Short,Char,Byte,Bool}Storage. Anything else throws ragruss::Error naming
// the global. No Python object is ever constructed.
#include <ATen/core/Tensor.h>

#include <cstdint>
#include <functional>
#include <string>
#include <string_view>

#include "ragruss/checkpoint/checkpoint.h"

namespace ragruss::checkpoint {

// Bounds that keep malformed or hostile pickles from exhausting memory.
struct UnpicklerLimits {
  std::size_t max_stack = 1 << 20;         // values on the stack at once
  std::size_t max_memo = 1 << 20;          // memo entries
  std::size_t max_values = 1 << 22;        // values created in total
  std::size_t max_nesting = 64;            // dict nesting when flattening keys
  std::size_t max_string_bytes = 1 << 28;  // one string
};

// Returns the bytes of storage record `key` (torch.save's "data/<key>") as a 1-D contiguous uint8
// CPU tensor; throws Error when there is no such record.
using StorageLoader = std::function<at::Tensor(const std::string& key)>;

// Unpickles a state dict: a dict or OrderedDict whose values are tensors or nested dicts (flattened
// with '.'); None/bool/int/float/str values are skipped (training counters such as "epoch").
// `what` names the source in error messages.
TensorMap unpickle_state_dict(std::string_view pickle, const StorageLoader& load_storage, const std::string& what,
                              const UnpicklerLimits& limits = {});

}  // namespace ragruss::checkpoint
