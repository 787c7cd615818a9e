// B-mode synthesis, label volumes and waypoints of one synthetic subject.
#include <algorithm>
#include <cmath>
#include <limits>

#include "anatomy.h"
#include "ragruss/core/error.h"
#include "ragruss/core/parallel.h"
#include "ragruss/phantom/phantom.h"
#include "ragruss/workflow/workflow.h"

namespace ragruss::phantom {

namespace {

constexpr double kPi = 3.14159265358979323846;

int resolve_threads(int threads) { return threads <= 0 ? hardware_threads() : threads; }

// Gaussian PSF taps along one axis, normalised to unit energy (sum of squares 1) so that white
// complex noise of unit power stays unit power: the envelope of homogeneous tissue of echogenicity e
// is then Rayleigh with mean e * sqrt(pi) / 2.
std::vector<float> psf_taps(double sigma_mm, double spacing_mm, double truncate_sigma) {
  const int radius = std::max(1, static_cast<int>(std::ceil(truncate_sigma * sigma_mm / spacing_mm)));
  std::vector<double> g(2 * radius + 1);
  double energy = 0;
  for (int t = -radius; t <= radius; ++t) {
    const double u = t * spacing_mm / sigma_mm;
    g[t + radius] = std::exp(-0.5 * u * u);
    energy += g[t + radius] * g[t + radius];
  }
  std::vector<float> taps(g.size());
  for (std::size_t i = 0; i < g.size(); ++i) taps[i] = static_cast<float>(g[i] / std::sqrt(energy));
  return taps;
}

struct TissueTables {
  std::array<float, detail::kTissueCount> echo{};
  std::array<float, detail::kTissueCount> att_full{};  // amplitude transmission through one voxel, round trip
  std::array<float, detail::kTissueCount> att_half{};  // to the middle of the voxel
};

TissueTables tissue_tables(const PhantomOptions& o, const SubjectParameters& p) {
  using namespace detail;
  TissueTables t;
  t.echo[tBackground] = p.echo_background;
  t.echo[tLumen] = p.echo_lumen;
  t.echo[tIntimaMedia] = p.echo_intima_media;
  t.echo[tAdventitia] = p.echo_adventitia;
  t.echo[tIjv] = p.echo_vein;
  t.echo[tThyroid] = p.echo_thyroid;
  t.echo[tMuscle] = p.echo_muscle;
  t.echo[tSeptum] = p.echo_septum;
  t.echo[tFat] = p.echo_fat;
  t.echo[tSkin] = p.echo_skin;
  t.echo[tBoneCortex] = p.echo_bone;
  t.echo[tBoneInterior] = p.echo_bone_interior;
  t.echo[tFascia] = p.echo_fascia;
  t.echo[tGel] = 0.0f;
  const double f = o.acoustics.frequency_mhz, dy_cm = o.grid.spacing_mm / 10.0;
  for (int c = 0; c < kTissueCount; ++c) {
    double alpha = p.attenuation_db_cm_mhz;
    if (c == tLumen || c == tIjv) alpha = o.acoustics.fluid_attenuation_db_cm_mhz;
    if (c == tBoneCortex || c == tBoneInterior) alpha = o.acoustics.bone_attenuation_db_cm_mhz;
    if (c == tGel) alpha = 0;
    const double db = 2.0 * alpha * f * dy_cm;  // round trip, amplitude dB
    t.att_full[c] = static_cast<float>(std::pow(10.0, -db / 20.0));
    t.att_half[c] = static_cast<float>(std::pow(10.0, -db / 40.0));
  }
  return t;
}

// out[i] = sum_t taps[t] * in[i + t], i in [0, n).
inline void convolve_row(const float* in, const std::vector<float>& taps, int n, float* out) {
  std::fill(out, out + n, 0.0f);
  for (std::size_t t = 0; t < taps.size(); ++t) {
    const float w = taps[t];
    const float* src = in + t;
    for (int i = 0; i < n; ++i) out[i] += w * src[i];
  }
}

// Linear envelope (before TGC) and the B-mode image.
struct BmodeResult {
  volume::VolumeU8 image;
  volume::VolumeF32 envelope;
};

void synthesize(const PhantomOptions& o, const detail::Anatomy& anatomy, std::uint64_t seed, std::size_t index,
                int threads, bool keep_envelope, volume::VolumeU8& labels, BmodeResult& result) {
  const volume::Geometry& geo = anatomy.geometry();
  const SubjectParameters& p = anatomy.parameters();
  const int nx = geo.size[0], ny = geo.size[1], nz = geo.size[2];
  const double h = o.grid.spacing_mm;
  const AcousticOptions& ac = o.acoustics;
  const std::vector<float> hx = psf_taps(ac.psf_sigma_lateral_mm, h, ac.psf_truncate_sigma);
  const std::vector<float> hy = psf_taps(ac.psf_sigma_axial_mm, h, ac.psf_truncate_sigma);
  const std::vector<float> hz = psf_taps(ac.psf_sigma_elevation_mm, h, ac.psf_truncate_sigma);
  const int rx = static_cast<int>(hx.size() / 2), ry = static_cast<int>(hy.size() / 2),
            rz = static_cast<int>(hz.size() / 2);
  const int wx = nx + 2 * rx, wy = ny + 2 * ry, pz = nz + 2 * rz;
  const std::size_t plane = std::size_t(nx) * ny;
  const TissueTables tables = tissue_tables(o, p);
  const auto& to_label = detail::tissue_labels();
  const Rng speckle = Rng(seed, {index}).child(detail::kStreamSpeckle);

  labels = volume::VolumeU8(geo);
  // The speckle field after the in-plane PSF, per padded z slice (re and im planes).
  std::vector<float> field_re(plane * pz), field_im(plane * pz);
  const int workers = resolve_threads(threads);
  struct Scratch {
    std::vector<std::uint8_t> tissue;
    std::vector<float> re, im, xre, xim, acc;
  };
  std::vector<Scratch> scratch(workers);

  parallel_for(pz, workers, [&](std::size_t kp, int worker) {
    Scratch& s = scratch[worker];
    s.tissue.resize(std::size_t(wx) * wy);
    s.re.resize(std::size_t(wx) * wy);
    s.im.resize(std::size_t(wx) * wy);
    s.xre.resize(std::size_t(nx) * wy);
    s.xim.resize(std::size_t(nx) * wy);
    s.acc.assign(wx, 1.0f);
    const int k = static_cast<int>(kp) - rz;
    const double z = geo.origin_mm.z() + k * h;
    anatomy.rasterise(z, -rx, -ry, wx, wy, s.tissue.data());
    if (k >= 0 && k < nz) {
      std::uint8_t* dst = labels.voxels.data() + plane * k;
      for (int j = 0; j < ny; ++j) {
        const std::uint8_t* src = s.tissue.data() + std::size_t(j + ry) * wx + rx;
        for (int i = 0; i < nx; ++i) dst[std::size_t(j) * nx + i] = to_label[src[i]];
      }
    }
    // Scatterer field: echogenicity x attenuation accumulated from the skin down each column (the
    // beam runs along +y for any rotation about the probe's depth axis) x complex Gaussian noise.
    Rng noise = speckle.child(kp);
    const float amp = static_cast<float>(std::sqrt(0.5));
    for (int j = 0; j < wy; ++j) {
      const std::uint8_t* t = s.tissue.data() + std::size_t(j) * wx;
      float* re = s.re.data() + std::size_t(j) * wx;
      float* im = s.im.data() + std::size_t(j) * wx;
      for (int i = 0; i < wx; ++i) {
        const std::uint8_t c = t[i];
        const float e = tables.echo[c] * s.acc[i] * tables.att_half[c] * amp;
        s.acc[i] *= tables.att_full[c];
        re[i] = e * static_cast<float>(noise.normal());
        im[i] = e * static_cast<float>(noise.normal());
      }
    }
    for (int j = 0; j < wy; ++j) {
      convolve_row(s.re.data() + std::size_t(j) * wx, hx, nx, s.xre.data() + std::size_t(j) * nx);
      convolve_row(s.im.data() + std::size_t(j) * wx, hx, nx, s.xim.data() + std::size_t(j) * nx);
    }
    float* out_re = field_re.data() + plane * kp;
    float* out_im = field_im.data() + plane * kp;
    std::fill(out_re, out_re + plane, 0.0f);
    std::fill(out_im, out_im + plane, 0.0f);
    for (int j = 0; j < ny; ++j) {
      float* ore = out_re + std::size_t(j) * nx;
      float* oim = out_im + std::size_t(j) * nx;
      for (std::size_t t = 0; t < hy.size(); ++t) {
        const float w = hy[t];
        const float* sre = s.xre.data() + std::size_t(j + t) * nx;
        const float* sim = s.xim.data() + std::size_t(j + t) * nx;
        for (int i = 0; i < nx; ++i) {
          ore[i] += w * sre[i];
          oim[i] += w * sim[i];
        }
      }
    }
  });

  // Elevation PSF, envelope, TGC and log compression.
  result.image = volume::VolumeU8(geo);
  if (keep_envelope) result.envelope = volume::VolumeF32(geo);
  std::vector<float> tgc_db(ny);
  for (int j = 0; j < ny; ++j)
    tgc_db[j] =
        static_cast<float>(ac.tgc_compensation * 2.0 * p.attenuation_db_cm_mhz * ac.frequency_mhz * (j * h / 10.0));
  const float ref_db = static_cast<float>(20.0 * std::log10(ac.reference_echo * std::sqrt(kPi) / 2.0));
  const float range_db = static_cast<float>(p.dynamic_range_db);
  const float scale = 255.0f / range_db;
  std::vector<std::vector<float>> rows(workers);
  parallel_for(nz, workers, [&](std::size_t k, int worker) {
    std::vector<float>& buf = rows[worker];
    buf.resize(2 * std::size_t(nx));
    float* are = buf.data();
    float* aim = buf.data() + nx;
    for (int j = 0; j < ny; ++j) {
      std::fill(buf.begin(), buf.end(), 0.0f);
      for (std::size_t t = 0; t < hz.size(); ++t) {
        const float w = hz[t];
        const float* sre = field_re.data() + plane * (k + t) + std::size_t(j) * nx;
        const float* sim = field_im.data() + plane * (k + t) + std::size_t(j) * nx;
        for (int i = 0; i < nx; ++i) {
          are[i] += w * sre[i];
          aim[i] += w * sim[i];
        }
      }
      const std::size_t off = plane * k + std::size_t(j) * nx;
      std::uint8_t* img = result.image.voxels.data() + off;
      const float gain_db = tgc_db[j] - ref_db + range_db;
      for (int i = 0; i < nx; ++i) {
        const float power = are[i] * are[i] + aim[i] * aim[i];
        // 10 log10(power) = 20 log10(envelope); the floor keeps log10 finite in silent voxels.
        const float db = 10.0f * std::log10(std::max(power, 1e-20f)) + gain_db;
        img[i] = static_cast<std::uint8_t>(std::clamp(db * scale + 0.5f, 0.0f, 255.0f));
      }
      if (keep_envelope) {
        float* env = result.envelope.voxels.data() + off;
        for (int i = 0; i < nx; ++i) env[i] = std::sqrt(are[i] * are[i] + aim[i] * aim[i]);
      }
    }
  });
}

// ---- waypoints --------------------------------------------------------------------------------

struct SliceStats {
  double centroid_x = 0;  // lumen centroid, mm (the CCA axis when the slice has no lumen)
  double thyroid_in_view_mm2 = 0;
  int thyroid_near_view = 0;  // thyroid voxels in the view grown by one voxel
  int lumen_components = 0;   // components >= min_component_area_mm2 in view
  double lumen_gap_mm = 0;    // closest distance between the two largest components
};

// Column range [ia, ib) of the view centred at x, grown by `grow` voxels.
void view_columns(const volume::Geometry& g, double cx, double half_width, int grow, int& ia, int& ib) {
  const double ox = g.origin_mm.x(), dx = g.spacing_mm.x();
  ia = std::max(0, static_cast<int>(std::ceil((cx - half_width - ox) / dx - 1e-9)) - grow);
  ib = std::min(g.size[0], static_cast<int>(std::floor((cx + half_width - ox) / dx + 1e-9)) + 1 + grow);
}

SliceStats slice_stats(const PhantomOptions& o, const volume::VolumeU8& labels, int k, double axis_x, bool components) {
  const volume::Geometry& g = labels.geometry;
  const int nx = g.size[0], ny = g.size[1];
  const double dx = g.spacing_mm.x(), dy = g.spacing_mm.y(), ox = g.origin_mm.x();
  const std::uint8_t* s = labels.voxels.data() + std::size_t(k) * nx * ny;
  SliceStats st;
  double sum_x = 0;
  std::size_t n_lumen = 0;
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i)
      if (s[std::size_t(j) * nx + i] == kLumen) {
        sum_x += ox + i * dx;
        ++n_lumen;
      }
  st.centroid_x = n_lumen ? sum_x / n_lumen : axis_x;
  const WaypointOptions& w = o.waypoints;
  int ia, ib, ia1, ib1;
  view_columns(g, st.centroid_x, w.footprint_width_mm / 2, 0, ia, ib);
  view_columns(g, st.centroid_x, w.footprint_width_mm / 2, 1, ia1, ib1);
  const int jb = std::min(ny, static_cast<int>(std::floor(w.view_depth_mm / dy + 1e-9)) + 1);
  const int jb1 = std::min(ny, jb + 1);
  int thyroid = 0;
  for (int j = 0; j < jb1; ++j)
    for (int i = ia1; i < ib1; ++i)
      if (s[std::size_t(j) * nx + i] == kThyroid) {
        ++st.thyroid_near_view;
        if (j < jb && i >= ia && i < ib) ++thyroid;
      }
  st.thyroid_in_view_mm2 = thyroid * dx * dy;
  if (!components) return st;

