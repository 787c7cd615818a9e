#include "ragruss/workflow/workflow.h"

#include <set>

#include "ragruss/core/config.h"
#include "ragruss/core/error.h"
#include "ragruss/core/resources.h"

namespace ragruss::workflow {

using config::between;
using config::one_of;
using config::positive;
using config::required;

template <class V>
void ApiSpec::fields(V& v) {
  v("name", name, required);
  v("motion", motion, required, one_of({"translate", "rotate", "stop"}));
  v("direction", direction, between(-1, 1));
  v("first_step_mm", first_step_mm, positive());
  v("step_mm", step_mm, positive());
  v("step_deg", step_deg, positive());
  v("max_deg", max_deg, positive());
}

template <class V>
void StageSpec::fields(V& v) {
  v("name", name, required);
  v("explanation", explanation, required);
  v("next_api", next_api, required);
  v("phase", phase, required, one_of({"forward", "return", "rotation", "longitudinal"}));
  v("embedding_fill", embedding_fill);
  v("embedding", embedding);
}

template <class V>
void WorkflowSpec::fields(V& v) {
  v("format", format, one_of({kFormat}));
  v("format_version", format_version, between(kFormatVersion, kFormatVersion));
  v("name", name, required);
  v("embedding_dim", embedding_dim, between(1, 4096));
  v("no_previous_stage_fill", no_previous_stage_fill);
  v("apis", apis, required);
  v("stages", stages, required);
}

void WorkflowSpec::validate() const {
  RAGRUSS_CHECK(!stages.empty(), "stages: the workflow has no stages");
  RAGRUSS_CHECK(!apis.empty(), "apis: the workflow has no APIs");
  std::set<std::string> api_names, stage_names;
  for (std::size_t i = 0; i < apis.size(); ++i)
    RAGRUSS_CHECK(api_names.insert(apis[i].name).second,
                  "apis[" << i << "].name: duplicate API \"" << apis[i].name << "\"");
  for (std::size_t i = 0; i < stages.size(); ++i) {
    const auto& s = stages[i];
    RAGRUSS_CHECK(stage_names.insert(s.name).second, "stages[" << i << "].name: duplicate stage \"" << s.name << "\"");
    RAGRUSS_CHECK(api_names.count(s.next_api), "stages[" << i << "].next_api: unknown API \"" << s.next_api << "\"");
    RAGRUSS_CHECK(s.embedding.empty() || static_cast<int>(s.embedding.size()) == embedding_dim,
                  "stages[" << i << "].embedding: expected " << embedding_dim << " values, got " << s.embedding.size());
  }
}

Workflow::Workflow(WorkflowSpec spec) : spec_(std::move(spec)) { spec_.validate(); }

Workflow Workflow::load(const std::filesystem::path& file) {
  return with_context("loading workflow " + file.string(), [&] {
    WorkflowSpec spec;
    config::read(config::load_file(file), spec);
    return Workflow(std::move(spec));
  });
}

Workflow Workflow::load_default() { return load(find_resource("configs/workflow/carotid.yaml")); }

const StageSpec& Workflow::stage(int number) const {
  RAGRUSS_CHECK(valid_stage(number), "stage number " << number << " is out of range 1.." << stage_count());
  return spec_.stages[number - 1];
}

int Workflow::find_stage(const std::string& name) const {
  for (int i = 0; i < stage_count(); ++i)
    if (spec_.stages[i].name == name) return i + 1;
  return 0;
}

int Workflow::stage_number(const std::string& name) const {
  const int n = find_stage(name);
  RAGRUSS_CHECK(n > 0, "unknown stage \"" << name << "\" (workflow " << spec_.name << " has: " << stage_list() << ")");
  return n;
}

int Workflow::api_index(const std::string& name) const {
  for (std::size_t i = 0; i < spec_.apis.size(); ++i)
    if (spec_.apis[i].name == name) return static_cast<int>(i);
  return -1;
}

const ApiSpec& Workflow::api(const std::string& name) const {
  const int i = api_index(name);
  RAGRUSS_CHECK(i >= 0, "unknown API \"" << name << "\"");
  return spec_.apis[i];
}

std::vector<float> Workflow::embedding(int stage_number) const {
  if (stage_number == 0)
    return std::vector<float>(spec_.embedding_dim, static_cast<float>(spec_.no_previous_stage_fill));
  const auto& s = stage(stage_number);
  if (!s.embedding.empty()) return std::vector<float>(s.embedding.begin(), s.embedding.end());
  return std::vector<float>(spec_.embedding_dim, static_cast<float>(s.embedding_fill));
}

bool Workflow::same_motion_as_next(int s) const {
  if (s < 1 || s >= stage_count()) return false;
  const StageSpec &here = stage(s), &next = stage(s + 1);
  return here.phase == next.phase && here.next_api == next.next_api;
}

std::string Workflow::stage_list() const {
  std::string out;
  for (int i = 0; i < stage_count(); ++i) out += (i ? ", " : "") + std::to_string(i + 1) + " " + spec_.stages[i].name;
  return out;
}

}  // namespace ragruss::workflow
