#pragma once
// How the model's answers are decoded, as a name: the one switch that eval-answers' `decodings`,
// closed-loop modes ("+constrained", "+consistent"), `ask --constrained / --consistent` and
// `ask --serve` requests all map to. Torch-free and header-only, so the request parser (and its
// fuzz target) uses it without the model.
#include <string>

#include "ragruss/core/error.h"

namespace ragruss::vlm {

// The decodings answers are evaluated and served with:
//   free        greedy over the vocabulary (the paper's);
//   constrained (ours) the stage and the API restricted to workflow_choices;
//   consistent  (ours) constrained, and once the stage is answered, the explanation and the next API
//               are the ones the workflow gives that stage (turns 1 and 2 restricted to that one
//               answer each), so the three answers cannot contradict each other;
//   consistent-back (ours) consistent, and the stage may also step back from the previous stage s to
//               s - 1 where the two move the probe alike (workflow::Workflow::same_motion_as_next(s - 1):
//               carotid 1 <-> 2 <-> 3), so an early answer there can be taken back: it has executed the
//               same motion the earlier stage would have.
enum class Decoding { free, constrained, consistent, consistent_back };

inline constexpr const char* kDecodingNames[] = {"free", "constrained", "consistent",
                                                 "consistent-back"};  // Decoding's order
inline const char* decoding_name(Decoding decoding) { return kDecodingNames[static_cast<int>(decoding)]; }

// "free" | "constrained" | "consistent" | "consistent-back"; Error naming the accepted ones otherwise.
inline Decoding parse_decoding(const std::string& name) {
  for (Decoding d : {Decoding::free, Decoding::constrained, Decoding::consistent, Decoding::consistent_back})
    if (name == decoding_name(d)) return d;
  RAGRUSS_FAIL("\"" << name << "\" is not a decoding (free, constrained, consistent, consistent-back)");
}

// The decoding two switches ask for (`--constrained`, `--consistent`; a request's "constrained",
// "consistent"): consistent implies constrained.
inline Decoding decoding_of(bool constrained, bool consistent) {
  return consistent ? Decoding::consistent : (constrained ? Decoding::constrained : Decoding::free);
}

}  // namespace ragruss::vlm