  // 8-connected lumen components inside the view.
  const int vw = ib - ia, vh = jb;
  std::vector<int> comp(std::size_t(vw) * vh, -1);
  std::vector<std::vector<std::pair<int, int>>> members;
  std::vector<std::pair<int, int>> stack;
  for (int j = 0; j < vh; ++j)
    for (int i = 0; i < vw; ++i) {
      if (s[std::size_t(j) * nx + ia + i] != kLumen || comp[std::size_t(j) * vw + i] >= 0) continue;
      const int id = static_cast<int>(members.size());
      members.emplace_back();
      stack.assign(1, {i, j});
      comp[std::size_t(j) * vw + i] = id;
      while (!stack.empty()) {
        const auto [ci, cj] = stack.back();
        stack.pop_back();
        members[id].push_back({ci, cj});
        for (int dj = -1; dj <= 1; ++dj)
          for (int di = -1; di <= 1; ++di) {
            const int ni = ci + di, nj = cj + dj;
            if (ni < 0 || nj < 0 || ni >= vw || nj >= vh) continue;
            if (comp[std::size_t(nj) * vw + ni] >= 0 || s[std::size_t(nj) * nx + ia + ni] != kLumen) continue;
            comp[std::size_t(nj) * vw + ni] = id;
            stack.push_back({ni, nj});
          }
      }
    }
  std::vector<int> big;
  for (std::size_t c = 0; c < members.size(); ++c)
    if (members[c].size() * dx * dy >= w.min_component_area_mm2) big.push_back(static_cast<int>(c));
  st.lumen_components = static_cast<int>(big.size());
  if (big.size() >= 2) {
    std::sort(big.begin(), big.end(), [&](int a, int b) { return members[a].size() > members[b].size(); });
    double best = std::numeric_limits<double>::max();
    for (const auto& [ai, aj] : members[big[0]])
      for (const auto& [bi, bj] : members[big[1]]) {
        const double ex = (ai - bi) * dx, ey = (aj - bj) * dy;
        best = std::min(best, ex * ex + ey * ey);
      }
    // Closest pixel centres are one pixel apart when touching; the wall between them is that minus one pixel.
    st.lumen_gap_mm = std::sqrt(best) - dx;
  }
  return st;
}

const workflow::Workflow& default_workflow() {
  static const workflow::Workflow wf = workflow::Workflow::load_default();
  return wf;
}

void compute_annotation(const PhantomOptions& o, const detail::Anatomy& anatomy, const volume::VolumeU8& labels,
                        volume::Annotation& a) {
  const volume::Geometry& g = labels.geometry;
  const SubjectParameters& p = anatomy.parameters();
  const int nz = g.size[2];
  const double dz = g.spacing_mm.z();
  const WaypointOptions& w = o.waypoints;
  auto z_of = [&](int k) { return g.origin_mm.z() + k * dz; };
  std::vector<SliceStats> stats(nz);
  const int k_branch = std::max(0, static_cast<int>(std::floor((p.branch_point_z_mm - g.origin_mm.z()) / dz)));
  for (int k = 0; k < nz; ++k) stats[k] = slice_stats(o, labels, k, anatomy.at(z_of(k)).axis_x, k >= k_branch);

  int k1 = -1;
  for (int k = 0; k < nz && k1 < 0; ++k)
    if (z_of(k) >= w.scan_start_mm - 1e-9 && stats[k].thyroid_in_view_mm2 >= w.thyroid_visible_area_mm2) k1 = k;
  RAGRUSS_CHECK(k1 >= 0, "no slice shows >= " << w.thyroid_visible_area_mm2
                                              << " mm^2 of thyroid (waypoints.thyroid_visible_area_mm2; thyroid top at "
                                              << p.flow_divider_z_mm - p.thyroid_top_below_fd_mm << " mm)");
  int k2 = -1;
  for (int k = k1 + 1; k < nz && k2 < 0; ++k)
    if (stats[k].thyroid_near_view == 0) k2 = k;
  RAGRUSS_CHECK(k2 >= 0, "the thyroid stays in view to the end of the volume");
  const double z_bulb = p.flow_divider_z_mm - p.bulb_start_below_fd_mm;
  int k3 = std::max(0, static_cast<int>(std::ceil((z_bulb - g.origin_mm.z()) / dz - 1e-9)));
  RAGRUSS_CHECK(k3 > k2, "the bulb starts (z "
                             << z_bulb << " mm) before the thyroid leaves the view (z " << z_of(k2)
                             << " mm): check thyroid.top_below_fd_mm and vessels.bulb_start_below_fd_mm");
  int k4 = -1;
  for (int k = std::max(k_branch, k3); k < nz && k4 < 0; ++k)
    if (stats[k].lumen_components >= 2 && stats[k].lumen_gap_mm >= w.divided_gap_mm) k4 = k;
  RAGRUSS_CHECK(k4 >= 0, "the ICA and ECA lumens are not divided by "
                             << w.divided_gap_mm << " mm before the volume ends (increase grid.above_fd_mm)");
  // Converged: one lumen component whose branch circles overlap so far (centre distance <=
  // converged_overlap x the sum of their radii) that it reads as one bulb, not a figure of eight.
  int k6 = -1;
  for (int k = k4 - 1; k >= 0 && k6 < 0; --k) {
    const detail::SliceGeometry s = anatomy.at(z_of(k));
    const double d = s.circles < 2 ? 0.0 : std::hypot(s.lumen[0].cx - s.lumen[1].cx, s.lumen[0].cy - s.lumen[1].cy);
    const double limit = s.circles < 2 ? 1.0 : w.converged_overlap * (s.lumen[0].r + s.lumen[1].r);
    if (stats[k].lumen_components == 1 && d <= limit) k6 = k;
  }
  RAGRUSS_CHECK(k6 >= 0, "no single-lumen slice below the divided lumens");

  const workflow::Workflow& wf = default_workflow();
  RAGRUSS_CHECK(wf.stage_count() == 8,
                "the phantom writes 8 carotid waypoints but the workflow has " << wf.stage_count() << " stages");
  const int ks[8] = {k1, k2, k3, k4, k4, k6, k6, k6};
  a.waypoints.clear();
  for (int s = 0; s < 8; ++s) {
    volume::Waypoint wp;
    wp.stage = wf.stage(s + 1).name;
    // Rounded to 1 nm so the annotation reads cleanly; nearest-neighbour lookups are unaffected.
    auto tidy = [](double v) { return std::round(v * 1e6) / 1e6; };
    wp.position_mm = {tidy(stats[ks[s]].centroid_x), 0.0, tidy(z_of(ks[s]))};
    wp.rotation_deg = s == 7 ? 90.0 : 0.0;
    a.waypoints.push_back(wp);
  }
  a.labels.clear();
  for (const auto& [name, id] : label_table()) a.labels[name] = id;
  // Centreline: CCA axis, then the ICA axis, caudal to cranial.
  a.centreline.clear();
  const double z_end = g.origin_mm.z() + (nz - 1) * dz;
  for (double z = g.origin_mm.z(); z <= z_end + 1e-9; z += w.centreline_step_mm) {
    const detail::SliceGeometry s = anatomy.at(z);
    a.centreline.push_back({s.lumen[0].cx, s.lumen[0].cy, z});
  }
}

}  // namespace

