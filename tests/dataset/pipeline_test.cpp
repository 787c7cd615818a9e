// End to end on a few fast-preset phantoms: phantom -> demos -> dataset (+ LLaVA export), through
// the libraries the subcommands call. Checks determinism, no leakage, stage labels against the
// annotation, h5py interop and the bad-input errors.
#include <gtest/gtest.h>

#include <fstream>
#include <map>
#include <regex>
#include <set>

#include "ragruss/core/config.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/progress.h"
#include "ragruss/dataset/dataset.h"
#include "ragruss/demo/expert.h"
#include "ragruss/h5/h5.h"
#include "ragruss/phantom/options.h"
#include "ragruss/phantom/phantom.h"
#include "ragruss/volume/subject.h"
#include "ragruss/workflow/workflow.h"
#include "support/test_support.h"

namespace fs = std::filesystem;

namespace ragruss::dataset {
namespace {

constexpr int kSubjects = 4;

class Pipeline : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    Progress::set_enabled(false);
    dir_ = new test::TempDir();
    phantom::PhantomRequest req;
    req.out = path("phantoms");
    req.subjects = kSubjects;
    req.seed = 5;
    req.threads = 2;
    req.preset = "fast";
    phantom::run_phantom(phantom::load_options("fast", config::empty_document()), req);
    demo_options_ = new demo::DemosOptions();
    demo_options_->expert.short_scans.count = 6;
    demo::run_demos({path("phantoms"), path("demos"), *demo_options_, 9, 2});
    run_dataset(make_run("ds1", path("llava")));
  }
  static void TearDownTestSuite() {
    delete demo_options_;
    delete dir_;
  }
  static fs::path path(const std::string& name) { return dir_->path() / name; }
  static DatasetRequest make_run(const std::string& out, const fs::path& llava = {}) {
    DatasetRequest o;
    o.demos_dir = path("demos");
    o.recipe_file = test::source_dir() / "datasets/carotid.yaml";
    o.recipe_sets = {"split.train_count=3", "split.test_count=1"};
    o.out_dir = path(out);
    o.export_llava_dir = llava;
    o.threads = 2;
    return o;
  }
  static std::vector<std::string> subjects() {
    std::vector<std::string> v;
    for (const auto& p : volume::list_subjects(path("phantoms"))) v.push_back(p.filename().string());
    return v;
  }
  static test::TempDir* dir_;
  static demo::DemosOptions* demo_options_;
};
test::TempDir* Pipeline::dir_ = nullptr;
demo::DemosOptions* Pipeline::demo_options_ = nullptr;

using test::error_of;

TEST_F(Pipeline, OutputsAndManifests) {
  for (const auto& s : subjects()) {
    EXPECT_TRUE(fs::exists(path("demos") / s / "frames.h5"));
    EXPECT_GT(fs::file_size(path("demos") / s / "trajectory.png"), 1000u);
  }
  EXPECT_TRUE(fs::exists(path("demos") / "summary.csv"));
  const auto m = nlohmann::json::parse(read_text_file(path("demos") / "manifest.json"));
  EXPECT_EQ(m["info"]["subjects"], kSubjects);
  EXPECT_GT(m["info"]["stage_counts"]["Return completed"].get<int>(), 0);
  const auto d = nlohmann::json::parse(read_text_file(path("ds1") / "manifest.json"));
  EXPECT_EQ(d["seed"], 0);
  EXPECT_EQ(d["info"]["subjects"]["test"].size(), 1u);
  EXPECT_GT(d["info"]["stage_counts"]["a"]["train"]["Transverse scan completed"].get<int>(), 0);
  EXPECT_TRUE(d["inputs"].size() > static_cast<std::size_t>(kSubjects));  // recipe + every demos file hashed
  for (const char* f : {"frames.h5", "a.h5", "b_train.jsonl", "b_test.jsonl", "c_train.jsonl", "c_test.jsonl"})
    EXPECT_TRUE(d["outputs"].contains(f)) << f;
  EXPECT_TRUE(fs::exists(path("llava") / "manifest.json"));
}

