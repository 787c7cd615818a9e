#include "ragruss/vision/vision_config.h"

#include <nlohmann/json.hpp>

#include "ragruss/core/error.h"
#include "ragruss/core/json_fields.h"

namespace ragruss::vision {

std::vector<std::string> VisionConfig::supported_activations() {
  return {"quick_gelu", "gelu", "gelu_new", "gelu_pytorch_tanh", "relu"};
}

void VisionConfig::validate() const {
  RAGRUSS_CHECK(hidden_size > 0 && intermediate_size > 0 && num_hidden_layers > 0 && num_attention_heads > 0 &&
                    image_size > 0 && patch_size > 0 && num_channels > 0,
                "hidden_size, intermediate_size, num_hidden_layers, num_attention_heads, image_size, patch_size and "
                "num_channels must be positive");
  RAGRUSS_CHECK(hidden_size % num_attention_heads == 0,
                "hidden_size " << hidden_size << " is not divisible by num_attention_heads " << num_attention_heads);
  RAGRUSS_CHECK(patch_size <= image_size, "patch_size " << patch_size << " is larger than image_size " << image_size);
  RAGRUSS_CHECK(layer_norm_eps > 0, "layer_norm_eps must be > 0, got " << layer_norm_eps);
  bool known = false;
  std::string list;
  for (const auto& a : supported_activations()) {
    known = known || a == hidden_act;
    list += (list.empty() ? "" : ", ") + a;
  }
  RAGRUSS_CHECK(known, "hidden_act \"" << hidden_act << "\" is not supported (supported: " << list << ")");
}

namespace {

// "<where>.<key>: expected ..." as the vision configs name their fields.
template <class T>
void read_field(const nlohmann::json& j, const char* key, T& out, const std::string& where) {
  json_fields::read(j, key, out, where + ".");
}

void read_doubles(const nlohmann::json& j, const char* key, std::vector<double>& out, const std::string& where) {
  if (!j.contains(key) || j[key].is_null()) return;
  const auto& v = j[key];
  if (v.is_number()) {  // transformers accepts a scalar mean/std for every channel
    out.assign(out.size(), v.get<double>());
    return;
  }
  RAGRUSS_CHECK(v.is_array(), where << "." << key << ": expected a list of numbers, got " << v.dump());
  std::vector<double> values;
  for (const auto& x : v) {
    RAGRUSS_CHECK(x.is_number(), where << "." << key << ": expected a list of numbers, got " << v.dump());
    values.push_back(x.get<double>());
  }
  out = values;
}

}  // namespace

VisionConfig vision_config_from_json(const nlohmann::json& config_json, const std::string& origin) {
  RAGRUSS_CHECK(config_json.is_object(), origin << ": expected a JSON object");
  const nlohmann::json* section = &config_json;
  std::string where = origin;
  if (config_json.contains("vision_config")) {
    section = &config_json["vision_config"];
    where = origin + ": vision_config";
    RAGRUSS_CHECK(section->is_object(), where << ": expected an object, got " << section->dump());
  } else {
    RAGRUSS_CHECK(config_json.contains("hidden_size"),
                  origin << ": no vision tower config: expected a \"vision_config\" section (CLIPModel) or "
                            "\"hidden_size\" at the top level (CLIPVisionModel)");
    where = origin + ": (top level)";
  }
  std::string model_type;
  read_field(*section, "model_type", model_type, where);
  RAGRUSS_CHECK(model_type.empty() || model_type == "clip" || model_type == "clip_vision_model",
                where << ".model_type: \"" << model_type << "\" is not a CLIP vision model");
  VisionConfig c;
  json_fields::read_fields(*section, c, where + ".");  // "<where>.<key>: expected ..."
  with_context(where, [&] { c.validate(); });
  return c;
}

VisionConfig load_vision_config_yaml(const std::filesystem::path& path) {
  const config::Document doc = config::load_file(path);
  VisionConfig c;
  config::read(doc, c);
  return c;
}

std::vector<int> EncoderOptions::shift_offsets_px() const {
  std::vector<int> offsets;
  // Centred grid: (i - (grid - 1) / 2) x step, rounded toward zero for an even grid's half steps.
  for (int i = 0; i < shift_grid; ++i) offsets.push_back(((2 * i - (shift_grid - 1)) * shift_step_px) / 2);
  return offsets;
}

PreprocessConfig PreprocessConfig::for_image_size(int image_size) {
  PreprocessConfig p;
  p.shortest_edge = image_size;
  p.crop_height = p.crop_width = image_size;
  return p;
}

namespace {

// `size` / `crop_size`: an int, {"shortest_edge": n}, or {"height": h, "width": w}.
void read_size(const nlohmann::json& j, const char* key, int& shortest, int& height, int& width, bool allow_shortest,
               const std::string& where) {
  if (!j.contains(key) || j[key].is_null()) return;
  const auto& v = j[key];
  const std::string path = where + "." + key;
  if (v.is_number_integer()) {
    if (allow_shortest) {
      shortest = v.get<int>();
      height = width = 0;
    } else {
      height = width = v.get<int>();
    }
  } else if (v.is_object() && v.contains("shortest_edge")) {
    RAGRUSS_CHECK(allow_shortest, path << ": shortest_edge is not valid here");
    RAGRUSS_CHECK(v["shortest_edge"].is_number_integer(), path << ".shortest_edge: expected an integer");
    shortest = v["shortest_edge"].get<int>();
    height = width = 0;
  } else if (v.is_object() && v.contains("height") && v.contains("width")) {
    RAGRUSS_CHECK(v["height"].is_number_integer() && v["width"].is_number_integer(),
                  path << ": height and width must be integers, got " << v.dump());
    height = v["height"].get<int>();
    width = v["width"].get<int>();
  } else {
    RAGRUSS_FAIL(path << ": expected an integer, {\"shortest_edge\": n} or {\"height\": h, \"width\": w}, got "
                      << v.dump());
  }
}

}  // namespace

PreprocessConfig preprocess_config_from_json(const nlohmann::json& json, const std::string& origin,
                                             const PreprocessConfig& defaults) {
  RAGRUSS_CHECK(json.is_object(), origin << ": expected a JSON object");
  PreprocessConfig p = defaults;
  read_field(json, "do_resize", p.do_resize, origin);
  read_size(json, "size", p.shortest_edge, p.resize_height, p.resize_width, true, origin);
  int unused = 0;
  read_size(json, "crop_size", unused, p.crop_height, p.crop_width, false, origin);
  read_field(json, "resample", p.resample, origin);
  read_field(json, "do_center_crop", p.do_center_crop, origin);
  read_field(json, "do_rescale", p.do_rescale, origin);
  read_field(json, "rescale_factor", p.rescale_factor, origin);
  read_field(json, "do_normalize", p.do_normalize, origin);
  read_doubles(json, "image_mean", p.image_mean, origin);
  read_doubles(json, "image_std", p.image_std, origin);
  RAGRUSS_CHECK(p.resample == 2 || p.resample == 3,
                origin << ".resample: PIL filter " << p.resample << " is not supported (2 = bilinear, 3 = bicubic)");
  RAGRUSS_CHECK(!p.do_resize || p.shortest_edge > 0 || (p.resize_height > 0 && p.resize_width > 0),
                origin << ".size: must be positive");
  RAGRUSS_CHECK(!p.do_center_crop || (p.crop_height > 0 && p.crop_width > 0), origin << ".crop_size: must be positive");
  for (double s : p.image_std) RAGRUSS_CHECK(s > 0, origin << ".image_std: values must be > 0");
  return p;
}

}  // namespace ragruss::vision
