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
  int retract = 0;      // the +retract suffix's window (0: none)
};

// Removes `suffix` from the end of `name`; true when it was there.
bool strip_suffix(std::string& name, const std::string& suffix) {
  if (name.size() <= suffix.size() || name.compare(name.size() - suffix.size(), suffix.size(), suffix) != 0)
    return false;
  name.resize(name.size() - suffix.size());
  return true;
}

// The N of `tail`, which starts with `word`: default_n for `word` alone, N for `word` and one digit
// N in min_n..max_n, -1 for anything else.
int count_of(const std::string& tail, const std::string& word, int default_n, int min_n, int max_n) {
  const std::string digits = tail.substr(word.size());
  if (digits.empty()) return default_n;
  if (digits.size() > 1 || digits[0] < '0' + min_n || digits[0] > '0' + max_n) return -1;
  return digits[0] - '0';
}

// The window of a last "+confirm" (2) or "+confirmN" (N in 2..eval::kMaxConfirmWindow), with an
// optional "-motion" (only changes of the next API confirmed), removed from `name`; window 0 without
// one, -1 for another N or tail.
ConfirmSpec strip_confirm(std::string& name) {
  const std::size_t at = name.rfind("+confirm");
  if (at == std::string::npos || at == 0) return {};
  std::string tail = name.substr(at);
  ConfirmSpec c;
  c.motion_only = strip_suffix(tail, "-motion");
  c.window = count_of(tail, "+confirm", 2, 2, eval::kMaxConfirmWindow);
  if (c.window > 0) name.resize(at);
  return c;
}

// The window of a last "+retract" (1) or "+retractN" (N in 1..eval::kMaxRetractWindow), removed from
// `name`; 0 without one, -1 for another N or tail.
int strip_retract(std::string& name) {
  const std::size_t at = name.rfind("+retract");
  if (at == std::string::npos || at == 0) return 0;
  const int window = count_of(name.substr(at), "+retract", 1, 1, eval::kMaxRetractWindow);
  if (window > 0) name.resize(at);
  return window;
}

// The mode, k and decoding of a mode name:
// <base>[+constrained|+consistent|+consistent-back][+retract[N]][+confirm[N][-motion]].
ModeSpec mode_of(std::string name) {
  const ConfirmSpec confirm = strip_confirm(name);
  if (confirm.window < 0) return {};
  const int retract = strip_retract(name);
  if (retract < 0) return {};
  const bool back = strip_suffix(name, "+consistent-back");
  const bool consistent = back || strip_suffix(name, "+consistent");
  const bool constrained = consistent || strip_suffix(name, "+constrained");
  const vlm::Decoding decoding = back ? vlm::Decoding::consistent_back : vlm::decoding_of(constrained, consistent);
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
  if (name == "rag-only") return {Mode::rag_only, constrained ? -1 : 1, vlm::Decoding::free, confirm, retract};
  if (const int k = k_after("rag-only@"); k > 0)
    return {Mode::rag_only, constrained ? -1 : k, vlm::Decoding::free, confirm, retract};
  if (name == "vlm-only") return {Mode::vlm_only, 0, decoding, confirm, retract};
  if (const int k = k_after("rag@"); k > 0) return {Mode::rag, k, decoding, confirm, retract};
  return {};
}

}  // namespace

std::vector<std::string> bundle_modes() { return {"rag-only", "vlm-only", "rag@1", "rag@2"}; }

bool is_bundle_mode(const std::string& mode) { return mode_of(mode).k >= 0; }

eval::PolicyFactory bundle_policy_factory(std::shared_ptr<const Assistant> assistant, std::int64_t max_new_tokens) {
  return [assistant, max_new_tokens](const std::string& name, const eval::PolicyContext& context) -> eval::Policy {
    const ModeSpec m = mode_of(name);
    RAGRUSS_CHECK(
        m.k >= 0,
        "mode \"" << name
                  << "\": not a bundle mode (rag-only, rag-only@K, vlm-only, rag@K; vlm-only and rag@K take "
                     "+constrained, +consistent or +consistent-back; any of them +retract or +retractN, N in 1.."
                  << eval::kMaxRetractWindow << ", then +confirm or +confirmN, N in 2.." << eval::kMaxConfirmWindow
                  << ", optionally with -motion, last)");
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
    if (m.confirm.window == 0 && m.retract == 0) return plain;
    RAGRUSS_CHECK(context.workflow, "mode \"" << name << "\": +retract and +confirm need the workflow");
    if (m.retract > 0) plain = eval::retract_same_motion(std::move(plain), *context.workflow, m.retract);
    if (m.confirm.window == 0) return plain;
    return eval::confirm_stage_changes(std::move(plain), *context.workflow, m.confirm.window, m.confirm.motion_only);
  };
}

Examination::Examination(std::shared_ptr<const Assistant> assistant, const std::string& mode,
                         std::int64_t max_new_tokens)
    : assistant_(std::move(assistant)) {
  eval::PolicyContext context;
  context.workflow = &assistant_->workflow();
  policy_ = bundle_policy_factory(assistant_, max_new_tokens)(mode, context);
}

eval::Decision Examination::step(const at::Tensor& current) {
  RAGRUSS_CHECK(current.dim() == 2 && current.scalar_type() == torch::kUInt8 &&
                    current.size(0) == assistant_->image_rows() && current.size(1) == assistant_->image_cols(),
                "current: expected a " << assistant_->image_rows() << " x " << assistant_->image_cols()
                                       << " 8-bit image (the bundle's), got " << current.sizes());
  frames_.push_back(current.contiguous());
  if (static_cast<int>(frames_.size()) > std::max(1, assistant_->window_frames())) frames_.pop_front();
  eval::Observation o;
  o.current = frames_.back().data_ptr<std::uint8_t>();
  o.previous = frames_.front().data_ptr<std::uint8_t>();
  o.rows = assistant_->image_rows();
  o.cols = assistant_->image_cols();
  feedback_.fill(o);
  eval::Decision d = policy_(o);
  feedback_.record(d, assistant_->workflow());
  return d;
}

nlohmann::json Examination::reply(const eval::Decision& d) const {
  const workflow::Workflow& wf = assistant_->workflow();
  const bool stage_ok = wf.valid_stage(d.stage), api_ok = wf.valid_api(d.api);
  nlohmann::json j{{"step", feedback_.step - 1},
                   {"stage", stage_ok ? wf.stage(d.stage).name : ""},
                   {"stage_number", stage_ok ? d.stage : 0},
                   {"next_api", api_ok ? wf.apis()[static_cast<std::size_t>(d.api)].name : ""},
                   {"valid", stage_ok && api_ok},
                   {"explanation", stage_ok ? wf.stage(d.stage).explanation : ""},
                   {"answer", d.text}};
  j.update(d.extra);
  return j;
}

}  // namespace ragruss::bundle
