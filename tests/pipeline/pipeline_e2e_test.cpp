// The default pipeline through the CLI, small: fast phantoms -> demos -> dataset -> pretrain-encoder
// -> features -> train-retriever (data-parallel and resumed) -> eval-topk. Slow (a few minutes).
#include <gtest/gtest.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <fstream>
#include <iterator>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "ragruss/core/fileio.h"
#include "support/test_support.h"

namespace fs = std::filesystem;

namespace ragruss {
namespace {

using test::run_ragruss;

void must(const std::string& args) {
  const auto r = run_ragruss(args + " --quiet");
  ASSERT_EQ(r.exit_code, 0) << "ragruss " << args << "\n" << r.output;
}

nlohmann::json manifest(const fs::path& dir) { return nlohmann::json::parse(read_text_file(dir / "manifest.json")); }

TEST(PipelineEndToEnd, FastPhantomsToTopkTable) {
  test::TempDir tmp;
  const std::string d = tmp.path().string();
  must("phantom --preset fast --subjects 4 --seed 1 --out " + d + "/ph");
  must("demos --subjects " + d + "/ph --out " + d + "/demos");
  must("dataset --demos " + d + "/demos --recipe datasets/carotid.yaml --out " + d +
       "/ds --set split.train_count=3 --set split.test_count=1");
  // A narrow ViT keeps the test quick; the default (configs/models/tiny.yaml) runs in make demo.
  test::write_text(
      tmp / "arch.yaml",
      "hidden_size: 64\nintermediate_size: 128\nnum_hidden_layers: 3\nnum_attention_heads: 2\n"
      "image_size: 224\npatch_size: 32\nnum_channels: 3\nhidden_act: quick_gelu\nlayer_norm_eps: 1.0e-5\n");
  // A file of someone else's in the folder (as `ragruss run` keeps run_step.log there, whose bytes
  // differ between a killed and an uninterrupted run) is not one of the step's outputs.
  test::write_text(tmp / "enc" / "run_step.log", "not the encoder's\n");
  must(
      "pretrain-encoder --dataset " + d + "/ds --out " + d + "/enc --set architecture=" + d +
      "/arch.yaml --set epochs=1 --set max_frames=256 --set probe_frames=128 --set probe_steps=50 --set batch_size=32");
  EXPECT_TRUE(manifest(d + "/enc")["info"].contains("linear_probe_test_accuracy"));
  std::set<std::string> enc_outputs;
  const auto enc_manifest = manifest(d + "/enc");
  for (const auto& [name, hash] : enc_manifest["outputs"].items()) enc_outputs.insert(name);
  EXPECT_EQ(enc_outputs, (std::set<std::string>{"config.json", "model.safetensors", "preprocessor_config.json"}));
  // The shipped window objective (configs/train/encoder.yaml): dataset A windows, boundary offsets,
  // displacement (the weights are set here too, so the test does not follow the shipped values), and
  // the lumen-shape term on the columns the demos recorded, with the zoom augmentation.
  must(
      "pretrain-encoder --dataset " + d + "/ds --out " + d +
      "/enc_windows --config configs/train/encoder.yaml --set architecture=" + d +
      "/arch.yaml --set epochs=1 --set window_weight=1 --set position_weight=2 --set displacement_weight=4" +
      " --set shape_weight=2 --set augment_scale=0.1 --set max_windows=128 --set probe_frames=64 --set probe_steps=50" +
      " --set batch_size=32");
  const auto wm = manifest(d + "/enc_windows")["info"];
  EXPECT_EQ(wm["train_windows"].get<int>(), 128);
  EXPECT_GT(wm["window_probe_test_accuracy"].get<double>(), 0.0);
  EXPECT_GT(wm["final_position_loss"].get<double>(), 0.0);
  EXPECT_GT(wm["final_displacement_loss"].get<double>(), 0.0);
  EXPECT_GT(wm["final_shape_loss"].get<double>(), 0.0);
  // make demo's second and third stages: the shipped fine-tuning config from the previous stage's folder.
  must("pretrain-encoder --dataset " + d + "/ds --out " + d +
       "/enc_tuned --config configs/train/encoder_finetune.yaml --set init=" + d +
       "/enc_windows --set epochs=1 --set max_windows=64 --set probe_frames=64 --set probe_steps=20 --set "
       "batch_size=32");
  EXPECT_EQ(manifest(d + "/enc_tuned")["info"]["train_windows"].get<int>(), 64);
  must("pretrain-encoder --dataset " + d + "/ds --out " + d +
       "/enc_polished --config configs/train/encoder_polish.yaml --set init=" + d +
       "/enc_tuned --set epochs=1 --set max_windows=64 --set probe_frames=64 --set probe_steps=20 --set batch_size=32");
  EXPECT_EQ(manifest(d + "/enc_polished")["info"]["train_windows"].get<int>(), 64);
  // The shipped features config: test-time shift averaging over 2 x 2 views.
  must("features --dataset " + d + "/ds --encoder " + d + "/enc --config configs/features/default.yaml --out " + d +
       "/feat/features.h5");
  const std::string train_args = "train-retriever --dataset " + d + "/ds --features " + d +
                                 "/feat/features.h5 --config configs/train/retriever_tiny.yaml --set epochs=2";
  must(train_args + " --out " + d + "/ret");
  // model.input_dim is derived from the features and the workflow: 2 x 64 + 16.
  EXPECT_EQ(YAML::LoadFile((tmp / "ret/retriever.yaml").string())["input_dim"].as<int>(), 144);
  // Two processes reach (within float tolerance) the single-process result; only rank 0 writes.
  must("launch --nproc 2 -- " + train_args + " --out " + d + "/ret2");
  EXPECT_EQ(manifest(d + "/ret2")["info"]["world_size"], 2);
  must("eval-topk --retriever " + d + "/ret --dataset " + d + "/ds --features " + d + "/feat/features.h5 --out " + d +
       "/topk");
  const auto topk = nlohmann::json::parse(read_text_file(tmp / "topk/topk.json"));
  ASSERT_TRUE(topk.contains("per_stage") && topk.contains("average"));
  for (const char* k : {"top1", "top2"}) {
    const double v = topk["average"][k];
    EXPECT_GE(v, 0.0);
    EXPECT_LE(v, 1.0);
  }
  EXPECT_GE(topk["average"]["top2"].get<double>(), topk["average"]["top1"].get<double>());
  EXPECT_TRUE(fs::exists(tmp / "topk/topk.md"));
  EXPECT_FALSE(topk.contains("away_from_delayed_entries"));  // the recipe holds back no stage entry
  // A dataset whose recipe holds back stage entries (label_delay_steps): Top@k also without the test
  // queries on such a stage's first frame (previous stage another), as many as dataset C's test rows.
  {
    const fs::path delayed = tmp / "ds_delayed";
    fs::copy(tmp / "ds", delayed, fs::copy_options::recursive);
    YAML::Node recipe = YAML::LoadFile((delayed / "config.yaml").string());
    recipe["label_delay_steps"] = YAML::Node(YAML::NodeType::Map);
    recipe["label_delay_steps"]["Examine CCA distal"] = 1;
    recipe["label_delay_steps"]["Examine bifurcation"] = 1;
    YAML::Emitter out;
    out << recipe;
    write_file_atomic(delayed / "config.yaml", std::string(out.c_str()) + "\n");
    must("eval-topk --retriever " + d + "/ret --dataset " + delayed.string() + " --features " + d +
         "/feat/features.h5 --out " + d + "/topk_delayed");
    const auto away = nlohmann::json::parse(read_text_file(tmp / "topk_delayed/topk.json"));
    std::int64_t entries = 0;
    std::istringstream c_test(read_text_file(delayed / "c_test.jsonl"));
    for (std::string line; std::getline(c_test, line);) {
      const auto c = nlohmann::json::parse(line);
      const std::string stage = c["stage"];
      entries += (stage == "Examine CCA distal" || stage == "Examine bifurcation") && c["previous_stage"] != stage;
    }
    ASSERT_GT(entries, 0);
    ASSERT_TRUE(away.contains("away_from_delayed_entries")) << away.dump();
    EXPECT_EQ(away["away_from_delayed_entries"]["excluded"].get<std::int64_t>(), entries);
    EXPECT_EQ(away["average"], topk["average"]);  // the rule score is unchanged
    for (const char* k : {"top1", "top2"}) {
      const double v = away["away_from_delayed_entries"]["average"][k];
      EXPECT_GE(v, 0.0);
      EXPECT_LE(v, 1.0);
    }
    EXPECT_NE(read_text_file(tmp / "topk_delayed/topk.md").find("Without the queries on a delayed stage's first frame"),
              std::string::npos);
  }
  // queries.csv: one row per query; its top-1 hits, averaged per stage and then over the stages,
  // are the table's average.
  {
    std::istringstream csv(read_text_file(tmp / "topk/queries.csv"));
    std::string line;
    std::getline(csv, line);
    EXPECT_EQ(line, "query,subject,last_frame,stage,stage_1,subject_1,score_1,stage_2,subject_2,score_2");
    std::map<int, std::pair<int, int>> per_stage;                            // stage -> (hits, queries)
    std::map<std::pair<std::string, int>, std::pair<int, int>> per_subject;  // (subject, stage) -> (hits, queries)
    int rows = 0;
    while (std::getline(csv, line)) {
      std::vector<std::string> f;
      std::stringstream ss(line);
      for (std::string cell; std::getline(ss, cell, ',');) f.push_back(cell);
      ASSERT_EQ(f.size(), 10u) << line;
      EXPECT_EQ(std::stoi(f[0]), rows++);
      EXPECT_NE(f[5], f[1]) << "a test query retrieved its own subject: " << line;
      auto& p = per_stage[std::stoi(f[3])];
      p.first += f[4] == f[3];
      p.second += 1;
      auto& u = per_subject[{f[1], std::stoi(f[3])}];
      u.first += f[4] == f[3];
      u.second += 1;
      EXPECT_GE(std::stod(f[6]), std::stod(f[9]));  // ranked by score
    }
    ASSERT_GT(rows, 0);
    double mean = 0;
    for (const auto& [stage, p] : per_stage) mean += static_cast<double>(p.first) / p.second;
    EXPECT_NEAR(mean / static_cast<double>(per_stage.size()), topk["average"]["top1"].get<double>(), 1e-6);
    // topk.json's per-subject breakdown is the same rows grouped by subject.
    for (const auto& [key, p] : per_subject) {
      const std::string stage_name = topk["stages"][key.second - 1];
      const auto& e = topk["per_subject"][key.first][stage_name];
      EXPECT_EQ(e["queries"].get<int>(), p.second) << key.first << " " << stage_name;
      EXPECT_NEAR(e["top1"].get<double>(), static_cast<double>(p.first) / p.second, 1e-12)
          << key.first << " " << stage_name;
    }
    EXPECT_NE(read_text_file(tmp / "topk/topk.md").find("## Top-1 per test subject"), std::string::npos);
  }

  // cross-validate: 2 folds of the 4 subjects, each subject a query subject once, against a
  // retriever trained on the other two; retriever-only fold datasets share the features file.
  {
    const std::string cv = "cross-validate --demos " + d + "/demos --features " + d +
                           "/feat/features.h5 --config configs/train/retriever_tiny.yaml --set epochs=1"
                           " --set model.input_dim=144 --folds 2 --out " +
                           d + "/cv";
    must(cv);
    const auto s = nlohmann::json::parse(read_text_file(tmp / "cv/summary.json"));
    std::vector<std::string> subjects;
    for (const auto& [name, _] : s["per_subject"].items()) subjects.push_back(name);
    std::sort(subjects.begin(), subjects.end());
    ASSERT_EQ(subjects.size(), 4u);
    ASSERT_EQ(s["folds"].size(), 2u);
    EXPECT_EQ(s["folds"][0]["test_subjects"], nlohmann::json({subjects[0], subjects[2]}));
    EXPECT_EQ(s["folds"][1]["test_subjects"], nlohmann::json({subjects[1], subjects[3]}));
    // Every window of the dataset is a query exactly once over the folds.
    std::int64_t pooled_queries = 0;
    for (const auto& [stage, e] : s["pooled"]["per_stage"].items()) pooled_queries += e["queries"].get<std::int64_t>();
    EXPECT_EQ(pooled_queries, manifest(d + "/ds")["info"]["windows"]["total"].get<std::int64_t>());
    double mean = 0;
    for (int f = 0; f < 2; ++f) {
      const auto fold =
          nlohmann::json::parse(read_text_file(tmp / ("cv/fold_" + std::to_string(f) + "/topk/topk.json")));
      EXPECT_DOUBLE_EQ(fold["average"]["top1"].get<double>(), s["folds"][f]["average"]["top1"].get<double>());
      mean += fold["average"]["top1"].get<double>() / 2;
    }
    EXPECT_NEAR(s["mean"]["average"]["top1"].get<double>(), mean, 1e-12);
    EXPECT_TRUE(fs::exists(tmp / "cv/fold_0/dataset/a.h5"));
    EXPECT_FALSE(fs::exists(tmp / "cv/fold_0/dataset/frames.h5"));
    // A rerun resumes the finished folds and gives the same summary; other options are refused.
    const std::string before = read_text_file(tmp / "cv/summary.json");
    must(cv);
    EXPECT_EQ(read_text_file(tmp / "cv/summary.json"), before);
    auto other = run_ragruss(cv + " --set epochs=2");
    EXPECT_NE(other.exit_code, 0);
    EXPECT_NE(other.output.find("holds folds of other inputs or options"), std::string::npos) << other.output;
    auto too_many = run_ragruss("cross-validate --demos " + d + "/demos --features " + d +
                                "/feat/features.h5 --folds 5 --out " + d + "/cv5");
    EXPECT_NE(too_many.exit_code, 0);
    EXPECT_NE(too_many.output.find("folds: 5 needs 2 to 4"), std::string::npos) << too_many.output;
    EXPECT_FALSE(fs::exists(tmp / "cv5/summary.json"));
  }

  // An extra training dataset (three more fast phantoms, two of them training subjects; features from
  // the same encoder): its training windows join the retriever's training data and its database.
  {
    must("phantom --preset fast --subjects 3 --seed 2 --out " + d + "/ph2");
    must("demos --subjects " + d + "/ph2 --out " + d + "/demos2");
    must("dataset --demos " + d + "/demos2 --recipe datasets/carotid.yaml --out " + d +
         "/ds2 --set split.train_count=2 --set split.test_count=1");
    must("features --dataset " + d + "/ds2 --encoder " + d + "/enc --config configs/features/default.yaml --out " + d +
         "/feat2/features.h5");
    const std::string extra = " --extra-dataset " + d + "/ds2 --extra-features " + d + "/feat2/features.h5";
    must(train_args + extra + " --out " + d + "/ret_extra");
    const auto windows = [&](const std::string& ds) {
      return manifest(d + "/" + ds)["info"]["windows"]["train"].get<std::int64_t>();
    };
    std::istringstream items(read_text_file(tmp / "ret_extra/database/items.jsonl"));
    std::int64_t rows = 0, from_extra = 0;
    for (std::string line; std::getline(items, line); ++rows) {
      const auto j = nlohmann::json::parse(line);
      if (!j.contains("source")) continue;
      ++from_extra;
      EXPECT_EQ(j["source"], d + "/ds2");
      EXPECT_EQ(j["subject"].get<std::string>().rfind(d + "/ds2/", 0), 0u) << line;
    }
    EXPECT_EQ(rows, windows("ds") + windows("ds2"));
    EXPECT_EQ(from_extra, windows("ds2"));
    EXPECT_GT(from_extra, 0);
    const auto inputs = manifest(d + "/ret_extra")["inputs"].dump();
    EXPECT_NE(inputs.find("feat2/features.h5"), std::string::npos) << inputs;
    must("eval-topk --retriever " + d + "/ret_extra --dataset " + d + "/ds --features " + d +
         "/feat/features.h5 --out " + d + "/topk_extra");
    // cross-validate passes the extra data to every fold and records it in its plan.
    must("cross-validate --demos " + d + "/demos --features " + d + "/feat/features.h5" + extra +
         " --config configs/train/retriever_tiny.yaml --set epochs=1 --set model.input_dim=144 --folds 2 --out " + d +
         "/cv_extra");
    const auto plan = nlohmann::json::parse(read_text_file(tmp / "cv_extra/plan.json"));
    ASSERT_EQ(plan["extra_training"].size(), 1u);
    EXPECT_EQ(plan["extra_training"][0]["features_sha256"], sha256_file(tmp / "feat2/features.h5"));
    std::ifstream db(tmp / "cv_extra/fold_0/retriever/database/items.jsonl");
    EXPECT_NE(std::string(std::istreambuf_iterator<char>(db), {}).find("\"source\""), std::string::npos);

    // Bad input: unpaired flags, features of another dataset or encoder, the main dataset again.
    auto unpaired = run_ragruss(train_args + " --extra-dataset " + d + "/ds2 --out " + d + "/bad1");
    EXPECT_NE(unpaired.exit_code, 0);
    EXPECT_NE(unpaired.output.find("--extra-dataset given 1 times but --extra-features 0 times"), std::string::npos)
        << unpaired.output;
    auto wrong_frames = run_ragruss(train_args + " --extra-dataset " + d + "/ds2 --extra-features " + d +
                                    "/feat/features.h5 --out " + d + "/bad2");
    EXPECT_NE(wrong_frames.exit_code, 0);
    EXPECT_NE(wrong_frames.output.find("run ragruss features on this dataset"), std::string::npos)
        << wrong_frames.output;
    must("features --dataset " + d + "/ds2 --encoder " + d + "/enc_tuned --set encoder.shift_grid=1 --out " + d +
         "/feat2_other/features.h5");
    auto other_encoder = run_ragruss(train_args + " --extra-dataset " + d + "/ds2 --extra-features " + d +
                                     "/feat2_other/features.h5 --out " + d + "/bad3");
    EXPECT_NE(other_encoder.exit_code, 0);
    EXPECT_NE(other_encoder.output.find("another encoder than the main dataset's"), std::string::npos)
        << other_encoder.output;
    auto itself = run_ragruss(train_args + " --extra-dataset " + d + "/ds --extra-features " + d +
                              "/feat/features.h5 --out " + d + "/bad4");
    EXPECT_NE(itself.exit_code, 0);
    EXPECT_NE(itself.output.find("must be another dataset than --dataset"), std::string::npos) << itself.output;
    for (const char* bad : {"bad1", "bad2", "bad3", "bad4"})
      EXPECT_FALSE(fs::exists(tmp / bad / "retriever.safetensors")) << bad;
  }

  // Bad input: k larger than the database, a features file of another dataset.
  auto r = run_ragruss("eval-topk --retriever " + d + "/ret --dataset " + d + "/ds --features " + d +
                       "/feat/features.h5 --out " + d + "/topk2 -k 100000000");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("out of range"), std::string::npos) << r.output;
}

}  // namespace
}  // namespace ragruss
