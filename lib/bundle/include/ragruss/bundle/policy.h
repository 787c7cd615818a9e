#pragma once
// A bundle as closed-loop policies (the paper's ablation modes): "rag-only" (stage and API of the
// top-1 retrieved context), "vlm-only" (k = 0), "rag@K" (RAG-RUSS with K contexts); "rag-only@K"
// (ours): the stage most of the top K contexts name, ties to the better ranked; a "+constrained"
// suffix decodes the model's stage and API over the workflow's allowed answers only, "+consistent"
// (ours) does so and takes the explanation and API the workflow gives the answered stage; a "+confirm"
// suffix (ours, last: "rag@2+constrained+confirm") accepts a change of stage only when two consecutive
// answers name the same new stage (until then the step reports the held stage, executes its next API
// and feeds it back as the previous stage): a temporal filter against a single early answer, which in
// the plain loop becomes the next query's previous stage and is rarely taken back; "+confirm-motion"
// confirms only the changes that change the next API (turn, rotate, stop) and takes the others at once.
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
// with "+consistent" (vlm::Decoding::consistent), each of them also with "+confirm" appended.
bool is_bundle_mode(const std::string& mode);
// Policies over one loaded assistant (shared: the factory may be called from several threads).
eval::PolicyFactory bundle_policy_factory(std::shared_ptr<const Assistant> assistant, std::int64_t max_new_tokens = 48);

}  // namespace ragruss::bundle
