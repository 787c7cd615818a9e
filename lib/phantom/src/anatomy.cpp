#include "anatomy.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "ragruss/core/error.h"

namespace ragruss::phantom {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kHuge = std::numeric_limits<double>::max();

double deg2rad(double d) { return d * kPi / 180.0; }
double smoothstep(double t) {
  t = std::clamp(t, 0.0, 1.0);
  return t * t * (3.0 - 2.0 * t);
}
double draw(Rng& r, const Uniform& u) { return u.min == u.max ? u.min : r.uniform(u.min, u.max); }
double draw(Rng& r, const Normal& n, double clip) { return n.sd == 0 ? n.mean : r.normal_clipped(n.mean, n.sd, clip); }

// Branch axis offset from the CCA axis at s mm above the branch point: leaves at the branch angle,
// then turns parallel to the CCA over `curve_mm` (offset saturates at tan(angle) * curve_mm).
double branch_offset(double s, double tan_angle, double curve_mm) {
  if (s <= 0) return 0.0;
  return tan_angle * curve_mm * (1.0 - std::exp(-s / curve_mm));
}

using detail::Circle;

struct Radii {
  double ica, eca;
};
// Lumen radii of the two branches at height z, s mm above the branch point: both start as the
// (dilated) CCA circle and blend to their own radius; the bulb dilation stays with the ICA.
Radii branch_radii(double r_cca, double r_ica, double r_eca, double bulb, double s, double blend_mm) {
  const double w = smoothstep(s / blend_mm);
  return {((1 - w) * r_cca + w * r_ica) * bulb, (1 - w) * r_cca * bulb + w * r_eca};
}

double bulb_factor_of(const SubjectParameters& p, double peak_fraction, double z) {
  const double z0 = p.flow_divider_z_mm - p.bulb_start_below_fd_mm;
  const double t = (z - z0) / p.bulb_length_mm;
  if (t <= 0 || t >= 1) return 1.0;
  const double f = t < peak_fraction ? smoothstep(t / peak_fraction) : smoothstep((1 - t) / (1 - peak_fraction));
  return 1.0 + (p.bulb_max_ratio - 1.0) * f;
}

// Depth of the deepest superficial layer (fat with its undulation, and its fascia), mm.
double fat_floor_mm(const PhantomOptions& o, const SubjectParameters& p) {
  return p.skin_mm + p.fat_mm * (1 + o.layers.fat_undulation) + p.fascia_mm;
}

}  // namespace

const std::vector<std::pair<std::string, int>>& label_table() {
  static const std::vector<std::pair<std::string, int>> t = {{"background", kBackground},
                                                             {"lumen", kLumen},
                                                             {"vessel_wall", kVesselWall},
                                                             {"ijv", kIjv},
                                                             {"thyroid", kThyroid},
                                                             {"muscle", kMuscle},
                                                             {"fat", kFat},
                                                             {"skin", kSkin},
                                                             {"bone", kBone},
                                                             {"fascia", kFascia}};
  return t;
}

std::string subject_id(std::size_t index) {
  std::string digits = std::to_string(index);
  while (digits.size() < 3) digits = "0" + digits;
  return "vol_" + digits;
}

