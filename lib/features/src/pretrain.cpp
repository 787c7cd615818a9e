#include "ragruss/features/pretrain.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <nlohmann/json.hpp>

#include "ragruss/checkpoint/checkpoint.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/log.h"
#include "ragruss/core/progress.h"
#include "ragruss/core/resources.h"
#include "ragruss/core/rng.h"
#include "ragruss/dataset/dataset.h"
#include "ragruss/demo/h5.h"
#include "ragruss/train/schedule.h"
#include "ragruss/vision/clip_vision.h"
#include "ragruss/vision/preprocess.h"

namespace fs = std::filesystem;
namespace h5 = ragruss::demo::h5;

namespace ragruss::features {

namespace {

struct FrameStore {
  h5::File file;
  std::vector<std::int8_t> split;
  std::vector<std::int32_t> stage;
  std::int64_t height = 0, width = 0;
  int stages = 0;
};

FrameStore open_store(const fs::path& dataset_dir) {
  const fs::path path = dataset_dir / "frames.h5";
  RAGRUSS_CHECK(fs::exists(path), dataset_dir.string() << ": no frames.h5 (not a ragruss dataset folder?)");
  FrameStore s{h5::File::open(path), {}, {}, 0, 0, 0};
  s.file.require_format(dataset::kFrameStoreFormat, dataset::kFrameStoreFormatVersion);
  s.split = s.file.read<std::int8_t>("split");
  s.stage = s.file.read<std::int32_t>("stage");
  s.stages = static_cast<int>(s.file.attribute_strings("/", "stage_names").size());
  const auto shape = s.file.open_dataset("images").shape();
  s.height = static_cast<std::int64_t>(shape.at(1));
  s.width = static_cast<std::int64_t>(shape.at(2));
  return s;
}

// Up to `limit` frame ids of split `which` (0 train, 1 test), a seeded sample in ascending order.
std::vector<std::int64_t> sample_frames(const FrameStore& s, int which, int limit, std::uint64_t seed) {
  std::vector<std::int64_t> ids;
  for (std::size_t i = 0; i < s.split.size(); ++i)
    if (s.split[i] == which) ids.push_back(static_cast<std::int64_t>(i));
  if (limit > 0 && static_cast<std::int64_t>(ids.size()) > limit) {
    Rng rng(seed, {0x73616d70ULL, static_cast<std::uint64_t>(which)});
    for (std::size_t i = ids.size() - 1; i > 0; --i) std::swap(ids[i], ids[rng.uniform_int(i + 1)]);
    ids.resize(static_cast<std::size_t>(limit));
    std::sort(ids.begin(), ids.end());
  }
  return ids;
}

// Training frames spread evenly over stages: each stage gets limit / stages frames (all of a rarer
// stage's frames, the remainder shared by the others), so rare stages shape the features too.
std::vector<std::int64_t> sample_balanced(const FrameStore& s, int limit, std::uint64_t seed) {
  std::vector<std::vector<std::int64_t>> per(static_cast<std::size_t>(s.stages));
  for (std::size_t i = 0; i < s.split.size(); ++i)
    if (s.split[i] == 0 && s.stage[i] >= 1 && s.stage[i] <= s.stages) per[s.stage[i] - 1].push_back(static_cast<std::int64_t>(i));
  std::size_t total = 0;
  for (const auto& p : per) total += p.size();
  if (limit <= 0 || total <= static_cast<std::size_t>(limit)) return sample_frames(s, 0, 0, seed);
  // Water-filling: the quota rises until the limit is used.
  std::vector<std::size_t> take(per.size(), 0);
  std::size_t left = static_cast<std::size_t>(limit);
  while (left > 0) {
    std::size_t open = 0;
    for (std::size_t k = 0; k < per.size(); ++k) open += take[k] < per[k].size();
    if (!open) break;
    const std::size_t share = std::max<std::size_t>(1, left / open);
    for (std::size_t k = 0; k < per.size() && left > 0; ++k) {
      const std::size_t add = std::min({share, per[k].size() - take[k], left});
      take[k] += add;
      left -= add;
    }
  }
  std::vector<std::int64_t> ids;
  Rng rng(seed, {0x62616c61ULL});
  for (std::size_t k = 0; k < per.size(); ++k) {
    auto& p = per[k];
    for (std::size_t i = p.size() - 1; i > 0 && !p.empty(); --i) std::swap(p[i], p[rng.uniform_int(i + 1)]);
    ids.insert(ids.end(), p.begin(), p.begin() + static_cast<std::ptrdiff_t>(take[k]));
  }
  std::sort(ids.begin(), ids.end());
  return ids;
}

// One training image, augmented in place: (H, W) uint8.
void augment(at::Tensor& img, const PretrainEncoderOptions& o, Rng rng) {
  const std::int64_t h = img.size(0), w = img.size(1);
  const bool flip = o.augment_flip && rng.bernoulli(0.5);
  const auto shift = [&] {
    return o.augment_shift_px ? static_cast<std::int64_t>(rng.uniform_int(2 * o.augment_shift_px + 1)) - o.augment_shift_px
                              : std::int64_t{0};
  };
  const std::int64_t dy = shift(), dx = shift();
  const double gain = o.augment_gain > 0 ? rng.uniform(1.0 - o.augment_gain, 1.0 + o.augment_gain) : 1.0;
  if (!flip && dy == 0 && dx == 0 && gain == 1.0) return;
  const at::Tensor src = img.clone();
  const std::uint8_t* s = src.data_ptr<std::uint8_t>();
  std::uint8_t* d = img.data_ptr<std::uint8_t>();
  for (std::int64_t y = 0; y < h; ++y)
    for (std::int64_t x = 0; x < w; ++x) {
      const std::int64_t sy = y - dy, sx0 = x - dx, sx = flip ? w - 1 - sx0 : sx0;
      const double v = (sy >= 0 && sy < h && sx >= 0 && sx < w) ? s[sy * w + sx] * gain : 0.0;
      d[y * w + x] = static_cast<std::uint8_t>(std::min(255.0, v + 0.5));
    }
}

// (n, 3, S, S) float32 preprocessed pixels of the given frames; augmented when `options` is given
// (a stream per frame from `rng`).
at::Tensor load_pixels(FrameStore& s, const std::vector<std::int64_t>& ids, const vision::PreprocessConfig& pre,
                       const PretrainEncoderOptions* options = nullptr, const Rng* rng = nullptr) {
  auto images = s.file.open_dataset("images");
  std::vector<at::Tensor> imgs;
  for (auto id : ids) {
    at::Tensor img = torch::empty({s.height, s.width}, torch::kUInt8);
    images.read_rows(static_cast<std::uint64_t>(id), 1, img.data_ptr<std::uint8_t>());
    if (options) augment(img, *options, rng->child(static_cast<std::uint64_t>(id)));
    imgs.push_back(img);
  }
  return vision::preprocess_images(imgs, pre);
}

at::Tensor feature_tokens(vision::ClipVisionTransformer& model, const at::Tensor& pixels, int layer, int batch) {
  torch::NoGradGuard no_grad;
  model->eval();
  std::vector<at::Tensor> parts;
  for (std::int64_t i = 0; i < pixels.size(0); i += batch)
    parts.push_back(model->hidden_state(pixels.narrow(0, i, std::min<std::int64_t>(batch, pixels.size(0) - i)), layer)
                        .select(1, 0));
  model->train();
  return torch::cat(parts);
}

// Multinomial logistic regression on standardised features; returns (train, test) accuracy.
std::pair<double, double> linear_probe(const at::Tensor& xtr, const at::Tensor& ytr, const at::Tensor& xte,
                                       const at::Tensor& yte, int classes, int steps) {
  const at::Tensor mean = xtr.mean(0, true), sd = xtr.std(0, true, true) + 1e-6;
  const at::Tensor a = (xtr - mean) / sd, b = (xte - mean) / sd;
  torch::manual_seed(0);
  torch::nn::Linear probe(a.size(1), classes);
  torch::optim::Adam opt(probe->parameters(), torch::optim::AdamOptions(1e-2).weight_decay(1e-4));
  for (int i = 0; i < steps; ++i) {
    opt.zero_grad();
    auto loss = torch::nn::functional::cross_entropy(probe(a), ytr);
    loss.backward();
    opt.step();
  }
  torch::NoGradGuard no_grad;
  const double tr = (probe(a).argmax(1) == ytr).to(torch::kFloat).mean().item<double>();
  const double te = b.size(0) ? (probe(b).argmax(1) == yte).to(torch::kFloat).mean().item<double>() : 0.0;
  return {tr, te};
}

void write_hf_folder(const fs::path& dir, vision::ClipVisionTransformer& model, const vision::VisionConfig& c,
                     const nlohmann::json& training) {
  ensure_output_dir(dir);
  checkpoint::TensorMap named;
  for (auto& [k, v] : checkpoint::state_of(*model)) named["vision_model." + k] = v.to(torch::kFloat).contiguous();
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
                     {"torch_dtype", "float32"},
                     {"ragruss_training", training}};
  write_file_atomic(dir / "config.json", cfg.dump(2) + "\n");
  const auto pre = vision::PreprocessConfig::for_image_size(c.image_size);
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
}

}  // namespace

