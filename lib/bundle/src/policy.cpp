#include "ragruss/bundle/policy.h"

#include <torch/torch.h>

#include "ragruss/core/error.h"
#include "ragruss/workflow/workflow.h"

namespace ragruss::bundle {

namespace {

// (mode, k) of a mode name; k = -1 when the name is not a bundle mode.
std::pair<Mode, int> mode_of(const std::string& name) {
  if (name == "rag-only") return {Mode::rag_only, 1};
  if (name == "vlm-only") return {Mode::vlm_only, 0};
  if (name.rfind("rag@", 0) == 0) {
    std::size_t used = 0;
    int k = -1;
    try {
      k = std::stoi(name.substr(4), &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used == name.size() - 4 && k >= 1 && k <= 16) return {Mode::rag, k};
  }
  return {Mode::rag, -1};
}

}  // namespace

std::vector<std::string> bundle_modes() { return {"rag-only", "vlm-only", "rag@1", "rag@2"}; }

bool is_bundle_mode(const std::string& mode) { return mode_of(mode).second >= 0; }

eval::PolicyFactory bundle_policy_factory(std::shared_ptr<const Assistant> assistant, std::int64_t max_new_tokens) {
  return [assistant, max_new_tokens](const std::string& name, const eval::PolicyContext&) -> eval::Policy {
    const auto [mode, k] = mode_of(name);
    RAGRUSS_CHECK(k >= 0, "mode \"" << name << "\": not a bundle mode (rag-only, vlm-only, rag@K)");
    return [assistant, mode = mode, k = k, max_new_tokens](const eval::Observation& o) {
      const auto wrap = [&](const std::uint8_t* p) {
        return torch::from_blob(const_cast<std::uint8_t*>(p), {o.rows, o.cols}, torch::kUInt8).clone();
      };
      const Answer a = assistant->ask(wrap(o.current), wrap(o.previous), o.previous_stage, k, mode, max_new_tokens);
      eval::Decision d;
      d.stage = a.stage;
      d.api = a.api;
      for (const auto& t : a.texts) d.text += (d.text.empty() ? "" : " | ") + t;
      d.extra = {{"contexts", a.contexts},
                 {"timing_ms", {{"encode", a.encode_ms}, {"retrieve", a.retrieve_ms}, {"prefill", a.prefill_ms}, {"decode", a.decode_ms}}},
                 {"prompt_tokens", a.prompt_tokens},
                 {"reused_tokens", a.reused_tokens}};
      return d;
    };
  };
}

}  // namespace ragruss::bundle
