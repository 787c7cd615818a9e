// Datasets B and C as LLaVA-style conversation records, and their schema check.
#include <cstdio>
#include <fstream>

#include "ragruss/core/bounded_io.h"
#include "ragruss/core/error.h"
#include "ragruss/core/rng.h"
#include "ragruss/dataset/dataset.h"
#include "ragruss/dataset/prompt.h"
#include "ragruss/workflow/workflow.h"

namespace ragruss::dataset {

namespace {
constexpr std::uint64_t kBKey = 0x4253'414dULL;  // "BSAM"
constexpr std::uint64_t kCKey = 0x4353'414dULL;  // "CSAM"
constexpr const char* kImageToken = "<image>";

const std::string& pick(const std::vector<std::string>& list, Rng& rng) { return list[rng.uniform_int(list.size())]; }

std::string image_prefix(int images) {
  std::string s;
  for (int i = 0; i < images; ++i) s += std::string(kImageToken) + "\n";
  return s;
}

nlohmann::ordered_json turn(const char* from, const std::string& value) {
  nlohmann::ordered_json t;
  t["from"] = from;
  t["value"] = value;
  return t;
}

std::size_t count_tokens(const std::string& text) {
  std::size_t n = 0;
  for (std::size_t pos = text.find(kImageToken); pos != std::string::npos; pos = text.find(kImageToken, pos + 1)) ++n;
  return n;
}

// Checks `conversations` and that its placeholders match `images` (a list of strings).
void validate_turns(const nlohmann::ordered_json& obj, const std::string& where) {
  RAGRUSS_CHECK(obj.contains("image") && obj["image"].is_array() && !obj["image"].empty(),
                where << ": image: expected a non-empty list of file names");
  for (std::size_t i = 0; i < obj["image"].size(); ++i)
    RAGRUSS_CHECK(obj["image"][i].is_string() && !obj["image"][i].get<std::string>().empty(),
                  where << ": image[" << i << "]: expected a file name");
  RAGRUSS_CHECK(obj.contains("conversations") && obj["conversations"].is_array() && !obj["conversations"].empty(),
                where << ": conversations: expected a non-empty list");
  const auto& conv = obj["conversations"];
  RAGRUSS_CHECK(conv.size() % 2 == 0,
                where << ": conversations: expected human/gpt pairs, got " << conv.size() << " turns");
  std::size_t tokens = 0;
  for (std::size_t i = 0; i < conv.size(); ++i) {
    const auto& t = conv[i];
    const std::string key = "conversations[" + std::to_string(i) + "]";
    RAGRUSS_CHECK(
        t.is_object() && t.contains("from") && t["from"].is_string() && t.contains("value") && t["value"].is_string(),
        where << ": " << key << ": expected {from, value} strings");
    const std::string from = t["from"];
    const char* expected = i % 2 == 0 ? "human" : "gpt";
    RAGRUSS_CHECK(from == expected,
                  where << ": " << key << ".from: expected \"" << expected << "\", got \"" << from << "\"");
    const std::size_t n = count_tokens(t["value"].get<std::string>());
    RAGRUSS_CHECK(from == "human" || n == 0,
                  where << ": " << key << ".value: <image> placeholders belong in human turns");
    tokens += n;
  }
  RAGRUSS_CHECK(tokens == obj["image"].size(), where << ": conversations hold " << tokens
                                                     << " <image> placeholders for " << obj["image"].size()
                                                     << " images");
}

}  // namespace

std::string frame_image_name(std::int64_t frame_id) {
  char buf[48];
  std::snprintf(buf, sizeof buf, "frames/%06lld.png", static_cast<long long>(frame_id));
  return buf;
}

nlohmann::ordered_json make_b_sample(const DatasetIndex& index, std::int64_t frame_id, const Recipe& recipe,
                                     std::uint64_t seed) {
  const StoreFrame& f = index.frames.at(static_cast<std::size_t>(frame_id));
  const std::string& stage = index.stage_names.at(f.record.stage - 1);
  const auto it = recipe.dataset_b.find(stage);
  RAGRUSS_CHECK(it != recipe.dataset_b.end(), "recipe: dataset_b: no texts for stage \"" << stage << "\"");
  Rng rng(seed, {kBKey, static_cast<std::uint64_t>(frame_id)});
  nlohmann::ordered_json s;
  s["id"] = "b_" + std::to_string(frame_id);
  s["split"] = split_name(index.subject_split[f.subject]);
  s["subject"] = index.subjects[f.subject];
  s["frame"] = frame_id;
  s["stage"] = stage;
  s["image"] = nlohmann::ordered_json::array({frame_image_name(frame_id)});
  s["conversations"] = nlohmann::ordered_json::array(
      {turn("human", image_prefix(1) + pick(recipe.b_questions == "stage_specific" ? it->second.specific_questions
                                                                                   : it->second.questions,
                                            rng)),
       turn("gpt", it->second.answer)});
  return s;
}

nlohmann::ordered_json make_c_sample(const DatasetIndex& index, Split split, std::size_t entry, const Recipe& recipe,
                                     const workflow::Workflow& wf, std::uint64_t seed) {
  const Window& w = (split == Split::train ? index.train : index.test).at(entry);
  const auto& c = recipe.dataset_c;
  Rng rng(seed, {kCKey, static_cast<std::uint64_t>(split), static_cast<std::uint64_t>(entry)});
  const std::string previous = w.previous_stage > 0 ? wf.stage(w.previous_stage).name : c.no_previous_stage;
  const auto& stage = wf.stage(w.stage);
  nlohmann::ordered_json s;
  s["id"] = std::string("c_") + split_name(split) + "_" + std::to_string(entry);
  s["split"] = split_name(split);
  s["subject"] = index.subjects[w.subject];
  s["entry"] = entry;
  s["frames"] = nlohmann::ordered_json::array({w.first_frame, w.last_frame});
  s["image"] = nlohmann::ordered_json::array({frame_image_name(w.first_frame), frame_image_name(w.last_frame)});
  s["previous_stage"] = previous;
  s["stage"] = stage.name;
  s["next_api"] = index.api_names.at(w.next_api);
  s["conversations"] = nlohmann::ordered_json::array(
      {turn("human", image_prefix(2) + replace_all(pick(c.stage_questions, rng), "{previous_stage}", previous)),
       turn("gpt", stage.name),
       turn("human", replace_all(pick(c.explanation_questions, rng), "{previous_stage}", previous)),
       turn("gpt", stage.explanation),
       turn("human", replace_all(pick(c.api_questions, rng), "{previous_stage}", previous)),
       turn("gpt", stage.next_api)});
  s["contexts"] = nlohmann::ordered_json::array();
  return s;
}

void validate_sample(const nlohmann::ordered_json& s, const std::string& where, int max_contexts) {
  RAGRUSS_CHECK(s.is_object(), where << ": expected a JSON object");
  RAGRUSS_CHECK(s.contains("id") && s["id"].is_string() && !s["id"].get<std::string>().empty(),
                where << ": id: expected a non-empty string");
  validate_turns(s, where);
  if (!s.contains("contexts")) return;
  const auto& ctx = s["contexts"];
  RAGRUSS_CHECK(ctx.is_array(), where << ": contexts: expected a list");
  RAGRUSS_CHECK(static_cast<int>(ctx.size()) <= max_contexts,
                where << ": contexts: " << ctx.size() << " contexts, at most " << max_contexts << " allowed");
  for (std::size_t i = 0; i < ctx.size(); ++i) {
    const std::string key = where + ": contexts[" + std::to_string(i) + "]";
    const auto& c = ctx[i];
    RAGRUSS_CHECK(c.is_object(), key << ": expected an object");
    RAGRUSS_CHECK(c.contains("frames") && c["frames"].is_array() && c["frames"].size() == 2 &&
                      c["frames"][0].is_number_integer() && c["frames"][1].is_number_integer(),
                  key << ".frames: expected two frame ids");
    RAGRUSS_CHECK(c.contains("previous_stage") && c["previous_stage"].is_string(),
                  key << ".previous_stage: expected a string");
    validate_turns(c, key);
    RAGRUSS_CHECK(c["image"].size() == 2, key << ".image: expected the two images of the context's window");
  }
}

std::vector<nlohmann::ordered_json> read_conversations(const std::filesystem::path& path, int max_contexts) {
  std::ifstream in(path, std::ios::binary);
  RAGRUSS_CHECK(in, path.string() << ": cannot open");
  std::vector<nlohmann::ordered_json> out;
  std::string line;
  for (int number = 1; read_line_bounded(in, line, path.string() + ":" + std::to_string(number)); ++number) {
    if (line.empty()) continue;
    const std::string where = path.string() + ":" + std::to_string(number);
    nlohmann::ordered_json s;
    try {
      s = nlohmann::ordered_json::parse(line);
    } catch (const nlohmann::json::exception& e) {
      RAGRUSS_FAIL(where << ": not valid JSON (" << e.what() << ")");
    }
    validate_sample(s, where, max_contexts);
    out.push_back(std::move(s));
  }
  return out;
}

nlohmann::ordered_json to_llava(const nlohmann::ordered_json& sample, const std::string& task,
                                const PromptOptions& options) {
  // Dataset-C samples carry the task and their contexts inside the first human turn (prompt text,
  // never assistant turns that would be trained on); dataset-B samples stay as they are.
  const bool is_c = sample.contains("contexts");
  const Prompt p = build_prompt(sample, is_c ? sample_k(sample) : 0, is_c ? task : std::string(), options);
  nlohmann::ordered_json out;
  out["id"] = sample["id"];
  // Stock LLaVA reads `image` as one file name; multi-image samples keep the list.
  out["image"] = p.images.size() == 1 ? nlohmann::ordered_json(p.images[0]) : nlohmann::ordered_json(p.images);
  out["conversations"] = p.conversations;
  return out;
}

}  // namespace ragruss::dataset
