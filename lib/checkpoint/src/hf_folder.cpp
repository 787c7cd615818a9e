// Hugging Face model folders: config.json plus one weights file or a sharded index.
#include <torch/torch.h>

#include <algorithm>
#include <set>

#include "ragruss/checkpoint/checkpoint.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"

namespace fs = std::filesystem;

namespace ragruss::checkpoint {

namespace {

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

nlohmann::json read_json(const fs::path& path) {
  const std::string text = read_text_file(path);
  try {
    return nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception& e) {
    RAGRUSS_FAIL(path.string() << ": invalid JSON: " << e.what());
  }
}

// Shards named by an index's weight_map, in first-seen file-name order; each must exist.
std::vector<fs::path> index_shards(const fs::path& index_path, std::map<std::string, std::string>& weight_map) {
  const nlohmann::json index = read_json(index_path);
  RAGRUSS_CHECK(index.is_object() && index.contains("weight_map") && index["weight_map"].is_object(),
                index_path.string() << ": weight_map: missing or not an object");
  std::set<std::string> names;
  for (const auto& [key, shard] : index["weight_map"].items()) {
    RAGRUSS_CHECK(shard.is_string(), index_path.string() << ": weight_map." << key << ": expected a file name");
    const std::string file = shard.get<std::string>();
    RAGRUSS_CHECK(!file.empty() && fs::path(file).filename().string() == file,
                  index_path.string() << ": weight_map." << key << ": '" << file << "' is not a plain file name");
    weight_map[key] = file;
    names.insert(file);
  }
  RAGRUSS_CHECK(!names.empty(), index_path.string() << ": weight_map is empty");
  std::vector<fs::path> shards;
  for (const std::string& name : names) {
    const fs::path p = index_path.parent_path() / name;
    RAGRUSS_CHECK(fs::is_regular_file(p), index_path.string() << ": names shard '" << name << "', which is missing");
    shards.push_back(p);
  }
  return shards;
}

}  // namespace

HfFolder open_hf_folder(const fs::path& dir) {
  RAGRUSS_CHECK_FOUND(fs::is_directory(dir), dir.string() << ": not a model folder (no such directory)");
  HfFolder f;
  f.dir = dir;
  const fs::path config = dir / "config.json";
  RAGRUSS_CHECK(fs::is_regular_file(config), dir.string() << ": no config.json in the model folder");
  f.config = read_json(config);
  RAGRUSS_CHECK(f.config.is_object(), config.string() << ": expected a JSON object");

  if (fs::is_regular_file(dir / "model.safetensors")) {
    f.weight_files = {dir / "model.safetensors"};
    f.safetensors = true;
  } else if (fs::is_regular_file(dir / "model.safetensors.index.json")) {
    f.weight_files = index_shards(dir / "model.safetensors.index.json", f.weight_map);
    f.safetensors = true;
  } else if (fs::is_regular_file(dir / "pytorch_model.bin")) {
    f.weight_files = {dir / "pytorch_model.bin"};
  } else if (fs::is_regular_file(dir / "pytorch_model.bin.index.json")) {
    f.weight_files = index_shards(dir / "pytorch_model.bin.index.json", f.weight_map);
  } else {
    RAGRUSS_FAIL(dir.string() << ": no weights (expected model.safetensors, model.safetensors.index.json, "
                                 "pytorch_model.bin or pytorch_model.bin.index.json)");
  }
  return f;
}

TensorMap read_weights_file(const fs::path& path) {
  const std::string name = path.filename().string();
  if (ends_with(name, ".safetensors")) return read_safetensors(path).tensors;
  return read_torch_zip(path);
}

TensorMap load_hf_weights(const HfFolder& folder, const HfLoadOptions& options) {
  return with_context("loading weights from " + folder.dir.string(), [&] {
    RAGRUSS_CHECK(!folder.weight_files.empty(), "no weight files");
    if (options.dtype) {
      RAGRUSS_CHECK(at::isFloatingType(*options.dtype),
                    "HfLoadOptions.dtype must be a floating dtype, got " << c10::toString(*options.dtype));
    }
    TensorMap out;
    std::map<std::string, std::string> origin;  // original key -> shard it came from
    std::size_t prefix_matches = 0;
    for (const fs::path& file : folder.weight_files) {
      TensorMap part = read_weights_file(file);
      const std::string shard = file.filename().string();
      for (auto& [key, tensor] : part) {
        const auto [it, inserted] = origin.emplace(key, shard);
        RAGRUSS_CHECK(inserted, "tensor '" << key << "' appears in two shards: " << it->second << " and " << shard);
        if (!folder.weight_map.empty()) {
          const auto w = folder.weight_map.find(key);
          RAGRUSS_CHECK(w != folder.weight_map.end(),
                        shard << ": tensor '" << key << "' is not in the index's weight_map");
          RAGRUSS_CHECK(w->second == shard,
                        "tensor '" << key << "' is in " << shard << " but the index names " << w->second);
        }
        if (!options.prefix.empty() && key.compare(0, options.prefix.size(), options.prefix) != 0) continue;
        ++prefix_matches;
        bool skip = false;
        for (const std::string& suffix : options.skip_suffixes)
          skip = skip || (!suffix.empty() && ends_with(key, suffix));
        if (skip) continue;
        std::string name = key.substr(options.prefix.size());
        RAGRUSS_CHECK(!name.empty(), "tensor '" << key << "' is named exactly the prefix '" << options.prefix << "'");
        if (options.dtype && at::isFloatingType(tensor.scalar_type()) && tensor.scalar_type() != *options.dtype)
          tensor = tensor.to(*options.dtype);
        out.emplace(std::move(name), std::move(tensor));
      }
    }
    for (const auto& [key, shard] : folder.weight_map)
      RAGRUSS_CHECK(origin.count(key),
                    "the index maps tensor '" << key << "' to " << shard << ", which does not hold it");
    RAGRUSS_CHECK(options.prefix.empty() || prefix_matches > 0,
                  "no tensor name starts with the prefix '" << options.prefix << "'");
    return out;
  });
}

}  // namespace ragruss::checkpoint