volume::VolumeU8 rasterise_labels(const PhantomOptions& options, const SubjectParameters& p, std::uint64_t seed,
                                  std::size_t index, int threads) {
  const detail::Anatomy anatomy(options, p, seed, index);
  const volume::Geometry& g = anatomy.geometry();
  volume::VolumeU8 labels(g);
  const int nx = g.size[0], ny = g.size[1];
  const std::size_t plane = std::size_t(nx) * ny;
  const auto& to_label = detail::tissue_labels();
  parallel_for(g.size[2], resolve_threads(threads), [&](std::size_t k, int) {
    std::uint8_t* dst = labels.voxels.data() + plane * k;
    anatomy.rasterise(g.origin_mm.z() + k * g.spacing_mm.z(), 0, 0, nx, ny, dst);
    for (std::size_t v = 0; v < plane; ++v) dst[v] = to_label[dst[v]];
  });
  return labels;
}

GeneratedSubject generate_subject(const PhantomOptions& options, std::uint64_t seed, std::size_t index,
                                  const GenerateOptions& generate) {
  GeneratedSubject out;
  out.id = subject_id(index);
  with_context("generating subject " + out.id, [&] {
    out.parameters = sample_parameters(options, seed, index);
    const detail::Anatomy anatomy(options, out.parameters, seed, index);
    BmodeResult bmode;
    synthesize(options, anatomy, seed, index, generate.threads, generate.keep_envelope, out.labels, bmode);
    out.image = std::move(bmode.image);
    out.envelope = std::move(bmode.envelope);
    out.annotation.subject = out.id;
    out.annotation.workflow = "carotid";
    compute_annotation(options, anatomy, out.labels, out.annotation);
  });
  return out;
}

}  // namespace ragruss::phantom
