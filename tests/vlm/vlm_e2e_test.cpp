// The VLM half of the pipeline through the CLI on freshly generated miniature data: fast phantoms ->
// demos -> dataset -> features (a narrow random encoder) -> train-retriever -> icl -> pretrain-lm ->
// pretrain-projector -> finetune -> eval-answers. Slow (a few minutes).
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "ragruss/core/fileio.h"
#include "ragruss/workflow/workflow.h"
#include "support/test_support.h"

namespace fs = std::filesystem;

namespace ragruss {
namespace {

void must(const std::string& args) {
  const auto r = test::run_ragruss(args + " --quiet");
  ASSERT_EQ(r.exit_code, 0) << "ragruss " << args << "\n" << r.output;
}

nlohmann::json manifest(const fs::path& dir) { return nlohmann::json::parse(read_text_file(dir / "manifest.json")); }

std::vector<nlohmann::json> lines(const fs::path& file) {
  std::ifstream in(file);
  std::vector<nlohmann::json> out;
  for (std::string line; std::getline(in, line);)
    if (!line.empty()) out.push_back(nlohmann::json::parse(line));
  return out;
}

TEST(VlmEndToEnd, MiniatureChainTrainsAndAnswers) {
  test::TempDir tmp;
  const std::string d = tmp.path().string();
  must("phantom --preset fast --subjects 4 --seed 3 --out " + d + "/ph");
  must("demos --subjects " + d + "/ph --out " + d + "/demos");
  must("dataset --demos " + d + "/demos --recipe datasets/carotid.yaml --out " + d +
       "/ds --set split.train_count=3 --set split.test_count=1");
  test::write_text(
      tmp / "arch.yaml",
      "hidden_size: 32\nintermediate_size: 64\nnum_hidden_layers: 2\nnum_attention_heads: 2\n"
      "image_size: 224\npatch_size: 32\nnum_channels: 3\nhidden_act: quick_gelu\nlayer_norm_eps: 1.0e-5\n");
  must("pretrain-encoder --dataset " + d + "/ds --out " + d + "/enc --set architecture=" + d +
       "/arch.yaml --set epochs=1 --set max_frames=128 --set probe_frames=64 --set probe_steps=10 --set batch_size=32");
  must("features --dataset " + d + "/ds --encoder " + d + "/enc --out " + d +
       "/feat/feat.h5 --set encoder.shift_grid=1");
  must("train-retriever --dataset " + d + "/ds --features " + d +
       "/feat/feat.h5 --config configs/train/retriever_tiny.yaml --set epochs=1 --set model.input_dim=80 --out " + d +
       "/ret");
  must("icl --dataset " + d + "/ds --retriever " + d + "/ret --features " + d + "/feat/feat.h5 --out " + d +
       "/icl --set train_previous_lag=0.5 --set train_previous_lead=0.3");
  // The previous-stage lag and lead: a share of the training samples that stay in a stage >= 2 name
  // the stage before as previous, a share of the others whose next stage moves the probe as theirs does
  // (the same phase and next API: stages 1 and 2) the stage after, in the field and the question; their
  // answer stays the truth; the test split keeps its previous stages.
  {
    const auto wf = workflow::Workflow::load_default();
    std::int64_t lagged = 0, led = 0, stays = 0;
    for (const auto& s : lines(fs::path(d) / "icl" / "c_train.jsonl")) {
      const int prev = wf.find_stage(s.value("previous_stage", std::string()));
      const int stage = wf.find_stage(s["stage"].get<std::string>());
      if (s.value("previous_stage_lagged", false)) {
        ++lagged;
        EXPECT_EQ(prev, stage - 1) << s.dump();
        EXPECT_NE(s["conversations"][0]["value"].get<std::string>().find(wf.stage(prev).name), std::string::npos);
        EXPECT_EQ(s["conversations"][1]["value"], s["stage"]);
      } else if (s.value("previous_stage_led", false)) {
        ++led;
        EXPECT_EQ(prev, stage + 1) << s.dump();
        EXPECT_EQ(wf.stage(stage).phase, wf.stage(prev).phase) << s.dump();
        EXPECT_EQ(wf.stage(stage).next_api, wf.stage(prev).next_api) << s.dump();
        EXPECT_NE(s["conversations"][0]["value"].get<std::string>().find(wf.stage(prev).name), std::string::npos);
        EXPECT_EQ(s["conversations"][1]["value"], s["stage"]);
      } else if (prev == stage && prev >= 2) {
        ++stays;
      }
    }
    EXPECT_GT(lagged, 0);
    EXPECT_GT(led, 0);
    EXPECT_GT(stays, 0);
    const auto info = nlohmann::json::parse(read_text_file(fs::path(d) / "icl" / "icl.json"));
    EXPECT_EQ(info["train_previous_lagged"].get<std::int64_t>(), lagged);
    EXPECT_EQ(info["train_previous_led"].get<std::int64_t>(), led);
    for (const auto& s : lines(fs::path(d) / "icl" / "c_test.jsonl")) {
      EXPECT_FALSE(s.contains("previous_stage_lagged"));
      EXPECT_FALSE(s.contains("previous_stage_led"));
    }
  }
  // Contexts never come from the query's subject; the test split keeps k = 2, training samples a mix.
  std::set<int> ks;
  for (const char* split : {"c_train.jsonl", "c_test.jsonl"})
    for (const auto& s : lines(fs::path(d) / "icl" / split)) {
      ASSERT_EQ(s["contexts"].size(), 2u);
      for (const auto& c : s["contexts"]) {
        EXPECT_NE(c["subject"], s["subject"]);
        EXPECT_TRUE(c.contains("similarity"));
      }
      if (std::string(split) == "c_train.jsonl")
        ks.insert(s["k"].get<int>());
      else
        EXPECT_EQ(s["k"].get<int>(), 2);
    }
  EXPECT_EQ(ks, (std::set<int>{0, 1, 2}));

  // Cross-fitting: three fold retrievers, each without one of the three training subjects (in training
  // and in its database); icl then takes each training sample's contexts from the one that never saw
  // its subject, the test samples' from the main retriever.
  std::set<std::string> held_out;
  std::string folds_flags;
  for (int f = 0; f < 3; ++f) {
    const std::string dir = d + "/ret_fold" + std::to_string(f);
    must("train-retriever --dataset " + d + "/ds --features " + d +
         "/feat/feat.h5 --config configs/train/retriever_tiny.yaml --set epochs=1 --set model.input_dim=80"
         " --set holdout_folds=3 --set holdout_fold=" +
         std::to_string(f) + " --out " + dir);
    const auto holdout = nlohmann::json::parse(read_text_file(fs::path(dir) / "holdout.json"));
    ASSERT_EQ(holdout["subjects"].size(), 1u);
    const std::string subject = holdout["subjects"][0];
    held_out.insert(subject);
    for (const auto& item : lines(fs::path(dir) / "database" / "items.jsonl")) EXPECT_NE(item["subject"], subject);
    folds_flags += " --fold-retriever " + dir;
  }
  EXPECT_EQ(held_out.size(), 3u);
  must("icl --dataset " + d + "/ds --retriever " + d + "/ret --features " + d + "/feat/feat.h5 --out " + d +
       "/icl_crossfit" + folds_flags);
  {
    const auto info = nlohmann::json::parse(read_text_file(fs::path(d) / "icl_crossfit" / "icl.json"));
    ASSERT_EQ(info["fold_retrievers"].size(), 3u);
    std::int64_t samples = 0;
    for (const auto& fold : info["fold_retrievers"]) samples += fold["samples"].get<std::int64_t>();
    EXPECT_EQ(samples, info["train_samples"].get<std::int64_t>());
    const auto plain = lines(fs::path(d) / "icl" / "c_train.jsonl");
    const auto crossfit = lines(fs::path(d) / "icl_crossfit" / "c_train.jsonl");
    ASSERT_EQ(plain.size(), crossfit.size());
    std::int64_t differ = 0;
    for (std::size_t i = 0; i < plain.size(); ++i) {
      for (const auto& c : crossfit[i]["contexts"]) EXPECT_NE(c["subject"], crossfit[i]["subject"]);
      differ += plain[i]["contexts"] != crossfit[i]["contexts"];
      EXPECT_EQ(plain[i]["k"], crossfit[i]["k"]);
    }
    EXPECT_GT(differ, 0);
    EXPECT_EQ(read_text_file(fs::path(d) / "icl" / "c_test.jsonl"),
              read_text_file(fs::path(d) / "icl_crossfit" / "c_test.jsonl"));
  }
  // Folds that leave a training subject out of every holdout, or hold one out twice: one clear error.
  for (const auto& [flags, message] :
       {std::pair<std::string, std::string>{
            " --fold-retriever " + d + "/ret_fold0 --fold-retriever " + d + "/ret_fold1",
            "no fold retriever holds out training subject"},
        {" --fold-retriever " + d + "/ret_fold0 --fold-retriever " + d + "/ret_fold0", "is also held out by"},
        {" --fold-retriever " + d + "/ret", "no holdout.json"}}) {
    const auto bad = test::run_ragruss("icl --dataset " + d + "/ds --retriever " + d + "/ret --features " + d +
                                       "/feat/feat.h5 --out " + d + "/icl_bad --quiet" + flags);
    EXPECT_NE(bad.exit_code, 0) << flags;
    EXPECT_NE(bad.output.find(message), std::string::npos) << bad.output;
    EXPECT_FALSE(fs::exists(fs::path(d) / "icl_bad" / "c_train.jsonl"));
  }

  // A narrow LLaMA keeps the test quick (the shipped configs/models/llm_tiny.yaml runs in make demo).
  test::write_text(tmp / "llm.yaml",
                   "vocab_size: 1000\nhidden_size: 64\nintermediate_size: 128\nnum_hidden_layers: 2\n"
                   "num_attention_heads: 2\nmax_position_embeddings: 1024\n");
  must("pretrain-lm --dataset " + d +
       "/ds --config configs/train/lm_tiny.yaml --set tokenizer.vocab_size=500"
       " --set model=" +
       d + "/llm.yaml --set max_sequences=600 --set train.epochs=3 --set train.lr=3e-3 --out " + d + "/lm");
  const auto lm = manifest(d + "/lm")["info"];
  EXPECT_LT(lm["last_validation_loss"].get<double>(), lm["first_validation_loss"].get<double>());
  must("generate --model " + d + "/lm --ids 1 --max-new-tokens 4");
  must("pretrain-projector --dataset " + d + "/ds --features " + d + "/feat/feat.h5 --llm " + d +
       "/lm"
       " --config configs/train/projector_tiny.yaml --set train.max_samples=300 --set train.lr=3e-3 --out " +
       d + "/proj");
  const auto proj = manifest(d + "/proj")["info"];
  EXPECT_LT(proj["last_validation_loss"].get<double>(), proj["first_validation_loss"].get<double>());
  must("finetune --dataset " + d + "/icl --features " + d + "/feat/feat.h5 --init " + d +
       "/proj"
       " --config configs/train/finetune_tiny.yaml --set train.max_samples=600 --set train.epochs=2 --set train.lr=3e-3"
       " --out " +
       d + "/ft");
  const auto ft = manifest(d + "/ft")["info"];
  EXPECT_LT(ft["last_validation_loss"].get<double>(), ft["first_validation_loss"].get<double>());
  EXPECT_TRUE(fs::exists(fs::path(d) / "ft" / "adapter" / "adapter_config.json"));
  must("eval-answers --model " + d + "/ft --dataset " + d + "/icl --features " + d +
       "/feat/feat.h5 --k 0,2"
       " --set max_samples=10 --set max_new_tokens=24 --out " +
       d + "/answers");
  const auto answers = nlohmann::json::parse(read_text_file(fs::path(d) / "answers" / "answers.json"));
  for (const char* k : {"0", "2"}) {
    // Trained on the dataset's own strings: the answers parse as workflow stages and APIs; decoded
    // over the workflow's allowed answers, none is invalid.
    EXPECT_LT(answers["k"][k]["overall"]["invalid"].get<double>(), 0.5) << "k = " << k;
    EXPECT_EQ(answers["k"][std::string(k) + "+constrained"]["overall"]["invalid"].get<double>(), 0.0) << "k = " << k;
  }
  EXPECT_EQ(lines(fs::path(d) / "answers" / "generations.jsonl").size(), 40u);  // 10 samples x 2 k x 2 decodings

  // The bundle: export, verify, ask, serve, and the closed loop with the paper's modes.
  must("export --encoder " + d + "/enc --features " + d + "/feat/feat.h5 --retriever " + d + "/ret --model " + d +
       "/ft --dataset " + d + "/icl --out " + d + "/bundle");
  const auto bm = nlohmann::json::parse(read_text_file(fs::path(d) / "bundle" / "bundle.json"));
  EXPECT_EQ(bm["format"], "ragruss.bundle");
  EXPECT_TRUE(bm["files"].contains("llm/model.safetensors"));
  EXPECT_TRUE(bm["files"].contains("vlm/mm_projector.bin"));
  EXPECT_FALSE(fs::exists(fs::path(d) / "bundle.partial"));
  must("slice --subject " + d + "/ph/vol_000 --z 40 --out " + d + "/cur.png");
  must("slice --subject " + d + "/ph/vol_000 --z 36 --out " + d + "/prev.png");
  const auto ask = test::run_ragruss("ask --bundle " + d + "/bundle --image " + d + "/cur.png --image " + d +
                                     "/prev.png --previous-stage \"Examine CCA proximal\" --json --quiet");
  ASSERT_EQ(ask.exit_code, 0) << ask.output;
  const auto answer = nlohmann::json::parse(ask.output.substr(ask.output.find('{')));
  EXPECT_EQ(answer["contexts"].size(), 2u);
  EXPECT_EQ(answer["answers"].size(), 3u);
  // The same query twice gives the same answer (deterministic greedy decoding).
  const auto again = test::run_ragruss("ask --bundle " + d + "/bundle --image " + d + "/cur.png --image " + d +
                                       "/prev.png --previous-stage \"Examine CCA proximal\" --json --quiet");
  EXPECT_EQ(nlohmann::json::parse(again.output.substr(again.output.find('{')))["answers"], answer["answers"]);
  // rag-only over k contexts answers the stage most of them name (ties to the better ranked).
  for (int k : {1, 5, 9}) {
    const auto vote = test::run_ragruss("ask --bundle " + d + "/bundle --image " + d + "/cur.png --image " + d +
                                        "/prev.png --mode rag-only --k " + std::to_string(k) + " --json --quiet");
    ASSERT_EQ(vote.exit_code, 0) << vote.output;
    const auto v = nlohmann::json::parse(vote.output.substr(vote.output.find('{')));
    ASSERT_EQ(v["contexts"].size(), static_cast<std::size_t>(k));
    std::map<std::string, int> count;
    for (const auto& c : v["contexts"]) ++count[c["stage"].get<std::string>()];
    std::string expected;
    for (const auto& c : v["contexts"])  // in rank order: the first stage to reach the top count wins ties
      if (expected.empty() || count[c["stage"].get<std::string>()] > count[expected]) expected = c["stage"];
    EXPECT_EQ(v["stage"], expected) << v.dump();
    if (k == 1) EXPECT_EQ(v["stage"], v["contexts"][0]["stage"]);
  }
  // distinct_subjects: icl's k contexts come from k subjects, the first is the plain top-1; the bundle
  // exported from that icl folder retrieves so (ask.yaml), the plain one does not.
  must("icl --dataset " + d + "/ds --retriever " + d + "/ret --features " + d + "/feat/feat.h5 --out " + d +
       "/icl_distinct --set distinct_subjects=true");
  {
    const auto plain = lines(fs::path(d) / "icl" / "c_test.jsonl");
    const auto distinct = lines(fs::path(d) / "icl_distinct" / "c_test.jsonl");
    ASSERT_EQ(plain.size(), distinct.size());
    std::int64_t same_subject_pairs = 0;
    for (std::size_t i = 0; i < plain.size(); ++i) {
      same_subject_pairs += plain[i]["contexts"][0]["subject"] == plain[i]["contexts"][1]["subject"];
      EXPECT_NE(distinct[i]["contexts"][0]["subject"], distinct[i]["contexts"][1]["subject"]) << distinct[i].dump();
      EXPECT_EQ(distinct[i]["contexts"][0]["id"], plain[i]["contexts"][0]["id"]);
    }
    EXPECT_GT(same_subject_pairs, 0);  // the plain top-2 often holds two frames of one examination
    EXPECT_TRUE(nlohmann::json::parse(read_text_file(fs::path(d) / "icl_distinct" / "icl.json"))["distinct_subjects"]);
  }
  must("export --encoder " + d + "/enc --features " + d + "/feat/feat.h5 --retriever " + d + "/ret --model " + d +
       "/ft --dataset " + d + "/icl_distinct --out " + d + "/bundle_distinct");
  EXPECT_NE(read_text_file(fs::path(d) / "bundle_distinct" / "ask.yaml").find("distinct_subjects: true"),
            std::string::npos);
  EXPECT_NE(read_text_file(fs::path(d) / "bundle" / "ask.yaml").find("distinct_subjects: false"), std::string::npos);
  for (const auto& [bundle, distinct] : {std::pair<std::string, bool>{"bundle", false}, {"bundle_distinct", true}}) {
    const auto r = test::run_ragruss("ask --bundle " + d + "/" + bundle + " --image " + d + "/cur.png --image " + d +
                                     "/prev.png --mode rag-only --k 2 --json --quiet");
    ASSERT_EQ(r.exit_code, 0) << r.output;
    const auto v = nlohmann::json::parse(r.output.substr(r.output.find('{')));
    if (distinct) EXPECT_NE(v["contexts"][0]["subject"], v["contexts"][1]["subject"]) << v.dump();
  }
  // --serve: one JSON line per request; malformed requests get an error line and the server goes on.
  test::write_text(tmp / "requests.jsonl",
                   "{\"id\": 1, \"current\": \"" + d + "/cur.png\", \"previous\": {\"path\": \"" + d +
                       "/prev.png\"}}\n"
                       "{not json\n"
                       "{\"id\": 3, \"current\": \"" +
                       d + "/missing.png\", \"previous\": \"" + d +
                       "/prev.png\"}\n"
                       "{\"id\": 4, \"current\": \"" +
                       d + "/cur.png\", \"previous\": \"" + d +
                       "/prev.png\", \"previous_stage\": \"Nope\"}\n"
                       "{\"id\": 5, \"current\": \"" +
                       d + "/cur.png\", \"previous\": \"" + d + "/prev.png\", \"mode\": \"rag-only\"}\n");
  const auto served = test::run_shell(std::string(std::getenv("RAGRUSS_BINARY")) + " ask --serve --bundle " + d +
                                      "/bundle --quiet < " + (tmp / "requests.jsonl").string() + " 2>/dev/null");
  ASSERT_EQ(served.exit_code, 0) << served.output;
  std::vector<nlohmann::json> replies;
  std::istringstream rs(served.output);
  for (std::string line; std::getline(rs, line);)
    if (!line.empty() && line[0] == '{') replies.push_back(nlohmann::json::parse(line));
  ASSERT_EQ(replies.size(), 5u) << served.output;
  EXPECT_TRUE(replies[0]["ok"].get<bool>());
  EXPECT_FALSE(replies[1]["ok"].get<bool>());
  EXPECT_FALSE(replies[2]["ok"].get<bool>());
  EXPECT_NE(replies[2]["error"].get<std::string>().find("missing.png"), std::string::npos);
  EXPECT_FALSE(replies[3]["ok"].get<bool>());
  EXPECT_NE(replies[3]["error"].get<std::string>().find("not a stage"), std::string::npos);
  EXPECT_TRUE(replies[4]["ok"].get<bool>());
  EXPECT_TRUE(replies[4]["valid"].get<bool>());  // the top-1 context's stage and API are workflow names
  // --serve keeps its memory flat: 1,000 requests (every 20th through the language model) peak no
  // higher than 100 do, beyond allocator slack.
  auto soak = [&](int n) {
    std::string req;
    for (int i = 0; i < n; ++i)
      req += "{\"id\": " + std::to_string(i) + ", \"current\": \"" + d + "/cur.png\", \"previous\": \"" + d +
             "/prev.png\", \"mode\": \"" + (i % 20 == 0 ? "rag" : "rag-only") + "\", \"k\": 2}\n" +
             (i % 50 == 7 ? "{\"current\": 5}\n" : "");
    test::write_text(tmp / "soak.jsonl", req);
    const auto r = test::run_shell("/usr/bin/time -f %M -o " + (tmp / "rss.txt").string() + " " +
                                   std::string(std::getenv("RAGRUSS_BINARY")) + " ask --serve --bundle " + d +
                                   "/bundle --max-new-tokens 8 --quiet < " + (tmp / "soak.jsonl").string() + " > " +
                                   (tmp / "soak.out").string());
    EXPECT_EQ(r.exit_code, 0) << r.output;
    std::istringstream out(read_text_file(tmp / "soak.out"));
    int replies = 0, errors = 0;
    for (std::string line; std::getline(out, line);)
      if (!line.empty() && line[0] == '{') {
        ++replies;
        errors += !nlohmann::json::parse(line)["ok"].get<bool>();
      }
    EXPECT_EQ(replies, n + (n + 42) / 50);
    EXPECT_EQ(errors, (n + 42) / 50);  // exactly the malformed ones
    return std::stol(read_text_file(tmp / "rss.txt"));
  };
  const long rss_100 = soak(100), rss_1000 = soak(1000);
  EXPECT_LT(rss_1000, rss_100 + rss_100 / 20 + 4096)
      << "100 requests: " << rss_100 << " kB, 1000: " << rss_1000 << " kB";

  must("evaluate --bundle " + d + "/bundle --subjects " + d +
       "/ph --subject-ids vol_000 --modes rag-only,vlm-only,rag@2,rag@2+confirm,rag-only@3,rag@2+consistent"
       " --set loop.max_steps=8 --max-new-tokens 24 --out " +
       d + "/closed");
  const auto cl = nlohmann::json::parse(read_text_file(fs::path(d) / "closed" / "closed_loop.json"));
  for (const char* m : {"rag-only", "vlm-only", "rag@2", "rag@2+confirm", "rag-only@3", "rag@2+consistent"})
    EXPECT_TRUE(cl["modes"].contains(m)) << m;
  // `ask --serve --policy MODE` replays an examination: fed the frames evaluate rendered (--save-frames),
  // an examination decides every step as evaluate's policy of that mode did. Two examinations interleaved keep
  // their own state; a refused request is not a step; "end" closes an examination.
  for (const std::string mode : {"rag@2+consistent+confirm-motion", "rag@2+retract"}) {
    const fs::path out = fs::path(d) / ("replay_" + std::to_string(mode.size()));
    must("evaluate --bundle " + d + "/bundle --subjects " + d + "/ph --subject-ids vol_000 --modes " + mode +
         " --set loop.max_steps=8 --max-new-tokens 24 --save-frames --out " + out.string());
    const auto steps = lines(out / mode / "vol_000" / "steps.jsonl");
    ASSERT_FALSE(steps.empty()) << mode;
    std::string req;
    for (std::size_t t = 0; t < steps.size(); ++t) {
      char name[16];
      std::snprintf(name, sizeof name, "%04zu.png", t);
      const std::string frame = (out / mode / "vol_000" / "frames" / name).string();
      ASSERT_TRUE(fs::exists(frame)) << frame;
      for (const char* examination : {"\"a\"", "7"})
        req += "{\"id\": " + std::to_string(t) + ", \"examination\": " + examination + ", \"current\": \"" + frame +
               "\"}\n";
      if (t == 0)
        req += "{\"id\": \"bad\", \"examination\": \"a\", \"current\": \"" + frame +
               "\", \"previous_stage\": \"Examine CCA proximal\"}\n";
    }
    req +=
        "{\"id\": \"end\", \"examination\": 7, \"end\": true}\n{\"id\": \"again\", \"examination\": 7, \"end\": "
        "true}\n";
    test::write_text(tmp / "examination.jsonl", req);
    const auto served = test::run_shell(std::string(std::getenv("RAGRUSS_BINARY")) + " ask --serve --policy " + mode +
                                        " --bundle " + d + "/bundle --max-new-tokens 24 --quiet < " +
                                        (tmp / "examination.jsonl").string() + " 2>/dev/null");
    ASSERT_EQ(served.exit_code, 0) << served.output;
    std::map<std::string, std::vector<nlohmann::json>> by_examination;
    std::vector<nlohmann::json> others;
    std::istringstream rs(served.output);
    for (std::string line; std::getline(rs, line);) {
      if (line.empty() || line[0] != '{') continue;
      const auto j = nlohmann::json::parse(line);
      if (j.contains("step"))
        by_examination[j.contains("examination") ? j["examination"].dump() : ""].push_back(j);
      else
        others.push_back(j);
    }
    ASSERT_EQ(others.size(), 3u) << served.output;
    EXPECT_EQ(others[0]["id"], "bad");
    EXPECT_NE(others[0]["error"].get<std::string>().find("previous_stage: not taken with --policy"), std::string::npos);
    EXPECT_TRUE(others[1]["ok"].get<bool>());
    EXPECT_EQ(others[1]["steps"], static_cast<int>(steps.size()));
    EXPECT_FALSE(others[2]["ok"].get<bool>());  // already ended
    for (const char* examination : {"\"a\"", "7"}) {
      const auto& replies = by_examination[examination];
      ASSERT_EQ(replies.size(), steps.size()) << mode << " examination " << examination;
      for (std::size_t t = 0; t < steps.size(); ++t) {
        EXPECT_EQ(replies[t]["step"], static_cast<int>(t));
        EXPECT_EQ(replies[t]["stage_number"], steps[t]["stage"]) << mode << " step " << t;
        EXPECT_EQ(replies[t]["next_api"], steps[t]["api"]) << mode << " step " << t;
        EXPECT_EQ(replies[t]["answer"], steps[t]["text"]) << mode << " step " << t;
      }
    }
  }
  const auto no_serve = test::run_ragruss("ask --bundle " + d + "/bundle --policy rag@2 --quiet");
  EXPECT_NE(no_serve.exit_code, 0);
  EXPECT_NE(no_serve.output.find("--policy: runs examinations through --serve"), std::string::npos) << no_serve.output;
  const auto with_k = test::run_ragruss("ask --bundle " + d + "/bundle --serve --policy rag@2 --k 1 --quiet");
  EXPECT_NE(with_k.output.find("--k: not taken with --policy"), std::string::npos) << with_k.output;
  const auto bad_policy = test::run_shell(std::string(std::getenv("RAGRUSS_BINARY")) + " ask --bundle " + d +
                                          "/bundle --serve --policy rag@2+nope --quiet < /dev/null 2>&1");
  EXPECT_NE(bad_policy.exit_code, 0);
  EXPECT_NE(bad_policy.output.find("rag@2+nope"), std::string::npos) << bad_policy.output;

  // The suffixes go in one order: +constrained, then +confirm.
  const auto bad_mode = test::run_ragruss("evaluate --bundle " + d + "/bundle --subjects " + d +
                                          "/ph --subject-ids vol_000 --modes rag@2+confirm+constrained --out " + d +
                                          "/closed_bad --quiet");
  EXPECT_NE(bad_mode.exit_code, 0);
  EXPECT_NE(bad_mode.output.find("rag@2+confirm+constrained"), std::string::npos) << bad_mode.output;
  EXPECT_FALSE(fs::exists(fs::path(d) / "closed_bad" / "closed_loop.json"));
  // A bundle with one byte changed, a file removed or a file added is refused before use.
  fs::copy(fs::path(d) / "bundle", fs::path(d) / "b2", fs::copy_options::recursive);
  test::write_text(fs::path(d) / "b2" / "workflow.yaml",
                   read_text_file(fs::path(d) / "bundle" / "workflow.yaml") + " ");
  auto bad =
      test::run_ragruss("ask --bundle " + d + "/b2 --image " + d + "/cur.png --image " + d + "/prev.png --quiet");
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.output.find("workflow.yaml"), std::string::npos) << bad.output;
  fs::copy_file(fs::path(d) / "bundle" / "workflow.yaml", fs::path(d) / "b2" / "workflow.yaml",
                fs::copy_options::overwrite_existing);
  test::write_text(fs::path(d) / "b2" / "extra.txt", "x");
  bad = test::run_ragruss("ask --bundle " + d + "/b2 --image " + d + "/cur.png --image " + d + "/prev.png --quiet");
  EXPECT_NE(bad.output.find("extra.txt: not listed"), std::string::npos) << bad.output;
  fs::remove(fs::path(d) / "b2" / "extra.txt");
  fs::remove(fs::path(d) / "b2" / "retriever" / "retriever.yaml");
  bad = test::run_ragruss("ask --bundle " + d + "/b2 --image " + d + "/cur.png --image " + d + "/prev.png --quiet");
  EXPECT_NE(bad.output.find("retriever/retriever.yaml: missing"), std::string::npos) << bad.output;

  // Bad input: a missing retriever folder, k above the stored contexts.
  EXPECT_NE(test::run_ragruss("icl --dataset " + d + "/ds --retriever " + d + "/nothing --features " + d +
                              "/feat/feat.h5 --out " + d + "/icl2 --quiet")
                .exit_code,
            0);
  const auto bad_k = test::run_ragruss("eval-answers --model " + d + "/ft --dataset " + d + "/icl --features " + d +
                                       "/feat/feat.h5 --k 5 --out " + d + "/answers5 --quiet");
  EXPECT_NE(bad_k.exit_code, 0);
  EXPECT_NE(bad_k.output.find("5 contexts asked for"), std::string::npos) << bad_k.output;
}

}  // namespace
}  // namespace ragruss