PretrainEncoderResult pretrain_encoder(const fs::path& dataset_dir, const fs::path& out_dir,
                                       const PretrainEncoderOptions& o) {
  const auto t0 = std::chrono::steady_clock::now();
  FrameStore store = open_store(dataset_dir);
  const vision::VisionConfig vc = vision::load_vision_config_yaml(resolve_path(o.architecture));
  const auto pre = vision::PreprocessConfig::for_image_size(vc.image_size);
  const auto train_ids = o.balance_stages ? sample_balanced(store, o.max_frames, o.seed)
                                          : sample_frames(store, 0, o.max_frames, o.seed);
  RAGRUSS_CHECK(!train_ids.empty(), dataset_dir.string() << "/frames.h5: no training-subject frames");
  RAGRUSS_LOG(info, "pretrain-encoder: " << train_ids.size() << " training frames, " << o.epochs << " epochs");

  vision::ClipVisionTransformer model(vc);
  model->init_random(o.seed);
  const int layer = model->resolve_layer(o.layer);
  torch::manual_seed(mix64(o.seed ^ 0x68656164ULL));
  torch::nn::Linear head(vc.hidden_size, o.projection_dim);
  at::Tensor texts = torch::randn({store.stages, o.projection_dim}) * 0.02;
  texts.set_requires_grad(true);
  std::vector<at::Tensor> params = model->parameters();
  for (auto& p : head->parameters()) params.push_back(p);
  params.push_back(texts);
  torch::optim::AdamW opt(params, torch::optim::AdamWOptions(o.lr).weight_decay(o.weight_decay));

  const std::int64_t n = static_cast<std::int64_t>(train_ids.size());
  const std::int64_t steps_per_epoch = (n + o.batch_size - 1) / o.batch_size;
  train::CosineSchedule schedule{o.lr, 0.0, o.warmup_fraction, steps_per_epoch * o.epochs};
  Progress progress("pretrain-encoder", static_cast<std::uint64_t>(steps_per_epoch * o.epochs), "steps");
  PretrainEncoderResult result;
  result.train_frames = n;
  std::int64_t step = 0;
  model->train();
  for (int epoch = 0; epoch < o.epochs; ++epoch) {
    std::vector<std::int64_t> order(train_ids);
    Rng rng(o.seed, {0x65706f63ULL, static_cast<std::uint64_t>(epoch)});
    for (std::size_t i = order.size() - 1; i > 0; --i) std::swap(order[i], order[rng.uniform_int(i + 1)]);
    double epoch_loss = 0;
    for (std::int64_t b = 0; b < steps_per_epoch; ++b, ++step) {
      const std::int64_t lo = b * o.batch_size, hi = std::min(n, lo + o.batch_size);
      std::vector<std::int64_t> ids(order.begin() + lo, order.begin() + hi);
      std::sort(ids.begin(), ids.end());  // sequential reads
      std::vector<std::int64_t> labels;
      for (auto id : ids) labels.push_back(store.stage[static_cast<std::size_t>(id)] - 1);
      const Rng augment_rng(o.seed, {0x61756721ULL, static_cast<std::uint64_t>(epoch)});
      const at::Tensor pixels = load_pixels(store, ids, pre, &o, &augment_rng);
      for (auto& g : opt.param_groups()) g.options().set_lr(schedule.lr(step));
      const at::Tensor z = torch::nn::functional::normalize(head(model->hidden_state(pixels, layer).select(1, 0)),
                                                           torch::nn::functional::NormalizeFuncOptions().dim(1));
      const at::Tensor t = torch::nn::functional::normalize(texts, torch::nn::functional::NormalizeFuncOptions().dim(1));
      const at::Tensor loss =
          torch::nn::functional::cross_entropy(torch::matmul(z, t.t()) / o.temperature, torch::tensor(labels, torch::kLong));
      opt.zero_grad();
      loss.backward();
      opt.step();
      epoch_loss += loss.item<double>();
      progress.tick();
    }
    result.final_loss = epoch_loss / steps_per_epoch;
    RAGRUSS_LOG(info, "pretrain-encoder: epoch " << epoch + 1 << " loss " << result.final_loss);
  }
  progress.finish();

  // Linear probe of the frozen feature token: training subjects vs test subjects.
  const auto probe_train = sample_frames(store, 0, o.probe_frames, o.seed + 1);
  const auto probe_test = sample_frames(store, 1, o.probe_frames, o.seed + 1);
  auto labels_of = [&](const std::vector<std::int64_t>& ids) {
    std::vector<std::int64_t> y;
    for (auto id : ids) y.push_back(store.stage[static_cast<std::size_t>(id)] - 1);
    return torch::tensor(y, torch::kLong);
  };
  const at::Tensor xtr = feature_tokens(model, load_pixels(store, probe_train, pre), layer, o.batch_size);
  const at::Tensor xte = probe_test.empty() ? torch::empty({0, vc.hidden_size})
                                            : feature_tokens(model, load_pixels(store, probe_test, pre), layer, o.batch_size);
  std::tie(result.probe_train_accuracy, result.probe_test_accuracy) =
      linear_probe(xtr, labels_of(probe_train), xte, probe_test.empty() ? torch::empty({0}, torch::kLong) : labels_of(probe_test),
                   store.stages, o.probe_steps);
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  write_hf_folder(out_dir, model, vc,
                  {{"objective", "image-to-stage-text InfoNCE"},
                   {"layer", o.layer},
                   {"train_frames", n},
                   {"final_loss", result.final_loss},
                   {"probe_train_accuracy", result.probe_train_accuracy},
                   {"probe_test_accuracy", result.probe_test_accuracy}});
  return result;
}

}  // namespace ragruss::features
