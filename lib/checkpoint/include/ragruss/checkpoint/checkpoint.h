#pragma once
// Checkpoint formats: safetensors (read memory-mapped, write), PyTorch zip files as torch.save writes
// them (restricted unpickler: tensor rebuilds and containers only), and Hugging Face model folders.
// Tensors are CPU tensors; names are the file's keys.
#include <ATen/core/Tensor.h>

#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

namespace torch::nn {
class Module;
}

namespace ragruss::checkpoint {

using TensorMap = std::map<std::string, at::Tensor>;

// ---- safetensors ----------------------------------------------------------------------------
struct SafetensorsFile {
  TensorMap tensors;                            // views of the mapped file where dtype allows
  std::map<std::string, std::string> metadata;  // "__metadata__"
};
// Validates as the reference reader does; every violation throws ragruss::Error naming the file.
SafetensorsFile read_safetensors(const std::filesystem::path& path);
// The same from a whole file's bytes held in memory (tensors view the buffer); `what` names it in errors.
SafetensorsFile read_safetensors_bytes(std::string bytes, const std::string& what);
// Tensors are written contiguous, in key order; atomic.
void write_safetensors(const std::filesystem::path& path, const TensorMap& tensors,
                       const std::map<std::string, std::string>& metadata = {});

// ---- PyTorch zip (torch.save) ------------------------------------------------------------------
// A state dict (dict or OrderedDict of tensors; nested dicts flattened with '.'). Anything other than
// tensor rebuilds and container globals is rejected with a clear error; legacy non-zip files too.
TensorMap read_torch_zip(const std::filesystem::path& path);

// ---- Hugging Face folders ----------------------------------------------------------------------
struct HfLoadOptions {
  std::string prefix;                      // keep only keys starting with it, prefix removed ("vision_model.")
  std::vector<std::string> skip_suffixes;  // dropped keys, e.g. "position_ids", "rotary_emb.inv_freq"
  std::optional<at::ScalarType> dtype;     // convert floating tensors to this dtype
};
struct HfFolder {
  std::filesystem::path dir;
  nlohmann::json config;                            // config.json
  std::vector<std::filesystem::path> weight_files;  // resolved: safetensors preferred over .bin
  bool safetensors = false;
  std::map<std::string, std::string> weight_map;  // tensor -> shard file name, from the index (empty: one file)
};
// Finds config.json and the weights (model.safetensors, model.safetensors.index.json,
// pytorch_model.bin, pytorch_model.bin.index.json, in that order of preference).
HfFolder open_hf_folder(const std::filesystem::path& dir);
// Every shard's tensors, selected, renamed and converted by `options`. Throws when a tensor is in two
// shards, when a shard disagrees with the index, or when a prefix matches nothing.
TensorMap load_hf_weights(const HfFolder& folder, const HfLoadOptions& options = {});
// One weights file by its extension: `.safetensors` through read_safetensors, anything else as torch.save zip.
TensorMap read_weights_file(const std::filesystem::path& path);

// ---- loading into modules ----------------------------------------------------------------------
struct LoadReport {
  std::vector<std::string> missing;     // module parameters/buffers with no tensor
  std::vector<std::string> unexpected;  // tensors with no parameter
  std::vector<std::string> mismatched;  // "name: file (a, b) vs module (c, d)"
  bool ok() const { return missing.empty() && unexpected.empty() && mismatched.empty(); }
  std::string describe(std::size_t max_names = 8) const;
};
// Copies tensors into the module's named parameters and buffers (names as Module::named_parameters
// gives them). Strict: throws ragruss::Error with the report unless every name matches with equal
// shapes. `ignore_missing` lists module names allowed to stay as initialised.
LoadReport load_into(torch::nn::Module& module, const TensorMap& tensors, bool strict = true,
                     const std::vector<std::string>& ignore_missing = {});

// Module state as a TensorMap (parameters then buffers), for writing.
TensorMap state_of(const torch::nn::Module& module);

}  // namespace ragruss::checkpoint