TEST_F(Pipeline, DeterministicBytes) {
  demo::run_demos({path("phantoms"), path("demos2"), *demo_options_, 9, 1});
  for (const auto& s : subjects())
    EXPECT_EQ(sha256_file(path("demos") / s / "frames.h5"), sha256_file(path("demos2") / s / "frames.h5")) << s;
  run_dataset(make_run("ds2"));
  for (const char* f : {"frames.h5", "a.h5", "b_train.jsonl", "b_test.jsonl", "c_train.jsonl", "c_test.jsonl"})
    EXPECT_EQ(sha256_file(path("ds1") / f), sha256_file(path("ds2") / f)) << f;
}

TEST_F(Pipeline, StageLabelsFollowTheAnnotationAndPhase) {
  const auto wf = workflow::Workflow::load_default();
  for (const auto& s : subjects()) {
    const auto annotation = volume::read_annotation(path("phantoms") / s / "annotation.yaml", wf);
    const auto regions = demo::StageRegions::from_annotation(annotation, wf);
    const auto sf = demo::read_subject_frames(path("demos") / s / "frames.h5", false);
    std::vector<int> seen(9, 0);
    for (const auto& f : sf.frames) {
      const double z = regions.position_mm(Eigen::Vector3d(f.position_mm[0], f.position_mm[1], f.position_mm[2]));
      ASSERT_EQ(f.stage, demo::stage_at(regions, {z, f.rotation_deg, f.phase}));
      ASSERT_EQ(wf.apis()[f.next_api].name, wf.stage(f.stage).next_api);
      ASSERT_EQ(wf.stage(f.stage).phase, demo::phase_name(f.phase == demo::MotionPhase::rotation && f.stage == 8
                                                              ? demo::MotionPhase::longitudinal
                                                              : f.phase));
      ++seen[f.stage];
    }
    for (int st = 1; st <= 8; ++st) EXPECT_GT(seen[st], 0) << s << " stage " << st;
  }
}

TEST_F(Pipeline, LumenShapeAgreesWithTheStageRulesAndReachesTheFrameStore) {
  // The phantom's rules (lib/phantom generate.cpp): stage 4 begins where the lumens are divided by a
  // wall gap of at least 1 mm; stage 6 where they have converged into one lumen. A frame past a
  // waypoint samples the voxel slices of that side, so its label slice shows the same.
  const auto wf = workflow::Workflow::load_default();
  double elongation5 = 0, elongation6 = 0;
  int n5 = 0, n6 = 0;
  for (const auto& s : subjects()) {
    const auto sf = demo::read_subject_frames(path("demos") / s / "frames.h5", false);
    ASSERT_TRUE(sf.has_lumen_shape()) << s;
    ASSERT_TRUE(sf.has_lumen_area()) << s;
    for (const auto& f : sf.frames) {
      if (f.rotation_deg != 0.0) continue;
      EXPECT_GE(f.lumen_components, 1) << s;  // every transverse frame is centred on the artery
      // The CCA's lumen (6.3 +- 0.5 mm across) before the bulb: about 31 mm^2.
      if (f.stage <= 2)
        EXPECT_TRUE(f.lumen_area_mm2 > 15.0f && f.lumen_area_mm2 < 60.0f) << s << " " << f.lumen_area_mm2;
      if (f.stage == 4) {
        EXPECT_GE(f.lumen_components, 2) << s;
        EXPECT_GE(f.lumen_gap_mm, 0.8f) << s;
      }
      if (f.stage == 1 || f.stage == 6) EXPECT_EQ(f.lumen_components, 1) << s << " stage " << f.stage;
      if (f.stage == 5 && f.lumen_components == 1) elongation5 += f.lumen_elongation, ++n5;
      if (f.stage == 6) elongation6 += f.lumen_elongation, ++n6;
    }
  }
  ASSERT_GT(n5, 0);
  ASSERT_GT(n6, 0);
  EXPECT_LT(elongation6 / n6, elongation5 / n5);  // converged: rounder than while still converging
  // The frame store carries the columns of the frames it holds.
  h5::File store = h5::File::open(path("ds1") / "frames.h5");
  const auto names = store.attribute_strings("/", "subjects");
  const auto subject = store.read<std::int32_t>("subject");
  const auto row = store.read<std::int32_t>("source_row");
  const auto components = store.read<std::int32_t>("lumen_components");
  const auto elongation = store.read<float>("lumen_elongation");
  const auto gap = store.read<float>("lumen_gap_mm");
  const auto area = store.read<float>("lumen_area_mm2");
  ASSERT_EQ(components.size(), subject.size());
  ASSERT_EQ(area.size(), subject.size());
  std::map<int, demo::SubjectFrames> frames;
  for (std::size_t i = 0; i < subject.size(); i += 7) {
    if (!frames.count(subject[i]))
      frames[subject[i]] = demo::read_subject_frames(path("demos") / names[subject[i]] / "frames.h5", false);
    const auto& f = frames[subject[i]].frames.at(static_cast<std::size_t>(row[i]));
    EXPECT_EQ(components[i], f.lumen_components);
    EXPECT_EQ(elongation[i], f.lumen_elongation);
    EXPECT_EQ(gap[i], f.lumen_gap_mm);
    EXPECT_EQ(area[i], f.lumen_area_mm2);
  }
}

