#include "ragruss/vlm/trainer.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <map>
#include <numeric>

#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/log.h"
#include "ragruss/core/progress.h"
#include "ragruss/core/rng.h"
#include "ragruss/train/distributed.h"
#include "ragruss/train/schedule.h"
#include "ragruss/train/state.h"

namespace fs = std::filesystem;

namespace ragruss::vlm {

namespace {

// The checkpoint's view of the trainable tensors: the same tensors, registered under names without
// dots, so train::save_state / load_state read and write them in place.
class TrainableState : public torch::nn::Module {
 public:
  TrainableState(const std::vector<std::string>& names, const std::vector<at::Tensor>& tensors) {
    for (std::size_t i = 0; i < names.size(); ++i) {
      std::string key = names[i];
      std::replace(key.begin(), key.end(), '.', '_');
      register_parameter(key, tensors[i], /*requires_grad=*/true);
    }
  }
};

// The epoch's sample order: a permutation that depends on (seed, epoch) only.
std::vector<std::int64_t> epoch_order(std::int64_t n, std::uint64_t seed, std::int64_t epoch) {
  std::vector<std::int64_t> order(static_cast<std::size_t>(n));
  std::iota(order.begin(), order.end(), 0);
  Rng rng(seed, {0x6f72646572ULL, static_cast<std::uint64_t>(epoch)});
  for (std::size_t i = order.size(); i > 1; --i) std::swap(order[i - 1], order[rng.uniform_int(i)]);
  return order;
}

}  // namespace

nlohmann::json TrainResult::to_json() const {
  return {{"steps", steps},
          {"final_train_loss", final_train_loss},
          {"first_validation_loss", first_validation_loss},
          {"last_validation_loss", last_validation_loss},
          {"resumed", resumed},
          {"seconds", seconds},
          {"tokens", tokens},
          {"samples", samples},
          {"tokens_per_second", seconds > 0 ? static_cast<double>(tokens_now) / seconds : 0.0},
          {"samples_per_second", seconds > 0 ? static_cast<double>(samples_now) / seconds : 0.0},
          {"complete", complete}};
}

std::vector<std::int64_t> even_subset(std::int64_t n, std::int64_t max) {
  std::vector<std::int64_t> out;
  const std::int64_t m = max > 0 ? std::min(n, max) : n;
  for (std::int64_t i = 0; i < m; ++i) out.push_back(m == n ? i : (i * n) / m);
  return out;
}

std::vector<std::int64_t> stratified_subset(const std::vector<int>& labels, std::int64_t max,
                                            std::int64_t min_per_label) {
  const auto n = static_cast<std::int64_t>(labels.size());
  if (max <= 0 || max >= n) return even_subset(n, 0);
  std::map<int, std::vector<std::int64_t>> rows;
  for (std::int64_t i = 0; i < n; ++i) rows[labels[static_cast<std::size_t>(i)]].push_back(i);
  std::map<int, std::int64_t> quota;
  std::int64_t left = max, spare = 0;
  for (const auto& [label, r] : rows) {
    quota[label] = std::min<std::int64_t>(static_cast<std::int64_t>(r.size()), min_per_label);
    left -= quota[label];
    spare += static_cast<std::int64_t>(r.size()) - quota[label];
  }
  RAGRUSS_CHECK(left >= 0, "min_per_stage " << min_per_label << " over " << rows.size()
                                            << " stages asks for more than max_samples " << max);
  // Shares of `left` in proportion to each label's remaining rows: floors, then largest remainders.
  std::vector<std::pair<std::int64_t, int>> remainders;  // (remainder numerator, label)
  std::int64_t given = 0;
  for (const auto& [label, r] : rows) {
    const std::int64_t cap = static_cast<std::int64_t>(r.size()) - quota[label];
    const std::int64_t share = spare > 0 ? (left * cap) / spare : 0;
    quota[label] += share;
    given += share;
    remainders.push_back({spare > 0 ? (left * cap) % spare : 0, label});
  }
  std::stable_sort(remainders.begin(), remainders.end(),
                   [](const auto& a, const auto& b) { return a.first > b.first; });
  for (std::size_t j = 0; given < left && j < remainders.size(); ++j, ++given) ++quota[remainders[j].second];
  std::vector<std::int64_t> out;
  for (const auto& [label, r] : rows)
    if (quota[label] > 0)
      for (auto j : even_subset(static_cast<std::int64_t>(r.size()), quota[label]))
        out.push_back(r[static_cast<std::size_t>(j)]);
  std::sort(out.begin(), out.end());
  return out;
}

std::int64_t planned_steps(const TrainOptions& o, std::int64_t samples) {
  const std::int64_t per_epoch = (samples + o.batch_size - 1) / o.batch_size;
  const std::int64_t total = per_epoch * o.epochs;
  return o.max_steps > 0 ? std::min(total, o.max_steps) : total;
}

TrainResult run_training(const TrainOptions& o, TrainingProblem& p, const fs::path& out_dir, train::ProcessGroup& group,
                         std::int64_t stop_after_steps) {
  RAGRUSS_CHECK(p.train_samples > 0, p.name << ": no training samples");
  RAGRUSS_CHECK(p.parameters.size() == p.parameter_names.size() && !p.parameters.empty(),
                p.name << ": nothing to train");
  const auto& env = group.env();
  RAGRUSS_CHECK(o.batch_size >= env.world_size,
                p.name << ": batch_size " << o.batch_size << " is smaller than the " << env.world_size << " processes");
  const bool writer = env.is_main();
  if (writer) ensure_output_dir(out_dir);
  const fs::path ckpt_dir = out_dir / "checkpoint";

  group.broadcast(p.parameters, 0);  // identical start on every rank
  torch::optim::AdamW optimizer(p.parameters, torch::optim::AdamWOptions(o.lr).weight_decay(o.weight_decay));
  TrainableState state(p.parameter_names, p.parameters);

  const std::int64_t n = p.train_samples;
  const std::int64_t steps_per_epoch = (n + o.batch_size - 1) / o.batch_size;
  const std::int64_t total = planned_steps(o, n);
  train::CosineSchedule schedule{o.lr, o.min_lr, o.warmup_fraction, total};
  train::MetricsLog metrics(out_dir / "metrics.jsonl", writer);

  TrainResult result;
  std::int64_t step = 0;
  struct Window {
    double loss = 0.0;
    std::int64_t steps = 0, tokens = 0;
  } resumed_window;
  if (auto saved = train::load_state(ckpt_dir, state, optimizer)) {
    const std::string was = saved->extra.value("fingerprint", std::string());
    RAGRUSS_CHECK(was == p.fingerprint, ckpt_dir.string() << ": the checkpoint was written with other options or data ("
                                                          << "fingerprint " << was.substr(0, 12) << " against "
                                                          << p.fingerprint.substr(0, 12) << "); remove "
                                                          << ckpt_dir.string() << " or use another --out");
    step = saved->step;
    result.resumed = true;
    metrics.truncate_after(step);
    // What the steps before the checkpoint leave to the result and to the next metrics record, so that
    // a resumed run reports what the uninterrupted one does (also when resumed at the last step).
    if (saved->extra.contains("progress")) {
      const auto& g = saved->extra.at("progress");
      result.final_train_loss = g.value("final_train_loss", 0.0);
      result.first_validation_loss = g.value("first_validation_loss", -1.0);
      result.last_validation_loss = g.value("last_validation_loss", -1.0);
      result.tokens = g.value("tokens", std::int64_t{0});
      result.samples = g.value("samples", std::int64_t{0});
      resumed_window = {g.value("window_loss", 0.0), g.value("window_steps", std::int64_t{0}),
                        g.value("window_tokens", std::int64_t{0})};
    }
    RAGRUSS_LOG(info, p.name << ": resuming at step " << step << " of " << total << " from " << ckpt_dir.string());
  } else {
    // A fresh start: records of a run killed before its first checkpoint go, or they would repeat.
    metrics.truncate_after(-1);
    if (writer && p.validation_loss) {
      result.first_validation_loss = p.validation_loss();
      metrics.write({{"step", 0}, {"val_loss", result.first_validation_loss}});
    }
  }
  const std::int64_t stop = stop_after_steps >= 0 ? std::min(total, stop_after_steps) : total;
  Progress progress(p.name, static_cast<std::uint64_t>(total), "steps");
  progress.tick(static_cast<std::uint64_t>(step));
  const auto start = std::chrono::steady_clock::now();
  std::vector<std::int64_t> order;
  std::int64_t order_epoch = -1;
  double window_loss = resumed_window.loss;
  std::int64_t window_steps = resumed_window.steps, window_tokens = resumed_window.tokens;
  while (step < stop) {
    const std::int64_t epoch = step / steps_per_epoch, batch = step % steps_per_epoch;
    if (order_epoch != epoch) {
      order = epoch_order(n, o.seed, epoch);
      order_epoch = epoch;
    }
    const std::int64_t begin = batch * o.batch_size, end = std::min(n, begin + o.batch_size);
    const std::int64_t global = end - begin;
    const std::int64_t lo = begin + global * env.rank / env.world_size;
    const std::int64_t hi = begin + global * (env.rank + 1) / env.world_size;
    for (auto& g : optimizer.param_groups()) g.options().set_lr(schedule.lr(step));
    const std::uint64_t step_seed =
        mix64(o.seed ^ (0x7374657000ULL + static_cast<std::uint64_t>(step) * 0x9e3779b9ULL));
    torch::manual_seed(step_seed);
    if (p.before_step) p.before_step(step_seed);
    optimizer.zero_grad();
    double step_loss = 0.0;
    std::int64_t step_tokens = 0;
    for (std::int64_t m = lo; m < hi; m += o.micro_batch_size) {
      std::vector<std::int64_t> micro(order.begin() + m, order.begin() + std::min(hi, m + o.micro_batch_size));
      std::int64_t labelled = 0, tokens = 0;
      at::Tensor loss = p.loss(micro, labelled, tokens);
      RAGRUSS_CHECK(std::isfinite(loss.item<double>()), p.name << ": the loss is not finite at step " << step);
      // Sample-weighted mean over the global batch: averaged gradients x world size = the full batch's.
      const double weight = static_cast<double>(micro.size()) / static_cast<double>(global);
      (loss * weight).backward();
      step_loss += loss.item<double>() * weight;
      step_tokens += tokens;
    }
    if (env.enabled()) {
      std::vector<at::Tensor> grads;
      for (auto& prm : p.parameters) {
        if (!prm.grad().defined()) prm.mutable_grad() = torch::zeros_like(prm);
        grads.push_back(prm.grad());
      }
      group.allreduce_mean(grads);
      for (auto& g : grads) g.mul_(env.world_size);
      std::vector<at::Tensor> stats{torch::tensor({step_loss, static_cast<double>(step_tokens)}, torch::kDouble)};
      group.allreduce_mean(stats);
      step_loss = stats[0][0].item<double>() * env.world_size;
      step_tokens = static_cast<std::int64_t>(stats[0][1].item<double>() * env.world_size + 0.5);
    }
    if (o.clip_grad_norm > 0) torch::nn::utils::clip_grad_norm_(p.parameters, o.clip_grad_norm);
    optimizer.step();
    ++step;
    progress.tick();
    result.final_train_loss = step_loss;
    result.tokens += step_tokens;
    result.samples += global;
    result.tokens_now += step_tokens;
    result.samples_now += global;
    window_loss += step_loss;
    window_tokens += step_tokens;
    ++window_steps;
    const bool epoch_end = step % steps_per_epoch == 0 || step == total;
    const bool validate = o.validate_every_steps > 0 ? step % o.validate_every_steps == 0 || step == total : epoch_end;
    if (validate || step % 10 == 0) {
      const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      nlohmann::json rec{{"step", step},
                         {"epoch", static_cast<double>(step) / steps_per_epoch},
                         {"lr", schedule.lr(step - 1)},
                         {"train_loss", window_loss / window_steps},
                         {"tokens", window_tokens},
                         {"tokens_per_second", seconds > 0 ? result.tokens_now / seconds : 0.0}};
      if (validate && writer && p.validation_loss) {
        result.last_validation_loss = p.validation_loss();
        rec["val_loss"] = result.last_validation_loss;
        RAGRUSS_LOG(info, p.name << ": step " << step << "/" << total << " train loss " << window_loss / window_steps
                                 << ", validation loss " << result.last_validation_loss);
      }
      metrics.write(rec);
      window_loss = 0.0;
      window_steps = 0;
      window_tokens = 0;
    }
    if (writer && (step % o.checkpoint_every_steps == 0 || step == stop))
      train::save_state(ckpt_dir, state, optimizer,
                        {step,
                         step / steps_per_epoch,
                         {{"fingerprint", p.fingerprint},
                          {"progress",
                           {{"final_train_loss", result.final_train_loss},
                            {"first_validation_loss", result.first_validation_loss},
                            {"last_validation_loss", result.last_validation_loss},
                            {"tokens", result.tokens},
                            {"samples", result.samples},
                            {"window_loss", window_loss},
                            {"window_steps", window_steps},
                            {"window_tokens", window_tokens}}}}});
  }
  progress.finish();
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  result.steps = step;
  result.complete = step == total;
  if (result.complete && writer && p.validation_loss && result.last_validation_loss < 0)
    result.last_validation_loss = p.validation_loss();
  group.barrier();
  return result;
}

}  // namespace ragruss::vlm
