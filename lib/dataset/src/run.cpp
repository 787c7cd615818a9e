// The `ragruss dataset` step (files and manifest) and the LLaVA export.
#include <algorithm>
#include <map>

#include "ragruss/core/config.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/log.h"
#include "ragruss/core/manifest.h"
#include "ragruss/core/parallel.h"
#include "ragruss/core/progress.h"
#include "ragruss/core/resources.h"
#include "ragruss/dataset/dataset.h"
#include "ragruss/h5/h5.h"
#include "ragruss/sim/frame_png.h"
#include "ragruss/workflow/workflow.h"

namespace fs = std::filesystem;

namespace ragruss::dataset {

namespace {

using h5::DatasetOptions;
using h5::DType;

DatasetOptions table(std::size_t rows, std::vector<std::uint64_t> rest = {}) {
  DatasetOptions o;
  o.chunk = {std::max<std::uint64_t>(1, std::min<std::uint64_t>(rows, 4096))};
  for (auto r : rest) o.chunk.push_back(r);
  o.deflate_level = 4;
  return o;
}

std::vector<std::string> phase_names() {
  std::vector<std::string> v;
  for (int p = 0; p < demo::kMotionPhaseCount; ++p) v.push_back(demo::phase_name(static_cast<demo::MotionPhase>(p)));
  return v;
}

void write_root_attributes(h5::File& f, const char* format, int version, const DatasetIndex& idx) {
  f.set_attribute("/", "format", std::string(format));
  f.set_attribute("/", "format_version", std::int64_t{version});
  f.set_attribute("/", "subjects", idx.subjects);
  f.set_attribute("/", "stage_names", idx.stage_names);
  f.set_attribute("/", "api_names", idx.api_names);
  f.set_attribute("/", "phase_names", phase_names());
  f.set_attribute("/", "window_frames", std::int64_t{idx.window_frames});
}

// The frame store: every frame referenced by a window, once; images copied chunk by chunk.
void write_frame_store(const fs::path& path, const DatasetIndex& idx, const std::vector<fs::path>& sources, int rows,
                       int columns, int deflate_level) {
  write_atomically(path, [&](const fs::path& tmp) {
    h5::File f = h5::File::create(tmp);
    write_root_attributes(f, kFrameStoreFormat, kFrameStoreFormatVersion, idx);
    const std::size_t n = idx.frames.size();
    DatasetOptions img;
    img.chunk = {1, static_cast<std::uint64_t>(rows), static_cast<std::uint64_t>(columns)};
    img.deflate_level = deflate_level;
    h5::Dataset images = f.create_dataset(
        "images", DType::u8, {n, static_cast<std::uint64_t>(rows), static_cast<std::uint64_t>(columns)}, img);
    const std::size_t frame_bytes = static_cast<std::size_t>(rows) * columns;
    // Frames of one subject are contiguous in the store.
    std::size_t i = 0;
    Progress progress("frame store", n, "frames");
    while (i < n) {
      const int subject = idx.frames[i].subject;
      std::size_t end = i;
      while (end < n && idx.frames[end].subject == subject) ++end;
      h5::File src = h5::File::open(sources[subject]);
      h5::Dataset src_images = src.open_dataset("images");
      RAGRUSS_CHECK(src_images.shape().size() == 3 && src_images.shape()[1] == static_cast<std::uint64_t>(rows) &&
                        src_images.shape()[2] == static_cast<std::uint64_t>(columns),
                    sources[subject].string() << ": images: expected (N, " << rows << ", " << columns << ")");
      if (src_images.one_row_chunks() && src_images.deflate_only() && images.one_row_chunks()) {
        // Compressed chunks copy as they are: no decompression, no recompression.
        for (std::size_t k = i; k < end; ++k)
          images.write_chunk_raw(k, src_images.read_chunk_raw(idx.frames[k].source_row));
      } else {
        std::vector<std::uint8_t> pixels(frame_bytes);
        for (std::size_t k = i; k < end; ++k) {
          src_images.read_rows(idx.frames[k].source_row, 1, pixels.data());
          images.write_rows(k, 1, pixels.data());
        }
      }
      progress.tick(end - i);
      i = end;
    }
    progress.finish();
    auto col = [&](auto get, auto tag) {
      using T = decltype(tag);
      std::vector<T> v;
      v.reserve(n);
      for (const auto& fr : idx.frames) v.push_back(static_cast<T>(get(fr)));
      return v;
    };
    f.write("subject", {n}, col([](const StoreFrame& s) { return s.subject; }, std::int32_t{}), table(n));
    f.write("split", {n},
            col([&](const StoreFrame& s) { return static_cast<int>(idx.subject_split[s.subject]); }, std::int8_t{}),
            table(n));
    f.write("source_row", {n}, col([](const StoreFrame& s) { return s.source_row; }, std::int32_t{}), table(n));
    f.write("scan", {n}, col([](const StoreFrame& s) { return s.record.scan; }, std::int32_t{}), table(n));
    f.write("step", {n}, col([](const StoreFrame& s) { return s.record.step; }, std::int32_t{}), table(n));
    f.write("stage", {n}, col([](const StoreFrame& s) { return s.record.stage; }, std::int32_t{}), table(n));
    f.write("next_api", {n}, col([](const StoreFrame& s) { return s.record.next_api; }, std::int32_t{}), table(n));
    f.write("phase", {n}, col([](const StoreFrame& s) { return static_cast<int>(s.record.phase); }, std::int32_t{}),
            table(n));
    f.write("rotation_deg", {n}, col([](const StoreFrame& s) { return s.record.rotation_deg; }, double{}), table(n));
    // The lumen shape columns, when the demonstrations recorded them for every frame.
    if (std::all_of(idx.frames.begin(), idx.frames.end(),
                    [](const StoreFrame& s) { return s.record.lumen_components >= 0; }) &&
        n > 0) {
      f.write("lumen_components", {n},
              col([](const StoreFrame& s) { return s.record.lumen_components; }, std::int32_t{}), table(n));
      f.write("lumen_elongation", {n}, col([](const StoreFrame& s) { return s.record.lumen_elongation; }, float{}),
              table(n));
      f.write("lumen_gap_mm", {n}, col([](const StoreFrame& s) { return s.record.lumen_gap_mm; }, float{}), table(n));
    }
    if (n > 0 && std::all_of(idx.frames.begin(), idx.frames.end(),
                             [](const StoreFrame& s) { return s.record.lumen_area_mm2 >= 0; }))
      f.write("lumen_area_mm2", {n}, col([](const StoreFrame& s) { return s.record.lumen_area_mm2; }, float{}),
              table(n));
    std::vector<double> pose, pos;
    for (const auto& fr : idx.frames) {
      pose.insert(pose.end(), fr.record.probe_to_world.begin(), fr.record.probe_to_world.end());
      pos.insert(pos.end(), fr.record.position_mm.begin(), fr.record.position_mm.end());
    }
    f.write("pose", {n, 4, 4}, pose, table(n, {4, 4}));
    f.write("position_mm", {n, 3}, pos, table(n, {3}));
    std::vector<std::int8_t> subject_split;
    for (auto s : idx.subject_split) subject_split.push_back(static_cast<std::int8_t>(s));
    f.create_group("subjects");
    f.write_strings("subjects/name", idx.subjects);
    f.write("subjects/split", {subject_split.size()}, subject_split);
    f.close();
  });
}

void write_entries(h5::File& f, const std::string& group, const std::vector<Window>& w) {
  const std::size_t n = w.size();
  f.create_group(group);
  auto col = [&](auto get, auto tag) {
    using T = decltype(tag);
    std::vector<T> v;
    v.reserve(n);
    for (const auto& x : w) v.push_back(static_cast<T>(get(x)));
    return v;
  };
  f.write(group + "/first_frame", {n}, col([](const Window& x) { return x.first_frame; }, std::int64_t{}), table(n));
  f.write(group + "/last_frame", {n}, col([](const Window& x) { return x.last_frame; }, std::int64_t{}), table(n));
  f.write(group + "/previous_stage", {n}, col([](const Window& x) { return x.previous_stage; }, std::int32_t{}),
          table(n));
  f.write(group + "/stage", {n}, col([](const Window& x) { return x.stage; }, std::int32_t{}), table(n));
  f.write(group + "/next_api", {n}, col([](const Window& x) { return x.next_api; }, std::int32_t{}), table(n));
  f.write(group + "/subject", {n}, col([](const Window& x) { return x.subject; }, std::int32_t{}), table(n));
  f.write(group + "/scan", {n}, col([](const Window& x) { return x.scan; }, std::int32_t{}), table(n));
  f.write(group + "/start_step", {n}, col([](const Window& x) { return x.start_step; }, std::int32_t{}), table(n));
}

void write_dataset_a(const fs::path& path, const DatasetIndex& idx) {
  write_atomically(path, [&](const fs::path& tmp) {
    h5::File f = h5::File::create(tmp);
    write_root_attributes(f, kDatasetAFormat, kDatasetAFormatVersion, idx);
    f.set_attribute("/", "triplets_per_entry", std::int64_t{idx.triplets_per_entry});
    f.set_attribute("/", "frames", static_cast<std::int64_t>(idx.frames.size()));  // rows of frames.h5 (and features)
    write_entries(f, "train", idx.train);
    write_entries(f, "test", idx.test);
    std::vector<std::int64_t> t;
    t.reserve(idx.triplets.size() * 2);
    for (const auto& x : idx.triplets) {
      t.push_back(x.positive);
      t.push_back(x.negative);
    }
    const std::uint64_t per = static_cast<std::uint64_t>(idx.triplets_per_entry);
    f.write("train/triplets", {idx.train.size(), per, 2}, t, table(idx.train.size(), {per, 2}));
    f.close();
  });
}

void write_jsonl(const fs::path& path, const std::vector<nlohmann::ordered_json>& samples) {
  std::string text;
  for (const auto& s : samples) text += s.dump() + "\n";
  write_file_atomic(path, text);
}

nlohmann::ordered_json stage_counts_json(const std::vector<std::string>& names, const std::vector<long>& counts) {
  nlohmann::ordered_json j = nlohmann::ordered_json::object();
  for (std::size_t s = 0; s < names.size(); ++s) j[names[s]] = counts[s];
  return j;
}

}  // namespace

std::vector<std::string> demo_subjects(const fs::path& demos_dir) {
  RAGRUSS_CHECK_FOUND(fs::is_directory(demos_dir), demos_dir.string() << ": demos folder not found");
  RAGRUSS_CHECK(fs::exists(demos_dir / "manifest.json"),
                demos_dir.string() << ": no manifest.json (an unfinished `ragruss demos` run, or not a demos folder)");
  const auto m = nlohmann::json::parse(read_text_file(demos_dir / "manifest.json"), nullptr, false);
  const std::string step =
      m.is_object() && m.contains("step") && m["step"].is_string() ? m["step"].get<std::string>() : "";
  RAGRUSS_CHECK(step == "demos", demos_dir.string() << ": manifest.json is from step \"" << step
                                                    << "\", not `ragruss demos` (pass the demos output folder)");
  // The subjects of that run (not whatever folders lie around from earlier runs).
  RAGRUSS_CHECK(m.contains("info") && m["info"].contains("per_subject") && m["info"]["per_subject"].is_object(),
                demos_dir.string() << ": manifest.json: info.per_subject is missing");
  std::vector<std::string> names;
  for (const auto& [name, _] : m["info"]["per_subject"].items()) {
    const fs::path f = demos_dir / name / "frames.h5";
    RAGRUSS_CHECK_FOUND(fs::exists(f),
                        f.string() << ": file not found (listed in " << (demos_dir / "manifest.json").string() << ")");
    names.push_back(name);
  }
  std::sort(names.begin(), names.end());
  RAGRUSS_CHECK(!names.empty(), demos_dir.string() << ": the demos run holds no subjects");
  return names;
}

DatasetCounts run_dataset(const DatasetRequest& o) {
  const fs::path recipe_path = resolve_path(o.recipe_file.string());
  Recipe recipe =
      with_context("recipe " + recipe_path.string(), [&] { return load_recipe(recipe_path, o.recipe_sets); });
  const workflow::Workflow wf = workflow::Workflow::load(resolve_path(recipe.workflow));
  recipe.check_against(wf, recipe_path.string());
  if (o.seed_given) recipe.seed = o.seed;
  const std::uint64_t seed = recipe.seed;

  std::vector<fs::path> sources;
  for (const std::string& name : demo_subjects(o.demos_dir)) sources.push_back(o.demos_dir / name / "frames.h5");
  std::sort(sources.begin(), sources.end());

  std::vector<demo::SubjectFrames> meta(sources.size());
  parallel_for(sources.size(), o.threads,
               [&](std::size_t i, int) { meta[i] = demo::read_subject_frames(sources[i], false); });
  // build_index sorts by subject id; the store reads images back by subject index.
  std::vector<std::size_t> order(sources.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(), [&](auto a, auto b) { return meta[a].subject < meta[b].subject; });
  std::vector<fs::path> sorted_sources;
  for (auto i : order) sorted_sources.push_back(sources[i]);
  const DatasetIndex idx = build_index(meta, recipe, wf, seed);
  const int rows = meta[0].rows, columns = meta[0].columns;
  for (const auto& m : meta)
    RAGRUSS_CHECK(m.rows == rows && m.columns == columns, "subject " << m.subject << ": frames are " << m.rows << "x"
                                                                     << m.columns << ", others " << rows << "x"
                                                                     << columns);

  RunManifest manifest("dataset", o.out_dir, seed);
  manifest.write_config(config::to_yaml(recipe));
  manifest.add_input(recipe_path);
  manifest.add_input(o.demos_dir / "manifest.json");
  for (const auto& f : sorted_sources) manifest.add_input(f);

  if (!o.retriever_only)
    write_frame_store(o.out_dir / "frames.h5", idx, sorted_sources, rows, columns, recipe.deflate_level);
  write_dataset_a(o.out_dir / "a.h5", idx);

  // Datasets B (every frame) and C (every window), per split.
  const int stages = wf.stage_count();
  std::map<std::string, std::vector<nlohmann::ordered_json>> b, c;
  std::map<std::string, std::vector<long>> b_counts, a_counts;
  for (const char* s : {"train", "test"}) {
    b_counts[s].assign(stages, 0);
    a_counts[s].assign(stages, 0);
  }
  // A retriever-only folder writes no B / C, so only their counts are taken.
  for (std::size_t i = 0; i < idx.frames.size(); ++i) {
    const std::string split = split_name(idx.subject_split[idx.frames[i].subject]);
    ++b_counts[split][idx.frames[i].record.stage - 1];
    if (!o.retriever_only) b[split].push_back(make_b_sample(idx, static_cast<std::int64_t>(i), recipe, seed));
  }
  for (Split split : {Split::train, Split::test}) {
    const auto& entries = split == Split::train ? idx.train : idx.test;
    for (std::size_t e = 0; e < entries.size(); ++e) {
      if (!o.retriever_only) c[split_name(split)].push_back(make_c_sample(idx, split, e, recipe, wf, seed));
      ++a_counts[split_name(split)][entries[e].stage - 1];
    }
  }
  if (o.retriever_only) {
    manifest.add_output(o.out_dir / "a.h5");
  } else {
    for (const char* s : {"train", "test"}) {
      write_jsonl(o.out_dir / (std::string("b_") + s + ".jsonl"), b[s]);
      write_jsonl(o.out_dir / (std::string("c_") + s + ".jsonl"), c[s]);
    }
    for (const char* name : {"frames.h5", "a.h5", "b_train.jsonl", "b_test.jsonl", "c_train.jsonl", "c_test.jsonl"})
      manifest.add_output(o.out_dir / name);
  }

  DatasetCounts counts;
  counts.frames = static_cast<long>(idx.frames.size());
  counts.train_windows = static_cast<long>(idx.train.size());
  counts.test_windows = static_cast<long>(idx.test.size());
  counts.windows = counts.train_windows + counts.test_windows;
  counts.triplets = static_cast<long>(idx.triplets.size());
  std::vector<std::string> train_subjects, test_subjects;
  for (std::size_t i = 0; i < idx.subjects.size(); ++i) {
    if (idx.subject_split[i] == Split::train) train_subjects.push_back(idx.subjects[i]);
    if (idx.subject_split[i] == Split::test) test_subjects.push_back(idx.subjects[i]);
  }
  counts.train_subjects = static_cast<int>(train_subjects.size());
  counts.test_subjects = static_cast<int>(test_subjects.size());

  auto& info = manifest.info();
  info["recipe"] = recipe_path.string();
  info["recipe_sha256"] = sha256_file(recipe_path);
  info["recipe_name"] = recipe.name;
  info["window_frames"] = recipe.window_frames;
  info["formats"] = {{"frames.h5", {kFrameStoreFormat, kFrameStoreFormatVersion}},
                     {"a.h5", {kDatasetAFormat, kDatasetAFormatVersion}},
                     {"conversations", {kConversationFormat, kConversationFormatVersion}}};
  info["subjects"] = {{"train", train_subjects}, {"test", test_subjects}};
  info["frames"] = counts.frames;
  if (o.retriever_only) info["retriever_only"] = true;  // a.h5 only: no frame store, no datasets B / C
  info["windows"] = {{"total", counts.windows}, {"train", counts.train_windows}, {"test", counts.test_windows}};
  info["triplets"] = counts.triplets;
  nlohmann::json per_stage;
  for (const char* s : {"train", "test"}) {
    per_stage["a"][s] = stage_counts_json(idx.stage_names, a_counts[s]);
    per_stage["b"][s] = stage_counts_json(idx.stage_names, b_counts[s]);
    per_stage["c"][s] = stage_counts_json(idx.stage_names, a_counts[s]);
  }
  info["stage_counts"] = per_stage;
  manifest.finish();
  RAGRUSS_LOG(info, "dataset: " << counts.frames << " frames, " << counts.windows << " windows ("
                                << counts.train_windows << " train from " << counts.train_subjects << " subjects, "
                                << counts.test_windows << " test from " << counts.test_subjects << ") -> "
                                << o.out_dir.string());
  if (!o.export_llava_dir.empty()) export_llava(o.out_dir, o.export_llava_dir, o.threads);
  return counts;
}

void export_llava(const fs::path& dataset_dir, const fs::path& out_dir, int threads) {
  const fs::path store_path = dataset_dir / "frames.h5";
  h5::File store = h5::File::open(store_path);
  store.require_format(kFrameStoreFormat, kFrameStoreFormatVersion);
  RunManifest manifest("export-llava", out_dir, 0);
  manifest.write_config(YAML::Node(YAML::NodeType::Map));
  manifest.add_input(dataset_dir);
  fs::create_directories(out_dir / "frames");
  h5::Dataset images = store.open_dataset("images");
  RAGRUSS_CHECK(images.shape().size() == 3 && images.dtype() == DType::u8,
                store_path.string() << ": images: expected (N, rows, columns) uint8");
  const std::size_t n = images.shape()[0];
  const int rows = static_cast<int>(images.shape()[1]), columns = static_cast<int>(images.shape()[2]);
  const std::size_t frame_bytes = static_cast<std::size_t>(rows) * columns;
  const std::size_t batch = 512;
  std::vector<std::uint8_t> pixels;
  Progress progress("export png", n, "frames");
  for (std::size_t start = 0; start < n; start += batch) {
    const std::size_t count = std::min(batch, n - start);
    pixels.resize(count * frame_bytes);
    images.read_rows(start, count, pixels.data());
    parallel_for(count, threads, [&](std::size_t k, int) {
      write_file_atomic(out_dir / frame_image_name(static_cast<std::int64_t>(start + k)),
                        sim::encode_frame_png(pixels.data() + k * frame_bytes, rows, columns));
      progress.tick();
    });
  }
  progress.finish();
  const Recipe recipe = load_recipe(dataset_dir / "config.yaml");  // the resolved recipe
  const PromptOptions prompt;                                      // the layout ragruss finetune trains with by default
  const std::string task = task_description(workflow::Workflow::load(resolve_path(recipe.workflow)), prompt);
  for (const char* name : {"b_train", "b_test", "c_train", "c_test"}) {
    const auto samples = read_conversations(dataset_dir / (std::string(name) + ".jsonl"));
    nlohmann::ordered_json list = nlohmann::ordered_json::array();
    for (const auto& s : samples) list.push_back(to_llava(s, task, prompt));
    write_file_atomic(out_dir / (std::string(name) + ".json"), list.dump(1) + "\n");
    manifest.add_output(out_dir / (std::string(name) + ".json"));
  }
  manifest.add_output(out_dir / "frames");
  manifest.info()["frames"] = n;
  manifest.finish();
  RAGRUSS_LOG(info, "export-llava: " << n << " PNG frames and LLaVA JSON -> " << out_dir.string());
}

}  // namespace ragruss::dataset
