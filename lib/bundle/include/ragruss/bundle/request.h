#pragma once
// What a query to a bundle is made of, parsed from outside data: the answer mode, the B-mode
// images, and the request lines of `ragruss ask --serve` (one JSON object per line). Torch-light:
// no model is involved, so the fuzz target tests/fuzz/serve_request_fuzz.cpp builds this alone.
#include <ATen/core/Tensor.h>

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>

#include "ragruss/vlm/decoding.h"

namespace ragruss::workflow {
class Workflow;
}

namespace ragruss::bundle {

enum class Mode { rag, rag_only, vlm_only };
// "rag" (RAG-RUSS: k retrieved contexts, then the VLM), "rag-only" (the stage most of the k contexts
// name, ties to the better ranked, and that context's next API: for k <= 2 the top-1 context's
// answers), "vlm-only" (the VLM with k = 0).
Mode parse_mode(const std::string& name);

// Reads a PNG (or any OpenCV format) as a (rows, cols) uint8 tensor; 8-bit grayscale only (a
// colour image is converted when its three channels are equal, else an error).
at::Tensor read_grayscale_image(const std::filesystem::path& path);
at::Tensor decode_grayscale_image(const std::string& bytes, const std::string& what);

// An image of a request: a file to read (`path`), or the bytes of an image file given inline.
struct RequestImage {
  bool is_inline = false;
  std::filesystem::path path;  // when !is_inline
  std::string bytes;           // when is_inline: the decoded base64 (a PNG file's bytes)
};
// The (rows, cols) uint8 image: read_grayscale_image(path) or decode_grayscale_image(bytes, key).
at::Tensor load_request_image(const RequestImage& image, const std::string& key);

// A previous stage given by name (`--previous-stage`, a request's "previous_stage"): 0 for none ("",
// "none", "No previous stage"), else its 1-based number in the workflow; another name throws Error.
int previous_stage_number(const workflow::Workflow& wf, const std::string& name);

// Standard base64 (RFC 4648 alphabet; '=', CR and LF ignored); other characters throw Error.
std::string base64_decode(std::string_view text);

// What a request may leave out.
struct ServeDefaults {
  int k = 2;                                     // contexts when the request has no "k"
  std::string mode = "rag";                      // when it has no "mode"
  vlm::Decoding decoding = vlm::Decoding::free;  // when it has neither "constrained" nor "consistent"
};

// One `ask --serve` request line:
//   {"id": any, "current": IMAGE, "previous": IMAGE, "previous_stage": "Examine CCA proximal",
//    "k": 2, "mode": "rag", "constrained": false, "consistent": false}
// IMAGE is a file path string, {"path": FILE} or {"base64": "<PNG bytes>"}. Keys other than these
// are ignored.
struct ServeRequest {
  RequestImage current, previous;  // I_t, I_{t-D}
  int previous_stage = 0;          // 1-based stage of the workflow; 0 = none ("", "none", "No previous stage")
  int k = 2;                       // >= 0; the assistant checks the upper bound against its database
  Mode mode = Mode::rag;
  // "constrained": true -> constrained; "consistent": true -> consistent (either way); a key left
  // out takes the default's.
  vlm::Decoding decoding = vlm::Decoding::free;
};
// Parses and checks one line against the workflow; every fault throws Error("<key>: ..."). The
// images are not read here (load_request_image). `id`, when given, is set to the request's "id" as
// soon as the line is a JSON object holding one, so that an error reply can carry it.
ServeRequest parse_serve_request(std::string_view line, const workflow::Workflow& wf, const ServeDefaults& defaults,
                                 nlohmann::json* id = nullptr);

// One `ask --serve --policy MODE` request line, a step of an examination:
//   {"id": any, "examination": "any string or number", "current": IMAGE, "reset": false}
//   {"id": any, "examination": ..., "end": true}
// The server pairs the frames and feeds back the policy's own stage (bundle::Examination), so the
// keys of a single query ("previous", "previous_stage", "k", "mode", "constrained", "consistent")
// are refused, each with an error naming it. "examination" defaults to "" (one examination at a time);
// "reset": true starts that examination again before this frame; "end": true (no image)
// forgets it. Other keys are ignored.
struct ExaminationRequest {
  std::string examination;  // the "examination" value as JSON text ("\"left\"", "3"; "" when absent)
  bool reset = false, end = false;
  RequestImage current;  // unless end
};
ExaminationRequest parse_examination_request(std::string_view line, nlohmann::json* id = nullptr);

}  // namespace ragruss::bundle
