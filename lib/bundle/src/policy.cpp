#include "ragruss/bundle/policy.h"

#include <torch/torch.h>

#include "ragruss/core/error.h"
#include "ragruss/workflow/workflow.h"

namespace ragruss::bundle {

namespace {

struct ConfirmSpec {
  int window = 0;  // 0: none, -1: not a valid suffix
  bool motion_only = false;
};

struct ModeSpec {
  Mode mode = Mode::rag;
  int k = -1;  // -1 = not a bundle mode
  vlm::Decoding decoding = vlm::Decoding::free;
  ConfirmSpec confirm;  // the +confirm suffix (window 0: none)
};

// Removes `suffix` from the end of `name`; true when it was there.
bool strip_suffix(std::string& name, const std::string& suffix) {
  if (name.size() <= suffix.size() || name.compare(name.size() - suffix.size(), suffix.size(), suffix) != 0)
    return false;
  name.resize(name.size() - suffix.size());
  return true;
}

// The window of a last "+confirm" (2) or "+confirmN" (N in 2..eval::kMaxConfirmWindow), with an
// optional "-motion" (only changes of the next API confirmed), removed from `name`; window 0 without
// one, -1 for another N or tail.
ConfirmSpec strip_confirm(std::string& name) {
  const std::size_t at = name.rfind("+confirm");
  if (at == std::string::npos || at == 0) return {};
  std::string digits = name.substr(at + 8);
  ConfirmSpec c{2, false};
  const std::string motion = "-motion";
  c.motion_only =
      digits.size() >= motion.size() && digits.compare(digits.size() - motion.size(), motion.size(), motion) == 0;
  if (c.motion_only) digits.resize(digits.size() - motion.size());
  if (!digits.empty()) {
    if (digits.size() > 1 || digits[0] < '2' || digits[0] > '0' + eval::kMaxConfirmWindow) return {-1, false};
    c.window = digits[0] - '0';
  }
  name.resize(at);
  return c;
}

// The mode, k and decoding of a mode name: <base>[+constrained|+consistent][+confirm[N][-motion]].
ModeSpec mode_of(std::string name) {
  const ConfirmSpec confirm = strip_confirm(name);
  if (confirm.window < 0) return {};
  const bool consistent = strip_suffix(name, "+consistent");
  const bool constrained = consistent || strip_suffix(name, "+constrained");
  const vlm::Decoding decoding = vlm::decoding_of(constrained, consistent);
  // K of "<prefix>K" in 1..16, or -1.
  const auto k_after = [&name](const std::string& prefix) {
    if (name.rfind(prefix, 0) != 0) return -1;
    std::size_t used = 0;
    int k = -1;
    try {
      k = std::stoi(name.substr(prefix.size()), &used);
    } catch (const std::exception&) {
      used = 0;
    }
    return used == name.size() - prefix.size() && k >= 1 && k <= 16 ? k : -1;
  };
  // rag-only answers no model text, so there is nothing to constrain.
  if (name == "rag-only") return {Mode::rag_only, constrained ? -1 : 1, vlm::Decoding::free, confirm};
  if (const int k = k_after("rag-only@"); k > 0)
    return {Mode::rag_only, constrained ? -1 : k, vlm::Decoding::free, confirm};
  if (name == "vlm-only") return {Mode::vlm_only, 0, decoding, confirm};
  if (const int k = k_after("rag@"); k > 0) return {Mode::rag, k, decoding, confirm};
  return {};
}

}  // namespace

std::vector<std::string> bundle_modes() { return {"rag-only", "vlm-only", "rag@1", "rag@2"}; }

bool is_bundle_mode(const std::string& mode) { return mode_of(mode).k >= 0; }

eval::PolicyFactory bundle_policy_factory(std::shared_ptr<const Assistant> assistant, std::int64_t max_new_tokens) {
  return [assistant, max_new_tokens](const std::string& name, const eval::PolicyContext& context) -> eval::Policy {
    const ModeSpec m = mode_of(name);
    RAGRUSS_CHECK(m.k >= 0,
                  "mode \"" << name
                            << "\": not a bundle mode (rag-only, rag-only@K, vlm-only, rag@K; vlm-only and rag@K take "
                               "+constrained or +consistent; any of them +confirm or +confirmN, N in 2.."
                            << eval::kMaxConfirmWindow << ", optionally with -motion, last)");
    eval::Policy plain = [assistant, m, max_new_tokens](const eval::Observation& o) {
      const auto wrap = [&](const std::uint8_t* p) {
        return torch::from_blob(const_cast<std::uint8_t*>(p), {o.rows, o.cols}, torch::kUInt8).clone();
      };
      const Answer a =
          assistant->ask(wrap(o.current), wrap(o.previous), o.previous_stage, m.k, m.mode, max_new_tokens, m.decoding);
      eval::Decision d;
      d.stage = a.stage;
      d.api = a.api;
      for (const auto& t : a.texts) d.text += (d.text.empty() ? "" : " | ") + t;
      d.extra = a.work_json();
      return d;
    };
    if (m.confirm.window == 0) return plain;
    RAGRUSS_CHECK(context.workflow, "mode \"" << name << "\": +confirm needs the workflow");
    return eval::confirm_stage_changes(std::move(plain), *context.workflow, m.confirm.window, m.confirm.motion_only);
  };
}

}  // namespace ragruss::bundle
