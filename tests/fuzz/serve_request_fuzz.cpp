// `ragruss ask --serve` request lines: parse_serve_request against the default (carotid) workflow
// and parse_examination_request (`--serve --policy`), then the inline ({"base64"}) images through OpenCV's decoder (not
// instrumented; a crash inside it is still reported). Image paths are not opened: the server reads the files a request
// names by design.
#include "fuzz_support.h"
#include "ragruss/bundle/request.h"
#include "ragruss/workflow/workflow.h"

namespace {

// As cmd_ask.cpp's serve loops: parse, then the reply, an error one too, must serialise (dump throws on
// bad UTF-8).
template <class Parse>
void parse_and_reply(Parse&& parse) {
  ragruss::fuzz::expect_clean([&] {
    nlohmann::json reply;
    nlohmann::json id(nlohmann::json::value_t::discarded);
    try {
      parse(reply, id);
    } catch (const ragruss::Error& e) {
      reply["ok"] = false;
      reply["error"] = e.what();
      if (!id.is_discarded()) reply["id"] = id;
      reply.dump();
      throw;
    }
    if (!id.is_discarded()) reply["id"] = id;
    reply.dump();
  });
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const auto wf = ragruss::workflow::Workflow::load_default();
  const std::string_view line(reinterpret_cast<const char*>(data), size);
  parse_and_reply([&](nlohmann::json&, nlohmann::json& id) {
    const auto r = ragruss::bundle::parse_serve_request(line, wf, ragruss::bundle::ServeDefaults{}, &id);
    if (r.previous.is_inline) ragruss::bundle::load_request_image(r.previous, "previous");
    if (r.current.is_inline) ragruss::bundle::load_request_image(r.current, "current");
  });
  parse_and_reply([&](nlohmann::json& reply, nlohmann::json& id) {
    const auto r = ragruss::bundle::parse_examination_request(line, &id);
    if (!r.examination.empty()) reply["examination"] = nlohmann::json::parse(r.examination);
    if (!r.end && r.current.is_inline) ragruss::bundle::load_request_image(r.current, "current");
  });
  return 0;
}