namespace detail {

const std::array<std::uint8_t, kTissueCount>& tissue_labels() {
  static const std::array<std::uint8_t, kTissueCount> t = [] {
    std::array<std::uint8_t, kTissueCount> a{};
    a[tBackground] = kBackground;
    a[tLumen] = kLumen;
    a[tIntimaMedia] = kVesselWall;
    a[tAdventitia] = kVesselWall;
    a[tIjv] = kIjv;
    a[tThyroid] = kThyroid;
    a[tMuscle] = kMuscle;
    a[tSeptum] = kMuscle;
    a[tFat] = kFat;
    a[tSkin] = kSkin;
    a[tBoneCortex] = kBone;
    a[tBoneInterior] = kBone;
    a[tFascia] = kFascia;
    a[tGel] = kBackground;
    return a;
  }();
  return t;
}

void solve_branch_point(const PhantomOptions& o, SubjectParameters& p) {
  const double r_cca = p.cca_diameter_mm / 2, r_ica = r_cca * p.ica_diameter_ratio,
               r_eca = r_cca * p.eca_diameter_ratio;
  const double tan_i = std::tan(deg2rad(p.ica_angle_deg)), tan_e = std::tan(deg2rad(p.eca_angle_deg));
  const double bulb = bulb_factor_of(p, o.vessels.bulb_peak_fraction, p.flow_divider_z_mm);
  // f(d): separation minus the sum of the radii at z_fd when the branch point is d mm below z_fd;
  // increasing in d (separation grows, radii blend toward the smaller branch radii).
  auto f = [&](double d) {
    const Radii r = branch_radii(r_cca, r_ica, r_eca, bulb, d, o.vessels.branch_blend_mm);
    return branch_offset(d, tan_i, o.vessels.branch_curve_mm) + branch_offset(d, tan_e, o.vessels.branch_curve_mm) -
           r.ica - r.eca;
  };
  double lo = 0.0, hi = 80.0;
  RAGRUSS_CHECK(f(hi) > 0, "the ICA and ECA lumens never separate (bifurcation angle "
                               << p.bifurcation_angle_deg << " deg, ICA " << p.ica_angle_deg
                               << " deg): check vessels.bifurcation_angle_deg and vessels.branch_curve_mm");
  for (int it = 0; it < 60; ++it) {
    const double mid = 0.5 * (lo + hi);
    (f(mid) > 0 ? hi : lo) = mid;
  }
  p.branch_point_z_mm = p.flow_divider_z_mm - 0.5 * (lo + hi);
}

Anatomy::Anatomy(const PhantomOptions& options, const SubjectParameters& p, std::uint64_t seed, std::size_t index)
    : o_(options), p_(p), geometry_(subject_geometry(options, p)) {
  r_cca_ = p.cca_diameter_mm / 2;
  r_ica_ = r_cca_ * p.ica_diameter_ratio;
  r_eca_ = r_cca_ * p.eca_diameter_ratio;
  wall_mm_ = p.intima_media_mm + p.adventitia_mm;
  tan_ica_ = std::tan(deg2rad(p.ica_angle_deg));
  tan_eca_ = std::tan(deg2rad(p.eca_angle_deg));
  ux_ = std::cos(deg2rad(p.ica_azimuth_deg));
  uy_ = std::sin(deg2rad(p.ica_azimuth_deg));
  Rng texture = Rng(seed, {index}).child(kStreamTexture);
  const int n = p.septa_count;
  for (int s = 0; s < n; ++s) {
    Septum sp;
    sp.u = (s + 0.5 + texture.uniform(-0.3, 0.3)) / n;
    sp.amplitude = options.layers.septum_amplitude;
    sp.wavelength_mm = draw(texture, options.layers.septum_wavelength_mm);
    sp.phase = texture.uniform(0, 2 * kPi);
    sp.gap_wavelength_mm = draw(texture, options.layers.septum_gap_wavelength_mm);
    sp.gap_phase = texture.uniform(0, 2 * kPi);
    septa_.push_back(sp);
  }
}

double Anatomy::bulb_factor(double z) const { return bulb_factor_of(p_, o_.vessels.bulb_peak_fraction, z); }

SliceGeometry Anatomy::at(double z) const {
  SliceGeometry g;
  g.z_mm = z;
  g.axis_x =
      p_.cca_lateral_mm + p_.drift_amplitude_mm * std::sin(2 * kPi * z / p_.drift_wavelength_mm + p_.drift_phase_rad);
  g.axis_y = p_.cca_depth_mm + p_.cca_rise_mm_per_mm * std::max(0.0, p_.flow_divider_z_mm - z);
  const double bulb = bulb_factor(z);
  if (z < p_.branch_point_z_mm) {
    g.circles = 1;
    g.lumen[0] = {g.axis_x, g.axis_y, r_cca_ * bulb};
  } else {
    const double s = z - p_.branch_point_z_mm;
    const Radii r = branch_radii(r_cca_, r_ica_, r_eca_, bulb, s, o_.vessels.branch_blend_mm);
    const double oi = branch_offset(s, tan_ica_, o_.vessels.branch_curve_mm);
    const double oe = branch_offset(s, tan_eca_, o_.vessels.branch_curve_mm);
    g.circles = 2;
    g.lumen[0] = {g.axis_x + ux_ * oi, g.axis_y + uy_ * oi, r.ica};
    g.lumen[1] = {g.axis_x - ux_ * oe, g.axis_y - uy_ * oe, r.eca};
  }
  g.ijv_cx = g.axis_x + p_.ijv_centre_dx_mm;
  g.ijv_cy = g.axis_y + p_.ijv_centre_dy_mm;
  g.ijv_a = p_.ijv_width_mm / 2;
  g.ijv_b = p_.ijv_height_mm / 2;

  const double tz = (z - p_.thyroid_centre_z_mm) / (p_.thyroid_length_mm / 2);
  if (tz > -1 && tz < 1) {
    const double q = std::sqrt(1 - tz * tz);
    g.thyroid = true;
    g.thyroid_cx = p_.thyroid_centre_x_mm;
    g.thyroid_cy = p_.thyroid_centre_y_mm;
    g.thyroid_a = q * p_.thyroid_width_mm / 2;
    g.thyroid_b = q * p_.thyroid_depth_mm / 2;
  }

  const double period = p_.vertebra_period_mm;
  const double level = std::fmod(z - p_.vertebra_phase_mm, period);
  g.vertebra = (level < 0 ? level + period : level) < period - o_.layers.disc_mm;
  g.vertebra_x = g.axis_x + o_.layers.vertebra_offset_mm;
  g.vertebra_y = g.axis_y + p_.vertebra_below_cca_mm;
  g.longus_cx = g.axis_x + o_.layers.longus_offset_mm;
  const double dxl = g.longus_cx - g.vertebra_x;
  g.longus_cy = g.vertebra_y + o_.layers.vertebra_curvature_per_mm * dxl * dxl - o_.layers.longus_half_height_mm - 0.5;
  g.fat_wave_z = std::sin(2 * kPi * z / o_.layers.fat_wavelength_z_mm + p_.fat_phase_z_rad);
  return g;
}

void Anatomy::rasterise(double z, int i0, int j0, int width, int height, std::uint8_t* out) const {
  const SliceGeometry g = at(z);
  const double ox = geometry_.origin_mm.x(), dx = geometry_.spacing_mm.x(), dy = geometry_.spacing_mm.y();
  const LayerOptions& L = o_.layers;
  const int ns = static_cast<int>(septa_.size());

  // Per-column boundaries (depths, mm), so the row loop below only compares.
  thread_local std::vector<double> fat_b, musc_t, musc_b, deep_f, vert_y, septa_y;
  fat_b.resize(width);
  musc_t.resize(width);
  musc_b.resize(width);
  deep_f.resize(width);
  vert_y.resize(width);
  septa_y.resize(std::size_t(width) * std::max(ns, 1));
  const double half_septum = L.septum_mm / 2;
  for (int i = 0; i < width; ++i) {
    const double x = ox + (i0 + i) * dx;
    const double fat = p_.fat_mm * (1 + L.fat_undulation * g.fat_wave_z *
                                            std::sin(2 * kPi * x / L.fat_wavelength_x_mm + p_.fat_phase_x_rad));
    fat_b[i] = p_.skin_mm + fat;
    musc_t[i] = fat_b[i] + p_.fascia_mm;
    const double xr = x - g.axis_x;
    const double scm_share = smoothstep((xr + L.scm_medial_extent_mm + L.scm_taper_mm) / L.scm_taper_mm);
    double bottom = musc_t[i] + p_.strap_mm + (p_.scm_mm - p_.strap_mm) * scm_share;
    // The muscle drapes over the carotid sheath: it ends sheath_gap_mm above the vessels and the IJV.
    for (int c = 0; c < g.circles; ++c) {
      const double ro = g.lumen[c].r + wall_mm_ + L.sheath_gap_mm, d = x - g.lumen[c].cx;
      if (std::abs(d) < ro) bottom = std::min(bottom, g.lumen[c].cy - std::sqrt(ro * ro - d * d));
    }
    {
      const double a = g.ijv_a + L.sheath_gap_mm, b = g.ijv_b + L.sheath_gap_mm, d = (x - g.ijv_cx) / a;
      if (std::abs(d) < 1) bottom = std::min(bottom, g.ijv_cy - b * std::sqrt(1 - d * d));
    }
    musc_b[i] = std::max(bottom, musc_t[i]);
    deep_f[i] = musc_b[i] + p_.fascia_mm;
    const double dv = x - g.vertebra_x;
    vert_y[i] = (g.vertebra && std::abs(dv) < L.vertebra_half_width_mm)
                    ? g.vertebra_y + L.vertebra_curvature_per_mm * dv * dv
                    : kHuge;
    const double thick = musc_b[i] - musc_t[i];
    for (int s = 0; s < ns; ++s) {
      const Septum& sp = septa_[s];
      const bool present =
          std::sin(2 * kPi * x / sp.gap_wavelength_mm + sp.gap_phase) > std::cos(kPi * L.septum_presence);
      const double u = sp.u + sp.amplitude * std::sin(2 * kPi * x / sp.wavelength_mm + sp.phase);
      septa_y[std::size_t(s) * width + i] = (present && thick > 4 * L.septum_mm) ? musc_t[i] + thick * u : kHuge;
    }
  }

  // Layers, row by row.
  for (int j = 0; j < height; ++j) {
    const double y = (j0 + j) * dy;
    std::uint8_t* row = out + std::size_t(j) * width;
    if (y < 0) {
      std::fill(row, row + width, detail::tGel);
      continue;
    }
    if (y < p_.skin_mm) {
      std::fill(row, row + width, detail::tSkin);
      continue;
    }
    for (int i = 0; i < width; ++i) {
      std::uint8_t t;
      if (y >= vert_y[i]) {
        t = y < vert_y[i] + L.cortex_mm ? tBoneCortex : tBoneInterior;
      } else if (y < fat_b[i]) {
        t = tFat;
      } else if (y < musc_t[i]) {
        t = tFascia;
      } else if (y < musc_b[i]) {
        t = tMuscle;
        for (int s = 0; s < ns; ++s)
          if (std::abs(y - septa_y[std::size_t(s) * width + i]) < half_septum) t = tSeptum;
      } else if (y < deep_f[i]) {
        t = tFascia;
      } else {
        t = tBackground;
      }
      row[i] = t;
    }
  }

  // Structures, painted in increasing priority inside their bounding boxes.
  auto box = [&](double cx, double cy, double ax, double ay, int& ia, int& ib, int& ja, int& jb) {
    ia = std::max(0, static_cast<int>(std::floor((cx - ax - ox) / dx)) - i0);
    ib = std::min(width, static_cast<int>(std::ceil((cx + ax - ox) / dx)) - i0 + 1);
    ja = std::max(0, static_cast<int>(std::floor((cy - ay) / dy)) - j0);
    jb = std::min(height, static_cast<int>(std::ceil((cy + ay) / dy)) - j0 + 1);
  };
  auto paint_ellipse = [&](double cx, double cy, double a, double b, double rim, std::uint8_t inner,
                           std::uint8_t rim_t) {
    if (a <= 0 || b <= 0) return;
    int ia, ib, ja, jb;
    box(cx, cy, a + rim, b + rim, ia, ib, ja, jb);
    const double ia2 = 1 / (a * a), ib2 = 1 / (b * b), ra2 = 1 / ((a + rim) * (a + rim)),
                 rb2 = 1 / ((b + rim) * (b + rim));
    for (int j = ja; j < jb; ++j) {
      const double ddy = (j0 + j) * dy - cy;
      std::uint8_t* row = out + std::size_t(j) * width;
      for (int i = ia; i < ib; ++i) {
        if (row[i] == tBoneCortex || row[i] == tBoneInterior) continue;
        const double ddx = ox + (i0 + i) * dx - cx;
        if (ddx * ddx * ia2 + ddy * ddy * ib2 < 1) {
          row[i] = inner;
        } else if (rim > 0 && ddx * ddx * ra2 + ddy * ddy * rb2 < 1) {
          row[i] = rim_t;
        }
      }
    }
  };
  paint_ellipse(g.longus_cx, g.longus_cy, L.longus_half_width_mm, L.longus_half_height_mm, 0.0, tMuscle, tMuscle);
  if (g.thyroid)
    paint_ellipse(g.thyroid_cx, g.thyroid_cy, g.thyroid_a, g.thyroid_b, o_.thyroid.capsule_mm, tThyroid, tFascia);
  paint_ellipse(g.ijv_cx, g.ijv_cy, g.ijv_a, g.ijv_b, 0.0, tIjv, tIjv);

  // Vessels: signed distance to the union of the lumen circles.
  double x_lo = kHuge, x_hi = -kHuge, y_lo = kHuge, y_hi = -kHuge;
  for (int c = 0; c < g.circles; ++c) {
    const double ro = g.lumen[c].r + wall_mm_;
    x_lo = std::min(x_lo, g.lumen[c].cx - ro);
    x_hi = std::max(x_hi, g.lumen[c].cx + ro);
    y_lo = std::min(y_lo, g.lumen[c].cy - ro);
    y_hi = std::max(y_hi, g.lumen[c].cy + ro);
  }
  int ia, ib, ja, jb;
  box(0.5 * (x_lo + x_hi), 0.5 * (y_lo + y_hi), 0.5 * (x_hi - x_lo), 0.5 * (y_hi - y_lo), ia, ib, ja, jb);
  const double im = p_.intima_media_mm;
  for (int j = ja; j < jb; ++j) {
    const double y = (j0 + j) * dy;
    std::uint8_t* row = out + std::size_t(j) * width;
    for (int i = ia; i < ib; ++i) {
      const double x = ox + (i0 + i) * dx;
      double sd = kHuge;
      for (int c = 0; c < g.circles; ++c) {
        const double ex = x - g.lumen[c].cx, ey = y - g.lumen[c].cy;
        sd = std::min(sd, std::sqrt(ex * ex + ey * ey) - g.lumen[c].r);
      }
      if (sd < 0) {
        row[i] = tLumen;
      } else if (sd < im) {
        row[i] = tIntimaMedia;
      } else if (sd < wall_mm_) {
        row[i] = tAdventitia;
      }
    }
  }
}

}  // namespace detail

