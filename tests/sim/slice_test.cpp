// slice_subject and `ragruss slice` on a small subject folder written here.
#include "ragruss/sim/slice.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/rng.h"
#include "ragruss/sim/frame_png.h"
#include "ragruss/sim/slicer.h"
#include "ragruss/volume/io.h"
#include "ragruss/workflow/workflow.h"
#include "support/test_support.h"

namespace fs = std::filesystem;

namespace ragruss::sim {
namespace {

const workflow::Workflow& carotid() {
  static const workflow::Workflow wf = workflow::Workflow::load(test::source_dir() / "configs/workflow/carotid.yaml");
  return wf;
}

// 60 x 40 x 60 voxels of 0.5 mm: world x in [-15, 14.5], y in [0, 19.5], z in [0, 29.5] mm.
fs::path make_subject(const fs::path& dir) {
  volume::Geometry g;
  g.size = {60, 40, 60};
  g.spacing_mm = Eigen::Vector3d::Constant(0.5);
  g.origin_mm = Eigen::Vector3d(-15.0, 0.0, 0.0);
  volume::VolumeU8 image(g), labels(g);
  Rng rng(4);
  for (auto& v : image.voxels) v = static_cast<std::uint8_t>(rng.uniform_int(256));
  for (int k = 0; k < 60; ++k)
    for (int j = 0; j < 40; ++j)
      for (int i = 0; i < 60; ++i) labels.at(i, j, k) = static_cast<std::uint8_t>((i / 8 + j / 8 + k / 8) % 3);
  volume::Annotation a;
  a.subject = "vol_test";
  a.labels = {{"lumen", 1}, {"thyroid", 2}};
  for (int s = 1; s <= carotid().stage_count(); ++s) {
    volume::Waypoint w;
    w.stage = carotid().stage(s).name;
    w.position_mm = {2.0, 0.0, 5.0 + s};
    w.rotation_deg = s == 8 ? 90.0 : 0.0;
    a.waypoints.push_back(w);
  }
  fs::create_directories(dir);
  volume::write_volume(dir / "volume.mha", image);
  volume::write_volume(dir / "labels.mha", labels);
  volume::write_annotation(dir / "annotation.yaml", a);
  return dir;
}

ProbeOptions small_probe() {
  ProbeOptions o;
  o.footprint_width_mm = 20.0;
  o.depth_mm = 15.0;
  o.columns = 32;
  o.rows = 24;
  return o;
}

std::vector<std::uint8_t> read_png(const fs::path& path) {
  const cv::Mat m = cv::imread(path.string(), cv::IMREAD_UNCHANGED);
  EXPECT_FALSE(m.empty()) << path;
  EXPECT_EQ(m.type(), CV_8UC1);
  return std::vector<std::uint8_t>(m.data, m.data + m.total());
}

TEST(Slice, RendersAtTheFirstWaypointsLateralPosition) {
  test::TempDir dir;
  const volume::Subject subject = volume::load_subject(make_subject(dir / "s"), carotid());
  const ProbeOptions probe = small_probe();
  SliceRequest request;
  request.z_mm = 14.0;
  request.rotation_deg = 45.0;
  const SliceFrame frame = slice_subject(subject, probe, request);
  const Eigen::Isometry3d expected_pose = probe_pose(Eigen::Vector3d(2.0, 0.0, 14.0), 45.0);
  EXPECT_TRUE(frame.probe_to_world.isApprox(expected_pose));
  std::vector<std::uint8_t> image(24 * 32), labels(24 * 32);
  const double coverage = Slicer(subject.image, probe).render(expected_pose, image.data()).coverage;
  Slicer::render_labels(subject.labels, probe, expected_pose, labels.data());
  EXPECT_EQ(frame.image, image);
  EXPECT_EQ(frame.labels, labels);
  EXPECT_DOUBLE_EQ(frame.coverage, coverage);
  request.lateral_mm = -3.0;
  EXPECT_EQ(slice_subject(subject, probe, request).probe_to_world.translation().x(), -3.0);
}

TEST(Slice, OutsideTheVolumeIsAClearError) {
  test::TempDir dir;
  const volume::Subject subject = volume::load_subject(make_subject(dir / "s"), carotid());
  SliceRequest request;
  request.z_mm = 45.0;
  try {
    slice_subject(subject, small_probe(), request);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("subject vol_test"), std::string::npos) << m;
    EXPECT_NE(m.find("coverage 0"), std::string::npos) << m;
    EXPECT_NE(m.find("spans z 0 .. 29.5 mm"), std::string::npos) << m;
  }
  request.z_mm = NAN;
  EXPECT_THROW(slice_subject(subject, small_probe(), request), Error);
}

// Each `ragruss` start loads libtorch (seconds on a busy machine): few invocations.
TEST(FramePng, EncodesTheFrameLosslesslyAndWritesItAtomically) {
  std::vector<std::uint8_t> ramp(3 * 4);
  for (std::size_t i = 0; i < ramp.size(); ++i) ramp[i] = static_cast<std::uint8_t>(20 * i);
  const std::string png = encode_frame_png(ramp.data(), 3, 4);
  const cv::Mat back = cv::imdecode(std::vector<std::uint8_t>(png.begin(), png.end()), cv::IMREAD_UNCHANGED);
  ASSERT_EQ(back.type(), CV_8UC1);
  ASSERT_EQ(back.rows, 3);
  ASSERT_EQ(back.cols, 4);
  EXPECT_TRUE(std::equal(ramp.begin(), ramp.end(), back.data));
  test::TempDir dir;
  write_frame_png(dir / "a" / "b.png", ramp.data(), 3, 4);  // the folder is created
  EXPECT_EQ(read_text_file(dir / "a" / "b.png"), png);
  EXPECT_THROW(encode_frame_png(ramp.data(), 0, 4), Error);
}

TEST(Slice, CommandWritesTheFrameAndLabelPngs) {
  test::TempDir dir;
  const fs::path s = make_subject(dir / "s");
  const auto r = test::run_ragruss("slice --subject '" + s.string() + "' --z 14 --rotation-deg 45 --out '" +
                                   (dir / "out/frame.png").string() + "' --labels-out '" +
                                   (dir / "out/labels.png").string() + "' --set probe.rows=200");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  // The shipped probe file with the --set override applied.
  ProbeOptions probe = load_probe_options((test::source_dir() / "configs/probe/linear.yaml").string());
  probe.rows = 200;
  const volume::Subject subject = volume::load_subject(s, carotid());
  SliceRequest request;
  request.z_mm = 14.0;
  request.rotation_deg = 45.0;
  const SliceFrame frame = slice_subject(subject, probe, request);
  const cv::Mat m = cv::imread((dir / "out/frame.png").string(), cv::IMREAD_UNCHANGED);
  EXPECT_EQ(m.rows, 200);
  EXPECT_EQ(m.cols, 224);
  EXPECT_EQ(read_png(dir / "out/frame.png"), frame.image);
  EXPECT_EQ(read_png(dir / "out/labels.png"), frame.labels);
  // No temporaries left next to the outputs.
  int files = 0;
  for (const auto& e : fs::directory_iterator(dir / "out")) files += e.is_regular_file();
  EXPECT_EQ(files, 2);
  // --config names the probe options file, as --probe does.
  test::write_text(dir / "probe.yaml", "probe:\n  rows: 200\n  columns: 96\n");
  const auto r2 =
      test::run_ragruss("slice --subject '" + s.string() + "' --z 14 --rotation-deg 45 --config '" +
                        (dir / "probe.yaml").string() + "' --out '" + (dir / "config/frame.png").string() + "'");
  ASSERT_EQ(r2.exit_code, 0) << r2.output;
  const SliceFrame frame2 = slice_subject(subject, load_probe_options((dir / "probe.yaml").string()), request);
  EXPECT_EQ(cv::imread((dir / "config/frame.png").string(), cv::IMREAD_UNCHANGED).cols, 96);
  EXPECT_EQ(read_png(dir / "config/frame.png"), frame2.image);
}

TEST(Slice, CommandErrorsAreOneClearLine) {
  test::TempDir dir;
  const fs::path s = make_subject(dir / "s");
  const std::string out = " --out '" + (dir / "f.png").string() + "'";
  auto expect_failure = [&](const std::string& args, const std::string& message) {
    const auto r = test::run_ragruss(args);
    EXPECT_NE(r.exit_code, 0) << args;
    EXPECT_NE(r.output.find(message), std::string::npos) << args << "\n" << r.output;
    EXPECT_FALSE(fs::exists(dir / "f.png"));
  };
  expect_failure("slice --subject '" + (dir / "missing").string() + "' --z 10" + out, "subject folder not found");
  expect_failure("slice --subject '" + s.string() + "' --z 80" + out, "coverage 0");
  expect_failure("slice --subject '" + s.string() + "' --z 10 --out '" + (dir / "f.jpg").string() + "'",
                 "must end in .png");
  const std::string probe = (test::source_dir() / "configs/probe/linear.yaml").string();
  expect_failure("slice --subject '" + s.string() + "' --z 10 --probe '" + probe + "' --config '" + probe + "'" + out,
                 "--config and --probe both name the probe options file");
}

}  // namespace
}  // namespace ragruss::sim
