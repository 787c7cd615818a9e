#pragma once
// The clinical workflow as data (configs/workflow/carotid.yaml): stages with their answer texts,
// next API, motion phase and 16-d embedding; APIs with their probe motion parameters.
#include <filesystem>
#include <string>
#include <vector>

namespace ragruss::workflow {

inline constexpr const char* kFormat = "ragruss.workflow";
inline constexpr int kFormatVersion = 1;

struct ApiSpec {
  std::string name;            // exact answer text, e.g. "tracking forward"
  std::string motion;          // translate | rotate | stop
  int direction = 1;           // translate: +1 cranial, -1 caudal
  double first_step_mm = 1.0;  // translate: first step after a change of motion, mm, > 0
  double step_mm = 1.0;        // translate: later steps, mm, > 0
  double step_deg = 10.0;      // rotate: per step, degrees, > 0
  double max_deg = 90.0;       // rotate: total rotation, degrees, > 0
  template <class V>
  void fields(V& v);
};

struct StageSpec {
  std::string name;               // exact answer text, e.g. "Examine CCA proximal"
  std::string explanation;        // answer text for "why"
  std::string next_api;           // name of an ApiSpec
  std::string phase;              // forward | return | rotation | longitudinal
  double embedding_fill = 0.0;    // every entry of the stage embedding (unless `embedding` is given)
  std::vector<double> embedding;  // optional explicit embedding (embedding_dim values)
  template <class V>
  void fields(V& v);
};

struct WorkflowSpec {
  std::string format = kFormat;
  int format_version = kFormatVersion;
  std::string name;
  int embedding_dim = 16;               // stage embedding width, [1, 4096]
  double no_previous_stage_fill = 0.0;  // embedding of "no previous stage"
  std::vector<ApiSpec> apis;
  std::vector<StageSpec> stages;
  template <class V>
  void fields(V& v);
  void validate() const;
};

// A loaded, validated workflow. Stage numbers are 1-based as in the paper (0 = no previous stage).
class Workflow {
 public:
  explicit Workflow(WorkflowSpec spec);
  static Workflow load(const std::filesystem::path& file);
  // configs/workflow/carotid.yaml from the shipped resources.
  static Workflow load_default();

  int stage_count() const { return static_cast<int>(spec_.stages.size()); }
  bool valid_stage(int number) const { return number >= 1 && number <= stage_count(); }  // 1..stage_count
  bool valid_api(int index) const { return index >= 0 && index < static_cast<int>(spec_.apis.size()); }
  const StageSpec& stage(int number) const;           // 1..stage_count
  int stage_number(const std::string& name) const;    // throws Error for unknown names
  int find_stage(const std::string& name) const;      // 0 when unknown
  const ApiSpec& api(const std::string& name) const;  // throws Error for unknown names
  int api_index(const std::string& name) const;       // -1 when unknown
  const std::vector<ApiSpec>& apis() const { return spec_.apis; }
  const ApiSpec& next_api(int stage_number) const { return api(stage(stage_number).next_api); }
  // True when stage s + 1 has stage s's motion phase and next API (carotid: stages 1 and 2), so a
  // premature answer s + 1 in stage s moved the probe as s does and the examination can go back to s.
  // False for s outside 1..stage_count - 1.
  bool same_motion_as_next(int s) const;
  // Embedding of a (previous) stage: 0 = no previous stage. embedding_dim floats.
  std::vector<float> embedding(int stage_number) const;
  int embedding_dim() const { return spec_.embedding_dim; }
  const WorkflowSpec& spec() const { return spec_; }
  std::string stage_list() const;  // "1 Examine CCA proximal, 2 ..." for messages

 private:
  WorkflowSpec spec_;
};

}  // namespace ragruss::workflow