volume::Geometry subject_geometry(const PhantomOptions& o, const SubjectParameters& p) {
  volume::Geometry g;
  const double h = o.grid.spacing_mm;
  const int nx = static_cast<int>(std::floor(2 * o.grid.half_width_mm / h)) + 1;
  const int ny = static_cast<int>(std::floor(o.grid.depth_mm / h)) + 1;
  const int nz = static_cast<int>(std::floor((p.flow_divider_z_mm + o.grid.above_fd_mm) / h)) + 1;
  g.size = {nx, ny, nz};
  g.spacing_mm = Eigen::Vector3d(h, h, h);
  // Centred on the CCA axis laterally; y starts on the skin, z at the clavicle.
  g.origin_mm = Eigen::Vector3d(p.cca_lateral_mm - (nx - 1) * h / 2, 0.0, 0.0);
  return g;
}

SubjectParameters sample_parameters(const PhantomOptions& o, std::uint64_t seed, std::size_t index) {
  const Rng root(seed, {index});
  const double k = o.clip_sigma;
  SubjectParameters p;
  {
    Rng r = root.child(detail::kStreamVessels);
    const VesselOptions& v = o.vessels;
    p.flow_divider_z_mm = draw(r, v.flow_divider_z_mm, k);
    p.cca_diameter_mm = draw(r, v.cca_diameter_mm, k);
    p.cca_depth_mm = draw(r, v.cca_depth_mm);
    p.cca_rise_mm_per_mm = draw(r, v.cca_rise_mm_per_mm);
    p.cca_lateral_mm = v.cca_lateral_mm;
    p.drift_amplitude_mm = draw(r, v.drift_amplitude_mm);
    p.drift_wavelength_mm = draw(r, v.drift_wavelength_mm);
    p.drift_phase_rad = r.uniform(0, 2 * kPi);
    p.bulb_max_ratio = draw(r, v.bulb_max_ratio);
    p.bulb_length_mm = draw(r, v.bulb_length_mm, k);
    p.bulb_start_below_fd_mm = draw(r, v.bulb_start_below_fd_mm);
    p.ica_diameter_ratio = draw(r, v.ica_diameter_ratio, k);
    p.eca_diameter_ratio = draw(r, v.eca_diameter_ratio, k);
    p.bifurcation_angle_deg = draw(r, v.bifurcation_angle_deg, k);
    p.ica_angle_deg = draw(r, v.ica_angle_deg, k);
    p.eca_angle_deg = std::max(p.bifurcation_angle_deg - p.ica_angle_deg, v.eca_min_angle_deg);
    p.variant_azimuth = r.bernoulli(v.variant_probability);
    const double az_default = draw(r, v.ica_azimuth_deg), az_variant = draw(r, v.variant_ica_azimuth_deg);
    p.ica_azimuth_deg = p.variant_azimuth ? az_variant : az_default;
    p.intima_media_mm = draw(r, v.intima_media_mm);
    p.adventitia_mm = draw(r, v.adventitia_mm);
  }
  {
    Rng r = root.child(detail::kStreamLayers);
    const LayerOptions& l = o.layers;
    p.skin_mm = draw(r, l.skin_mm);
    p.fat_mm = draw(r, l.fat_mm);
    p.fat_phase_x_rad = r.uniform(0, 2 * kPi);
    p.fat_phase_z_rad = r.uniform(0, 2 * kPi);
    p.scm_mm = draw(r, l.scm_mm);
    p.strap_mm = draw(r, l.strap_mm);
    p.fascia_mm = draw(r, l.fascia_mm);
    // Uniform integer in [min, max].
    p.septa_count = static_cast<int>(std::min(std::floor(draw(r, Uniform{l.septa_count.min, l.septa_count.max + 1})),
                                              std::floor(l.septa_count.max)));
    p.vertebra_below_cca_mm = draw(r, l.vertebra_below_cca_mm);
    p.vertebra_period_mm = draw(r, l.vertebra_period_mm);
    p.vertebra_phase_mm = r.uniform(0, p.vertebra_period_mm);
  }
  with_context("subject " + subject_id(index), [&] { detail::solve_branch_point(o, p); });
  const double r_outer = p.cca_diameter_mm / 2 + p.intima_media_mm + p.adventitia_mm;
  {
    Rng r = root.child(detail::kStreamJugular);
    const JugularOptions& j = o.jugular;
    p.ijv_width_mm = draw(r, j.width_mm, k);
    p.ijv_aspect = draw(r, j.aspect);
    p.ijv_azimuth_deg = draw(r, j.azimuth_deg);
    p.ijv_gap_mm = draw(r, j.gap_mm);
    // Anterolateral at the sampled azimuth and gap; where the vein would reach into the fat (the CCA
    // is shallowest at z_fd), turn it laterally, then flatten it (a compressed IJV).
    const double a = p.ijv_width_mm / 2;
    double b = a * p.ijv_aspect;
    const double min_top = fat_floor_mm(o, p) + j.min_depth_below_fat_mm;
    double az = p.ijv_azimuth_deg, cx = 0, cy = 0;
    auto place = [&] {
      const double ux = std::cos(deg2rad(az)), uy = std::sin(deg2rad(az));
      const double rho = 1 / std::sqrt((ux / a) * (ux / a) + (uy / b) * (uy / b));
      cx = (r_outer + p.ijv_gap_mm + rho) * ux;
      cy = (r_outer + p.ijv_gap_mm + rho) * uy;
    };
    place();
    while (p.cca_depth_mm + cy - b < min_top && az != 0.0) {
      az = az < 0 ? std::min(az + 1.0, 0.0) : std::max(az - 1.0, 0.0);
      place();
    }
    if (p.cca_depth_mm + cy - b < min_top) {
      b = std::max(0.2 * a, p.cca_depth_mm + cy - min_top);
      place();
    }
    // Keep the vein clear of the bulb, the ICA and the ECA up to the top of the volume: first move
    // it outward along its azimuth (the bulb dilates into a small gap), then, where a branch crosses
    // its place (a variant ECA runs anterolaterally), turn it lateral/posterior.
    auto collides = [&] {
      const double wall = p.intima_media_mm + p.adventitia_mm, r0 = p.cca_diameter_mm / 2;
      const double z_bulb = p.flow_divider_z_mm - p.bulb_start_below_fd_mm;
      const double s_top = p.flow_divider_z_mm + o.grid.above_fd_mm - p.branch_point_z_mm;
      const double ux = std::cos(deg2rad(p.ica_azimuth_deg)), uy = std::sin(deg2rad(p.ica_azimuth_deg));
      const double tan_i = std::tan(deg2rad(p.ica_angle_deg)), tan_e = std::tan(deg2rad(p.eca_angle_deg));
      const double ea = a + j.clearance_mm, eb = b + j.clearance_mm;
      const int samples = 24;
      for (int q = 0; q <= samples; ++q) {
        // Below the branch point: the dilating CCA; above: the two branches.
        const double z = q < samples / 4 ? z_bulb + (p.branch_point_z_mm - z_bulb) * q / (samples / 4)
                                         : p.branch_point_z_mm + s_top * (q - samples / 4) / (samples - samples / 4);
        const double s = std::max(0.0, z - p.branch_point_z_mm);
        const double bulb = bulb_factor_of(p, o.vessels.bulb_peak_fraction, z);
        const Radii r =
            branch_radii(r0, r0 * p.ica_diameter_ratio, r0 * p.eca_diameter_ratio, bulb, s, o.vessels.branch_blend_mm);
        const double oi = branch_offset(s, tan_i, o.vessels.branch_curve_mm);
        const double oe = branch_offset(s, tan_e, o.vessels.branch_curve_mm);
        const Circle branches[2] = {{ux * oi, uy * oi, r.ica + wall}, {-ux * oe, -uy * oe, r.eca + wall}};
        for (const Circle& c : branches)
          for (int t = 0; t < 16; ++t) {
            const double px = c.cx + c.r * std::cos(t * kPi / 8) - cx, py = c.cy + c.r * std::sin(t * kPi / 8) - cy;
            if ((px / ea) * (px / ea) + (py / eb) * (py / eb) < 1) return true;
          }
      }
      return false;
    };
    // Moving outward along an anterior azimuth lifts the vein: it may not rise above where the
    // fat rule put it.
    const double top_floor = std::min(min_top, p.cca_depth_mm + cy - b);
    auto fits = [&] { return p.cca_depth_mm + cy - b >= top_floor - 1e-9 && !collides(); };
    const double gap = p.ijv_gap_mm;
    const double az_limit = std::max(az, j.max_turn_azimuth_deg);
    bool clear = fits();
    while (!clear) {
      for (double extra = 0.25; extra <= j.max_push_mm + 1e-9 && !clear; extra += 0.25) {
        p.ijv_gap_mm = gap + extra;
        place();
        clear = fits();
      }
      if (clear || az >= az_limit) break;
      p.ijv_gap_mm = gap;
      az = std::min(az + 1.0, az_limit);
      place();
      clear = fits();
    }
    p.ijv_gap_mm = gap;  // the sampled gap; the centre below is where the vein was placed
    p.ijv_centre_dx_mm = cx;
    p.ijv_centre_dy_mm = cy;
    p.ijv_height_mm = 2 * b;
  }
  {
    Rng r = root.child(detail::kStreamThyroid);
    const ThyroidOptions& t = o.thyroid;
    p.thyroid_length_mm = draw(r, t.length_mm, k);
    p.thyroid_width_mm = draw(r, t.width_mm, k);
    p.thyroid_depth_mm = draw(r, t.depth_mm, k);
    p.thyroid_overlap_mm = draw(r, t.overlap_mm);
    p.thyroid_top_below_fd_mm = draw(r, t.top_below_fd_mm);
    p.thyroid_centre_z_mm = p.flow_divider_z_mm - p.thyroid_top_below_fd_mm - p.thyroid_length_mm / 2;
    // Medial to the CCA, its lateral edge overlapping the CCA's medial wall by overlap_mm.
    p.thyroid_centre_x_mm = p.cca_lateral_mm - r_outer + p.thyroid_overlap_mm - p.thyroid_width_mm / 2;
    const double axis_y =
        p.cca_depth_mm + p.cca_rise_mm_per_mm * std::max(0.0, p.flow_divider_z_mm - p.thyroid_centre_z_mm);
    // Below the strap muscles.
    const double min_y = fat_floor_mm(o, p) + p.strap_mm + t.capsule_mm + p.thyroid_depth_mm / 2;
    p.thyroid_centre_y_mm = std::max(axis_y + t.centre_depth_offset_mm, min_y);
  }
  {
    Rng r = root.child(detail::kStreamEcho);
    const EchoOptions& e = o.echo;
    p.echo_lumen = draw(r, e.lumen);
    p.echo_vein = draw(r, e.vein);
    p.echo_fat = draw(r, e.fat);
    p.echo_muscle = draw(r, e.muscle);
    p.echo_septum = draw(r, e.septum);
    p.echo_thyroid = draw(r, e.thyroid);
    p.echo_skin = draw(r, e.skin);
    p.echo_fascia = draw(r, e.fascia);
    p.echo_adventitia = draw(r, e.adventitia);
    p.echo_intima_media = draw(r, e.intima_media);
    p.echo_background = draw(r, e.background);
    p.echo_bone = draw(r, e.bone);
    p.echo_bone_interior = draw(r, e.bone_interior);
  }
  {
    Rng r = root.child(detail::kStreamAcoustics);
    p.attenuation_db_cm_mhz = draw(r, o.acoustics.attenuation_db_cm_mhz);
    p.dynamic_range_db = draw(r, o.acoustics.dynamic_range_db);
  }
  return p;
}

}  // namespace ragruss::phantom
