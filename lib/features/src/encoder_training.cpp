#include "ragruss/features/encoder_training.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <tuple>
#include <utility>

#include "ragruss/checkpoint/checkpoint.h"
#include "ragruss/core/config.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/log.h"
#include "ragruss/core/manifest.h"
#include "ragruss/core/progress.h"
#include "ragruss/core/resources.h"
#include "ragruss/core/rng.h"
#include "ragruss/dataset/dataset.h"
#include "ragruss/demo/stages.h"
#include "ragruss/h5/h5.h"
#include "ragruss/train/schedule.h"
#include "ragruss/vision/clip_vision.h"
#include "ragruss/vision/encoder.h"
#include "ragruss/vision/preprocess.h"

namespace fs = std::filesystem;
namespace h5 = ragruss::h5;

namespace ragruss::features {

namespace {

// Frames of the translating phases (forward, return): the ones with a position along the scan.
bool translating(std::int32_t phase) {
  return phase == static_cast<int>(demo::MotionPhase::forward) || phase == static_cast<int>(demo::MotionPhase::return_);
}

struct FrameStore {
  h5::File file;
  std::vector<std::int8_t> split;
  std::vector<std::int32_t> stage;
  std::int64_t height = 0, width = 0;
  int stages = 0;
  // (frames, stages - 1) float32: position of each frame relative to each of its subject's stage
  // boundaries, scaled and clipped to [-1, 1], with a 0/1 mask (see position_targets); undefined
  // until read.
  at::Tensor boundary_offset, boundary_mask;
  std::vector<double> position_mm;  // per frame along the scan (world z); empty until read
  std::vector<std::int32_t> phase;  // per frame; empty until read
  // (frames, 2) float32 lumen-shape targets [log2 elongation, gap / 2 mm] / shape_scale, each clipped to [0, 1],
  // and a (frames) 0/1 mask (translating-phase frames that show lumen); undefined until read.
  at::Tensor shape_target, shape_mask;
  std::vector<float> lumen_area_mm2;  // per frame (dilation objective); empty until read
};

FrameStore open_store(const fs::path& dataset_dir) {
  const fs::path path = dataset_dir / "frames.h5";
  RAGRUSS_CHECK(fs::exists(path), dataset_dir.string() << ": no frames.h5 (not a ragruss dataset folder?)");
  FrameStore s{h5::File::open(path), {}, {}, 0, 0, 0, {}, {}, {}, {}, {}, {}, {}};
  s.file.require_format(dataset::kFrameStoreFormat, dataset::kFrameStoreFormatVersion);
  s.split = s.file.read<std::int8_t>("split");
  s.stage = s.file.read<std::int32_t>("stage");
  s.stages = static_cast<int>(s.file.attribute_strings("/", "stage_names").size());
  const auto shape = s.file.open_dataset("images").shape();
  s.height = static_cast<std::int64_t>(shape.at(1));
  s.width = static_cast<std::int64_t>(shape.at(2));
  return s;
}

void read_position_targets(FrameStore& s, double scale_mm) {
  FrameTrack t;
  t.stage = s.stage;
  t.phase = s.file.read<std::int32_t>("phase");
  t.subject = s.file.read<std::int32_t>("subject");
  t.scan = s.file.read<std::int32_t>("scan");
  t.step = s.file.read<std::int32_t>("step");
  std::vector<std::uint64_t> shape;
  const auto position = s.file.read<double>("position_mm", &shape);
  const std::size_t n = s.stage.size();
  RAGRUSS_CHECK(
      t.phase.size() == n && t.subject.size() == n && t.scan.size() == n && t.step.size() == n && shape.size() == 2 &&
          shape[0] == n && shape[1] == 3,
      s.file.path().string() << ": phase, subject, scan, step and position_mm (frames x 3) must match stage in length");
  for (std::size_t i = 0; i < n; ++i) t.position_mm.push_back(position[3 * i + 2]);
  const BoundaryOffsets b = boundary_offsets(t, s.stages, scale_mm);
  s.position_mm = t.position_mm;
  s.phase = t.phase;
  const std::vector<std::int64_t> dims{static_cast<std::int64_t>(n), b.boundaries};
  s.boundary_offset = torch::tensor(b.offset, torch::kFloat).view(dims);
  s.boundary_mask = torch::tensor(b.mask, torch::kFloat).view(dims);
}

void read_shape_targets(FrameStore& s, double scale) {
  const std::string where = s.file.path().string();
  RAGRUSS_CHECK(
      s.file.exists("lumen_elongation"),
      where << ": no lumen_elongation (the frame store predates the lumen-shape columns): rerun ragruss demos "
               "and ragruss dataset, or set shape_weight: 0");
  const auto components = s.file.read<std::int32_t>("lumen_components");
  const auto elongation = s.file.read<float>("lumen_elongation");
  const auto gap = s.file.read<float>("lumen_gap_mm");
  const auto phase = s.file.read<std::int32_t>("phase");
  const std::size_t n = s.stage.size();
  RAGRUSS_CHECK(components.size() == n && elongation.size() == n && gap.size() == n && phase.size() == n,
                where << ": lumen_components, lumen_elongation, lumen_gap_mm and phase must match stage in length");
  std::vector<float> target(2 * n, 0.0f), mask(n, 0.0f);
  for (std::size_t i = 0; i < n; ++i) {
    if (components[i] < 1 || !translating(phase[i])) continue;
    target[2 * i] = static_cast<float>(std::clamp(std::log2(std::max(1.0, double{elongation[i]})) / scale, 0.0, 1.0));
    target[2 * i + 1] = static_cast<float>(std::clamp(gap[i] / (2.0 * scale), 0.0, 1.0));
    mask[i] = 1.0f;
  }
  s.shape_target = torch::tensor(target, torch::kFloat).view({static_cast<std::int64_t>(n), 2});
  s.shape_mask = torch::tensor(mask, torch::kFloat);
}

void read_lumen_areas(FrameStore& s) {
  const std::string where = s.file.path().string();
  RAGRUSS_CHECK(s.file.exists("lumen_area_mm2"),
                where << ": no lumen_area_mm2 (the frame store predates the column): rerun ragruss demos and "
                         "ragruss dataset, or set dilation_weight: 0");
  s.lumen_area_mm2 = s.file.read<float>("lumen_area_mm2");
  if (s.phase.empty()) s.phase = s.file.read<std::int32_t>("phase");
  RAGRUSS_CHECK(s.lumen_area_mm2.size() == s.stage.size() && s.phase.size() == s.stage.size(),
                where << ": lumen_area_mm2 and phase must match stage in length");
  for (std::size_t i = 0; i < s.lumen_area_mm2.size(); ++i)
    RAGRUSS_CHECK(std::isfinite(s.lumen_area_mm2[i]) && s.lumen_area_mm2[i] >= 0,
                  where << ": lumen_area_mm2[" << i << "] must be a finite value >= 0");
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

// Up to `limit` of the items whose label is in 1..classes, spread evenly over labels: each label gets
// limit / classes items (all of a rarer label's items, the remainder shared by the others), so rare
// stages shape the features too. A seeded sample in ascending order; every item when limit <= 0 or
// there are no more than limit.
std::vector<std::int64_t> sample_balanced(const std::vector<std::int32_t>& label, int classes, int limit,
                                          std::uint64_t seed) {
  std::vector<std::vector<std::int64_t>> per(static_cast<std::size_t>(classes));
  for (std::size_t i = 0; i < label.size(); ++i)
    if (label[i] >= 1 && label[i] <= classes)
      per[static_cast<std::size_t>(label[i] - 1)].push_back(static_cast<std::int64_t>(i));
  std::size_t total = 0;
  for (const auto& p : per) total += p.size();
  std::vector<std::size_t> take(per.size(), 0);
  if (limit <= 0 || total <= static_cast<std::size_t>(limit)) {
    for (std::size_t k = 0; k < per.size(); ++k) take[k] = per[k].size();
  } else {
    // Water-filling: the quota rises until the limit is used.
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

// Training-subject frames, balanced over stages.
std::vector<std::int64_t> sample_balanced_frames(const FrameStore& s, int limit, std::uint64_t seed) {
  std::vector<std::int32_t> label(s.stage);
  for (std::size_t i = 0; i < label.size(); ++i)
    if (s.split[i] != 0) label[i] = 0;
  return sample_balanced(label, s.stages, limit, seed);
}

// Dataset A's windows of one split (a.h5): the frames the retriever sees and the stages it decides.
struct WindowSet {
  std::vector<std::int64_t> first, last;  // frame-store rows of I_t-D and I_t
  std::vector<std::int32_t> prev, stage;  // previous stage (0 = none), stage of the last frame
  std::size_t size() const { return stage.size(); }
};

WindowSet read_windows(const fs::path& dataset_dir, const std::string& split, const FrameStore& store) {
  const fs::path path = dataset_dir / "a.h5";
  RAGRUSS_CHECK_FOUND(fs::exists(path), path.string()
                                            << ": no such file (window_weight > 0 trains on dataset A's windows; "
                                               "run ragruss dataset, or set window_weight: 0)");
  auto a = h5::File::open(path);
  a.require_format(dataset::kDatasetAFormat, dataset::kDatasetAFormatVersion);
  WindowSet w{a.read<std::int64_t>(split + "/first_frame"), a.read<std::int64_t>(split + "/last_frame"),
              a.read<std::int32_t>(split + "/previous_stage"), a.read<std::int32_t>(split + "/stage")};
  RAGRUSS_CHECK(
      w.first.size() == w.size() && w.last.size() == w.size() && w.prev.size() == w.size(),
      path.string() << ": " << split << ": first_frame, last_frame, previous_stage and stage differ in length");
  const auto frames = static_cast<std::int64_t>(store.stage.size());
  for (std::size_t i = 0; i < w.size(); ++i) {
    RAGRUSS_CHECK(w.first[i] >= 0 && w.first[i] < frames && w.last[i] >= 0 && w.last[i] < frames,
                  path.string() << ": " << split << " window " << i << " names a frame outside frames.h5 (0.."
                                << frames - 1 << ")");
    RAGRUSS_CHECK(w.stage[i] >= 1 && w.stage[i] <= store.stages && w.prev[i] >= 0 && w.prev[i] <= store.stages,
                  path.string() << ": " << split << " window " << i << ": stage or previous_stage out of range");
  }
  return w;
}

// The window head's input: [h(I_t), h(I_t-D), one-hot previous stage (index 0 = none)].
at::Tensor window_input(const at::Tensor& last, const at::Tensor& first, const std::vector<std::int64_t>& prev,
                        int stages) {
  const at::Tensor onehot =
      torch::nn::functional::one_hot(torch::tensor(prev, torch::kLong), stages + 1).to(torch::kFloat);
  return torch::cat({last, first, onehot}, 1);
}

// (n, 3, S, S) float32 preprocessed pixels of the given frames; augmented when `options` is given, by
// the stream rng.child(key) with key = keys[i] when given (frames of one window share a transform),
// else the frame id.
at::Tensor load_pixels(FrameStore& s, const std::vector<std::int64_t>& ids, const vision::PreprocessConfig& pre,
                       const PretrainEncoderOptions* options = nullptr, const Rng* rng = nullptr,
                       const std::vector<std::int64_t>* keys = nullptr) {
  auto images = s.file.open_dataset("images");
  std::vector<at::Tensor> imgs;
  for (std::size_t i = 0; i < ids.size(); ++i) {
    const std::int64_t id = ids[i];
    at::Tensor img = torch::empty({s.height, s.width}, torch::kUInt8);
    images.read_rows(static_cast<std::uint64_t>(id), 1, img.data_ptr<std::uint8_t>());
    if (options)
      augment_frame(img.data_ptr<std::uint8_t>(), s.height, s.width, *options,
                    rng->child(static_cast<std::uint64_t>(keys ? (*keys)[i] : id)));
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

struct ProbeResult {
  double train = 0.0, test = 0.0;  // accuracy
  double test_balanced = 0.0;      // test accuracy averaged over the classes present
};

// Multinomial logistic regression on standardised features.
ProbeResult linear_probe(const at::Tensor& xtr, const at::Tensor& ytr, const at::Tensor& xte, const at::Tensor& yte,
                         int classes, int steps) {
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
  ProbeResult r;
  r.train = (probe(a).argmax(1) == ytr).to(torch::kFloat).mean().item<double>();
  if (b.size(0)) {
    const at::Tensor hit = (probe(b).argmax(1) == yte).to(torch::kFloat);
    r.test = hit.mean().item<double>();
    int present = 0;
    for (int c = 0; c < classes; ++c) {
      const at::Tensor m = yte == c;
      if (m.any().item<bool>()) {
        r.test_balanced += hit.masked_select(m).mean().item<double>();
        ++present;
      }
    }
    r.test_balanced /= std::max(present, 1);
  }
  return r;
}

// What a training step gives each objective: the batch's feature tokens and what they are of.
struct Batch {
  at::Tensor h;                             // (frames, width) feature tokens, one row per frame id
  std::vector<std::int64_t> frames;         // frame ids; on windows every I_t, then every I_t-D
  std::int64_t windows = 0;                 // windows in the batch (0: a batch of frames)
  std::vector<std::int64_t> prev;           // per window: the previous stage (0 = none)
  std::vector<std::int64_t> window_labels;  // per window: its stage - 1
};

// One term of the pretraining loss besides InfoNCE: its heads, its weight, its loss on a batch and
// what it records in the encoder's training summary. The loss adds weight() x loss(); the heads are
// dropped with the objective after training.
class Objective {
 public:
  virtual ~Objective() = default;
  virtual const char* name() const = 0;  // "window", "displacement", ...: log lines, the summary
  virtual double weight() const = 0;     // 0: off (its heads are still built: see make_objectives)
  virtual std::vector<at::Tensor> parameters() const = 0;
  virtual at::Tensor loss(const FrameStore& store, const Batch& batch) = 0;
  // Its keys of the encoder's ragruss_training summary (final_<name>_loss is added by the caller).
  virtual void describe(const PretrainEncoderOptions& o, nlohmann::json& training) const = 0;
};

std::vector<at::Tensor> parameters_of(std::initializer_list<const torch::nn::Module*> modules) {
  std::vector<at::Tensor> out;
  for (const auto* m : modules)
    for (auto& p : m->parameters()) out.push_back(p);
  return out;
}

// A head's smooth L1 error against the batch frames' rows of per-frame `targets` (frames, T), and
// those rows of the targets and of their 0/1 `masks`, elementwise (no reduction).
struct FrameError {
  at::Tensor error, target, mask;
};
FrameError frame_error(torch::nn::Linear head, const Batch& b, const at::Tensor& targets, const at::Tensor& masks,
                       double beta) {
  const at::Tensor rows = torch::tensor(b.frames, torch::kLong);
  FrameError e{{}, targets.index_select(0, rows), masks.index_select(0, rows)};
  e.error = torch::nn::functional::smooth_l1_loss(
      head->forward(b.h), e.target,
      torch::nn::functional::SmoothL1LossFuncOptions().reduction(torch::kNone).beta(beta));
  return e;
}

// Window stage: a small MLP on [h(I_t), h(I_t-D), one-hot previous stage] -> stage (cross-entropy).
class WindowObjective : public Objective {
 public:
  WindowObjective(const PretrainEncoderOptions& o, std::int64_t width, int stages)
      : weight_(o.window_weight),
        stages_(stages),
        head_(torch::nn::LayerNorm(torch::nn::LayerNormOptions({2 * width + stages + 1})),
              torch::nn::Linear(2 * width + stages + 1, o.window_hidden), torch::nn::GELU(),
              torch::nn::Linear(o.window_hidden, stages)) {}
  const char* name() const override { return "window"; }
  double weight() const override { return weight_; }
  std::vector<at::Tensor> parameters() const override { return parameters_of({head_.ptr().get()}); }
  at::Tensor loss(const FrameStore&, const Batch& b) override {
    const std::int64_t m = b.windows;
    const at::Tensor logits = head_->forward(window_input(b.h.narrow(0, 0, m), b.h.narrow(0, m, m), b.prev, stages_));
    return torch::nn::functional::cross_entropy(logits, torch::tensor(b.window_labels, torch::kLong));
  }
  void describe(const PretrainEncoderOptions& o, nlohmann::json& t) const override {
    t["window_weight"] = o.window_weight;
  }

 private:
  double weight_;
  int stages_;
  torch::nn::Sequential head_;
};

// Boundary offsets: per stage boundary crossed in a translating phase, where the frame lies along the
// scan relative to its subject's crossing (smooth L1 on the clipped offset) and on which side of it
// (logistic), from the feature token.
class PositionObjective : public Objective {
 public:
  PositionObjective(const PretrainEncoderOptions& o, std::int64_t width, int stages)
      : weight_(o.position_weight),
        beta_(o.position_beta),
        offset_head_(width, std::max(stages - 1, 1)),
        side_head_(width, std::max(stages - 1, 1)) {}
  const char* name() const override { return "position"; }
  double weight() const override { return weight_; }
  std::vector<at::Tensor> parameters() const override {
    return parameters_of({offset_head_.ptr().get(), side_head_.ptr().get()});
  }
  at::Tensor loss(const FrameStore& s, const Batch& b) override {
    const FrameError e = frame_error(offset_head_, b, s.boundary_offset, s.boundary_mask, beta_);
    const at::Tensor side = torch::nn::functional::binary_cross_entropy_with_logits(
        side_head_(b.h), (e.target > 0).to(torch::kFloat),
        torch::nn::functional::BinaryCrossEntropyWithLogitsFuncOptions().reduction(torch::kNone));
    return ((e.error + side) * e.mask).sum() / e.mask.sum().clamp_min(1.0);
  }
  void describe(const PretrainEncoderOptions& o, nlohmann::json& t) const override {
    t["position_weight"] = o.position_weight;
    t["position_scale_mm"] = o.position_scale_mm;
  }

 private:
  double weight_, beta_;
  torch::nn::Linear offset_head_, side_head_;
};

// Lumen shape: [log2 elongation, gap] of the frame's lumen from the feature token (smooth L1).
class ShapeObjective : public Objective {
 public:
  ShapeObjective(const PretrainEncoderOptions& o, std::int64_t width)
      : weight_(o.shape_weight), beta_(o.shape_beta), head_(width, 2) {}
  const char* name() const override { return "shape"; }
  double weight() const override { return weight_; }
  std::vector<at::Tensor> parameters() const override { return parameters_of({head_.ptr().get()}); }
  at::Tensor loss(const FrameStore& s, const Batch& b) override {
    const FrameError e = frame_error(head_, b, s.shape_target, s.shape_mask, beta_);
    return (e.error.sum(1) * e.mask).sum() / e.mask.sum().clamp_min(1.0);
  }
  void describe(const PretrainEncoderOptions& o, nlohmann::json& t) const override {
    t["shape_weight"] = o.shape_weight;
    t["shape_scale"] = o.shape_scale;
  }

 private:
  double weight_, beta_;
  torch::nn::Linear head_;
};

// A bias-free linear head on h(I_t) - h(I_t-D) against one target per window of the batch: smooth L1,
// averaged over the windows whose mask is 1. target_of(last, first) gives a window's {target, mask}
// from the frame ids of its I_t and I_t-D.
template <class TargetOf>
at::Tensor window_difference_loss(torch::nn::Linear& head, const Batch& b, double beta, TargetOf target_of) {
  const std::int64_t m = b.windows;
  std::vector<float> target, mask;
  for (std::int64_t i = 0; i < m; ++i) {
    const auto [t, k] = target_of(static_cast<std::size_t>(b.frames[static_cast<std::size_t>(i)]),
                                  static_cast<std::size_t>(b.frames[static_cast<std::size_t>(m + i)]));
    target.push_back(t);
    mask.push_back(k);
  }
  const at::Tensor pred = head(b.h.narrow(0, 0, m) - b.h.narrow(0, m, m)).squeeze(1);
  const at::Tensor err = torch::nn::functional::smooth_l1_loss(
      pred, torch::tensor(target), torch::nn::functional::SmoothL1LossFuncOptions().reduction(torch::kNone).beta(beta));
  const at::Tensor mk = torch::tensor(mask);
  return (err * mk).sum() / mk.sum().clamp_min(1.0);
}

// Window displacement: the probe's move along the scan from I_t-D to I_t (recorded positions, both
// frames in translating phases), a linear map of h(I_t) - h(I_t-D) (smooth L1 on the clipped move).
class DisplacementObjective : public Objective {
 public:
  DisplacementObjective(const PretrainEncoderOptions& o, std::int64_t width)
      : weight_(o.window_weight > 0 ? o.displacement_weight : 0.0),
        beta_(o.displacement_beta),
        scale_mm_(o.position_scale_mm),
        head_(torch::nn::LinearOptions(width, 1).bias(false)) {}
  const char* name() const override { return "displacement"; }
  double weight() const override { return weight_; }
  std::vector<at::Tensor> parameters() const override { return parameters_of({head_.ptr().get()}); }
  at::Tensor loss(const FrameStore& s, const Batch& b) override {
    return window_difference_loss(head_, b, beta_, [&](std::size_t last, std::size_t first) {
      const bool moving = translating(s.phase[last]) && translating(s.phase[first]);
      return std::pair<float, float>{
          static_cast<float>(std::clamp((s.position_mm[last] - s.position_mm[first]) / scale_mm_, -1.0, 1.0)),
          moving ? 1.0f : 0.0f};
    });
  }
  void describe(const PretrainEncoderOptions& o, nlohmann::json& t) const override {
    t["displacement_weight"] = o.displacement_weight;
  }

 private:
  double weight_, beta_, scale_mm_;
  torch::nn::Linear head_;
};

// Window dilation (ours): how the lumen's area changed from I_t-D to I_t (log2 of the ratio, frames.h5
// lumen_area_mm2; both frames translating and showing lumen), a linear map of h(I_t) - h(I_t-D)
// (smooth L1 on the clipped, scaled ratio).
class DilationObjective : public Objective {
 public:
  DilationObjective(const PretrainEncoderOptions& o, std::int64_t width)
      : weight_(o.window_weight > 0 ? o.dilation_weight : 0.0),
        beta_(o.dilation_beta),
        scale_(o.dilation_scale),
        head_(torch::nn::LinearOptions(width, 1).bias(false)) {}
  const char* name() const override { return "dilation"; }
  double weight() const override { return weight_; }
  std::vector<at::Tensor> parameters() const override { return parameters_of({head_.ptr().get()}); }
  at::Tensor loss(const FrameStore& s, const Batch& b) override {
    return window_difference_loss(head_, b, beta_, [&](std::size_t last, std::size_t first) {
      const double a = s.lumen_area_mm2[last], a0 = s.lumen_area_mm2[first];
      const bool usable = translating(s.phase[last]) && translating(s.phase[first]) && a > 0 && a0 > 0;
      return std::pair<float, float>{
          usable ? static_cast<float>(std::clamp(std::log2(a / a0) / scale_, -1.0, 1.0)) : 0.0f, usable ? 1.0f : 0.0f};
    });
  }
  void describe(const PretrainEncoderOptions& o, nlohmann::json& t) const override {
    t["dilation_weight"] = o.dilation_weight;
    t["dilation_scale"] = o.dilation_scale;
  }

 private:
  double weight_, beta_, scale_;
  torch::nn::Linear head_;
};

struct Objectives {
  std::vector<std::unique_ptr<Objective>> on;  // in the order the loss adds them
  std::vector<at::Tensor> parameters;          // their heads' parameters
};

// The objectives whose weight is on. Every head is built, on or off, in one fixed order (window,
// position, shape, displacement), so that turning one objective on leaves the others' initial
// weights as they were; the dilation head (added later) is built after them and only when on, so
// that runs without it keep every random stream they had. The loss adds the terms in the order
// window, displacement (which extends the window term), position, shape, dilation.
Objectives make_objectives(const PretrainEncoderOptions& o, std::int64_t width, int stages) {
  std::vector<std::unique_ptr<Objective>> built;  // in the order their heads are built
  built.push_back(std::make_unique<WindowObjective>(o, width, stages));
  built.push_back(std::make_unique<PositionObjective>(o, width, stages));
  built.push_back(std::make_unique<ShapeObjective>(o, width));
  built.push_back(std::make_unique<DisplacementObjective>(o, width));
  if (o.window_weight > 0 && o.dilation_weight > 0) built.push_back(std::make_unique<DilationObjective>(o, width));
  Objectives out;
  for (const auto& ob : built)
    if (ob->weight() > 0)
      for (auto& p : ob->parameters()) out.parameters.push_back(p);
  for (const std::size_t i : {0, 3, 1, 2, 4})
    if (i < built.size() && built[i]->weight() > 0) out.on.push_back(std::move(built[i]));
  return out;
}

}  // namespace

void augment_frame(std::uint8_t* d, std::int64_t h, std::int64_t w, const PretrainEncoderOptions& o, Rng rng) {
  const bool flip = o.augment_flip && rng.bernoulli(0.5);
  const auto shift = [&] {
    return o.augment_shift_px
               ? static_cast<std::int64_t>(rng.uniform_int(2 * o.augment_shift_px + 1)) - o.augment_shift_px
               : std::int64_t{0};
  };
  const std::int64_t dy = shift(), dx = shift();
  const double gain = o.augment_gain > 0 ? rng.uniform(1.0 - o.augment_gain, 1.0 + o.augment_gain) : 1.0;
  // Drawn last, and only when on, so runs without it keep their streams.
  const double zoom = o.augment_scale > 0 ? rng.uniform(1.0 - o.augment_scale, 1.0 + o.augment_scale) : 1.0;
  const double ramp = o.augment_depth_gain > 0 ? rng.uniform(-o.augment_depth_gain, o.augment_depth_gain) : 0.0;
  if (!flip && dy == 0 && dx == 0 && gain == 1.0 && zoom == 1.0 && ramp == 0.0) return;
  const std::vector<std::uint8_t> src(d, d + h * w);
  const std::uint8_t* s = src.data();
  // Zoom about the footprint centre (row 0, middle column), as a larger or smaller neck would
  // image, then shift and mirror; bilinear, zero outside (exact pixel copies when zoom is 1).
  const double cx = 0.5 * static_cast<double>(w);
  auto at = [&](std::int64_t y, std::int64_t x) {
    return (y >= 0 && y < h && x >= 0 && x < w) ? static_cast<double>(s[y * w + x]) : 0.0;
  };
  for (std::int64_t y = 0; y < h; ++y)
    for (std::int64_t x = 0; x < w; ++x) {
      const double sx0 = static_cast<double>(x - dx), sxm = flip ? static_cast<double>(w - 1) - sx0 : sx0;
      const double fy = (static_cast<double>(y - dy) + 0.5) / zoom - 0.5, fx = (sxm + 0.5 - cx) / zoom + cx - 0.5;
      const auto y0 = static_cast<std::int64_t>(std::floor(fy)), x0 = static_cast<std::int64_t>(std::floor(fx));
      const double ay = fy - static_cast<double>(y0), ax = fx - static_cast<double>(x0);
      const double v = (1 - ay) * ((1 - ax) * at(y0, x0) + ax * at(y0, x0 + 1)) +
                       ay * ((1 - ax) * at(y0 + 1, x0) + ax * at(y0 + 1, x0 + 1));
      // The depth ramp brightens or darkens echoes linearly from the skin (-ramp / 2) to the
      // bottom row (+ramp / 2), as another attenuation or TGC slope would; black stays black.
      const double r =
          v > 0 ? ramp * (static_cast<double>(y) / static_cast<double>(std::max<std::int64_t>(1, h - 1)) - 0.5) : 0.0;
      d[y * w + x] = static_cast<std::uint8_t>(std::clamp(v * gain + r + 0.5, 0.0, 255.0));
    }
}

BoundaryOffsets boundary_offsets(const FrameTrack& t, int stages, double scale_mm) {
  const std::size_t n = t.stage.size();
  RAGRUSS_CHECK(t.phase.size() == n && t.subject.size() == n && t.scan.size() == n && t.step.size() == n &&
                    t.position_mm.size() == n,
                "boundary_offsets: stage, phase, subject, scan, step and position_mm differ in length");
  RAGRUSS_CHECK(scale_mm > 0, "boundary_offsets: scale_mm must be > 0");
  auto moving = [&](std::size_t i) { return translating(t.phase[i]); };
  std::vector<std::size_t> order(n);
  for (std::size_t i = 0; i < n; ++i) order[i] = i;
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    return std::tie(t.subject[a], t.scan[a], t.step[a]) < std::tie(t.subject[b], t.scan[b], t.step[b]);
  });
  BoundaryOffsets r;
  r.boundaries = std::max(stages - 1, 1);
  std::map<std::pair<int, int>, std::pair<double, int>> crossing;  // (subject, k) -> (sum of midpoints, count)
  for (std::size_t j = 1; j < n; ++j) {
    const std::size_t a = order[j - 1], b = order[j];
    if (t.subject[a] != t.subject[b] || t.scan[a] != t.scan[b] || t.step[b] != t.step[a] + 1) continue;
    if (!moving(a) || t.phase[a] != t.phase[b] || t.stage[b] != t.stage[a] + 1 || t.stage[a] < 1 ||
        t.stage[a] > r.boundaries)
      continue;
    auto& c = crossing[{t.subject[a], t.stage[a] - 1}];
    c.first += 0.5 * (t.position_mm[a] + t.position_mm[b]);
    c.second += 1;
  }
  r.offset.assign(n * static_cast<std::size_t>(r.boundaries), 0.0f);
  r.mask.assign(r.offset.size(), 0.0f);
  for (const auto& [key, c] : crossing) {
    const double boundary = c.first / c.second;
    for (std::size_t i = 0; i < n; ++i)
      if (t.subject[i] == key.first && moving(i)) {
        const std::size_t at = i * static_cast<std::size_t>(r.boundaries) + static_cast<std::size_t>(key.second);
        r.offset[at] = static_cast<float>(std::clamp((t.position_mm[i] - boundary) / scale_mm, -1.0, 1.0));
        r.mask[at] = 1.0f;
      }
  }
  return r;
}

// The model training starts from: a fresh one of `architecture`, or a copy of the `init` encoder
// (its own architecture, or its own at init_patch_size).
struct StartingModel {
  vision::VisionConfig config;
  vision::ClipVisionTransformer model{nullptr};
  bool resized = false;  // init's patch grid resized to init_patch_size
};

StartingModel starting_model(const PretrainEncoderOptions& o) {
  RAGRUSS_CHECK(o.init_patch_size == 0 || !o.init.empty(),
                "init_patch_size: " << o.init_patch_size << " needs an init encoder (init is empty)");
  std::optional<vision::VisionEncoder> init;
  if (!o.init.empty()) init = vision::VisionEncoder::load(o.init);
  StartingModel start;
  vision::VisionConfig& vc = start.config;
  vc = init ? init->config() : vision::load_vision_config_yaml(resolve_path(o.architecture));
  start.resized = init && o.init_patch_size > 0 && o.init_patch_size != vc.patch_size;
  if (start.resized) {
    RAGRUSS_CHECK(
        o.init_patch_size <= vc.image_size,
        "init_patch_size: " << o.init_patch_size << " is larger than the init encoder's image_size " << vc.image_size);
    vc.patch_size = o.init_patch_size;
  }
  start.model = vision::ClipVisionTransformer(vc);
  start.model->init_random(o.seed);
  if (start.resized) {
    vision::load_resized_patch_grid(*start.model, init->model());
    RAGRUSS_LOG(info, "pretrain-encoder: " << o.init << " resized from patch " << init->config().patch_size << " ("
                                           << init->config().grid() << " x " << init->config().grid() << ") to patch "
                                           << vc.patch_size << " (" << vc.grid() << " x " << vc.grid() << ")");
  } else if (init) {
    checkpoint::load_into(*start.model, checkpoint::state_of(init->model()));
  }
  return start;
}

// Linear probes of the frozen feature token, fit on training subjects, scored on test subjects:
// per frame (stage of the image) and, with the training windows (the window objective), per window
// of dataset A (the retriever's decision). Sets result's probe accuracies.
void probe_encoder(vision::ClipVisionTransformer& model, int layer, const vision::PreprocessConfig& pre,
                   FrameStore& store, const WindowSet* wtrain, const fs::path& dataset_dir,
                   const PretrainEncoderOptions& o, PretrainEncoderResult& result) {
  auto stages_of = [&](const std::vector<std::int64_t>& frames) {
    std::vector<std::int64_t> y;
    for (auto f : frames) y.push_back(store.stage[static_cast<std::size_t>(f)] - 1);
    return torch::tensor(y, torch::kLong);
  };
  const auto probe_train = sample_frames(store, 0, o.probe_frames, o.seed + 1);
  const auto probe_test = sample_frames(store, 1, o.probe_frames, o.seed + 1);
  const at::Tensor xtr = feature_tokens(model, load_pixels(store, probe_train, pre), layer, o.batch_size);
  const at::Tensor xte = probe_test.empty()
                             ? torch::empty({0, xtr.size(1)})
                             : feature_tokens(model, load_pixels(store, probe_test, pre), layer, o.batch_size);
  const ProbeResult frame_probe = linear_probe(
      xtr, stages_of(probe_train), xte, probe_test.empty() ? torch::empty({0}, torch::kLong) : stages_of(probe_test),
      store.stages, o.probe_steps);
  result.probe_train_accuracy = frame_probe.train;
  result.probe_test_accuracy = frame_probe.test;
  if (wtrain) {
    const WindowSet wtest = read_windows(dataset_dir, "test", store);
    auto window_features = [&](const WindowSet& w, const std::vector<std::int64_t>& ids, std::vector<std::int64_t>& y) {
      std::vector<std::int64_t> frames, prev;
      for (auto id : ids) frames.push_back(w.last[static_cast<std::size_t>(id)]);
      for (auto id : ids) frames.push_back(w.first[static_cast<std::size_t>(id)]);
      for (auto id : ids) {
        prev.push_back(w.prev[static_cast<std::size_t>(id)]);
        y.push_back(w.stage[static_cast<std::size_t>(id)] - 1);
      }
      const at::Tensor f = feature_tokens(model, load_pixels(store, frames, pre), layer, o.batch_size);
      const std::int64_t m = static_cast<std::int64_t>(ids.size());
      return window_input(f.narrow(0, 0, m), f.narrow(0, m, m), prev, store.stages);
    };
    auto all_or_sample = [&](const WindowSet& w) {
      return sample_balanced(w.stage, store.stages, o.probe_frames, o.seed + 2);
    };
    std::vector<std::int64_t> ytr, yte;
    const at::Tensor wxtr = window_features(*wtrain, all_or_sample(*wtrain), ytr);
    const auto test_ids = all_or_sample(wtest);
    const at::Tensor wxte = test_ids.empty() ? torch::empty({0, wxtr.size(1)}) : window_features(wtest, test_ids, yte);
    const ProbeResult wp = linear_probe(wxtr, torch::tensor(ytr, torch::kLong), wxte, torch::tensor(yte, torch::kLong),
                                        store.stages, o.probe_steps);
    result.window_probe_train_accuracy = wp.train;
    result.window_probe_test_accuracy = wp.test_balanced;
    RAGRUSS_LOG(info, "pretrain-encoder: window probe, test subjects: accuracy " << wp.test << ", averaged over stages "
                                                                                 << wp.test_balanced);
  }
}

PretrainEncoderResult pretrain_encoder(const fs::path& dataset_dir, const fs::path& out_dir,
                                       const PretrainEncoderOptions& o) {
  const auto t0 = std::chrono::steady_clock::now();
  FrameStore store = open_store(dataset_dir);
  const bool windows = o.window_weight > 0;
  const bool positions = o.position_weight > 0;
  const bool displacements = windows && o.displacement_weight > 0;
  RAGRUSS_CHECK(windows || o.displacement_weight == 0,
                "displacement_weight: " << o.displacement_weight << " needs the window objective (window_weight > 0)");
  if (positions || displacements) read_position_targets(store, o.position_scale_mm);
  const bool shapes = o.shape_weight > 0;
  if (shapes) read_shape_targets(store, o.shape_scale);
  RAGRUSS_CHECK(windows || o.dilation_weight == 0,
                "dilation_weight: " << o.dilation_weight << " needs the window objective (window_weight > 0)");
  if (windows && o.dilation_weight > 0) read_lumen_areas(store);

  StartingModel start = starting_model(o);
  const vision::VisionConfig vc = start.config;
  const bool resize = start.resized;
  vision::ClipVisionTransformer model = start.model;
  const auto pre = vision::PreprocessConfig::for_image_size(vc.image_size);
  const int layer = model->resolve_layer(o.layer);

  // Training items: frames, or dataset A windows (two frames each: I_t and I_t-D).
  WindowSet wtrain;
  std::vector<std::int64_t> items;
  if (windows) {
    wtrain = read_windows(dataset_dir, "train", store);
    if (o.balance_stages) {
      items = sample_balanced(wtrain.stage, store.stages, o.max_windows, o.seed);
    } else {
      const std::vector<std::int32_t> one(wtrain.size(), 1);  // a single class: a plain seeded sample
      items = sample_balanced(one, 1, o.max_windows, o.seed);
    }
    RAGRUSS_CHECK(!items.empty(), dataset_dir.string() << "/a.h5: no training windows");
  } else {
    items = o.balance_stages ? sample_balanced_frames(store, o.max_frames, o.seed)
                             : sample_frames(store, 0, o.max_frames, o.seed);
    RAGRUSS_CHECK(!items.empty(), dataset_dir.string() << "/frames.h5: no training-subject frames");
  }
  const std::int64_t per_step = windows ? std::max(1, o.batch_size / 2) : o.batch_size;
  RAGRUSS_LOG(info, "pretrain-encoder: " << items.size()
                                         << (windows ? " training windows (2 frames each), " : " training frames, ")
                                         << o.epochs << " epochs" << (o.init.empty() ? "" : ", from " + o.init));

  torch::manual_seed(mix64(o.seed ^ 0x68656164ULL));
  torch::nn::Linear head(vc.hidden_size, o.projection_dim);
  at::Tensor texts = torch::randn({store.stages, o.projection_dim}) * o.text_init_std;
  texts.set_requires_grad(true);
  Objectives objectives = make_objectives(o, vc.hidden_size, store.stages);
  std::vector<at::Tensor> params = model->parameters();
  for (auto& p : head->parameters()) params.push_back(p);
  params.push_back(texts);
  params.insert(params.end(), objectives.parameters.begin(), objectives.parameters.end());
  torch::optim::AdamW opt(params, torch::optim::AdamWOptions(o.lr).weight_decay(o.weight_decay));

  const std::int64_t n = static_cast<std::int64_t>(items.size());
  const std::int64_t steps_per_epoch = (n + per_step - 1) / per_step;
  train::CosineSchedule schedule{o.lr, 0.0, o.warmup_fraction, steps_per_epoch * o.epochs};
  Progress progress("pretrain-encoder", static_cast<std::uint64_t>(steps_per_epoch * o.epochs), "steps");
  PretrainEncoderResult result;
  (windows ? result.train_windows : result.train_frames) = n;
  std::int64_t step = 0;
  model->train();
  for (int epoch = 0; epoch < o.epochs; ++epoch) {
    std::vector<std::int64_t> order(items);
    Rng rng(o.seed, {0x65706f63ULL, static_cast<std::uint64_t>(epoch)});
    for (std::size_t i = order.size() - 1; i > 0; --i) std::swap(order[i], order[rng.uniform_int(i + 1)]);
    double epoch_loss = 0;
    std::vector<double> epoch_objective_loss(objectives.on.size(), 0.0);
    for (std::int64_t b = 0; b < steps_per_epoch; ++b, ++step) {
      const std::int64_t lo = b * per_step, hi = std::min(n, lo + per_step);
      std::vector<std::int64_t> ids(order.begin() + lo, order.begin() + hi);
      std::sort(ids.begin(), ids.end());  // sequential reads
      // Frames of the batch: the items themselves, or every window's I_t then every window's I_t-D.
      Batch batch;
      std::vector<std::int64_t> keys;
      if (windows) {
        for (auto id : ids) batch.frames.push_back(wtrain.last[static_cast<std::size_t>(id)]);
        for (auto id : ids) batch.frames.push_back(wtrain.first[static_cast<std::size_t>(id)]);
        for (int r = 0; r < 2; ++r) keys.insert(keys.end(), ids.begin(), ids.end());
        for (auto id : ids) {
          batch.prev.push_back(wtrain.prev[static_cast<std::size_t>(id)]);
          batch.window_labels.push_back(wtrain.stage[static_cast<std::size_t>(id)] - 1);
        }
        batch.windows = static_cast<std::int64_t>(ids.size());
      } else {
        batch.frames = ids;
      }
      std::vector<std::int64_t> labels;
      for (auto f : batch.frames) labels.push_back(store.stage[static_cast<std::size_t>(f)] - 1);
      const Rng augment_rng(o.seed, {0x61756721ULL, static_cast<std::uint64_t>(epoch)});
      const at::Tensor pixels = load_pixels(store, batch.frames, pre, &o, &augment_rng, windows ? &keys : nullptr);
      for (auto& g : opt.param_groups()) g.options().set_lr(schedule.lr(step));
      batch.h = model->hidden_state(pixels, layer).select(1, 0);
      const at::Tensor z =
          torch::nn::functional::normalize(head(batch.h), torch::nn::functional::NormalizeFuncOptions().dim(1));
      const at::Tensor t =
          torch::nn::functional::normalize(texts, torch::nn::functional::NormalizeFuncOptions().dim(1));
      at::Tensor loss = torch::nn::functional::cross_entropy(torch::matmul(z, t.t()) / o.temperature,
                                                             torch::tensor(labels, torch::kLong));
      epoch_loss += loss.item<double>();
      for (std::size_t i = 0; i < objectives.on.size(); ++i) {
        const at::Tensor term = objectives.on[i]->loss(store, batch);
        epoch_objective_loss[i] += term.item<double>();
        loss = loss + objectives.on[i]->weight() * term;
      }
      opt.zero_grad();
      loss.backward();
      opt.step();
      progress.tick();
    }
    result.final_loss = epoch_loss / steps_per_epoch;
    std::string terms;
    for (std::size_t i = 0; i < objectives.on.size(); ++i) {
      const double mean = epoch_objective_loss[i] / steps_per_epoch;
      result.final_objective_loss[objectives.on[i]->name()] = mean;
      terms += std::string(" ") + objectives.on[i]->name() + " loss " + std::to_string(mean);
    }
    RAGRUSS_LOG(info, "pretrain-encoder: epoch " << epoch + 1 << " loss " << result.final_loss << terms);
  }
  progress.finish();

  probe_encoder(model, layer, pre, store, windows ? &wtrain : nullptr, dataset_dir, o, result);
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  nlohmann::json training{{"objective", windows ? "image-to-stage-text InfoNCE + window stage cross-entropy"
                                                : "image-to-stage-text InfoNCE"},
                          {"layer", o.layer},
                          {"final_loss", result.final_loss},
                          {"probe_train_accuracy", result.probe_train_accuracy},
                          {"probe_test_accuracy", result.probe_test_accuracy}};
  if (windows) {
    training["train_windows"] = n;
    training["window_probe_test_accuracy"] = result.window_probe_test_accuracy;
  } else {
    training["train_frames"] = n;
  }
  for (const auto& ob : objectives.on) {
    ob->describe(o, training);
    training[std::string("final_") + ob->name() + "_loss"] = result.final_objective_loss.at(ob->name());
  }
  if (!o.init.empty()) training["init"] = o.init;
  if (resize) training["init_patch_size"] = o.init_patch_size;
  result.files = vision::write_hf_folder(out_dir, *model, vc, {{"ragruss_training", training}});
  return result;
}

PretrainEncoderResult run_pretrain_encoder(const PretrainEncoderRequest& request) {
  const PretrainEncoderOptions& o = request.options;
  RunManifest manifest("pretrain-encoder", request.out_dir, o.seed);
  manifest.write_config(config::to_yaml(o));
  const auto r = pretrain_encoder(request.dataset_dir, request.out_dir, o);
  manifest.add_input(request.dataset_dir / "frames.h5");
  if (o.window_weight > 0) manifest.add_input(request.dataset_dir / "a.h5");
  for (const auto& f : r.files) manifest.add_output(f);
  manifest.info() = {{"train_frames", r.train_frames},
                     {"train_windows", r.train_windows},
                     {"final_loss", r.final_loss},
                     {"final_window_loss", r.final_loss_of("window")},
                     {"final_position_loss", r.final_loss_of("position")},
                     {"final_shape_loss", r.final_loss_of("shape")},
                     {"final_dilation_loss", r.final_loss_of("dilation")},
                     {"final_displacement_loss", r.final_loss_of("displacement")},
                     {"linear_probe_train_accuracy", r.probe_train_accuracy},
                     {"linear_probe_test_accuracy", r.probe_test_accuracy},
                     {"window_probe_train_accuracy", r.window_probe_train_accuracy},
                     {"window_probe_test_accuracy", r.window_probe_test_accuracy},
                     {"seconds", r.seconds}};
  manifest.finish();
  return r;
}

}  // namespace ragruss::features
