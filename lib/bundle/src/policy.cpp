#include "ragruss/bundle/policy.h"

#include <torch/torch.h>

#include "ragruss/core/error.h"
#include "ragruss/workflow/workflow.h"

namespace ragruss::bundle {

namespace {

struct ModeSpec {
  Mode mode = Mode::rag;
  int k = -1;  // -1 = not a bundle mode
  bool constrained = false;
  bool confirm = false;
};

// Removes `suffix` from the end of `name`; true when it was there.
bool strip_suffix(std::string& name, const std::string& suffix) {
  if (name.size() <= suffix.size() || name.compare(name.size() - suffix.size(), suffix.size(), suffix) != 0) return false;
  name.resize(name.size() - suffix.size());
  return true;
}

// The mode, k and decoding of a mode name: <base>[+constrained][+confirm].
ModeSpec mode_of(std::string name) {
  const bool confirm = strip_suffix(name, "+confirm");
  const bool constrained = strip_suffix(name, "+constrained");
  if (name == "rag-only") return {Mode::rag_only, constrained ? -1 : 1, false, confirm};  // no model answers to constrain
  if (name == "vlm-only") return {Mode::vlm_only, 0, constrained, confirm};
  if (name.rfind("rag@", 0) == 0) {
    std::size_t used = 0;
    int k = -1;
    try {
      k = std::stoi(name.substr(4), &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used == name.size() - 4 && k >= 1 && k <= 16) return {Mode::rag, k, constrained, confirm};
  }
  return {};
}

}  // namespace

std::vector<std::string> bundle_modes() { return {"rag-only", "vlm-only", "rag@1", "rag@2"}; }

bool is_bundle_mode(const std::string& mode) { return mode_of(mode).k >= 0; }

eval::PolicyFactory bundle_policy_factory(std::shared_ptr<const Assistant> assistant, std::int64_t max_new_tokens) {
  return [assistant, max_new_tokens](const std::string& name, const eval::PolicyContext& context) -> eval::Policy {
    const ModeSpec m = mode_of(name);
    RAGRUSS_CHECK(m.k >= 0, "mode \"" << name
                                     << "\": not a bundle mode (rag-only, vlm-only, rag@K; vlm-only and rag@K take "
                                        "+constrained; any of them +confirm, last)");
    eval::Policy plain = [assistant, m, max_new_tokens](const eval::Observation& o) {
      const auto wrap = [&](const std::uint8_t* p) {
        return torch::from_blob(const_cast<std::uint8_t*>(p), {o.rows, o.cols}, torch::kUInt8).clone();
      };
      const Answer a =
          assistant->ask(wrap(o.current), wrap(o.previous), o.previous_stage, m.k, m.mode, max_new_tokens, m.constrained);
      eval::Decision d;
      d.stage = a.stage;
      d.api = a.api;
      for (const auto& t : a.texts) d.text += (d.text.empty() ? "" : " | ") + t;
      d.extra = a.work_json();
      return d;
    };
    if (!m.confirm) return plain;
    RAGRUSS_CHECK(context.workflow, "mode \"" << name << "\": +confirm needs the workflow");
    return eval::confirm_stage_changes(std::move(plain), *context.workflow);
  };
}

}  // namespace ragruss::bundle
