#include "ragruss/dataset/prompt.h"

#include "ragruss/core/error.h"
#include "ragruss/workflow/workflow.h"

namespace ragruss::dataset {

namespace {

std::size_t count_of(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  if (what.empty()) return 0;
  for (std::size_t pos = text.find(what); pos != std::string::npos; pos = text.find(what, pos + what.size())) ++n;
  return n;
}

std::string string_field(const nlohmann::ordered_json& obj, const char* key, const std::string& where) {
  RAGRUSS_CHECK(obj.contains(key) && obj[key].is_string(), where << ": " << key << ": expected a string");
  return obj[key].get<std::string>();
}

// The gpt answer of turn `turn` (0-based pair index) of a sample's own conversation.
std::string answer_of(const nlohmann::ordered_json& sample, std::size_t turn, const std::string& where) {
  const auto& conv = sample.at("conversations");
  RAGRUSS_CHECK(conv.size() > 2 * turn + 1, where << ": conversations: expected at least " << 2 * turn + 2 << " turns");
  return conv[2 * turn + 1].at("value").get<std::string>();
}

}  // namespace

std::string replace_all(std::string text, const std::string& from, const std::string& to) {
  if (from.empty()) return text;
  for (std::size_t pos = text.find(from); pos != std::string::npos; pos = text.find(from, pos + to.size()))
    text.replace(pos, from.size(), to);
  return text;
}

void PromptOptions::validate() const {
  RAGRUSS_CHECK(!image_placeholder.empty(), "prompt.image_placeholder: must not be empty");
  RAGRUSS_CHECK(count_of(context, image_placeholder) == 2,
                "prompt.context: expected exactly two " << image_placeholder << " placeholders (the context's frames)");
  for (const auto& [key, text] : {std::pair<const char*, const std::string*>{"task", &task},
                                  {"context_header", &context_header},
                                  {"query_header", &query_header}})
    RAGRUSS_CHECK(count_of(*text, image_placeholder) == 0, "prompt." << key << ": must not hold " << image_placeholder);
}

std::string task_description(const workflow::Workflow& wf, const PromptOptions& o) {
  std::string stages, apis;
  for (int s = 1; s <= wf.stage_count(); ++s)
    stages += (s > 1 ? ", " : "") + std::to_string(s) + " " + wf.stage(s).name;
  for (std::size_t i = 0; i < wf.apis().size(); ++i) apis += (i ? ", " : "") + wf.apis()[i].name;
  return replace_all(replace_all(o.task, "{stages}", stages), "{apis}", apis);
}

int sample_k(const nlohmann::ordered_json& sample) {
  if (sample.contains("k") && sample["k"].is_number_integer()) return sample["k"].get<int>();
  return sample.contains("contexts") ? static_cast<int>(sample["contexts"].size()) : 0;
}

Prompt build_prompt(const nlohmann::ordered_json& sample, int k, const std::string& task, const PromptOptions& o) {
  const std::string where = sample.value("id", std::string("sample"));
  const auto& conv = sample.at("conversations");
  RAGRUSS_CHECK(conv.is_array() && !conv.empty(), where << ": conversations: expected a non-empty list");
  const int present = sample.contains("contexts") ? static_cast<int>(sample["contexts"].size()) : 0;
  RAGRUSS_CHECK(k >= 0 && k <= present, where << ": k = " << k << " contexts asked for, the sample holds " << present
                                              << (present == 0 ? " (run ragruss icl on the dataset first)" : ""));
  Prompt p;
  std::string head;
  if (!task.empty()) head += task + "\n";
  if (k > 0) {
    head += o.context_header + "\n";
    for (int i = 0; i < k; ++i) {
      const auto& c = sample["contexts"][static_cast<std::size_t>(i)];
      const std::string cw = where + ": contexts[" + std::to_string(i) + "]";
      std::string text = o.context;
      text = replace_all(text, "{n}", std::to_string(i + 1));
      text = replace_all(text, "{previous_stage}", string_field(c, "previous_stage", cw));
      text = replace_all(text, "{stage}", string_field(c, "stage", cw));
      text = replace_all(text, "{explanation}", string_field(c, "explanation", cw));
      text = replace_all(text, "{next_api}", string_field(c, "next_api", cw));
      head += text + "\n";
      RAGRUSS_CHECK(c.contains("frames") && c["frames"].size() == 2 && c.contains("image") && c["image"].size() == 2,
                    cw << ": expected two frames and two images");
      for (int j = 0; j < 2; ++j) {
        p.frames.push_back(c["frames"][static_cast<std::size_t>(j)].get<std::int64_t>());
        p.images.push_back(c["image"][static_cast<std::size_t>(j)].get<std::string>());
      }
    }
  }
  if (!head.empty()) head += o.query_header + "\n";
  RAGRUSS_CHECK(sample.contains("image") && sample["image"].is_array(), where << ": image: expected a list");
  for (const auto& i : sample["image"]) p.images.push_back(i.get<std::string>());
  if (sample.contains("frames"))
    for (const auto& f : sample["frames"]) p.frames.push_back(f.get<std::int64_t>());
  else if (sample.contains("frame"))
    p.frames.push_back(sample["frame"].get<std::int64_t>());
  for (std::size_t t = 0; t < conv.size(); ++t) {
    nlohmann::ordered_json turn = conv[t];
    if (t == 0) turn["value"] = head + turn.at("value").get<std::string>();
    p.conversations.push_back(std::move(turn));
  }
  return p;
}

nlohmann::ordered_json make_context(const nlohmann::ordered_json& s, double similarity) {
  const std::string where = s.value("id", std::string("context"));
  nlohmann::ordered_json c;
  c["id"] = s.at("id");
  c["subject"] = s.at("subject");
  c["similarity"] = similarity;
  c["frames"] = s.at("frames");
  c["image"] = s.at("image");
  c["previous_stage"] = string_field(s, "previous_stage", where);
  c["stage"] = answer_of(s, 0, where);
  c["explanation"] = answer_of(s, 1, where);
  c["next_api"] = answer_of(s, 2, where);
  c["conversations"] = s.at("conversations");
  return c;
}

}  // namespace ragruss::dataset
