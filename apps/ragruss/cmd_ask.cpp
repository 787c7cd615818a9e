// `ragruss ask`: one query against a bundle, or a line-per-request JSON server on stdin/stdout.
#include <iostream>
#include <map>
#include <memory>
#include <string>

#include "cli.h"
#include "ragruss/bundle/bundle.h"
#include "ragruss/bundle/policy.h"
#include "ragruss/core/error.h"
#include "ragruss/workflow/workflow.h"

namespace {

struct Args {
  std::string bundle, previous_stage, mode = "rag", policy;
  std::vector<std::string> images;
  int k = 2;
  std::int64_t max_new_tokens = 48;
  bool json = false, serve = false, no_prefix_cache = false, no_frame_cache = false, constrained = false,
       consistent = false;
};

// Examinations open at once in `--serve --policy` (each holds window_frames frames and its policy state).
constexpr std::size_t kMaxExaminations = 64;

// Writes one reply line: the request's id (once known) and ok / error around what `answer` returns.
template <class Answer>
void reply_line(Answer&& answer) {
  nlohmann::json reply;
  nlohmann::json id(nlohmann::json::value_t::discarded);
  try {
    reply.update(answer(id));
    reply["ok"] = true;
  } catch (const ragruss::Error& e) {
    reply = {{"ok", false}, {"error", e.what()}};
  } catch (const std::exception& e) {
    reply = {{"ok", false}, {"error", std::string("internal: ") + e.what()}};
  }
  if (!id.is_discarded()) reply["id"] = id;
  std::cout << reply.dump() << std::endl;
}

// `--serve`: one independent query per line.
void serve(const ragruss::bundle::Assistant& a, const Args& defaults) {
  ragruss::bundle::ServeDefaults serve_defaults;
  serve_defaults.k = defaults.k;
  serve_defaults.mode = defaults.mode;
  serve_defaults.decoding = ragruss::vlm::decoding_of(defaults.constrained, defaults.consistent);
  std::string line;
  while (std::getline(std::cin, line)) {
    if (line.empty()) continue;
    reply_line([&](nlohmann::json& id) {
      const auto r = ragruss::bundle::parse_serve_request(line, a.workflow(), serve_defaults, &id);
      const at::Tensor previous = ragruss::bundle::load_request_image(r.previous, "previous");
      const at::Tensor current = ragruss::bundle::load_request_image(r.current, "current");
      const auto answer = a.ask(current, previous, r.previous_stage, r.k, r.mode, defaults.max_new_tokens, r.decoding);
      return answer.to_json(a.workflow());
    });
  }
}

// `--serve --policy MODE`: one Examination per "examination" id, stepped as evaluate steps MODE.
void serve_examinations(const std::shared_ptr<const ragruss::bundle::Assistant>& a, const Args& args) {
  ragruss::bundle::Examination(a, args.policy, args.max_new_tokens);  // an unknown mode fails here, once
  std::map<std::string, std::unique_ptr<ragruss::bundle::Examination>> examinations;
  std::string line;
  while (std::getline(std::cin, line)) {
    if (line.empty()) continue;
    reply_line([&](nlohmann::json& id) {
      const auto r = ragruss::bundle::parse_examination_request(line, &id);
      nlohmann::json reply;
      if (!r.examination.empty()) reply["examination"] = nlohmann::json::parse(r.examination);
      auto it = examinations.find(r.examination);
      if (r.end) {
        RAGRUSS_CHECK(it != examinations.end(),
                      "examination " << (r.examination.empty() ? "\"\"" : r.examination) << ": not open");
        reply.update({{"ended", true}, {"steps", it->second->steps()}});
        examinations.erase(it);
        return reply;
      }
      const at::Tensor current = ragruss::bundle::load_request_image(r.current, "current");
      if (it == examinations.end() || r.reset) {
        RAGRUSS_CHECK(it != examinations.end() || examinations.size() < kMaxExaminations,
                      "examination: " << kMaxExaminations
                                      << " examinations are open; end one with {\"examination\": ..., "
                                         "\"end\": true}");
        auto exam = std::make_unique<ragruss::bundle::Examination>(a, args.policy, args.max_new_tokens);
        it = examinations.insert_or_assign(r.examination, std::move(exam)).first;
      }
      reply.update(it->second->reply(it->second->step(current)));
      return reply;
    });
  }
}

void setup(ragruss::app::Command& cmd) {
  static Args args;
  cmd.add_input_dir("--bundle", args.bundle, "bundle folder (ragruss export)");
  cmd.app->add_option("--image", args.images, "CURRENT.png then PREVIOUS.png (I_t, I_t-D), 8-bit grayscale");
  cmd.app->add_option("--previous-stage", args.previous_stage, "the previously predicted stage (default: none)");
  cmd.app->add_option("--k", args.k, "retrieved contexts")->capture_default_str();
  cmd.app
      ->add_option("--mode", args.mode,
                   "rag (RAG-RUSS), rag-only (the answers of the stage most of the k contexts name; k <= 2: the top-1 "
                   "context's) or vlm-only (k = 0)")
      ->capture_default_str()
      ->check(CLI::IsMember({"rag", "rag-only", "vlm-only"}));
  cmd.app->add_option("--max-new-tokens", args.max_new_tokens, "per answer")->capture_default_str();
  cmd.app->add_flag(
      "--constrained", args.constrained,
      "decode the stage and API over the workflow's allowed answers only (the stage after the previous one: "
      "the same or the next)");
  cmd.app->add_flag("--consistent", args.consistent,
                    "as --constrained, and the explanation and next API are the ones the workflow gives the answered "
                    "stage (the three answers cannot contradict each other)");
  cmd.app->add_flag("--json", args.json, "print the answer as one JSON object");
  cmd.app->add_flag("--no-prefix-cache", args.no_prefix_cache,
                    "recompute the prompt's fixed beginning every query (the latency ablation)");
  cmd.app->add_flag("--no-frame-cache", args.no_frame_cache,
                    "project the contexts' frames again every query instead of keeping them by frame id (the latency "
                    "ablation; answers are the same)");
  cmd.app->add_flag(
      "--serve", args.serve,
      "keep the bundle loaded and answer one JSON request per stdin line with one JSON line:\n"
      "  {\"id\": 1, \"current\": {\"path\": \"a.png\"} | {\"base64\": \"...\"}, \"previous\": ..., "
      "\"previous_stage\": \"Examine CCA proximal\", \"k\": 2, \"mode\": \"rag\", \"constrained\": false, "
      "\"consistent\": false}\n"
      "a malformed request gets {\"ok\": false, \"error\": ...} and the server goes on");
  cmd.app->add_option(
      "--policy", args.policy,
      "with --serve: run whole examinations as `evaluate --modes MODE` runs them (e.g. "
      "rag@2+consistent+confirm-motion): one request per frame, {\"id\": 1, \"examination\": \"left\", \"current\": "
      "IMAGE, \"reset\": false}; the server pairs each frame with the one window_frames - 1 before it, feeds back "
      "its own stage and keeps the mode's state (+confirm, +retract) per examination; the robot executes the returned "
      "next_api. {\"examination\": ..., \"end\": true} closes an examination (at most 64 open)");
  cmd.reads_options = false;  // every input is a flag
  cmd.run = [&cmd] {
    if (!args.policy.empty()) {
      RAGRUSS_CHECK(args.serve, "--policy: runs examinations through --serve; give --serve too");
      for (const char* flag : {"--image", "--previous-stage", "--k", "--mode", "--constrained", "--consistent"})
        RAGRUSS_CHECK(cmd.app->count(flag) == 0,
                      flag << ": not taken with --policy (the mode \"" << args.policy << "\" decides the query)");
    }
    auto assistant = ragruss::bundle::Assistant::load(args.bundle);
    assistant.set_prefix_cache(!args.no_prefix_cache);
    assistant.set_frame_cache(!args.no_frame_cache);
    if (!args.policy.empty()) {
      serve_examinations(std::make_shared<const ragruss::bundle::Assistant>(std::move(assistant)), args);
      return;
    }
    if (args.serve) {
      serve(assistant, args);
      return;
    }
    RAGRUSS_CHECK(args.images.size() == 2,
                  "--image: give CURRENT.png and PREVIOUS.png (got " << args.images.size() << ")");
    const auto answer = assistant.ask(ragruss::bundle::read_grayscale_image(args.images[0]),
                                      ragruss::bundle::read_grayscale_image(args.images[1]),
                                      ragruss::bundle::previous_stage_number(assistant.workflow(), args.previous_stage),
                                      args.k, ragruss::bundle::parse_mode(args.mode), args.max_new_tokens,
                                      ragruss::vlm::decoding_of(args.constrained, args.consistent));
    const auto j = answer.to_json(assistant.workflow());
    if (args.json) {
      std::cout << j.dump(2) << "\n";
      return;
    }
    std::cout << "stage:       " << j["stage"].get<std::string>() << (answer.stage ? "" : " (invalid answer)") << "\n"
              << "explanation: " << j.value("explanation", std::string()) << "\n"
              << "next API:    " << j["next_api"].get<std::string>() << (answer.api >= 0 ? "" : " (invalid answer)")
              << "\n";
    for (const auto& c : answer.contexts)
      std::cout << "context:     " << c["stage"].get<std::string>() << " (" << c["subject"].get<std::string>()
                << ", similarity " << c["similarity"].get<double>() << ")\n";
  };
}

const ragruss::app::Registration reg{"ask", "answer one query (stage, explanation, next API) against a bundle", setup,
                                     85};

}  // namespace
