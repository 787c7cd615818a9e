#pragma once
// In-memory demonstrations for dataset tests: frame metadata shaped like a carotid scan.
#include <string>
#include <vector>

#include "ragruss/demo/frames.h"
#include "ragruss/workflow/workflow.h"

namespace ragruss::dataset::testing {

// One complete scan's stage sequence (steps per stage) and a short one around stage 4.
inline demo::SubjectFrames synthetic_subject(const workflow::Workflow& wf, const std::string& name, int extra = 0) {
  demo::SubjectFrames sf;
  sf.subject = name;
  sf.rows = 8;
  sf.columns = 8;
  for (int s = 1; s <= wf.stage_count(); ++s) sf.stage_names.push_back(wf.stage(s).name);
  for (const auto& a : wf.apis()) sf.api_names.push_back(a.name);
  const std::vector<std::vector<int>> scans = {{1, 1, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4, 5, 5, 6, 7, 7, 7, 8, 8},
                                               {1, 1, 1, 2, 2, 2, 2, 3, 3, 4, 4, 4, 5, 6, 7, 7, 8},
                                               {3, 3, 4, 4, 4, 4}};
  for (std::size_t k = 0; k < scans.size(); ++k) {
    std::vector<int> stages = scans[k];
    for (int e = 0; e < extra; ++e) stages.push_back(stages.back());
    demo::ScanInfo info{static_cast<int>(k),
                        k < 2 ? "complete" : "short",
                        k < 2 ? 0 : 4,
                        static_cast<int>(sf.frames.size()),
                        static_cast<int>(stages.size()),
                        0};
    sf.scans.push_back(info);
    for (std::size_t i = 0; i < stages.size(); ++i) {
      demo::FrameRecord r;
      r.scan = info.id;
      r.step = static_cast<int>(i);
      r.stage = stages[i];
      r.next_api = wf.api_index(wf.stage(stages[i]).next_api);
      r.phase = demo::parse_phase(wf.stage(stages[i]).phase);
      r.position_mm = {0.0, 0.0, static_cast<double>(i)};
      sf.frames.push_back(r);
    }
  }
  return sf;
}

}  // namespace ragruss::dataset::testing
