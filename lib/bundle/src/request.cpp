// Modes, B-mode images and `ask --serve` request lines (ragruss/bundle/request.h).
#include "ragruss/bundle/request.h"

#include <torch/torch.h>

#include <cstring>
#include <limits>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/workflow/workflow.h"

namespace fs = std::filesystem;

namespace ragruss::bundle {

namespace {

// {"path": FILE} or {"base64": PNG bytes}, or a plain string path.
RequestImage request_image(const nlohmann::json& v, const std::string& key) {
  RequestImage image;
  if (v.is_string()) {
    image.path = v.get<std::string>();
    return image;
  }
  RAGRUSS_CHECK(v.is_object(), key << ": expected a file path or {\"path\"} / {\"base64\"}");
  if (v.contains("path") && v["path"].is_string()) {
    image.path = v["path"].get<std::string>();
    return image;
  }
  RAGRUSS_CHECK(v.contains("base64") && v["base64"].is_string(), key << ": expected \"path\" or \"base64\" (a string)");
  image.is_inline = true;
  image.bytes = base64_decode(v["base64"].get<std::string>());
  return image;
}

// A request's optional boolean `key`: `otherwise` when absent, else it must be true or false.
bool optional_bool(const nlohmann::json& req, const char* key, bool otherwise) {
  RAGRUSS_CHECK(!req.contains(key) || req[key].is_boolean(), key << ": expected true or false");
  return req.value(key, otherwise);
}

nlohmann::json parse_request_object(std::string_view line, nlohmann::json* id) {
  nlohmann::json req;
  try {
    req = nlohmann::json::parse(line);
  } catch (const nlohmann::json::exception&) {
    RAGRUSS_FAIL("request: not valid JSON");
  }
  RAGRUSS_CHECK(req.is_object(), "request: expected a JSON object");
  if (id && req.contains("id")) *id = req["id"];
  return req;
}

}  // namespace

int previous_stage_number(const workflow::Workflow& wf, const std::string& name) {
  if (name.empty() || name == "none" || name == "No previous stage") return 0;
  const int s = wf.find_stage(name);
  RAGRUSS_CHECK(s > 0, "previous stage \"" << name << "\" is not a stage of the workflow (" << wf.stage_list() << ")");
  return s;
}

Mode parse_mode(const std::string& name) {
  if (name == "rag") return Mode::rag;
  if (name == "rag-only") return Mode::rag_only;
  if (name == "vlm-only") return Mode::vlm_only;
  RAGRUSS_FAIL("mode \"" << name << "\": expected rag, rag-only or vlm-only");
}

at::Tensor decode_grayscale_image(const std::string& bytes, const std::string& what) {
  const std::vector<std::uint8_t> buf(bytes.begin(), bytes.end());
  cv::Mat m;
  try {
    m = cv::imdecode(buf, cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception&) {
    m = cv::Mat();
  }
  RAGRUSS_CHECK(!m.empty(), what << ": not a readable image (PNG expected)");
  RAGRUSS_CHECK(m.depth() == CV_8U, what << ": expected 8-bit pixels, got depth " << m.depth()
                                         << " (16-bit or float images are not B-mode frames)");
  if (m.channels() == 3 || m.channels() == 4) {
    std::vector<cv::Mat> ch;
    cv::split(m, ch);
    RAGRUSS_CHECK(cv::countNonZero(ch[0] != ch[1]) == 0 && cv::countNonZero(ch[1] != ch[2]) == 0,
                  what << ": a colour image; expected a grayscale B-mode frame");
    m = ch[0];
  }
  RAGRUSS_CHECK(m.channels() == 1, what << ": expected one channel, got " << m.channels());
  at::Tensor t = torch::empty({m.rows, m.cols}, torch::kUInt8);
  for (int r = 0; r < m.rows; ++r)
    std::memcpy(t.data_ptr<std::uint8_t>() + static_cast<std::size_t>(r) * m.cols, m.ptr(r), m.cols);
  return t;
}

at::Tensor read_grayscale_image(const fs::path& path) {
  RAGRUSS_CHECK_FOUND(fs::exists(path), path.string() << ": no such file");
  return decode_grayscale_image(read_text_file(path), path.string());
}

at::Tensor load_request_image(const RequestImage& image, const std::string& key) {
  return image.is_inline ? decode_grayscale_image(image.bytes, key) : read_grayscale_image(image.path);
}

std::string base64_decode(std::string_view in) {
  static const std::string chars = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  int val = 0, bits = -8;
  for (unsigned char c : in) {
    if (c == '=' || c == '\n' || c == '\r') continue;
    const auto p = chars.find(static_cast<char>(c));
    RAGRUSS_CHECK(p != std::string::npos, "image: not valid base64");
    val = ((val << 6) + static_cast<int>(p)) & 0xffffff;  // only the last 24 bits are ever read
    bits += 6;
    if (bits >= 0) {
      out.push_back(static_cast<char>((val >> bits) & 0xff));
      bits -= 8;
    }
  }
  return out;
}

ServeRequest parse_serve_request(std::string_view line, const workflow::Workflow& wf, const ServeDefaults& defaults,
                                 nlohmann::json* id) {
  const nlohmann::json req = parse_request_object(line, id);
  RAGRUSS_CHECK(req.contains("current") && req.contains("previous"),
                "request: needs \"current\" and \"previous\" images");
  ServeRequest r;
  r.k = defaults.k;
  if (req.contains("k")) {
    const nlohmann::json& k = req["k"];
    const bool ok = (k.is_number_unsigned() && k.get<std::uint64_t>() <= std::numeric_limits<int>::max()) ||
                    (k.is_number_integer() && k.get<std::int64_t>() >= 0 &&
                     k.get<std::int64_t>() <= std::numeric_limits<int>::max());
    RAGRUSS_CHECK(ok, "k: expected a non-negative integer");
    r.k = static_cast<int>(k.get<std::int64_t>());
  }
  RAGRUSS_CHECK(r.k >= 0, "k: expected a non-negative integer");
  RAGRUSS_CHECK(!req.contains("previous_stage") || req["previous_stage"].is_string(),
                "previous_stage: expected a string");
  const std::string stage = req.value("previous_stage", std::string());
  RAGRUSS_CHECK(!req.contains("mode") || req["mode"].is_string(), "mode: expected a string (rag, rag-only, vlm-only)");
  const std::string mode = req.value("mode", defaults.mode);
  const bool constrained = optional_bool(req, "constrained", defaults.decoding != vlm::Decoding::free);
  const bool consistent = optional_bool(req, "consistent", defaults.decoding == vlm::Decoding::consistent);
  r.decoding = vlm::decoding_of(constrained, consistent);
  r.mode = parse_mode(mode);
  r.previous_stage = previous_stage_number(wf, stage);
  r.previous = request_image(req["previous"], "previous");
  r.current = request_image(req["current"], "current");
  return r;
}

ExaminationRequest parse_examination_request(std::string_view line, nlohmann::json* id) {
  const nlohmann::json req = parse_request_object(line, id);
  for (const char* key : {"previous", "previous_stage", "k", "mode", "constrained", "consistent"})
    RAGRUSS_CHECK(!req.contains(key), key << ": not taken with --policy (the examination pairs its own frames and "
                                             "feeds back its own stage; the policy's mode decides the rest)");
  ExaminationRequest r;
  if (req.contains("examination")) {
    const nlohmann::json& s = req["examination"];
    RAGRUSS_CHECK(s.is_string() || s.is_number_integer(), "examination: expected a string or an integer");
    r.examination = s.dump();
  }
  r.reset = optional_bool(req, "reset", false);
  r.end = optional_bool(req, "end", false);
  if (r.end) {
    RAGRUSS_CHECK(!req.contains("current") && !r.reset, "end: ends the examination; give no \"current\" or \"reset\"");
    return r;
  }
  RAGRUSS_CHECK(req.contains("current"), "request: needs a \"current\" image (or \"end\": true)");
  r.current = request_image(req["current"], "current");
  return r;
}

}  // namespace ragruss::bundle
