#include "ragruss/vision/encoder.h"

#include <c10/core/InferenceMode.h>

#include <algorithm>
#include <cstdlib>
#include <map>
#include <nlohmann/json.hpp>

#include "ragruss/checkpoint/checkpoint.h"
#include "ragruss/compat/cpu.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/vision/clip_vision.h"
#include "ragruss/vision/preprocess.h"

namespace fs = std::filesystem;

namespace ragruss::vision {

bool cpu_has_fast_bf16() { return compat::cpu_has_fast_bf16(); }

struct VisionEncoder::Impl {
  VisionConfig config;
  PreprocessConfig preprocess;
  EncoderOptions options;
  ClipVisionTransformer model{nullptr};
};

VisionEncoder::VisionEncoder(std::shared_ptr<Impl> impl) : impl_(std::move(impl)) {}

namespace {

Precision resolve_precision(const EncoderOptions& o) {
  RAGRUSS_CHECK(o.batch_size >= 1, "vision encoder: batch_size must be >= 1, got " << o.batch_size);
  RAGRUSS_CHECK(
      o.shift_grid >= 1 && o.shift_step_px >= 1,
      "vision encoder: shift_grid and shift_step_px must be >= 1, got " << o.shift_grid << " and " << o.shift_step_px);
  return compat::resolve_precision(o.precision, o.bf16_matmul, cpu_has_fast_bf16(), "vision encoder");
}

// x (n, C, H, W) moved by (dy, dx) px: out[.., y, x] = x[.., y - dy, x - dx], `fill` (1, C, 1, 1) where
// nothing moved in (as pretraining's augmentation shifts, with black).
at::Tensor shifted(const at::Tensor& x, int64_t dy, int64_t dx, const at::Tensor& fill) {
  if (dy == 0 && dx == 0) return x;
  const int64_t h = x.size(2), w = x.size(3);
  at::Tensor out = fill.expand_as(x).contiguous();
  const int64_t y0 = std::max<int64_t>(0, dy), y1 = h + std::min<int64_t>(0, dy);
  const int64_t x0 = std::max<int64_t>(0, dx), x1 = w + std::min<int64_t>(0, dx);
  out.narrow(2, y0, y1 - y0).narrow(3, x0, x1 - x0).copy_(x.narrow(2, y0 - dy, y1 - y0).narrow(3, x0 - dx, x1 - x0));
  return out;
}

// A black pixel after preprocessing, per channel: (1, C, 1, 1).
at::Tensor black_pixel(const PreprocessConfig& p, int64_t channels) {
  std::vector<float> v(static_cast<std::size_t>(channels), 0.0f);
  if (p.do_normalize)
    for (int64_t c = 0; c < channels; ++c) {
      const std::size_t k = std::min<std::size_t>(static_cast<std::size_t>(c), p.image_mean.size() - 1);
      v[c] = static_cast<float>(-p.image_mean[k] / p.image_std[k]);
    }
  return at::tensor(v, at::kFloat).view({1, channels, 1, 1});
}

}  // namespace

VisionEncoder VisionEncoder::load(const fs::path& dir, const EncoderOptions& options) {
  return with_context("loading vision encoder " + dir.string(), [&] {
    auto impl = std::make_shared<Impl>();
    impl->options = options;
    const Precision precision = resolve_precision(options);
    const checkpoint::HfFolder folder = checkpoint::open_hf_folder(dir);
    impl->config = vision_config_from_json(folder.config, (dir / "config.json").string());
    impl->preprocess = PreprocessConfig::for_image_size(impl->config.image_size);
    const fs::path pp = dir / "preprocessor_config.json";
    if (fs::exists(pp)) {
      nlohmann::json j;
      try {
        j = nlohmann::json::parse(read_text_file(pp));
      } catch (const nlohmann::json::exception& e) {
        RAGRUSS_FAIL(pp.string() << ": malformed JSON: " << e.what());
      }
      impl->preprocess = preprocess_config_from_json(j, pp.string(), impl->preprocess);
    }
    impl->model = ClipVisionTransformer(impl->config);
    checkpoint::HfLoadOptions lo;
    lo.prefix = "vision_model.";  // CLIPVisionModel and CLIPModel both keep the tower under it
    lo.skip_suffixes = {"position_ids"};
    lo.dtype = at::kFloat;
    const checkpoint::TensorMap tensors = checkpoint::load_hf_weights(folder, lo);
    RAGRUSS_CHECK(!tensors.empty(), "no tensors named vision_model.* in the weights (not a CLIP vision checkpoint?)");
    checkpoint::load_into(*impl->model, tensors);
    impl->model->eval();
    impl->model->set_precision(precision);
    return VisionEncoder(impl);
  });
}

VisionEncoder VisionEncoder::random(const VisionConfig& config, std::uint64_t seed, const EncoderOptions& options) {
  auto impl = std::make_shared<Impl>();
  impl->options = options;
  const Precision precision = resolve_precision(options);
  impl->config = config;
  impl->preprocess = PreprocessConfig::for_image_size(config.image_size);
  impl->model = ClipVisionTransformer(config);
  impl->model->init_random(seed);
  impl->model->eval();
  impl->model->set_precision(precision);
  return VisionEncoder(impl);
}

EncodedImages VisionEncoder::encode(const at::Tensor& pixels, int layer) const {
  const VisionConfig& c = impl_->config;
  RAGRUSS_CHECK(pixels.defined() && pixels.dim() == 4 && pixels.scalar_type() == at::kFloat,
                "vision encoder: expected (N, C, H, W) float32 pixels, got "
                    << (pixels.defined()
                            ? std::string(c10::toString(pixels.scalar_type())) + " of shape " + c10::str(pixels.sizes())
                            : std::string("nothing")));
  impl_->model->resolve_layer(layer);  // range check before any work
  const int64_t n = pixels.size(0);
  const int64_t batch = impl_->options.batch_size;
  const std::vector<int> offsets = impl_->options.shift_offsets_px();
  const int64_t side = std::min(pixels.size(2), pixels.size(3));
  RAGRUSS_CHECK(2 * std::abs(offsets.front()) < side, "vision encoder: shift_grid "
                                                          << impl_->options.shift_grid << " x shift_step_px "
                                                          << impl_->options.shift_step_px << " shifts images by up to "
                                                          << std::abs(offsets.front()) << " px, more than half their "
                                                          << side << " px side");
  const at::Tensor fill = black_pixel(impl_->preprocess, pixels.size(1));
  std::vector<at::Tensor> cls, patches;
  {
    // Pure inference: no autograd graph, no version counters.
    c10::InferenceMode inference;
    for (int64_t start = 0; start < n; start += batch) {
      const int64_t len = std::min(batch, n - start);
      const at::Tensor x = pixels.narrow(0, start, len);
      at::Tensor h;  // (b, 1 + P, D): the mean over the shifted views
      for (const int dy : offsets)
        for (const int dx : offsets) {
          const at::Tensor v = impl_->model->hidden_state(shifted(x, dy, dx, fill), layer).to(at::kFloat);
          h = h.defined() ? h.add_(v) : (offsets.size() > 1 ? v.clone() : v);
        }
      if (offsets.size() > 1) h.div_(static_cast<double>(offsets.size() * offsets.size()));
      cls.push_back(h.select(1, 0));
      patches.push_back(h.narrow(1, 1, c.num_patches()));
    }
  }
  // Concatenated outside inference mode: ordinary tensors, usable as inputs of code that trains
  // (inference tensors cannot be saved for backward).
  EncodedImages out;
  if (cls.empty()) {
    out.cls = at::empty({0, c.hidden_size}, at::kFloat);
    out.patches = at::empty({0, c.num_patches(), c.hidden_size}, at::kFloat);
  } else {
    out.cls = at::cat(cls, 0).to(at::kFloat);
    out.patches = at::cat(patches, 0).to(at::kFloat);
  }
  return out;
}

at::Tensor VisionEncoder::preprocess(const std::vector<at::Tensor>& images_u8) const {
  return preprocess_images(images_u8, impl_->preprocess);
}

EncodedImages VisionEncoder::encode_images(const std::vector<at::Tensor>& images_u8, int layer) const {
  return encode(preprocess(images_u8), layer);
}

const VisionConfig& VisionEncoder::config() const { return impl_->config; }
const PreprocessConfig& VisionEncoder::preprocess_config() const { return impl_->preprocess; }
const EncoderOptions& VisionEncoder::options() const { return impl_->options; }
ClipVisionTransformerImpl& VisionEncoder::model() const { return *impl_->model; }

std::string VisionEncoder::precision_description() const { return compat::precision_name(impl_->model->precision()); }

std::vector<fs::path> write_hf_folder(const fs::path& dir, ClipVisionTransformerImpl& model, const VisionConfig& c,
                                      const nlohmann::json& extra) {
  RAGRUSS_CHECK(extra.is_object(), "write_hf_folder: extra config keys must be a JSON object");
  ensure_output_dir(dir);
  checkpoint::TensorMap named;
  for (auto& [k, v] : checkpoint::state_of(model)) named["vision_model." + k] = v.to(torch::kFloat).contiguous();
  checkpoint::write_safetensors(dir / "model.safetensors", named, {{"format", "pt"}});
  nlohmann::json cfg{{"architectures", {"CLIPVisionModel"}},
                     {"model_type", "clip_vision_model"},
                     {"hidden_size", c.hidden_size},
                     {"intermediate_size", c.intermediate_size},
                     {"num_hidden_layers", c.num_hidden_layers},
                     {"num_attention_heads", c.num_attention_heads},
                     {"image_size", c.image_size},
                     {"patch_size", c.patch_size},
                     {"num_channels", c.num_channels},
                     {"hidden_act", c.hidden_act},
                     {"layer_norm_eps", c.layer_norm_eps},
                     {"torch_dtype", "float32"}};
  cfg.update(extra);
  write_file_atomic(dir / "config.json", cfg.dump(2) + "\n");
  const auto pre = PreprocessConfig::for_image_size(c.image_size);
  nlohmann::json pj{{"do_resize", pre.do_resize},
                    {"size", {{"shortest_edge", pre.shortest_edge}}},
                    {"resample", pre.resample},
                    {"do_center_crop", pre.do_center_crop},
                    {"crop_size", {{"height", pre.crop_height}, {"width", pre.crop_width}}},
                    {"do_rescale", pre.do_rescale},
                    {"rescale_factor", pre.rescale_factor},
                    {"do_normalize", pre.do_normalize},
                    {"image_mean", pre.image_mean},
                    {"image_std", pre.image_std},
                    {"image_processor_type", "CLIPImageProcessor"}};
  write_file_atomic(dir / "preprocessor_config.json", pj.dump(2) + "\n");
  return {dir / "model.safetensors", dir / "config.json", dir / "preprocessor_config.json"};
}

void write_encoded_images(const fs::path& out, const EncodedImages& encoded, const VisionEncoder& encoder,
                          const fs::path& encoder_dir, int layer, const std::vector<std::string>& images) {
  RAGRUSS_CHECK(out.extension() == ".safetensors", out.string() << ": the file name must end in .safetensors");
  RAGRUSS_CHECK(encoded.cls.size(0) == static_cast<std::int64_t>(images.size()),
                out.string() << ": " << encoded.cls.size(0) << " encoded rows for " << images.size() << " images");
  ensure_output_dir(folder_of(out));
  const std::map<std::string, std::string> metadata = {
      {"format", kEncodedImagesFormat},
      {"format_version", std::to_string(kEncodedImagesFormatVersion)},
      {"encoder", fs::absolute(encoder_dir).lexically_normal().string()},
      {"layer", std::to_string(layer)},
      {"precision", encoder.precision_description()},
      {"images", nlohmann::json(images).dump()},
  };
  checkpoint::write_safetensors(out, {{"cls", encoded.cls}, {"patches", encoded.patches}}, metadata);
}

}  // namespace ragruss::vision
