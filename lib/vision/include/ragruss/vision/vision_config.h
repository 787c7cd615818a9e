#pragma once
// Options of the CLIP vision tower: the architecture (Hugging Face `CLIPVisionConfig` names, read from
// a config.json or a YAML file), the image preprocessing (`CLIPImageProcessor`'s
// preprocessor_config.json) and how inference runs (precision, layer, batch size).
#include <filesystem>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "ragruss/core/config.h"

namespace ragruss::vision {

// Architecture. Defaults are Hugging Face's CLIPVisionConfig defaults (ViT-B/32, as PubMedCLIP), so a
// config.json that omits a key means what it means to transformers.
struct VisionConfig {
  int hidden_size = 768;                  // token width D, > 0, divisible by num_attention_heads
  int intermediate_size = 3072;           // MLP width, > 0
  int num_hidden_layers = 12;             // encoder layers, >= 1
  int num_attention_heads = 12;           // heads, >= 1
  int image_size = 224;                   // input side, px, >= patch_size
  int patch_size = 32;                    // patch side, px, >= 1
  int num_channels = 3;                   // input channels (grayscale is replicated to 3)
  std::string hidden_act = "quick_gelu";  // quick_gelu | gelu | gelu_new | gelu_pytorch_tanh | relu
  double layer_norm_eps = 1e-5;           // LayerNorm epsilon, > 0

  int grid() const { return image_size / patch_size; }  // patches per side (floor, as the conv does)
  int num_patches() const { return grid() * grid(); }
  int num_tokens() const { return num_patches() + 1; }  // CLS + patches

  template <class V>
  void fields(V& v) {
    v("hidden_size", hidden_size, config::at_least(1));
    v("intermediate_size", intermediate_size, config::at_least(1));
    v("num_hidden_layers", num_hidden_layers, config::at_least(1));
    v("num_attention_heads", num_attention_heads, config::at_least(1));
    v("image_size", image_size, config::at_least(1));
    v("patch_size", patch_size, config::at_least(1));
    v("num_channels", num_channels, config::at_least(1));
    v("hidden_act", hidden_act, config::one_of(supported_activations()));
    v("layer_norm_eps", layer_norm_eps, config::positive());
  }
  // Cross-field checks; throws ragruss::Error.
  void validate() const;
  static std::vector<std::string> supported_activations();
};

// Reads the vision tower's config from a parsed config.json: its `vision_config` section (a full
// CLIPModel) or the top level (CLIPVisionModel). Known keys are type-checked; other keys (dropout,
// projection_dim, ...) are ignored as transformers does. `origin` names the file in errors.
VisionConfig vision_config_from_json(const nlohmann::json& config_json, const std::string& origin);
// A YAML file whose top level holds VisionConfig's keys (configs/models/tiny.yaml). Strict.
VisionConfig load_vision_config_yaml(const std::filesystem::path& path);

// CLIPImageProcessor settings for our inputs. Defaults are CLIPImageProcessor's.
struct PreprocessConfig {
  bool do_resize = true;
  int shortest_edge = 224;  // resize target of the shorter side, px (when resize_height == 0)
  int resize_height = 0;    // > 0: resize to exactly resize_height x resize_width instead
  int resize_width = 0;
  int resample = 3;  // PIL filter id: 3 = bicubic (CLIP), 2 = bilinear
  bool do_center_crop = true;
  int crop_height = 224;  // px
  int crop_width = 224;   // px
  bool do_rescale = true;
  double rescale_factor = 1.0 / 255.0;
  bool do_normalize = true;
  std::vector<double> image_mean = {0.48145466, 0.4578275, 0.40821073};  // per channel, RGB
  std::vector<double> image_std = {0.26862954, 0.26130258, 0.27577711};  // per channel, RGB, > 0

  // Defaults for an image side (no preprocessor_config.json): resize and crop to `image_size`.
  static PreprocessConfig for_image_size(int image_size);
};
// Parses preprocessor_config.json; `size`/`crop_size` may be an int or {shortest_edge} /
// {height, width} as the transformers versions write them. Unknown keys are ignored.
PreprocessConfig preprocess_config_from_json(const nlohmann::json& json, const std::string& origin,
                                             const PreprocessConfig& defaults);

// How inference runs.
struct EncoderOptions {
  std::string precision = "fp32";  // fp32 | bf16 (weights and activations rounded to bf16)
  // bf16 matrix products: native (oneDNN bf16 kernels, fast only with AVX512/AMX), emulated (bf16
  // operands, fp32 products: the same numbers on CPUs whose libtorch bf16 GEMM is a slow scalar
  // loop), auto (native where the CPU has AVX512-BW/VL/DQ, as libtorch's own dispatch requires).
  std::string bf16_matmul = "auto";
  int layer = -2;       // hidden state index (HF hidden_states; negative from the end)
  int batch_size = 32;  // images per forward pass, >= 1
  // Test-time shift averaging: the hidden state is the mean over shift_grid x shift_grid views of
  // each image, shifted by offsets shift_step_px apart and centred on zero (grid 2, step 16: +-8 px
  // on both axes), uncovered pixels black. It averages out where the patch grid falls on the
  // anatomy (a patch-32 ViT sees a 1 mm wall differently 8 px apart). 1 = off: the image as is.
  int shift_grid = 1;
  int shift_step_px = 16;

  template <class V>
  void fields(V& v) {
    v("precision", precision, config::one_of({"fp32", "bf16"}));
    v("bf16_matmul", bf16_matmul, config::one_of({"auto", "native", "emulated"}));
    v("layer", layer);
    v("batch_size", batch_size, config::at_least(1));
    v("shift_grid", shift_grid, config::at_least(1));
    v("shift_step_px", shift_step_px, config::at_least(1));
  }
  // The shift offsets along one axis, px (one 0 when shift_grid is 1).
  std::vector<int> shift_offsets_px() const;
};

}  // namespace ragruss::vision
