// `ragruss export`.
#include <torch/torch.h>

#include <fstream>

#include "contexts.h"
#include "manifest_hash.h"
#include "ragruss/bundle/bundle.h"
#include "ragruss/checkpoint/checkpoint.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/log.h"
#include "ragruss/core/manifest.h"
#include "ragruss/core/resources.h"
#include "ragruss/core/version.h"
#include "ragruss/dataset/dataset.h"
#include "ragruss/dataset/prompt.h"
#include "ragruss/features/features.h"
#include "ragruss/h5/h5.h"
#include "ragruss/llm/lora.h"
#include "ragruss/rag/database.h"
#include "ragruss/rag/train_retriever.h"
#include "ragruss/vlm/vlm.h"
#include "ragruss/workflow/workflow.h"

namespace fs = std::filesystem;

namespace ragruss::bundle {

namespace {

void copy_file_to(const fs::path& from, const fs::path& to) {
  RAGRUSS_CHECK_FOUND(fs::exists(from), from.string() << ": no such file");
  fs::create_directories(to.parent_path());
  fs::copy_file(from, to, fs::copy_options::overwrite_existing);
}

fs::path recipe_of(const fs::path& dataset_dir) {
  for (const char* name : {"recipe.yaml", "config.yaml"})
    if (fs::exists(dataset_dir / name)) return dataset_dir / name;
  RAGRUSS_FAIL(dataset_dir.string() << ": holds neither recipe.yaml nor config.yaml (not a dataset or icl folder)");
}

// The files of a base LLM folder that loading it reads (config, weights, shard indexes, tokenizer),
// relative names, sorted. Other files there (a training run's logs, checkpoint/) are not the model.
std::vector<std::string> base_llm_files(const fs::path& dir) {
  std::vector<std::string> out;
  for (const auto& e : fs::directory_iterator(dir)) {
    if (!e.is_regular_file()) continue;
    const std::string name = e.path().filename().string();
    const std::string ext = e.path().extension().string();
    const bool index = name.size() > 11 && name.compare(name.size() - 11, 11, ".index.json") == 0;
    if (name == "config.json" || name == vlm::kTokenizerFile || ext == ".safetensors" || ext == ".bin" || index)
      out.push_back(name);
  }
  std::sort(out.begin(), out.end());
  RAGRUSS_CHECK(std::find(out.begin(), out.end(), "config.json") != out.end(),
                dir.string() << ": no config.json (not a Hugging Face LLM folder)");
  return out;
}

}  // namespace

ExportSummary run_export(const ExportRequest& r) {
  return with_context("export", [&] {
    for (const auto& [flag, dir] : {std::pair<const char*, const fs::path*>{"--encoder", &r.encoder_dir},
                                    {"--retriever", &r.retriever_dir},
                                    {"--model", &r.model_dir},
                                    {"--dataset", &r.dataset_dir}})
      RAGRUSS_CHECK_FOUND(fs::is_directory(*dir), flag << " " << dir->string() << ": no such folder");
    RAGRUSS_CHECK_FOUND(fs::exists(r.features_file), "--features " << r.features_file.string() << ": no such file");
    const ExportOptions& o = r.options;
    RAGRUSS_CHECK(o.llm == "merged" || o.llm == "adapter", "llm \"" << o.llm << "\": expected merged or adapter");
    fs::path tmp = r.out_dir;
    tmp += ".partial";
    // One export into a folder at a time: the lock sits beside it (the folder itself is replaced).
    fs::path lock_file = r.out_dir;
    lock_file += ".lock";
    if (lock_file.has_parent_path()) ensure_output_dir(lock_file.parent_path());
    const OutputLock lock(lock_file, "bundle folder " + r.out_dir.string());
    fs::remove_all(tmp);
    ensure_output_dir(tmp);
    ExportSummary summary;

    // Workflow and questions.
    const dataset::Recipe recipe = dataset::load_recipe(recipe_of(r.dataset_dir));
    const fs::path workflow_file = resolve_path(recipe.workflow);
    const auto wf = workflow::Workflow::load(workflow_file);
    copy_file_to(workflow_file, tmp / "workflow.yaml");
    AskSpec ask;
    RAGRUSS_CHECK(!recipe.dataset_c.stage_questions.empty() && !recipe.dataset_c.explanation_questions.empty() &&
                      !recipe.dataset_c.api_questions.empty(),
                  "the dataset recipe has no dataset_c questions");
    ask.stage_question = recipe.dataset_c.stage_questions.front();
    ask.explanation_question = recipe.dataset_c.explanation_questions.front();
    ask.api_question = recipe.dataset_c.api_questions.front();
    ask.no_previous_stage = recipe.dataset_c.no_previous_stage;
    ask.window_frames = recipe.window_frames;
    // How icl retrieved the contexts the model was tuned with (a dataset folder without icl.json: the
    // paper's top-k).
    if (const fs::path icl_info = r.dataset_dir / "icl.json"; fs::exists(icl_info)) {
      const auto info = nlohmann::json::parse(read_text_file(icl_info), nullptr, false);
      RAGRUSS_CHECK(info.is_object() && info.value("distinct_subjects", nlohmann::json(false)).is_boolean(),
                    icl_info.string() << ": distinct_subjects: expected true or false");
      ask.distinct_subjects = info.value("distinct_subjects", false);
    }
    // The encoder options the features were made with (their config.yaml), so ask encodes alike.
    const fs::path features_config = r.features_file.parent_path() / "config.yaml";
    if (fs::exists(features_config)) {
      const auto doc = config::load_file(features_config);
      features::FeaturesOptions fo;
      config::read(doc, fo);
      ask.encoder = fo.encoder;
    } else {
      RAGRUSS_LOG(warn, features_config.string() << ": missing; the bundle encodes with default encoder options");
    }
    config::write_yaml(tmp / "ask.yaml", config::to_yaml(ask));

    // The vision encoder: its Hugging Face files.
    int files = 0;
    for (const auto& e : fs::directory_iterator(r.encoder_dir)) {
      const std::string name = e.path().filename().string();
      const bool weights = name == "model.safetensors" || name == "pytorch_model.bin" || name == "config.json" ||
                           name == "preprocessor_config.json" || name.rfind("model-", 0) == 0 ||
                           name.rfind("pytorch_model-", 0) == 0 || name.find(".index.json") != std::string::npos;
      if (e.is_regular_file() && weights) {
        copy_file_to(e.path(), tmp / "encoder" / name);
        ++files;
      }
    }
    RAGRUSS_CHECK(files >= 2, r.encoder_dir.string() << ": no Hugging Face vision tower (config.json + weights)");

    // The retriever and its database: the dataset's own training entries, each with its context.
    for (const char* f : {rag::kRetrieverWeightsFile, rag::kRetrieverOptionsFile})
      copy_file_to(r.retriever_dir / f, tmp / "retriever" / f);
    if (fs::exists(r.retriever_dir / "features_encoder_id.txt"))
      copy_file_to(r.retriever_dir / "features_encoder_id.txt", tmp / "retriever" / "features_encoder_id.txt");
    const auto c_train = dataset::read_conversations(r.dataset_dir / "c_train.jsonl");
    const auto full = rag::ContextDatabase::load(r.retriever_dir / "database");
    std::vector<std::int64_t> rows, frames;
    std::vector<rag::ContextItem> items;
    for (std::int64_t i = 0; i < full.size(); ++i) {
      rag::ContextItem it = full.item(i);
      if (!it.source.empty() || it.id.rfind("train_", 0) != 0) continue;
      const auto e = static_cast<std::size_t>(std::stoll(it.id.substr(6)));
      RAGRUSS_CHECK(e < c_train.size() && c_train[e]["subject"] == it.subject,
                    r.retriever_dir.string() << "/database: item " << it.id << " does not match "
                                             << (r.dataset_dir / "c_train.jsonl").string() << " (another dataset?)");
      nlohmann::ordered_json ctx = dataset::make_context(c_train[e], 0.0);
      ctx.erase("conversations");
      ctx.erase("similarity");
      it.qa = nlohmann::json::parse(ctx.dump());
      frames.push_back(std::stoll(it.frame_first));
      frames.push_back(std::stoll(it.frame_last));
      rows.push_back(i);
      items.push_back(std::move(it));
    }
    RAGRUSS_CHECK(!items.empty(), r.retriever_dir.string() << "/database: no entries of this dataset");
    fs::create_directories(tmp / "database");
    write_contexts(tmp / "database" / "contexts.h5",
                   full.embeddings().index_select(0, torch::tensor(rows, torch::kLong)), items);
    summary.contexts = static_cast<std::int64_t>(items.size());
    std::sort(frames.begin(), frames.end());
    frames.erase(std::unique(frames.begin(), frames.end()), frames.end());
    const auto features = features::FeatureFile::open(r.features_file);
    const at::Tensor patches = features.patch_tokens(frames).contiguous();
    {
      auto f = h5::File::create(tmp / "database" / "context_patches.h5");
      f.set_attribute("/", "format", "ragruss.context_patches");
      f.set_attribute("/", "format_version", static_cast<std::int64_t>(1));
      f.set_attribute("/", "encoder_id", features.encoder_id());
      const auto n = static_cast<std::uint64_t>(frames.size());
      f.create_dataset("frame_id", h5::DType::i64, {n}).write_rows(0, n, frames.data());
      f.create_dataset("patches", h5::DType::f32,
                       {n, static_cast<std::uint64_t>(features.patches()), static_cast<std::uint64_t>(features.dim())})
          .write_rows(0, n, patches.data_ptr<float>());
      f.close();
    }

    // The VLM: the LLM (merged, or the adapter over a referenced base), the projector (ours and
    // LLaVA's names).
    vlm::VlmModel m = vlm::load_vlm(r.model_dir);
    RAGRUSS_CHECK(m.spec.encoder_id == features.encoder_id(),
                  r.model_dir.string() << ": the model was trained on features of another encoder than "
                                       << r.features_file.string());
    std::int64_t merged = 0;
    nlohmann::json llm_section{{"packaging", o.llm}};
    if (o.llm == "merged") {
      merged = llm::merge_lora(m.llm);
      llm::export_hf_folder(m.llm, tmp / "llm");
      m.tokenizer->save(tmp / "llm" / vlm::kTokenizerFile);
      m.llm_dir = tmp / "llm";
      m.spec.adapter.clear();
      vlm::save_vlm(tmp / "vlm", m, nullptr);
      m.spec.llm = "../llm";  // relative: the bundle moves as one folder
      config::write_yaml(tmp / "vlm" / vlm::kVlmSpecFile, config::to_yaml(m.spec));
    } else {
      RAGRUSS_CHECK(!m.spec.adapter.empty(),
                    "--llm adapter: " << r.model_dir.string()
                                      << " holds no adapter (not a finetune output?); export with --llm merged");
      const fs::path base = fs::canonical(m.llm_dir);
      m.llm_dir = base;
      vlm::save_vlm(tmp / "vlm", m, nullptr);  // vlm.yaml: llm = the base's absolute path, adapter kept
      const fs::path adapter_dir = r.model_dir / m.spec.adapter;
      for (const auto& e : fs::directory_iterator(adapter_dir))
        if (e.is_regular_file()) copy_file_to(e.path(), tmp / "vlm" / m.spec.adapter / e.path().filename());
      nlohmann::json files = nlohmann::json::object();
      for (const auto& f : base_llm_files(base))
        files[f] = {{"size", static_cast<std::int64_t>(fs::file_size(base / f))}, {"sha256", sha256_file(base / f)}};
      llm_section["base"] = {{"path", base.string()}, {"files", files}};
    }
    c10::Dict<std::string, at::Tensor> llava;
    for (const auto& p : m.projector->named_parameters())
      llava.insert("model.mm_projector." + p.key(), p.value().detach().contiguous());
    const std::vector<char> pickled = torch::pickle_save(c10::IValue(llava));
    write_file_atomic(tmp / "vlm" / "mm_projector.bin", std::string_view(pickled.data(), pickled.size()));

    // bundle.json: every file with its size and SHA-256.
    nlohmann::json list = nlohmann::json::object();
    for (const auto& e : fs::recursive_directory_iterator(tmp)) {
      if (!e.is_regular_file()) continue;
      const std::string rel = fs::relative(e.path(), tmp).generic_string();
      if (rel == kManifestFile) continue;
      list[rel] = {{"size", static_cast<std::int64_t>(fs::file_size(e.path()))}, {"sha256", sha256_file(e.path())}};
      summary.bytes += static_cast<std::int64_t>(fs::file_size(e.path()));
      ++summary.files;
    }
    nlohmann::json j{{"format", kBundleFormat},
                     {"format_version", kBundleFormatVersion},
                     {"toolkit_version", version_string()},
                     {"git_hash", git_hash()},
                     {"created", utc_timestamp(std::chrono::system_clock::now())},
                     {"sources",
                      {{"encoder", fs::absolute(r.encoder_dir).string()},
                       {"features", fs::absolute(r.features_file).string()},
                       {"retriever", fs::absolute(r.retriever_dir).string()},
                       {"model", fs::absolute(r.model_dir).string()},
                       {"dataset", fs::absolute(r.dataset_dir).string()}}},
                     {"configs",
                      {{"ask", read_text_file(tmp / "ask.yaml")},
                       {"vlm", read_text_file(tmp / "vlm" / vlm::kVlmSpecFile)},
                       {"retriever", read_text_file(tmp / "retriever" / rag::kRetrieverOptionsFile)},
                       {"export", {{"llm", o.llm}}},
                       {"merged_adapters", merged}}},
                     {"llm", llm_section},
                     {"contexts", summary.contexts},
                     {"files", list}};
    j[detail::kSelfHashKey] = detail::bundle_self_hash(j);
    write_file_atomic(tmp / kManifestFile, j.dump(2) + "\n");
    fs::remove_all(r.out_dir);
    fs::rename(tmp, r.out_dir);
    RAGRUSS_LOG(info, "export: " << summary.files << " files, " << summary.bytes / 1e6 << " MB, " << summary.contexts
                                 << " contexts -> " << r.out_dir.string());
    return summary;
  });
}

}  // namespace ragruss::bundle
