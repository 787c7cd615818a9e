// The images carry the stage cues (issue: "The images must carry the stage cues"), checked on frames
// rendered with sim::Slicer at the annotated waypoints, and the B-mode statistics.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/imgproc.hpp>

#include "fixture.h"
#include "ragruss/sim/probe.h"
#include "ragruss/sim/slicer.h"

namespace ragruss::phantom {
namespace {

using test::fast_options;
using test::fast_subjects;

struct Frame {
  int rows = 0, cols = 0;
  std::vector<std::uint8_t> px;
  double pixel_area_mm2 = 0;
  int count(std::uint8_t v) const { return static_cast<int>(std::count(px.begin(), px.end(), v)); }
  cv::Mat mask(std::uint8_t v) const {
    cv::Mat m(rows, cols, CV_8UC1);
    for (int i = 0; i < rows * cols; ++i) m.data[i] = px[i] == v ? 255 : 0;
    return m;
  }
};

Frame render(const GeneratedSubject& s, const Eigen::Vector3d& p, double rotation_deg, bool labels) {
  const sim::ProbeOptions probe;
  Frame f;
  f.rows = probe.rows;
  f.cols = probe.columns;
  f.px.resize(std::size_t(f.rows) * f.cols);
  f.pixel_area_mm2 = (probe.footprint_width_mm / probe.columns) * (probe.depth_mm / probe.rows);
  const Eigen::Isometry3d pose = sim::probe_pose(p, rotation_deg);
  if (labels) {
    sim::Slicer::render_labels(s.labels, probe, pose, f.px.data());
  } else {
    sim::Slicer(s.image, probe).render(pose, f.px.data());
  }
  return f;
}

Eigen::Vector3d position(const volume::Waypoint& w) { return {w.position_mm[0], w.position_mm[1], w.position_mm[2]}; }
Frame labels_at(const GeneratedSubject& s, int stage) {
  const auto& w = s.annotation.waypoints.at(stage - 1);
  return render(s, position(w), w.rotation_deg, true);
}

struct Components {
  int count = 0;                               // components of at least min_pixels
  std::vector<std::vector<cv::Point>> pixels;  // largest first
  std::vector<cv::Rect> boxes;
};
Components components(const cv::Mat& mask, int min_pixels) {
  cv::Mat ids, stats, centroids;
  const int n = cv::connectedComponentsWithStats(mask, ids, stats, centroids, 8);
  std::vector<int> keep;
  for (int c = 1; c < n; ++c)
    if (stats.at<int>(c, cv::CC_STAT_AREA) >= min_pixels) keep.push_back(c);
  std::sort(keep.begin(), keep.end(),
            [&](int a, int b) { return stats.at<int>(a, cv::CC_STAT_AREA) > stats.at<int>(b, cv::CC_STAT_AREA); });
  Components out;
  out.count = static_cast<int>(keep.size());
  for (int c : keep) {
    out.boxes.emplace_back(stats.at<int>(c, cv::CC_STAT_LEFT), stats.at<int>(c, cv::CC_STAT_TOP),
                           stats.at<int>(c, cv::CC_STAT_WIDTH), stats.at<int>(c, cv::CC_STAT_HEIGHT));
    out.pixels.emplace_back();
    for (int r = 0; r < ids.rows; ++r)
      for (int q = 0; q < ids.cols; ++q)
        if (ids.at<int>(r, q) == c) out.pixels.back().emplace_back(q, r);
  }
  return out;
}

// Closest distance between two pixel sets, in pixels, minus one (0 when they touch).
double gap_pixels(const std::vector<cv::Point>& a, const std::vector<cv::Point>& b) {
  double best = std::numeric_limits<double>::max();
  for (const auto& p : a)
    for (const auto& q : b) best = std::min(best, double((p.x - q.x) * (p.x - q.x) + (p.y - q.y) * (p.y - q.y)));
  return std::sqrt(best) - 1.0;
}

TEST(PhantomCues, WaypointsAreOrderedAndOnTheSkin) {
  for (const auto& s : fast_subjects()) {
    const auto& w = s.annotation.waypoints;
    ASSERT_EQ(w.size(), 8u);
    for (int i = 1; i < 3; ++i) EXPECT_LT(w[i - 1].position_mm[2], w[i].position_mm[2]) << s.id << " stage " << i + 1;
    EXPECT_LT(w[2].position_mm[2], w[3].position_mm[2]) << s.id;
    EXPECT_EQ(w[4].position_mm, w[3].position_mm);
    EXPECT_LT(w[5].position_mm[2], w[4].position_mm[2]);
    EXPECT_GE(w[5].position_mm[2], s.parameters.branch_point_z_mm - 1.0);
    EXPECT_LE(w[5].position_mm[2], s.parameters.flow_divider_z_mm + 1.0) << "converged at the flow divider";
    EXPECT_GT(w[3].position_mm[2], s.parameters.flow_divider_z_mm) << "divided beyond the flow divider";
    EXPECT_EQ(w[6].position_mm, w[5].position_mm);
    EXPECT_EQ(w[7].position_mm, w[5].position_mm);
    EXPECT_EQ(w[6].rotation_deg, 0.0);
    EXPECT_EQ(w[7].rotation_deg, 90.0);
    for (const auto& p : w) EXPECT_EQ(p.position_mm[1], 0.0);
    EXPECT_TRUE(s.labels.geometry.contains_world(position(w[3])));
  }
}

TEST(PhantomCues, ThyroidInViewAtStage1AndNotAtStage2) {
  for (const auto& s : fast_subjects()) {
    const Frame f1 = labels_at(s, 1), f2 = labels_at(s, 2);
    EXPECT_GE(f1.count(kThyroid) * f1.pixel_area_mm2, 0.5 * fast_options().waypoints.thyroid_visible_area_mm2) << s.id;
    EXPECT_EQ(f2.count(kThyroid), 0) << s.id;
    EXPECT_GT(f1.count(kLumen), 0) << s.id;
    EXPECT_GT(f2.count(kLumen), 0) << s.id;
  }
}

TEST(PhantomCues, LumenWidensIntoTheBulbAtStage3) {
  const double peak_fraction = fast_options().vessels.bulb_peak_fraction;
  for (const auto& s : fast_subjects()) {
    const auto& w3 = s.annotation.waypoints[2];
    const Eigen::Vector3d p3 = position(w3);
    double cca = 0;
    int n = 0;
    for (double dz = -15; dz <= -5; dz += 1, ++n)
      cca += render(s, p3 + Eigen::Vector3d(0, 0, dz), 0, true).count(kLumen);
    cca /= n;
    const double into_bulb_mm = peak_fraction * s.parameters.bulb_length_mm;
    const double bulb = render(s, p3 + Eigen::Vector3d(0, 0, into_bulb_mm), 0, true).count(kLumen);
    EXPECT_GT(bulb, 1.05 * cca) << s.id << ": lumen " << bulb << " px " << into_bulb_mm << " mm into the bulb vs CCA "
                                << cca << " px";
  }
}

TEST(PhantomCues, LumenIsTwoComponentsWithAWallGapAtStage4) {
  for (const auto& s : fast_subjects()) {
    const Frame f = labels_at(s, 4);
    const Components c = components(f.mask(kLumen), 20);
    ASSERT_EQ(c.count, 2) << s.id;
    const double mm_per_px = sim::ProbeOptions{}.footprint_width_mm / f.cols;
    EXPECT_GE(gap_pixels(c.pixels[0], c.pixels[1]) * mm_per_px, 0.8) << s.id;
    // Between the two lumens lies wall, not lumen.
    EXPECT_GT(f.count(kVesselWall), 0);
    // Converged again at stage 6.
    EXPECT_EQ(components(labels_at(s, 6).mask(kLumen), 20).count, 1) << s.id;
  }
}

TEST(PhantomCues, LumenIsElongatedInTheLongitudinalView) {
  const PhantomOptions& o = fast_options();
  for (const auto& s : fast_subjects()) {
    const Frame f = labels_at(s, 8);
    const Components c = components(f.mask(kLumen), 20);
    ASSERT_GE(c.count, 1) << s.id;
    const cv::Rect box = c.boxes[0];
    // Width over the mean thickness of the lumen band (area / width): a posterior ICA leaves the
    // plane as the lower limb of a Y, which makes the bounding box tall although every limb is thin.
    const double thickness = double(c.pixels[0].size()) / box.width;
    EXPECT_GT(box.width / thickness, 3.0) << s.id << ": " << box.width << " px wide, " << thickness << " px thick";
    const bool posterolateral = !s.parameters.variant_azimuth;
    if (posterolateral)
      EXPECT_GT(double(box.width) / box.height, 3.0) << s.id << ": " << box.width << " x " << box.height << " px";
    // The transverse frame at the same point is not elongated.
    const Components t = components(labels_at(s, 7).mask(kLumen), 20);
    ASSERT_GE(t.count, 1);
    EXPECT_LT(double(t.boxes[0].width) / t.boxes[0].height, 2.0) << s.id;
  }
  (void)o;
}

// 1 where the column above (and including) the voxel holds no fluid and no bone: there the
// attenuation is the tissue's alone (no enhancement, no shadow).
volume::VolumeU8 clear_columns(const volume::VolumeU8& labels) {
  volume::VolumeU8 clear(labels.geometry, 0);
  const auto& g = labels.geometry;
  for (int k = 0; k < g.size[2]; ++k)
    for (int i = 0; i < g.size[0]; ++i)
      for (int j = 0; j < g.size[1]; ++j) {
        const std::uint8_t l = labels.at(i, j, k);
        if (l == kLumen || l == kIjv || l == kBone) break;
        clear.at(i, j, k) = 1;
      }
  return clear;
}

TEST(PhantomCues, LumenIsFarDarkerThanTissue) {
  for (const auto& s : fast_subjects()) {
    for (int stage : {1, 3}) {
      const auto& w = s.annotation.waypoints[stage - 1];
      const Frame lab = render(s, position(w), 0, true), img = render(s, position(w), 0, false);
      cv::Mat lumen = lab.mask(kLumen);
      cv::erode(lumen, lumen, cv::Mat(), cv::Point(-1, -1), 3);  // away from the blurred wall
      double lumen_sum = 0, tissue_sum = 0;
      int lumen_n = 0, tissue_n = 0;
      for (int i = 0; i < lab.rows * lab.cols; ++i) {
        if (lumen.data[i]) {
          lumen_sum += img.px[i];
          ++lumen_n;
        } else if (lab.px[i] == kMuscle || lab.px[i] == kBackground || lab.px[i] == kThyroid) {
          tissue_sum += img.px[i];
          ++tissue_n;
        }
      }
      ASSERT_GT(lumen_n, 50);
      ASSERT_GT(tissue_n, 1000);
      EXPECT_LT(lumen_sum / lumen_n, 0.35 * tissue_sum / tissue_n) << s.id << " stage " << stage;
    }
  }
}

// Voxels of `label` whose neighbourhood (+-r voxels on every axis) is all `label`.
template <class F>
void for_interior(const volume::VolumeU8& labels, std::uint8_t label, int r, F&& f) {
  const auto& g = labels.geometry;
  for (int k = r; k < g.size[2] - r; ++k)
    for (int j = r; j < g.size[1] - r; ++j)
      for (int i = r; i < g.size[0] - r; ++i) {
        if (labels.at(i, j, k) != label) continue;
        bool inside = true;
        for (int d = -r; d <= r && inside; ++d)
          inside =
              labels.at(i + d, j, k) == label && labels.at(i, j + d, k) == label && labels.at(i, j, k + d) == label;
        if (inside) f(i, j, k);
      }
}

TEST(PhantomCues, SpeckleIsFullyDevelopedInHomogeneousTissue) {
  // Rayleigh envelope: mean / sd = sqrt(pi / (4 - pi)) = 1.91. Each voxel is divided by the mean of
  // its depth row, which removes the (smooth) attenuation; columns below fluid or bone are left out.
  for (std::uint8_t label : {kThyroid, kBackground}) {
    double sum = 0, sum2 = 0;
    std::size_t n = 0;
    for (const auto& s : fast_subjects()) {
      const int ny = s.labels.geometry.size[1];
      std::vector<double> row_sum(ny, 0.0);
      std::vector<std::size_t> row_n(ny, 0);
      const volume::VolumeU8 clear = clear_columns(s.labels);
      for_interior(s.labels, label, 2, [&](int i, int j, int k) {
        if (!clear.at(i, j, k)) return;
        row_sum[j] += s.envelope.at(i, j, k);
        ++row_n[j];
      });
      for_interior(s.labels, label, 2, [&](int i, int j, int k) {
        if (!clear.at(i, j, k) || row_n[j] < 200) return;
        const double v = s.envelope.at(i, j, k) / (row_sum[j] / row_n[j]);
        sum += v;
        sum2 += v * v;
        ++n;
      });
    }
    ASSERT_GT(n, 5000u) << int(label);
    const double mean = sum / n, sd = std::sqrt(sum2 / n - mean * mean);
    EXPECT_NEAR(mean / sd, 1.91, 0.12) << "label " << int(label) << ", " << n << " voxels";
  }
}

TEST(PhantomCues, AttenuationIsVisibleWithDepth) {
  // Background tissue in columns without fluid or bone above: the envelope (before TGC) falls as the
  // configured round-trip attenuation predicts; the final image, partly compensated, still darkens.
  const PhantomOptions& o = fast_options();
  int checked = 0;
  for (const auto& s : fast_subjects()) {
    const auto& g = s.labels.geometry;
    const double dy = g.spacing_mm.y();
    const double y_a = 14, y_b = 30, band = 4;
    double env[2] = {0, 0}, img[2] = {0, 0};
    std::size_t n[2] = {0, 0};
    const volume::VolumeU8 clear = clear_columns(s.labels);
    for (int k = 0; k < g.size[2]; ++k)
      for (int j = 1; j < g.size[1] - 1; ++j) {
        const double y = j * dy;
        const int b = (y >= y_a && y < y_a + band) ? 0 : (y >= y_b && y < y_b + band) ? 1 : -1;
        if (b < 0) continue;
        for (int i = 1; i < g.size[0] - 1; ++i) {
          const std::uint8_t l = s.labels.at(i, j, k);
          if (!clear.at(i, j, k) || l != kBackground || s.labels.at(i - 1, j, k) != l ||
              s.labels.at(i + 1, j, k) != l || s.labels.at(i, j - 1, k) != l || s.labels.at(i, j + 1, k) != l)
            continue;
          env[b] += s.envelope.at(i, j, k);
          img[b] += s.image.at(i, j, k);
          ++n[b];
        }
      }
    if (n[0] < 300 || n[1] < 300) continue;  // this subject has too little clear background tissue
    const double measured_db = 20 * std::log10((env[1] / n[1]) / (env[0] / n[0]));
    const double expected_db = -2 * s.parameters.attenuation_db_cm_mhz * o.acoustics.frequency_mhz * (y_b - y_a) / 10;
    EXPECT_NEAR(measured_db, expected_db, 1.0) << s.id;
    EXPECT_LT(img[1] / n[1], img[0] / n[0]) << s.id << ": TGC compensates only partly";
    ++checked;
  }
  EXPECT_GE(checked, test::kSubjects / 2);
}

}  // namespace
}  // namespace ragruss::phantom