TEST_F(Pipeline, NoTestSubjectInTraining) {
  const auto manifest = nlohmann::json::parse(read_text_file(path("ds1") / "manifest.json"));
  const std::set<std::string> test_subjects = manifest["info"]["subjects"]["test"].get<std::set<std::string>>();
  ASSERT_EQ(test_subjects.size(), 1u);
  h5::File a = h5::File::open(path("ds1") / "a.h5");
  const auto names = a.attribute_strings("/", "subjects");
  for (int s : a.read<std::int32_t>("train/subject")) EXPECT_EQ(test_subjects.count(names[s]), 0u);
  for (int s : a.read<std::int32_t>("test/subject")) EXPECT_EQ(test_subjects.count(names[s]), 1u);
  h5::File store = h5::File::open(path("ds1") / "frames.h5");
  const auto frame_subject = store.read<std::int32_t>("subject");
  const auto frame_split = store.read<std::int8_t>("split");
  for (std::size_t i = 0; i < frame_subject.size(); ++i)
    EXPECT_EQ(frame_split[i] == 1, test_subjects.count(names[frame_subject[i]]) == 1);
  // Every frame a training entry or its triplets reference is a training frame.
  std::vector<std::uint64_t> shape;
  const auto triplets = a.read<std::int64_t>("train/triplets", &shape);
  const auto n_train = a.read<std::int64_t>("train/last_frame").size();
  ASSERT_EQ(shape, (std::vector<std::uint64_t>{n_train, 20, 2}));
  for (auto t : triplets) ASSERT_LT(static_cast<std::uint64_t>(t), n_train);
  for (const char* split : {"train/first_frame", "train/last_frame"})
    for (auto f : a.read<std::int64_t>(split)) ASSERT_EQ(frame_split[f], 0);
  for (const char* file : {"b_train.jsonl", "c_train.jsonl"})
    for (const auto& s : read_conversations(path("ds1") / file)) {
      ASSERT_EQ(test_subjects.count(s["subject"].get<std::string>()), 0u) << file;
      ASSERT_EQ(s["split"], "train");
    }
  for (const auto& s : read_conversations(path("ds1") / "c_test.jsonl"))
    ASSERT_EQ(test_subjects.count(s["subject"].get<std::string>()), 1u);
}

