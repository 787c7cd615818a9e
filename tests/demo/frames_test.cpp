#include "ragruss/demo/frames.h"

#include <gtest/gtest.h>

#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/h5/h5.h"
#include "support/test_support.h"

namespace ragruss::demo {
namespace {

SubjectFrames synthetic_frames(int n, int scans) {
  SubjectFrames sf;
  sf.subject = "vol_x";
  sf.rows = 16;
  sf.columns = 12;
  sf.stage_names = {"a", "b", "c"};
  sf.api_names = {"go", "stop"};
  int per = n / scans;
  for (int s = 0; s < scans; ++s) {
    ScanInfo info{s, s == 0 ? "complete" : "short", s == 0 ? 0 : 2, s * per, s == scans - 1 ? n - s * per : per, s};
    sf.scans.push_back(info);
    for (int k = 0; k < info.frame_count; ++k) {
      FrameRecord r;
      r.scan = s;
      r.step = k;
      r.stage = 1 + (k % 3);
      r.next_api = k % 2;
      r.phase = static_cast<MotionPhase>(k % 4);
      r.rotation_deg = k * 1.5;
      r.position_mm = {double(k), 2.0 * k, -1.0};
      for (int i = 0; i < 16; ++i) r.probe_to_world[i] = i + k;
      r.coverage = 0.5f;
      r.lumen_components = k % 3;
      r.lumen_elongation = 1.0f + 0.25f * k;
      r.lumen_gap_mm = k % 3 == 2 ? 0.5f * k : 0.0f;
      r.lumen_area_mm2 = k % 3 == 0 ? 0.0f : 20.0f + 0.5f * k;
      sf.frames.push_back(r);
    }
  }
  sf.images.resize(sf.frames.size() * sf.frame_bytes());
  for (std::size_t i = 0; i < sf.images.size(); ++i) sf.images[i] = static_cast<std::uint8_t>((i * 7) % 251);
  return sf;
}

TEST(Frames, RoundTripAndByteIdentical) {
  test::TempDir dir;
  const SubjectFrames sf = synthetic_frames(23, 3);
  write_subject_frames(dir / "a.h5", sf);
  FramesWriteOptions two;
  two.threads = 2;
  write_subject_frames(dir / "b.h5", sf, two);
  EXPECT_EQ(sha256_file(dir / "a.h5"), sha256_file(dir / "b.h5"));
  const SubjectFrames back = read_subject_frames(dir / "a.h5");
  EXPECT_EQ(back.subject, "vol_x");
  EXPECT_EQ(back.images, sf.images);
  ASSERT_EQ(back.frames.size(), sf.frames.size());
  for (std::size_t i = 0; i < sf.frames.size(); ++i) {
    EXPECT_EQ(back.frames[i].stage, sf.frames[i].stage);
    EXPECT_EQ(back.frames[i].phase, sf.frames[i].phase);
    EXPECT_EQ(back.frames[i].probe_to_world, sf.frames[i].probe_to_world);
    EXPECT_EQ(back.frames[i].position_mm, sf.frames[i].position_mm);
    EXPECT_EQ(back.frames[i].lumen_components, sf.frames[i].lumen_components);
    EXPECT_EQ(back.frames[i].lumen_elongation, sf.frames[i].lumen_elongation);
    EXPECT_EQ(back.frames[i].lumen_gap_mm, sf.frames[i].lumen_gap_mm);
    EXPECT_EQ(back.frames[i].lumen_area_mm2, sf.frames[i].lumen_area_mm2);
  }
  ASSERT_EQ(back.scans.size(), 3u);
  EXPECT_EQ(back.scans[1].kind, "short");
  EXPECT_EQ(back.scans[2].frame_count, 23 - 14);
  EXPECT_EQ(back.stage_names, sf.stage_names);
  EXPECT_EQ(back.api_names, sf.api_names);
  const SubjectFrames meta = read_subject_frames(dir / "a.h5", false);
  EXPECT_TRUE(meta.images.empty());
}

TEST(Frames, FilesWithoutLumenShapeColumnsReadAsNotRecorded) {
  test::TempDir dir;
  SubjectFrames sf = synthetic_frames(6, 1);
  for (auto& r : sf.frames) r.lumen_components = -1;  // as frames.h5 written before the columns existed
  ASSERT_FALSE(sf.has_lumen_shape());
  write_subject_frames(dir / "old.h5", sf);
  EXPECT_FALSE(h5::File::open(dir / "old.h5").exists("lumen_components"));
  const SubjectFrames back = read_subject_frames(dir / "old.h5");
  EXPECT_FALSE(back.has_lumen_shape());
  EXPECT_EQ(back.frames[0].lumen_components, -1);
  EXPECT_TRUE(synthetic_frames(6, 1).has_lumen_shape());
  // The area column came later: a file with the shape columns and without it reads area -1.
  SubjectFrames shape_only = synthetic_frames(6, 1);
  for (auto& r : shape_only.frames) r.lumen_area_mm2 = -1.0f;
  ASSERT_FALSE(shape_only.has_lumen_area());
  write_subject_frames(dir / "shape_only.h5", shape_only);
  const auto file = h5::File::open(dir / "shape_only.h5");
  EXPECT_TRUE(file.exists("lumen_components"));
  EXPECT_FALSE(file.exists("lumen_area_mm2"));
  const SubjectFrames back_shape = read_subject_frames(dir / "shape_only.h5");
  EXPECT_TRUE(back_shape.has_lumen_shape());
  EXPECT_FALSE(back_shape.has_lumen_area());
  EXPECT_EQ(back_shape.frames[1].lumen_area_mm2, -1.0f);
}

TEST(Frames, H5pyReadsTheFile) {
  if (!test::python_has("h5py")) GTEST_SKIP() << "h5py not available under /usr/bin/python3";
  test::TempDir dir;
  write_subject_frames(dir / "f.h5", synthetic_frames(10, 2));
  const auto r = test::run_shell("/usr/bin/python3 -c \"import h5py; f = h5py.File('" + (dir / "f.h5").string() +
                                 "', 'r'); im = f['images']; print(im.shape, im.dtype, int(im[3].sum()), "
                                 "f.attrs['format'], list(f.attrs['stage_names']), f['pose'].shape, "
                                 "list(f['scans/kind'].asstr()[:]))\"");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const SubjectFrames sf = synthetic_frames(10, 2);
  long sum = 0;
  for (std::size_t i = 3 * sf.frame_bytes(); i < 4 * sf.frame_bytes(); ++i) sum += sf.images[i];
  EXPECT_NE(r.output.find("(10, 16, 12) uint8 " + std::to_string(sum) +
                          " ragruss.demo_frames ['a', 'b', 'c'] (10, 4, 4) ['complete', 'short']"),
            std::string::npos)
      << r.output;
}

TEST(Frames, AnotherHdf5FileIsRefused) {
  test::TempDir dir;
  {
    h5::File f = h5::File::create(dir / "x.h5");
    f.write<std::int32_t>("v", {3}, {1, 2, 3});
    f.close();
  }
  EXPECT_THROW(read_subject_frames(dir / "x.h5"), Error);
}

}  // namespace
}  // namespace ragruss::demo
