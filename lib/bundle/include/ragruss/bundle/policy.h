#pragma once
// A bundle as closed-loop policies (the paper's ablation modes): "rag-only" (stage and API of the
// top-1 retrieved context), "vlm-only" (k = 0), "rag@K" (RAG-RUSS with K contexts); "rag-only@K"
// (ours): the stage most of the top K contexts name, ties to the better ranked; a "+constrained"
// suffix decodes the model's stage and API over the workflow's allowed answers only, "+consistent"
// (ours) does so and takes the explanation and API the workflow gives the answered stage, "+consistent-back"
// (ours) also allows the stage before the previous one where the two move the probe alike; a "+confirm"
// suffix (ours, last: "rag@2+constrained+confirm") accepts a change of stage only when two consecutive
// answers name the same new stage (until then the step reports the held stage, executes its next API
// and feeds it back as the previous stage): a temporal filter against a single early answer, which in
// the plain loop becomes the next query's previous stage and is rarely taken back; "+confirm-motion"
// confirms only the changes that change the next API (turn, rotate, stop) and takes the others at once.
#include <ATen/core/Tensor.h>

#include <deque>
#include <memory>
#include <string>
#include <vector>

#include "ragruss/bundle/bundle.h"
#include "ragruss/eval/policy.h"

namespace ragruss::bundle {

// The modes a bundle serves by default, in the paper's table order.
std::vector<std::string> bundle_modes();
// True for "rag-only", "rag-only@K", "vlm-only" and "rag@K" (K in 1..16), and for "vlm-only+constrained" and
// "rag@K+constrained" (the workflow-constrained answers ablation: vlm::workflow_choices) and the same
// with "+consistent" or "+consistent-back" (vlm::Decoding), each of them also with "+confirm" appended.
bool is_bundle_mode(const std::string& mode);
// Policies over one loaded assistant (shared: the factory may be called from several threads).
eval::PolicyFactory bundle_policy_factory(std::shared_ptr<const Assistant> assistant, std::int64_t max_new_tokens = 48);

// One examination as a robot runs it (`ask --serve --policy MODE`): the evaluate mode's policy
// (bundle_policy_factory, with its state: a held stage, a confirmation window, a retraction) stepped
// as eval::run_closed_loop steps it. Each frame I_t is paired with the frame window_frames - 1 steps
// before it (the first while fewer exist), and the previous stage and executed motion are the
// policy's own decisions (eval::Feedback). The robot executes the returned API between steps. The
// same frames give the same decisions as the closed loop's policy of that mode.
class Examination {
 public:
  // Throws Error for a mode that is not a bundle mode.
  Examination(std::shared_ptr<const Assistant> assistant, const std::string& mode, std::int64_t max_new_tokens = 48);
  // The decision of the next step for frame I_t ((rows, cols) uint8, the bundle's image size).
  eval::Decision step(const at::Tensor& current);
  // The reply of the last step's decision d: {"step", "stage", "stage_number", "next_api", "valid", "explanation" (the
  // workflow's for the stage), "answer" (the raw text)} and the decision's extra (contexts, timings,
  // confirm / retract).
  nlohmann::json reply(const eval::Decision& d) const;
  int steps() const { return feedback_.step; }

 private:
  std::shared_ptr<const Assistant> assistant_;
  eval::Policy policy_;
  eval::Feedback feedback_;
  std::deque<at::Tensor> frames_;  // the last window_frames frames, oldest first
};

}  // namespace ragruss::bundle