TEST_F(Pipeline, H5pyReadsEveryFileAndLlavaJsonLoads) {
  if (!test::python_has("h5py")) GTEST_SKIP() << "h5py not available under /usr/bin/python3";
  std::string files;
  for (const auto& s : subjects()) files += "'" + (path("demos") / s / "frames.h5").string() + "',";
  const std::string script =
      "import h5py, json, os\n"
      "for p in [" +
      files + "'" + (path("ds1") / "frames.h5").string() +
      "']:\n"
      "    f = h5py.File(p, 'r'); im = f['images']\n"
      "    assert im.dtype == 'uint8' and im.shape[1:] == (224, 224), im.shape\n"
      "    assert im[im.shape[0] - 1].max() > 0\n"
      "    assert f['pose'].shape == (im.shape[0], 4, 4)\n"
      "a = h5py.File('" +
      (path("ds1") / "a.h5").string() +
      "', 'r')\n"
      "assert a['train/triplets'].shape[1:] == (20, 2)\n"
      "assert a.attrs['format'] == 'ragruss.dataset_a'\n"
      "c = json.load(open('" +
      (path("llava") / "c_train.json").string() +
      "'))\n"
      "assert isinstance(c, list) and len(c) == a['train/last_frame'].shape[0]\n"
      "for s in c[:50]:\n"
      "    assert len(s['image']) == 2 and s['conversations'][0]['value'].count('<image>') == 2\n"
      "    for i in s['image']: assert os.path.exists(os.path.join('" +
      path("llava").string() +
      "', i))\n"
      "b = json.load(open('" +
      (path("llava") / "b_test.json").string() +
      "'))\n"
      "assert isinstance(b[0]['image'], str)\n"
      "print('ok', len(c))\n";
  test::write_text(path("check.py"), script);
  const auto r = test::run_shell("/usr/bin/python3 " + path("check.py").string());
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("ok "), std::string::npos) << r.output;
}

TEST_F(Pipeline, BadInputIsOneClearError) {
  auto demos_error = [&](const std::string& name, const std::function<void(const fs::path&)>& damage) {
    const fs::path root = path(name);
    const fs::path subject = root / "vol_000";
    fs::create_directories(root);
    fs::copy(path("phantoms") / "vol_000", subject, fs::copy_options::recursive);
    damage(subject);
    return error_of([&] { demo::run_demos({root, path(name + "_out"), *demo_options_, 9, 1}); });
  };
  // Missing subject files.
  const std::string missing = demos_error("missing", [](const fs::path& s) { fs::remove(s / "labels.mha"); });
  EXPECT_NE(missing.find("labels.mha: file not found"), std::string::npos) << missing;
  // An annotation without one stage's waypoint.
  const std::string no_stage = demos_error("nostage", [](const fs::path& s) {
    std::string text = read_text_file(s / "annotation.yaml");
    const std::regex line("[^\n]*stage: Return completed[^\n]*\n");
    text = std::regex_replace(text, line, "");
    test::write_text(s / "annotation.yaml", text);
  });
  EXPECT_NE(no_stage.find("stage 6 \"Return completed\" has no waypoint"), std::string::npos) << no_stage;
  // Datasets.
  auto dataset_error = [&](std::vector<std::string> sets) {
    DatasetRequest o = make_run("bad");
    o.recipe_sets.insert(o.recipe_sets.end(), sets.begin(), sets.end());
    return error_of([&] { run_dataset(o); });
  };
  EXPECT_NE(dataset_error({"window_frames=900"}).find("shorter than the window (window_frames = 900)"),
            std::string::npos);
  EXPECT_NE(dataset_error({"split.train_count=4", "split.test_count=0"}).find("split: the test split is empty"),
            std::string::npos);
  const std::string unknown = dataset_error({"split.test_subjects=[vol_999]"});
  EXPECT_NE(unknown.find("split.test_subjects[0]: unknown subject \"vol_999\""), std::string::npos) << unknown;
  EXPECT_NE(dataset_error({"dataset_b.Return completed.answer="}).find("dataset_b.Return completed.answer"),
            std::string::npos);
  DatasetRequest no_demos = make_run("bad");
  no_demos.demos_dir = path("phantoms");
  EXPECT_NE(
      error_of([&] { run_dataset(no_demos); }).find("manifest.json is from step \"phantom\", not `ragruss demos`"),
      std::string::npos);
}

}  // namespace
}  // namespace ragruss::dataset
