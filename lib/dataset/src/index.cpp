#include <algorithm>
#include <map>
#include <numeric>
#include <set>

#include "ragruss/core/error.h"
#include "ragruss/core/rng.h"
#include "ragruss/dataset/dataset.h"
#include "ragruss/workflow/workflow.h"

namespace ragruss::dataset {

namespace {
// Stream keys: each random choice of the dataset step draws from its own stream.
constexpr std::uint64_t kSplitKey = 0x5350'4c49'54ULL;      // "SPLIT"
constexpr std::uint64_t kTripletKey = 0x5452'4950'4cULL;    // "TRIPL"
constexpr std::uint64_t kBoundaryKey = 0x4244'5259ULL;      // "BDRY"
constexpr std::uint64_t kRulePreviousKey = 0x5250'5256ULL;  // "RPRV"

std::string join(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += (s.empty() ? "" : ", ") + x;
  return s;
}
}  // namespace

const char* split_name(Split s) { return s == Split::train ? "train" : s == Split::test ? "test" : "unused"; }

std::vector<Split> resolve_split(const std::vector<std::string>& subjects, const SplitOptions& o, std::uint64_t seed) {
  const std::size_t n = subjects.size();
  std::map<std::string, std::size_t> by_name;
  for (std::size_t i = 0; i < n; ++i) by_name[subjects[i]] = i;
  auto check_known = [&](const std::vector<std::string>& list, const char* key) {
    for (std::size_t i = 0; i < list.size(); ++i)
      RAGRUSS_CHECK(by_name.count(list[i]), "split." << key << "[" << i << "]: unknown subject \"" << list[i]
                                                     << "\" (the demos hold: " << join(subjects) << ")");
  };
  check_known(o.train_subjects, "train_subjects");
  check_known(o.test_subjects, "test_subjects");
  // -1: in neither split (only possible with two explicit lists).
  std::vector<int> assigned(n, -1);
  if (!o.test_subjects.empty() || !o.train_subjects.empty()) {
    for (const auto& s : o.test_subjects) assigned[by_name[s]] = 1;
    for (const auto& s : o.train_subjects) {
      RAGRUSS_CHECK(assigned[by_name[s]] != 1,
                    "split: subject \"" << s << "\" is in both train_subjects and test_subjects");
      assigned[by_name[s]] = 0;
    }
    if (o.train_subjects.empty())
      for (auto& a : assigned)
        if (a < 0) a = 0;
    if (o.test_subjects.empty())
      for (auto& a : assigned)
        if (a < 0) a = 1;
  } else {
    RAGRUSS_CHECK(static_cast<std::size_t>(o.train_count + o.test_count) == n,
                  "split: train_count " << o.train_count << " + test_count " << o.test_count << " = "
                                        << o.train_count + o.test_count << " subjects, but the demos hold " << n
                                        << " (set split.train_count and split.test_count, or list the subjects)");
    std::vector<std::size_t> order(n);
    std::iota(order.begin(), order.end(), 0);
    Rng rng(seed, {kSplitKey});
    for (std::size_t i = n; i > 1; --i) std::swap(order[i - 1], order[rng.uniform_int(i)]);  // Fisher-Yates
    for (std::size_t k = 0; k < n; ++k) assigned[order[k]] = k < static_cast<std::size_t>(o.test_count) ? 1 : 0;
  }
  const auto train = std::count(assigned.begin(), assigned.end(), 0);
  const auto test = std::count(assigned.begin(), assigned.end(), 1);
  RAGRUSS_CHECK(train > 0, "split: the train split is empty");
  RAGRUSS_CHECK(test > 0, "split: the test split is empty");
  std::vector<Split> out;
  for (int a : assigned) out.push_back(a == 1 ? Split::test : a == 0 ? Split::train : Split::unused);
  return out;
}

std::vector<int> boundary_distances(const std::vector<int>& stages) {
  const int n = static_cast<int>(stages.size());
  std::vector<int> out(stages.size(), TripletEntry::kNoBoundary);
  // Two sweeps: the steps to the last change before a frame and to the first change after it.
  int last_change = -1;  // index of the first frame of the current run
  for (int i = 1; i < n; ++i) {
    if (stages[i] != stages[i - 1]) last_change = i;
    if (last_change >= 0) out[i] = i - last_change + 1;
  }
  int next_change = -1;  // index of the last frame before a change
  for (int i = n - 2; i >= 0; --i) {
    if (stages[i] != stages[i + 1]) next_change = i;
    if (next_change >= 0) out[i] = std::min(out[i], next_change - i + 1);
  }
  return out;
}

std::vector<Triplet> sample_triplets(const std::vector<TripletEntry>& entries, const TripletOptions& o,
                                     std::uint64_t seed) {
  const std::size_t n = entries.size();
  // Entries sorted by (stage, subject): each stage and each (stage, subject) is one contiguous block,
  // so "same stage, other subject" and "other stage" are two blocks each, sampled without rejection.
  std::vector<std::int64_t> sorted(n);
  std::iota(sorted.begin(), sorted.end(), 0);
  std::stable_sort(sorted.begin(), sorted.end(), [&](std::int64_t a, std::int64_t b) {
    return std::tie(entries[a].stage, entries[a].subject) < std::tie(entries[b].stage, entries[b].subject);
  });
  std::map<int, std::pair<std::size_t, std::size_t>> stage_block;
  std::map<std::pair<int, int>, std::pair<std::size_t, std::size_t>> subject_block;
  for (std::size_t k = 0; k < n; ++k) {
    const auto& e = entries[sorted[k]];
    auto [it, fresh] = stage_block.try_emplace(e.stage, k, k + 1);
    if (!fresh) it->second.second = k + 1;
    auto [jt, fresh2] = subject_block.try_emplace({e.stage, e.subject}, k, k + 1);
    if (!fresh2) jt->second.second = k + 1;
  }
  // Uniform pick from [0, total) minus the block [b, e).
  auto pick_outside = [&](Rng& rng, std::size_t b, std::size_t e, std::size_t lo, std::size_t hi) {
    const std::size_t outside = (hi - lo) - (e - b);
    const std::size_t k = rng.uniform_int(outside);
    return sorted[k < b - lo ? lo + k : e + (k - (b - lo))];
  };
  // Transition triplets: per stage, the entries within boundary_steps of a boundary.
  std::map<int, std::vector<std::int64_t>> near;
  if (o.boundary_fraction > 0)
    for (std::size_t i = 0; i < n; ++i)
      if (entries[i].boundary_distance <= o.boundary_steps)
        near[entries[i].stage].push_back(static_cast<std::int64_t>(i));
  // A uniform draw from `pools` (concatenated) of an entry of another subject than `subject`, or -1
  // when 64 draws find none.
  auto pick_near = [&](Rng& rng, const std::vector<const std::vector<std::int64_t>*>& pools, int subject) {
    std::size_t total = 0;
    for (const auto* p : pools) total += p->size();
    for (int attempt = 0; total > 0 && attempt < 64; ++attempt) {
      std::size_t k = rng.uniform_int(total);
      for (const auto* p : pools) {
        if (k < p->size()) {
          const std::int64_t e = (*p)[k];
          if (entries[static_cast<std::size_t>(e)].subject != subject) return e;
          break;
        }
        k -= p->size();
      }
    }
    return std::int64_t(-1);
  };
  const std::vector<std::int64_t> none;
  auto near_of = [&](int stage) -> const std::vector<std::int64_t>* {
    auto it = near.find(stage);
    return it == near.end() ? &none : &it->second;
  };
  std::vector<Triplet> out(n * o.per_entry);
  for (std::size_t i = 0; i < n; ++i) {
    const auto& a = entries[i];
    const auto [sb, se] = stage_block.at(a.stage);
    const auto [vb, ve] = subject_block.at({a.stage, a.subject});
    RAGRUSS_CHECK(se - sb > ve - vb,
                  "triplets: every training entry of stage "
                      << a.stage << " comes from one subject; positives need the same stage from another volume");
    RAGRUSS_CHECK(n > se - sb,
                  "triplets: every training entry has stage " << a.stage << "; negatives need another stage");
    // Adjacent stages (harder negatives): the blocks of stage - 1 and stage + 1 that exist.
    std::vector<std::pair<std::size_t, std::size_t>> adjacent;
    for (int s : {a.stage - 1, a.stage + 1}) {
      auto it = stage_block.find(s);
      if (it != stage_block.end()) adjacent.push_back(it->second);
    }
    Rng rng(seed, {kTripletKey, static_cast<std::uint64_t>(i)});
    // Its own stream, so that the other draws are the same with the option on or off.
    Rng boundary_rng(seed, {kBoundaryKey, static_cast<std::uint64_t>(i)});
    const bool at_boundary = o.boundary_fraction > 0 && a.boundary_distance <= o.boundary_steps;
    for (int t = 0; t < o.per_entry; ++t) {
      Triplet& tr = out[i * o.per_entry + t];
      tr.positive = pick_outside(rng, vb, ve, sb, se);
      if (!adjacent.empty() && rng.bernoulli(o.adjacent_negative_fraction)) {
        std::size_t total = 0;
        for (const auto& b : adjacent) total += b.second - b.first;
        std::size_t k = rng.uniform_int(total);
        for (const auto& b : adjacent) {
          if (k < b.second - b.first) {
            tr.negative = sorted[b.first + k];
            break;
          }
          k -= b.second - b.first;
        }
      } else {
        tr.negative = pick_outside(rng, sb, se, 0, n);
      }
      // The plain draw above always happens, so the other rows stay the draws without the option.
      if (at_boundary && boundary_rng.bernoulli(o.boundary_fraction)) {
        const std::int64_t p = pick_near(boundary_rng, {near_of(a.stage)}, a.subject);
        const std::int64_t q = pick_near(boundary_rng, {near_of(a.stage - 1), near_of(a.stage + 1)}, a.subject);
        if (p >= 0 && q >= 0) {
          tr.positive = p;
          tr.negative = q;
        }
      }
    }
  }
  return out;
}

void apply_label_delay(const std::vector<int>& delay_steps, std::vector<int>& stages, std::vector<int>& apis) {
  RAGRUSS_CHECK(stages.size() == apis.size(),
                "apply_label_delay: " << stages.size() << " stages, " << apis.size() << " APIs");
  const std::vector<int> rule_stages = stages;
  for (std::size_t k = 1; k < rule_stages.size(); ++k) {
    const int s = rule_stages[k];
    if (s == rule_stages[k - 1] || s < 0 || static_cast<std::size_t>(s) >= delay_steps.size()) continue;
    // Frame k enters stage s: it and the next delay - 1 frames of s keep the label of frame k - 1.
    const int from_stage = stages[k - 1], from_api = apis[k - 1];
    for (std::size_t j = k;
         j < rule_stages.size() && j < k + static_cast<std::size_t>(delay_steps[s]) && rule_stages[j] == s; ++j) {
      stages[j] = from_stage;
      apis[j] = from_api;
    }
  }
}

DatasetIndex build_index(const std::vector<demo::SubjectFrames>& demos_in, const Recipe& recipe,
                         const workflow::Workflow& wf, std::uint64_t seed) {
  RAGRUSS_CHECK(!demos_in.empty(), "dataset: no demonstrations");
  std::vector<const demo::SubjectFrames*> demos;
  for (const auto& d : demos_in) demos.push_back(&d);
  std::sort(demos.begin(), demos.end(), [](auto* a, auto* b) { return a->subject < b->subject; });
  DatasetIndex idx;
  for (int s = 1; s <= wf.stage_count(); ++s) idx.stage_names.push_back(wf.stage(s).name);
  for (const auto& a : wf.apis()) idx.api_names.push_back(a.name);
  for (std::size_t i = 0; i < demos.size(); ++i) {
    const auto& d = *demos[i];
    RAGRUSS_CHECK(i == 0 || d.subject != demos[i - 1]->subject,
                  "dataset: subject \"" << d.subject << "\" appears twice");
    RAGRUSS_CHECK(d.stage_names == idx.stage_names,
                  "subject " << d.subject << ": its demonstrations were made with other workflow stages ("
                             << join(d.stage_names) << "); rerun `ragruss demos` with this workflow");
    RAGRUSS_CHECK(d.api_names == idx.api_names, "subject " << d.subject
                                                           << ": its demonstrations use other workflow APIs ("
                                                           << join(d.api_names) << ")");
    idx.subjects.push_back(d.subject);
  }
  idx.subject_split = resolve_split(idx.subjects, recipe.split, seed);
  idx.window_frames = recipe.window_frames;
  const int n = recipe.window_frames;
  std::vector<int> delay(static_cast<std::size_t>(wf.stage_count()) + 1, 0);  // Recipe::label_delay_steps by stage
  for (const auto& [name, steps] : recipe.label_delay_steps) {
    const int s = wf.find_stage(name);
    RAGRUSS_CHECK(s > 0,
                  "dataset: label_delay_steps." << name << ": unknown stage (known stages: " << wf.stage_list() << ")");
    delay[static_cast<std::size_t>(s)] = steps;
  }
  // Each stored frame's steps to a stage boundary of its scan (TripletEntry::boundary_distance).
  std::vector<int> boundary;
  for (std::size_t si = 0; si < demos.size(); ++si) {
    const auto& d = *demos[si];
    const Split split = idx.subject_split[si];
    if (split == Split::unused) continue;
    for (const auto& scan : d.scans) {
      RAGRUSS_CHECK(scan.frame_count >= n, "subject "
                                               << d.subject << ": scan " << scan.id << " has " << scan.frame_count
                                               << " frames, shorter than the window (window_frames = " << n << ")");
      const std::int64_t base = static_cast<std::int64_t>(idx.frames.size());
      std::vector<int> stages, apis;  // the windows' labels of each frame of the scan
      for (int k = 0; k < scan.frame_count; ++k) {
        StoreFrame f;
        f.subject = static_cast<int>(si);
        f.source_row = scan.first_frame + k;
        f.record = d.frames[scan.first_frame + k];
        stages.push_back(f.record.stage);
        apis.push_back(f.record.next_api);
        idx.frames.push_back(f);
      }
      const std::vector<int> rule_stages = stages;
      if (split == Split::train) apply_label_delay(delay, stages, apis);
      const auto distances = boundary_distances(stages);
      boundary.insert(boundary.end(), distances.begin(), distances.end());
      // The window [first, last] of this scan; previous_stage < 0: that of the frame before `last`.
      auto add_window = [&](std::int64_t first, std::int64_t last, int start_step, int previous_stage) {
        Window w;
        w.first_frame = first;
        w.last_frame = last;
        if (previous_stage < 0) {
          // Recipe::label_delay_rule_previous: where the delay moved the previous stage, the rules' one on a share.
          const auto k = static_cast<std::size_t>(last - 1 - base);
          previous_stage = stages[k];
          if (rule_stages[k] != stages[k] && recipe.label_delay_rule_previous > 0.0 &&
              Rng(seed, {kRulePreviousKey, idx.train.size()}).bernoulli(recipe.label_delay_rule_previous))
            previous_stage = rule_stages[k];
        }
        w.previous_stage = previous_stage;
        w.stage = stages[static_cast<std::size_t>(last - base)];
        w.next_api = apis[static_cast<std::size_t>(last - base)];
        w.subject = static_cast<int>(si);
        w.scan = scan.id;
        w.start_step = start_step;
        (split == Split::train ? idx.train : idx.test).push_back(w);
      };
      // The examination's first steps (Recipe::start_windows): the earlier frame clamped to the scan's
      // first, as the closed loop pairs them, and no previous stage at the very first.
      if (recipe.start_windows && scan.offset_steps == 0)
        for (int t = 0; t + 1 < n; ++t) add_window(base, base + t, 0, t > 0 ? -1 : 0);
      for (int start = 0; start + n <= scan.frame_count; ++start)
        add_window(base + start, base + start + n - 1, start, -1);
    }
  }
  std::vector<TripletEntry> entries;
  for (const auto& w : idx.train)
    entries.push_back({w.stage, w.subject, boundary[static_cast<std::size_t>(w.last_frame)]});
  idx.triplets = sample_triplets(entries, recipe.triplets, seed);
  idx.triplets_per_entry = recipe.triplets.per_entry;
  return idx;
}

}  // namespace ragruss::dataset
