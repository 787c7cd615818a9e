#include "ragruss/rag/train_retriever.h"

#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>

#include "ragruss/checkpoint/checkpoint.h"
#include "ragruss/core/config.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/log.h"
#include "ragruss/core/progress.h"
#include "ragruss/core/rng.h"
#include "ragruss/train/distributed.h"
#include "ragruss/train/schedule.h"
#include "ragruss/train/state.h"

namespace fs = std::filesystem;

namespace ragruss::rag {

template <class V>
void RetrieverTrainOptions::fields(V& v) {
  v("model", model);
  v("lr", lr, config::positive());
  v("weight_decay", weight_decay, config::non_negative());
  v("epochs", epochs, config::between(1, 1000000));
  v("batch_size", batch_size, config::between(1, 1 << 20));
  v("val_batch_size", val_batch_size, config::between(1, 1 << 20));
  v("warmup_fraction", warmup_fraction, config::Range{0.0, 1.0, false, true});
  v("margin", margin, config::positive());
  v("mining", mining, config::one_of({"none", "batch_hard", "semi_hard"}));
  v("triplets_per_anchor", triplets_per_anchor, config::one_of({"one", "all"}));
  v("nearest_negatives", nearest_negatives, config::between(0, 4096));
  v("balance_stages", balance_stages);
  v("proxy_weight", proxy_weight, config::non_negative());
  v("proxy_scale", proxy_scale, config::positive());
  v("previous_stage_noise", previous_stage_noise, config::between(0.0, 1.0));
  v("previous_stage_noise_scope", previous_stage_noise_scope, config::one_of({"adjacent", "same_motion"}));
  v("holdout_folds", holdout_folds, config::between(0, 64));
  v("holdout_fold", holdout_fold, config::between(0, 63));
  v("checkpoint_every_steps", checkpoint_every_steps, config::between(1, 1 << 30));
  v("top_k", top_k, config::between(1, 64));
  v("backend", backend, config::one_of({"auto", "gloo", "nccl"}));
  v("seed", seed);
}
template void RetrieverTrainOptions::fields(config::detail::Reader&);
template void RetrieverTrainOptions::fields(config::detail::Writer&);

void RetrieverData::validate(const std::string& name) const {
  RAGRUSS_CHECK(size() > 0, name << " split is empty");
  RAGRUSS_CHECK(inputs.dim() == 2, name << ": inputs must be (N, D)");
  RAGRUSS_CHECK(stages.dim() == 1 && stages.size(0) == size(), name << ": stages must be (N)");
  RAGRUSS_CHECK(subjects.dim() == 1 && subjects.size(0) == size(), name << ": subjects must be (N)");
  if (triplets.defined()) {
    RAGRUSS_CHECK(triplets.dim() == 3 && triplets.size(0) == size() && triplets.size(2) == 2 && triplets.size(1) >= 1,
                  name << ": triplets must be (N, K, 2), got " << triplets.sizes());
    RAGRUSS_CHECK(triplets.min().item<std::int64_t>() >= 0 && triplets.max().item<std::int64_t>() < size(),
                  name << ": triplet index out of range");
  }
}

at::Tensor embed_all(ResMlp& model, const at::Tensor& inputs, int batch_size) {
  torch::NoGradGuard no_grad;
  const bool was_training = model->is_training();
  model->eval();
  std::vector<at::Tensor> parts;
  for (std::int64_t i = 0; i < inputs.size(0); i += batch_size)
    parts.push_back(model->forward(inputs.narrow(0, i, std::min<std::int64_t>(batch_size, inputs.size(0) - i))));
  if (was_training) model->train();
  return torch::cat(parts, 0);
}

namespace {

// Anchor order for an epoch and the triplet picked at each position: a function of (seed, epoch) only.
// `all` (triplets_per_anchor: all): n x k positions instead of n.
struct EpochPlan {
  std::vector<std::int64_t> order;
  std::vector<std::int64_t> choice;
};
EpochPlan plan_epoch(std::uint64_t seed, std::int64_t epoch, const at::Tensor& stages, std::int64_t k, bool balance,
                     bool all) {
  EpochPlan p;
  const std::int64_t n = stages.size(0), m = all ? n * k : n;
  Rng rng(seed, {0x7472706cULL, static_cast<std::uint64_t>(epoch)});
  p.order.resize(m);
  if (all && !balance) {
    // Every (anchor, triplet) pair once: a shuffled permutation of the n x k pairs.
    std::vector<std::int64_t> pair(m);
    for (std::int64_t i = 0; i < m; ++i) pair[i] = i;
    for (std::int64_t i = m - 1; i > 0; --i) std::swap(pair[i], pair[rng.uniform_int(i + 1)]);
    p.choice.resize(m);
    for (std::int64_t i = 0; i < m; ++i) {
      p.order[i] = pair[i] / k;
      p.choice[i] = pair[i] % k;
    }
    return p;
  }
  if (balance) {
    // m anchors drawn with replacement, each stage equally likely: P(a) = 1 / (S * count(stage[a])).
    auto st = stages.accessor<std::int64_t, 1>();
    std::map<std::int64_t, double> count;
    for (std::int64_t i = 0; i < n; ++i) count[st[i]] += 1.0;
    std::vector<double> cumulative(n);
    double total = 0.0;
    for (std::int64_t i = 0; i < n; ++i) cumulative[i] = total += 1.0 / count[st[i]];
    for (std::int64_t i = 0; i < m; ++i) {
      const double u = rng.uniform() * total;
      const auto it = std::upper_bound(cumulative.begin(), cumulative.end(), u);
      p.order[i] = std::min<std::int64_t>(n - 1, it - cumulative.begin());
    }
  } else {
    for (std::int64_t i = 0; i < n; ++i) p.order[i] = i;
    for (std::int64_t i = n - 1; i > 0; --i) std::swap(p.order[i], p.order[rng.uniform_int(i + 1)]);
  }
  p.choice.resize(m);  // the dataset triplet used at each position
  for (std::int64_t i = 0; i < m; ++i) p.choice[i] = static_cast<std::int64_t>(rng.uniform_int(k));
  return p;
}

// previous_stage_noise: row r of `anchors` (training row rows[r], global batch position first + r)
// gets, with probability p, the embedding of the stage before or after its previous stage (scope
// "same_motion": only one with the same motion phase and next API; neither: no swap). A function of
// (seed, step, batch position) only: the same on every rank and after a resume.
void swap_previous_stages(at::Tensor& anchors, const std::vector<std::int64_t>& rows, std::int64_t first,
                          const RetrieverData& train, const RetrieverTrainOptions& o, std::int64_t step) {
  const std::int64_t last_stage = train.stage_table.size(0) - 1, width = train.stage_table.size(1);
  const std::int64_t* prev = train.previous.data_ptr<std::int64_t>();
  const bool same_motion = o.previous_stage_noise_scope == "same_motion";
  const bool* next_same = same_motion ? train.same_motion_next.data_ptr<bool>() : nullptr;
  for (std::size_t r = 0; r < rows.size(); ++r) {
    const std::uint64_t h =
        mix64(mix64(o.seed ^ 0x9e5f1a7cULL) ^ (static_cast<std::uint64_t>(step) * 0x100000001b3ULL) ^
              static_cast<std::uint64_t>(first + static_cast<std::int64_t>(r)));
    if (static_cast<double>(h >> 11) * 0x1.0p-53 >= o.previous_stage_noise) continue;
    const std::int64_t was = prev[rows[r]];
    const auto allowed = [&](std::int64_t s) {
      if (s < 0 || s > last_stage) return false;
      return !same_motion || (was > 0 && s > 0 && next_same[std::min(s, was)]);
    };
    const std::int64_t preferred = (h & 1) ? was + 1 : was - 1, other = (h & 1) ? was - 1 : was + 1;
    const std::int64_t now = allowed(preferred) ? preferred : other;  // the other neighbour at the ends
    if (!allowed(now)) continue;
    anchors[static_cast<std::int64_t>(r)].narrow(0, anchors.size(1) - width, width).copy_(train.stage_table[now]);
  }
}

// For each anchor, a negative drawn uniformly from its `pool` most similar entries (cosine of the
// current embeddings) of another stage; a function of (weights, seed, epoch) only, so every rank
// and a resumed run draw the same. Returns (N) int64.
at::Tensor mine_nearest_negatives(ResMlp& model, const RetrieverData& train, int pool, int batch_size,
                                  std::uint64_t seed, std::int64_t epoch) {
  torch::NoGradGuard no_grad;
  const at::Tensor emb = torch::nn::functional::normalize(embed_all(model, train.inputs, batch_size),
                                                          torch::nn::functional::NormalizeFuncOptions().dim(1));
  const std::int64_t n = emb.size(0), chunk = 1024;
  const std::int64_t k = std::min<std::int64_t>(pool, n);
  at::Tensor out = torch::empty({n}, torch::kLong);
  auto out_a = out.accessor<std::int64_t, 1>();
  Rng rng(seed, {0x6d696e65ULL, static_cast<std::uint64_t>(epoch)});
  for (std::int64_t lo = 0; lo < n; lo += chunk) {
    const std::int64_t m = std::min(chunk, n - lo);
    at::Tensor s = torch::matmul(emb.narrow(0, lo, m), emb.t());  // (m, N)
    const at::Tensor same = train.stages.narrow(0, lo, m).unsqueeze(1) == train.stages.unsqueeze(0);
    s.masked_fill_(same, -std::numeric_limits<float>::infinity());
    const auto [val, idx] = torch::topk(s, k, 1);
    auto val_a = val.accessor<float, 2>();
    auto idx_a = idx.accessor<std::int64_t, 2>();
    for (std::int64_t i = 0; i < m; ++i) {
      std::int64_t valid = 0;
      while (valid < k && std::isfinite(val_a[i][valid])) ++valid;
      RAGRUSS_CHECK(valid > 0, "training entry " << lo + i << ": no entry of another stage to mine a negative from");
      out_a[lo + i] = idx_a[i][static_cast<std::int64_t>(rng.uniform_int(static_cast<std::uint64_t>(valid)))];
    }
  }
  return out;
}

// triplets_per_anchor: true for "all", false for "one", Error otherwise (for callers from code; the
// YAML reader checks the same list).
bool all_triplets(const std::string& triplets_per_anchor) {
  RAGRUSS_CHECK(triplets_per_anchor == "one" || triplets_per_anchor == "all",
                "triplets_per_anchor: \"" << triplets_per_anchor << "\" is not one of: one, all");
  return triplets_per_anchor == "all";
}

}  // namespace

std::vector<std::int64_t> epoch_anchor_order(const at::Tensor& stages, std::uint64_t seed, std::int64_t epoch,
                                             bool balance_stages) {
  return plan_epoch(seed, epoch, stages, 1, balance_stages, false).order;
}

EpochPositions epoch_positions(const at::Tensor& stages, std::int64_t triplets_per_row, std::uint64_t seed,
                               std::int64_t epoch, bool balance_stages, const std::string& triplets_per_anchor) {
  const bool all = all_triplets(triplets_per_anchor);
  RAGRUSS_CHECK(triplets_per_row >= 1, "epoch_positions: " << triplets_per_row << " triplets per row");
  auto p = plan_epoch(seed, epoch, stages, triplets_per_row, balance_stages, all);
  return {std::move(p.order), std::move(p.choice)};
}

namespace {

nlohmann::json validate_epoch(ResMlp& model, const RetrieverTrainOptions& o, const RetrieverData& train,
                              const RetrieverData& val) {
  torch::NoGradGuard no_grad;
  const at::Tensor db = embed_all(model, train.inputs, o.val_batch_size);
  const at::Tensor q = embed_all(model, val.inputs, o.val_batch_size);
  nlohmann::json out;
  if (val.triplets.defined()) {
    const at::Tensor pos = q.index_select(0, val.triplets.select(1, 0).select(1, 0));
    const at::Tensor neg = q.index_select(0, val.triplets.select(1, 0).select(1, 1));
    out["val_loss"] = triplet_loss(q, pos, neg, o.margin).item<double>();
  }
  const int k = static_cast<int>(std::min<std::int64_t>(o.top_k, db.size(0)));
  const at::Tensor scores =
      torch::matmul(torch::nn::functional::normalize(q, torch::nn::functional::NormalizeFuncOptions().dim(1)),
                    torch::nn::functional::normalize(db, torch::nn::functional::NormalizeFuncOptions().dim(1)).t());
  const at::Tensor idx = std::get<1>(torch::topk(scores, k, 1));
  const at::Tensor retrieved = train.stages.index({idx});
  const at::Tensor hit_raw = (retrieved == val.stages.unsqueeze(1)).to(at::kFloat);
  const at::Tensor hit = std::get<0>(torch::cummax(hit_raw, 1));
  for (int j = 0; j < k; ++j) out["val_top" + std::to_string(j + 1)] = hit.select(1, j).mean().item<double>();
  return out;
}

// One rank's share of a global batch: the rows of its (anchor, positive, negative) triplets.
struct ShardTriplets {
  std::vector<std::int64_t> anchors, positives, negatives;
  std::int64_t first = 0;   // the shard's first position in the epoch (previous_stage_noise draws by it)
  std::int64_t global = 0;  // the global batch's size
};

// The shard's loss, scaled by its share of the global batch (summed over ranks, then averaged, the
// gradients are the full batch's): the triplet loss, plus the mined and stage-proxy terms when on.
at::Tensor shard_loss(ResMlp& model, const RetrieverTrainOptions& o, const RetrieverData& train,
                      const at::Tensor& proxies, const ShardTriplets& t, std::int64_t step) {
  const auto idx = [](const std::vector<std::int64_t>& v) { return torch::tensor(v, torch::kLong); };
  // x * rows / global, in that order (the bits of the training before this function existed).
  const auto share = [&](const at::Tensor& x) {
    return x * static_cast<double>(t.anchors.size()) / static_cast<double>(t.global);
  };
  at::Tensor anchors = train.inputs.index_select(0, idx(t.anchors));
  if (o.previous_stage_noise > 0) swap_previous_stages(anchors, t.anchors, t.first, train, o, step);
  const at::Tensor ea = model->forward(anchors);
  const at::Tensor ep = model->forward(train.inputs.index_select(0, idx(t.positives)));
  const at::Tensor en = model->forward(train.inputs.index_select(0, idx(t.negatives)));
  at::Tensor loss = share(triplet_loss(ea, ep, en, o.margin));
  if (o.mining != "none") {
    const at::Tensor all = torch::cat({ea, ep, en});
    const at::Tensor all_idx = torch::cat({idx(t.anchors), idx(t.positives), idx(t.negatives)});
    loss = loss + share(mined_triplet_loss(all, train.stages.index_select(0, all_idx),
                                           train.subjects.index_select(0, all_idx), o.margin, o.mining));
  }
  if (proxies.defined()) {
    namespace F = torch::nn::functional;
    const auto unit = F::NormalizeFuncOptions().dim(1);
    const at::Tensor logits = o.proxy_scale * torch::matmul(F::normalize(ea, unit), F::normalize(proxies, unit).t());
    const at::Tensor target = train.stages.index_select(0, idx(t.anchors)) - 1;
    loss = loss + share(o.proxy_weight * F::cross_entropy(logits, target));
  }
  return loss;
}

// `options` with model.input_dim resolved from the training inputs (0 = derived), after checking that
// the data is what they train on.
RetrieverTrainOptions resolved_options(const RetrieverTrainOptions& options, const RetrieverData& train,
                                       const RetrieverData* validation) {
  train.validate("training");
  RAGRUSS_CHECK(train.triplets.defined(), "training split has no triplets");
  if (validation) validation->validate("validation");
  RetrieverTrainOptions o = options;
  if (o.model.input_dim == 0) o.model.input_dim = static_cast<int>(train.inputs.size(1));  // derived
  RAGRUSS_CHECK(
      train.inputs.size(1) == o.model.input_dim,
      "features give " << train.inputs.size(1) << "-d retriever inputs, model.input_dim is " << o.model.input_dim
                       << " (2 x vision width + stage embedding width; 0 or no key takes it from the features)");
  if (o.previous_stage_noise > 0) {
    RAGRUSS_CHECK(train.previous.defined() && train.previous.dim() == 1 && train.previous.size(0) == train.size() &&
                      train.stage_table.defined() && train.stage_table.dim() == 2,
                  "previous_stage_noise " << o.previous_stage_noise
                                          << ": the training split carries no previous stages and stage table");
    RAGRUSS_CHECK(train.stage_table.size(1) < train.inputs.size(1),
                  "previous_stage_noise: stage embeddings of width " << train.stage_table.size(1)
                                                                     << " in inputs of width " << train.inputs.size(1));
    if (o.previous_stage_noise_scope == "same_motion")
      RAGRUSS_CHECK(train.same_motion_next.defined() && train.same_motion_next.dim() == 1 &&
                        train.same_motion_next.scalar_type() == torch::kBool &&
                        train.same_motion_next.size(0) == train.stage_table.size(0),
                    "previous_stage_noise_scope same_motion: the training split carries no motion phases per stage");
  }
  return o;
}

// The mined negatives a checkpoint in the middle of epoch `epoch` was written with: (N) int64.
at::Tensor read_mined_negatives(const fs::path& file, std::int64_t epoch, std::int64_t entries) {
  RAGRUSS_CHECK(fs::exists(file), file.string() << ": missing (the checkpoint was written without mining?)");
  const auto f = checkpoint::read_safetensors(file);
  RAGRUSS_CHECK(f.metadata.count("epoch") && std::stoll(f.metadata.at("epoch")) == epoch,
                file.string() << ": belongs to another epoch than the checkpoint");
  at::Tensor mined = f.tensors.at("negatives").clone();
  RAGRUSS_CHECK(mined.size(0) == entries, file.string()
                                              << ": " << mined.size(0) << " negatives for " << entries << " entries");
  return mined;
}

// The stage proxies a checkpoint at `step` was written with, into `proxies` (their shape).
void read_proxies(const fs::path& ckpt_dir, std::int64_t step, at::Tensor& proxies) {
  const fs::path file = ckpt_dir / "proxies.safetensors";
  RAGRUSS_CHECK(fs::exists(file), file.string() << ": missing (the checkpoint was written with proxy_weight: 0)");
  const auto f = checkpoint::read_safetensors(file);
  RAGRUSS_CHECK(f.metadata.count("step") && std::stoll(f.metadata.at("step")) == step,
                file.string() << ": belongs to another step than the checkpoint (step " << step << "); remove "
                              << ckpt_dir.string() << " to start over");
  const at::Tensor saved = f.tensors.at("proxies");
  RAGRUSS_CHECK(saved.sizes() == proxies.sizes(),
                file.string() << ": proxies " << saved.sizes() << ", expected " << proxies.sizes());
  torch::NoGradGuard no_grad;
  proxies.copy_(saved);
}

// What a checkpoint holds besides the model and optimizer: the epoch's mined negatives and the stage
// proxies, each in its own file beside the state, written first (a kill between them leaves the
// previous state, which the step metadata of the proxies and the epoch of the negatives then refuse).
struct CheckpointExtras {
  at::Tensor mined;  // undefined without nearest_negatives
  std::int64_t mined_epoch = -1;
  at::Tensor proxies;  // undefined without proxy_weight
};

void write_checkpoint(const fs::path& ckpt_dir, ResMlp& model, torch::optim::Optimizer& optimizer, std::int64_t step,
                      std::int64_t steps_per_epoch, const nlohmann::json& extra, const CheckpointExtras& x) {
  if (x.mined.defined())
    checkpoint::write_safetensors(ckpt_dir / "mined_negatives.safetensors", {{"negatives", x.mined}},
                                  {{"format", "ragruss.mined_negatives"}, {"epoch", std::to_string(x.mined_epoch)}});
  if (x.proxies.defined())
    checkpoint::write_safetensors(ckpt_dir / "proxies.safetensors", {{"proxies", x.proxies.detach()}},
                                  {{"format", "ragruss.stage_proxies"}, {"step", std::to_string(step)}});
  train::save_state(ckpt_dir, *model, optimizer, {step, step / steps_per_epoch, extra});
}

}  // namespace

RetrieverTrainResult train_retriever(const RetrieverTrainOptions& options, const RetrieverData& train,
                                     const RetrieverData* validation, const fs::path& out_dir,
                                     train::ProcessGroup& group, std::int64_t max_steps) {
  const RetrieverTrainOptions o = resolved_options(options, train, validation);
  const auto& env = group.env();
  RAGRUSS_CHECK(o.batch_size >= env.world_size,
                "batch_size " << o.batch_size << " is smaller than the " << env.world_size << " processes");
  const bool writer = env.is_main();
  const fs::path ckpt_dir = out_dir / "checkpoint";
  if (writer) ensure_output_dir(out_dir);

  torch::manual_seed(static_cast<std::uint64_t>(mix64(o.seed)));
  ResMlp model(o.model);
  model->set_input_statistics(train.inputs);  // the same data on every rank: identical buffers
  // The stage proxies (proxy_weight > 0): trained with the model, kept beside its checkpoint.
  const std::int64_t stage_count = train.stages.max().item<std::int64_t>();
  at::Tensor proxies;
  if (o.proxy_weight > 0) proxies = (torch::randn({stage_count, o.model.output_dim}) * 0.1).requires_grad_();
  std::vector<at::Tensor> params = model->parameters();
  if (proxies.defined()) params.push_back(proxies);
  group.broadcast(params, 0);  // identical start on every rank
  torch::optim::AdamW optimizer(params, torch::optim::AdamWOptions(o.lr).weight_decay(o.weight_decay));

  const bool all_triplets_per_anchor = all_triplets(o.triplets_per_anchor);
  const std::int64_t n = train.size();
  // Positions (anchor, triplet) per epoch: every anchor once, or every (anchor, triplet) pair once.
  const std::int64_t positions = all_triplets_per_anchor ? n * train.triplets.size(1) : n;
  const std::int64_t steps_per_epoch = (positions + o.batch_size - 1) / o.batch_size;
  train::CosineSchedule schedule{o.lr, 0.0, o.warmup_fraction, steps_per_epoch * o.epochs};
  train::MetricsLog metrics(out_dir / "metrics.jsonl", writer);

  RetrieverTrainResult result;
  std::int64_t step = 0;
  double resumed_epoch_loss = 0.0;
  std::int64_t resumed_epoch_batches = 0;
  if (auto p = train::load_state(ckpt_dir, *model, optimizer)) {
    // A checkpoint of other training data (another --dataset, --extra-dataset added or dropped)
    // would silently continue on the wrong rows.
    RAGRUSS_CHECK(!p->extra.contains("entries") || p->extra.at("entries").get<std::int64_t>() == n,
                  ckpt_dir.string() << ": the checkpoint was written for " << p->extra.at("entries").get<std::int64_t>()
                                    << " training entries, this run has " << n << " (other datasets?); remove "
                                    << ckpt_dir.string() << " to start over");
    // Its steps count positions of epochs of another length under the other triplets_per_anchor.
    const std::string saved_tpa =
        p->extra.contains("triplets_per_anchor") ? p->extra.at("triplets_per_anchor").get<std::string>() : "one";
    RAGRUSS_CHECK(saved_tpa == o.triplets_per_anchor,
                  ckpt_dir.string() << ": the checkpoint was written with triplets_per_anchor: " << saved_tpa
                                    << ", this run has " << o.triplets_per_anchor << "; remove " << ckpt_dir.string()
                                    << " to start over");
    step = p->step;
    result.resumed = true;
    metrics.truncate_after(step);
    if (proxies.defined()) read_proxies(ckpt_dir, step, proxies);
    // What the steps before the checkpoint leave to the result and to the epoch's metrics record, so
    // that a resumed run reports what the uninterrupted one does (also when resumed at the last step).
    if (p->extra.contains("progress")) {
      const auto& g = p->extra.at("progress");
      result.final_train_loss = g.value("final_train_loss", 0.0);
      result.last_validation = g.value("last_validation", nlohmann::json());
      resumed_epoch_loss = g.value("epoch_loss", 0.0);
      resumed_epoch_batches = g.value("epoch_batches", std::int64_t{0});
    }
    RAGRUSS_LOG(info, "resuming retriever training at step " << step << " from " << ckpt_dir.string());
  } else {
    // No checkpoint yet: records a killed run wrote before its first checkpoint are redone.
    metrics.truncate_after(-1);
  }
  const std::int64_t total = steps_per_epoch * o.epochs;
  const std::int64_t stop = max_steps >= 0 ? std::min(total, max_steps) : total;
  Progress progress("train-retriever", static_cast<std::uint64_t>(total), "steps");
  progress.tick(static_cast<std::uint64_t>(step));
  const std::int64_t k_triplets = train.triplets.size(1);
  auto trip = train.triplets.contiguous();
  auto trip_a = trip.accessor<std::int64_t, 3>();

  model->train();
  double epoch_loss = resumed_epoch_loss;
  std::int64_t epoch_batches = resumed_epoch_batches;
  EpochPlan plan;
  std::int64_t plan_epoch_index = -1;
  // Mined negatives of the current epoch; saved beside each checkpoint, because a run resumed in the
  // middle of an epoch must use the ones mined from the epoch's starting weights.
  at::Tensor mined;
  const fs::path mined_file = ckpt_dir / "mined_negatives.safetensors";
  if (o.nearest_negatives > 0 && result.resumed && step % steps_per_epoch != 0)
    mined = read_mined_negatives(mined_file, step / steps_per_epoch, n);
  std::int64_t mined_epoch = mined.defined() ? step / steps_per_epoch : -1;
  while (step < stop) {
    const std::int64_t epoch = step / steps_per_epoch, batch = step % steps_per_epoch;
    if (plan_epoch_index != epoch) {
      plan = plan_epoch(o.seed, epoch, train.stages, k_triplets, o.balance_stages, all_triplets_per_anchor);
      plan_epoch_index = epoch;
    }
    if (o.nearest_negatives > 0 && mined_epoch != epoch) {
      mined = mine_nearest_negatives(model, train, o.nearest_negatives, o.val_batch_size, o.seed, epoch);
      mined_epoch = epoch;
    }
    const std::int64_t begin = batch * o.batch_size, end = std::min(positions, begin + o.batch_size);
    const std::int64_t global = end - begin;
    // This rank's shard of the global batch.
    const std::int64_t lo = begin + global * env.rank / env.world_size;
    const std::int64_t hi = begin + global * (env.rank + 1) / env.world_size;
    ShardTriplets shard;
    shard.first = lo;
    shard.global = global;
    const std::int64_t* mined_row = mined.defined() ? mined.data_ptr<std::int64_t>() : nullptr;  // (N) int64
    for (std::int64_t i = lo; i < hi; ++i) {
      const std::int64_t anchor = plan.order[i], c = plan.choice[i];
      shard.anchors.push_back(anchor);
      shard.positives.push_back(trip_a[anchor][c][0]);
      shard.negatives.push_back(mined_row ? mined_row[anchor] : trip_a[anchor][c][1]);
    }
    for (auto& g : optimizer.param_groups()) g.options().set_lr(schedule.lr(step));
    torch::manual_seed(mix64(o.seed ^ (0x5eedULL + static_cast<std::uint64_t>(step) * 0x9e37ULL)));
    optimizer.zero_grad();
    at::Tensor loss_sum = torch::zeros({});
    if (!shard.anchors.empty()) {
      loss_sum = shard_loss(model, o, train, proxies, shard, step);
      loss_sum.backward();
    }
    if (env.enabled()) {
      std::vector<at::Tensor> grads;
      for (auto& prm : params) {
        if (!prm.grad().defined()) prm.mutable_grad() = torch::zeros_like(prm);
        grads.push_back(prm.grad());
      }
      group.allreduce_mean(grads);
      for (auto& g : grads) g.mul_(env.world_size);
    }
    optimizer.step();
    ++step;
    progress.tick();
    epoch_loss += loss_sum.item<double>() * env.world_size;
    ++epoch_batches;
    result.final_train_loss = loss_sum.item<double>() * env.world_size;
    const bool epoch_end = step % steps_per_epoch == 0;
    if (epoch_end) {
      nlohmann::json rec{{"epoch", epoch + 1},
                         {"step", step},
                         {"lr", schedule.lr(step - 1)},
                         {"train_loss", epoch_batches ? epoch_loss / epoch_batches : 0.0}};
      if (validation && writer) {
        const auto v = validate_epoch(model, o, train, *validation);
        rec.update(v);
        result.last_validation = v;
      }
      metrics.write(rec);
      RAGRUSS_LOG(debug, rec.dump());
      epoch_loss = 0.0;
      epoch_batches = 0;
    }
    if (writer && (step % o.checkpoint_every_steps == 0 || step == stop))
      write_checkpoint(ckpt_dir, model, optimizer, step, steps_per_epoch,
                       {{"entries", n},
                        {"triplets_per_anchor", o.triplets_per_anchor},
                        {"progress",
                         {{"final_train_loss", result.final_train_loss},
                          {"last_validation", result.last_validation},
                          {"epoch_loss", epoch_loss},
                          {"epoch_batches", epoch_batches}}}},
                       {mined, mined_epoch, proxies});
  }
  progress.finish();
  result.steps = step;
  if (writer && step == total) save_retriever(out_dir, model);
  group.barrier();
  return result;
}

void save_retriever(const fs::path& dir, ResMlp& model) {
  ensure_output_dir(dir);
  checkpoint::write_safetensors(
      dir / kRetrieverWeightsFile, checkpoint::state_of(*model),
      {{"format", kRetrieverFormat}, {"format_version", std::to_string(kRetrieverFormatVersion)}});
  config::write_yaml(dir / kRetrieverOptionsFile, config::to_yaml(model->options()));
}

ResMlp load_retriever(const fs::path& dir) {
  return with_context("loading retriever " + dir.string(), [&] {
    const fs::path weights_file = dir / kRetrieverWeightsFile, options_file = dir / kRetrieverOptionsFile;
    for (const fs::path& f : {weights_file, options_file})
      RAGRUSS_CHECK_FOUND(fs::exists(f), f.string() << ": no such file (a retriever folder holds "
                                                    << kRetrieverWeightsFile << " and " << kRetrieverOptionsFile
                                                    << ", as ragruss train-retriever writes them)");
    auto weights = checkpoint::read_safetensors(weights_file);
    const auto meta = [&](const char* key) {
      const auto it = weights.metadata.find(key);
      return it == weights.metadata.end() ? std::string("(none)") : it->second;
    };
    RAGRUSS_CHECK(meta("format") == kRetrieverFormat,
                  weights_file.string() << ": format " << meta("format") << ", expected " << kRetrieverFormat
                                        << " (not a retriever written by ragruss train-retriever)");
    RAGRUSS_CHECK(meta("format_version") == std::to_string(kRetrieverFormatVersion),
                  weights_file.string() << ": format_version " << meta("format_version")
                                        << ", this ragruss reads version " << kRetrieverFormatVersion
                                        << " (train the retriever again)");
    ResMlpOptions options;
    config::read(config::load_file(options_file), options);
    ResMlp model(options);
    with_context(weights_file.string() + " against " + options_file.string(),
                 [&] { checkpoint::load_into(*model, weights.tensors); });
    model->eval();
    return model;
  });
}

}  // namespace ragruss::rag
