// The slicer: probe plane -> frame by trilinear sampling of a uint8 volume.
//
// Speed matters (every training frame and every closed-loop step), so the continuous index of pixel
// (r, c) is written as index = plane_origin + r * dv + c * du and evaluated per row:
//  - the in-volume column interval of a row is solved analytically per axis and then made exact
//    against the very float expression the inner loops use, so inner loops carry no bounds checks
//    (an index is inside when 0 <= index <= size - 1 on every axis, as Geometry::contains_index);
//  - rows along one index axis (every probe_pose in the phantom frame: depth = world y = index j, at
//    any rotation about the depth axis) make the frame separable: the column positions in the other
//    two axes are computed once per frame; each voxel line j is sampled once into Q_j (for the
//    transverse view from one contiguous, vectorised blend of two voxel rows); each image row is
//    then a contiguous, vectorised blend of two Q lines written straight to the frame. Voxel lines
//    walked with a stride or diagonally are software-prefetched a few lines ahead;
//  - general planes (tilted probes): a vectorisable pass computes voxel offsets and fractions for
//    the row, then a scalar pass gathers the 8 corners.
// The vectorised loops are plain C++ that GCC vectorises at -O3 (Release) with baseline SSE2
// (checked with -fopt-info-vec); the gathers are scalar.
#include "ragruss/sim/slicer.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <vector>

#include "ragruss/core/error.h"
#include "ragruss/core/parallel.h"

namespace ragruss::sim {

namespace {

using volume::Geometry;

// A volume as the kernels see it.
struct Grid {
  const std::uint8_t* data = nullptr;
  int size[3] = {0, 0, 0};
  std::int32_t stride[3] = {0, 0, 0};  // voxel offset of +1 along each index axis
  std::int32_t step[3] = {0, 0, 0};    // offset of the upper interpolation corner: stride, 0 on 1-voxel axes
  int max_corner[3] = {0, 0, 0};       // largest lower corner index, max(size - 2, 0)
  float upper[3] = {0, 0, 0};          // size - 1: the sampled region is [0, size - 1]
};

Grid make_grid(const volume::VolumeU8& v) {
  const Geometry& g = v.geometry;
  // world -> index uses direction^T, which needs an orthonormal direction.
  with_context("slicer: volume geometry", [&] { g.validate(); });
  RAGRUSS_CHECK(v.voxels.size() == g.voxel_count(),
                "slicer: volume holds " << v.voxels.size() << " voxels, its geometry needs " << g.voxel_count());
  RAGRUSS_CHECK(g.voxel_count() < std::size_t(std::numeric_limits<std::int32_t>::max()),
                "slicer: volumes above 2^31 voxels are not supported (" << g.voxel_count() << ")");
  Grid grid;
  grid.data = v.voxels.data();
  const std::int32_t strides[3] = {1, g.size[0], g.size[0] * g.size[1]};
  for (int a = 0; a < 3; ++a) {
    grid.size[a] = g.size[a];
    grid.stride[a] = strides[a];
    grid.step[a] = g.size[a] > 1 ? strides[a] : 0;
    grid.max_corner[a] = std::max(g.size[a] - 2, 0);
    grid.upper[a] = static_cast<float>(g.size[a] - 1);
  }
  return grid;
}

// Continuous index of pixel (r, c) on one elevation plane: origin + r * dv + c * du.
struct Plane {
  Eigen::Vector3d origin, du, dv;
};

struct Frame {
  std::vector<Plane> planes;
  // The index axis the rows run along when the columns stay in the other two (-1: general plane),
  // and the axis the columns run along when that is a single one too (-1: oblique columns).
  int row_axis = -1, column_axis = -1;
};

// The index axis `d` runs along, or -1 when it has more than one non-negligible component.
// `tolerance` is small enough that ignoring the other components moves no pixel by more than
// 1e-6 voxel across the whole frame.
int single_axis(const Eigen::Vector3d& d, double tolerance) {
  int axis = -1;
  for (int a = 0; a < 3; ++a) {
    if (std::abs(d[a]) > tolerance) {
      if (axis >= 0) return -1;
      axis = a;
    }
  }
  return axis;
}

Frame make_frame(const Geometry& g, const ProbeOptions& o, const Eigen::Isometry3d& probe_to_world) {
  RAGRUSS_CHECK(probe_to_world.matrix().allFinite(), "slicer: the probe pose holds non-finite numbers");
  // world -> continuous index: diag(1 / spacing) * direction^T * (p - origin).
  const Eigen::Matrix3d world_to_index = g.spacing_mm.cwiseInverse().asDiagonal() * g.direction.transpose();
  const Eigen::Matrix3d probe_to_index = world_to_index * probe_to_world.linear();
  const double pixel_x_mm = o.footprint_width_mm / o.columns;
  const double pixel_y_mm = o.depth_mm / o.rows;
  const Eigen::Vector3d du = probe_to_index.col(0) * pixel_x_mm;
  const Eigen::Vector3d dv = probe_to_index.col(1) * pixel_y_mm;
  const Eigen::Vector3d dw = probe_to_index.col(2);
  // Centre of pixel (0, 0) on the central plane (probe.h: x = (c + 0.5) w / cols - w / 2, y = (r + 0.5) d / rows).
  const Eigen::Vector3d first_pixel_probe(0.5 * pixel_x_mm - 0.5 * o.footprint_width_mm, 0.5 * pixel_y_mm, 0.0);
  const Eigen::Vector3d origin = world_to_index * (probe_to_world * first_pixel_probe - g.origin_mm);

  Frame f;
  for (double offset_mm : elevation_offsets_mm(o)) f.planes.push_back(Plane{origin + offset_mm * dw, du, dv});

  const double tolerance = 1e-6 / std::max(o.columns, o.rows);
  const int b = single_axis(dv, tolerance);
  if (b >= 0 && std::abs(du[b]) <= tolerance) {
    f.row_axis = b;
    const int a = single_axis(du, tolerance);
    if (a >= 0 && a != b) f.column_axis = a;
  }
  return f;
}

// Row base and per-column step as the inner loops use them (float).
struct Row {
  float base[3];
  float step[3];
};

Row make_row(const Plane& p, int r) {
  const Eigen::Vector3d b = p.origin + double(r) * p.dv;
  return Row{{float(b[0]), float(b[1]), float(b[2])}, {float(p.du[0]), float(p.du[1]), float(p.du[2])}};
}

// Exactly the expression of the inner loops: index of column c along axis a.
inline float index_at(const Row& row, int a, int c) { return row.base[a] + float(c) * row.step[a]; }

inline bool inside(const Row& row, const Grid& g, int c) {
  for (int a = 0; a < 3; ++a) {
    const float x = index_at(row, a, c);
    if (!(x >= 0.0f && x <= g.upper[a])) return false;
  }
  return true;
}

// Columns [lo, hi) of the row whose sample lies in the volume. Each axis' index is monotone in c
// (float rounding is monotone), so the inside set is one interval: estimate it in double, then move
// the ends onto the exact float boundary.
void row_interval(const Row& row, const Grid& g, int columns, int& lo, int& hi) {
  double lo_d = 0.0, hi_d = columns - 1.0;
  for (int a = 0; a < 3; ++a) {
    const double b = row.base[a], d = row.step[a], top = g.upper[a];
    if (d == 0.0) {
      if (!(b >= 0.0 && b <= top)) {
        lo = hi = 0;
        return;
      }
      continue;
    }
    double t0 = (0.0 - b) / d, t1 = (top - b) / d;
    if (d < 0) std::swap(t0, t1);
    lo_d = std::max(lo_d, std::ceil(t0));
    hi_d = std::min(hi_d, std::floor(t1));
  }
  int l = static_cast<int>(std::clamp(lo_d, -1.0, double(columns)));
  int h = static_cast<int>(std::clamp(hi_d, -1.0, double(columns)));
  if (l > h) {
    // The estimate may miss an interval of one or two columns by rounding: probe around it.
    int found = -1;
    for (int c : {l - 1, l, h, h + 1})
      if (c >= 0 && c < columns && inside(row, g, c)) found = c;
    if (found < 0) {
      lo = hi = 0;
      return;
    }
    l = h = found;
  }
  l = std::clamp(l, 0, columns - 1);
  h = std::clamp(h, 0, columns - 1);
  while (l <= h && !inside(row, g, l)) ++l;
  while (l <= h && !inside(row, g, h)) --h;
  if (l > h) {
    lo = hi = 0;
    return;
  }
  while (l > 0 && inside(row, g, l - 1)) --l;
  while (h + 1 < columns && inside(row, g, h + 1)) ++h;
  lo = l;
  hi = h + 1;
}

// Per-row scratch, sized once per call (calls may run concurrently, so nothing is shared).
struct Scratch {
  std::vector<float> acc, fx, fy, fz;
  std::vector<std::int32_t> offset;
  explicit Scratch(int columns) : acc(columns), fx(columns), fy(columns), fz(columns), offset(columns) {}
};

// General plane: acc[c] += trilinear sample for c in [lo, hi). `ahead` is the voxel offset of the
// same pixels a few rows further down (prefetched: a tilted plane walks the volume diagonally).
void trilinear_row(const Grid& g, const Row& row, int lo, int hi, std::ptrdiff_t ahead, Scratch& s) {
  const float bx = row.base[0], by = row.base[1], bz = row.base[2];
  const float dx = row.step[0], dy = row.step[1], dz = row.step[2];
  const int mx = g.max_corner[0], my = g.max_corner[1], mz = g.max_corner[2];
  const std::int32_t sy = g.stride[1], sz = g.stride[2];
  float* __restrict fx = s.fx.data();
  float* __restrict fy = s.fy.data();
  float* __restrict fz = s.fz.data();
  std::int32_t* __restrict off = s.offset.data();
  // Pass 1 (vectorisable): corner offsets and fractions. Indices are >= 0 up to rounding, so
  // truncation is floor; the clamp keeps the upper corner inside on the last voxel (fraction 1).
  for (int c = lo; c < hi; ++c) {
    const float cf = float(c);
    const float x = bx + cf * dx, y = by + cf * dy, z = bz + cf * dz;
    const std::int32_t ix = std::min(static_cast<std::int32_t>(x), mx);
    const std::int32_t iy = std::min(static_cast<std::int32_t>(y), my);
    const std::int32_t iz = std::min(static_cast<std::int32_t>(z), mz);
    fx[c] = x - float(ix);
    fy[c] = y - float(iy);
    fz[c] = z - float(iz);
    off[c] = ix + iy * sy + iz * sz;
  }
  // Pass 2: gather the 8 corners and interpolate along x, then y, then z.
  const std::uint8_t* data = g.data;
  const std::int32_t ox = g.step[0], oy = g.step[1], oz = g.step[2];
  if (ahead != 0) {
    // Addresses only: prefetching never faults, even past the volume's ends.
    const std::uintptr_t first = reinterpret_cast<std::uintptr_t>(data) + ahead;
    for (int c = lo; c < hi; ++c) {
      const std::uintptr_t p = first + off[c];
      __builtin_prefetch(reinterpret_cast<const void*>(p));
      __builtin_prefetch(reinterpret_cast<const void*>(p + oy));
      __builtin_prefetch(reinterpret_cast<const void*>(p + oz));
      __builtin_prefetch(reinterpret_cast<const void*>(p + oy + oz));
    }
  }
  float* __restrict acc = s.acc.data();
  for (int c = lo; c < hi; ++c) {
    const std::uint8_t* p = data + off[c];
    const float v000 = p[0], v100 = p[ox], v010 = p[oy], v110 = p[ox + oy];
    const float v001 = p[oz], v101 = p[ox + oz], v011 = p[oy + oz], v111 = p[ox + oy + oz];
    const float wx = fx[c], wy = fy[c], wz = fz[c];
    const float v00 = v000 + wx * (v100 - v000);
    const float v10 = v010 + wx * (v110 - v010);
    const float v01 = v001 + wx * (v101 - v001);
    const float v11 = v011 + wx * (v111 - v011);
    const float v0 = v00 + wy * (v10 - v00);
    const float v1 = v01 + wy * (v11 - v01);
    acc[c] += v0 + wz * (v1 - v0);
  }
}

// Frames whose rows run along one index axis b (every probe_pose in the phantom frame: probe depth =
// world y = index j). Then the column positions (the other two axes) are the same for every row and
// the frame is separable: per voxel line j along b, Q_j[c] = bilinear sample in the two column axes
// at b = j; row r is Q_j0 + f * (Q_j0+1 - Q_j0), a contiguous, vectorised blend. There are fewer
// voxel lines than rows (0.3 mm voxels, 0.18 mm pixels), and each line is computed once per frame.
struct ColumnPlan {
  int lo = 0, hi = 0;        // in-volume columns [lo, hi)
  bool on_one_axis = false;  // columns advance along one index axis (transverse / longitudinal)
  // on_one_axis: Q_j[c] = lerp(line[entry[c]], line[entry[c] + 1], weight[c]) where line[t] is the
  // voxel line along the column axis from `line_first`, blended over the constant axis.
  int column_axis = -1, fixed_axis = -1;
  int line_first = 0, line_length = 0;
  std::int32_t fixed_offset = 0;  // offset of the fixed axis' lower corner
  float fixed_weight = 0.0f;
  std::vector<std::int32_t> entry;
  std::vector<float> weight;
  std::vector<float> line;  // scratch: line_length entries
  // Otherwise: per column, offset of the lower corner in the two column axes and both fractions.
  int axis1 = -1, axis2 = -1;  // axis1 has stride 1 when the row axis is not the contiguous one
  std::vector<std::int32_t> offset;
  std::vector<float> w1, w2;
  std::vector<std::uint32_t> packed;  // scratch: the 4 corners of each column, one byte each
  // Two cached lines Q_j (columns floats each), keyed by j.
  int key[2] = {-1, -1};
  // Lines are computed in row order; the voxels of line j + prefetch_lines are prefetched meanwhile
  // (strided and diagonal walks defeat the hardware prefetcher). 0: contiguous, no prefetch.
  int prefetch_lines = 0;
  std::vector<float> q[2];
};

// Plans the columns of one plane; returns false when the plane is entirely outside.
bool plan_columns(const Grid& g, const Frame& f, const Plane& p, int columns, ColumnPlan& plan) {
  const int b = f.row_axis;
  const int prefetch_distance = 2;  // lines ahead: about one line computation plus two rows of work
  plan.prefetch_lines = p.dv[b] >= 0 ? prefetch_distance : -prefetch_distance;
  Row row = make_row(p, 0);
  row.base[b] = 0.0f;  // only the column axes decide the column interval
  row.step[b] = 0.0f;
  row_interval(row, g, columns, plan.lo, plan.hi);
  if (plan.lo >= plan.hi) return false;
  plan.q[0].assign(columns, 0.0f);
  plan.q[1].assign(columns, 0.0f);
  if (f.column_axis >= 0) {
    const int a = f.column_axis, e = 3 - a - b;
    plan.on_one_axis = true;
    plan.column_axis = a;
    plan.fixed_axis = e;
    const float ze = row.base[e];  // inside: row_interval checked it
    const int ie = std::min(static_cast<int>(ze), g.max_corner[e]);
    plan.fixed_offset = ie * g.stride[e];
    plan.fixed_weight = ze - float(ie);
    plan.entry.assign(columns, 0);
    plan.weight.assign(columns, 0.0f);
    int first = std::numeric_limits<int>::max(), last = -1;
    for (int c = plan.lo; c < plan.hi; ++c) {
      const float x = index_at(row, a, c);
      const int i = std::min(static_cast<int>(x), g.max_corner[a]);
      plan.entry[c] = i;
      plan.weight[c] = x - float(i);
      first = std::min(first, i);
      last = std::max(last, i);
    }
    for (int c = plan.lo; c < plan.hi; ++c) plan.entry[c] -= first;
    if (g.stride[a] == 1) plan.prefetch_lines = 0;  // contiguous lines: the hardware prefetches them
    plan.line_first = first;
    plan.line_length = last - first + 2;
    plan.line.assign(plan.line_length, 0.0f);
    return true;
  }
  plan.axis1 = b == 0 ? 1 : 0;
  plan.axis2 = 3 - b - plan.axis1;
  const int a1 = plan.axis1, a2 = plan.axis2;
  plan.offset.assign(columns, 0);
  plan.w1.assign(columns, 0.0f);
  plan.w2.assign(columns, 0.0f);
  plan.packed.assign(columns, 0u);
  const float b1 = row.base[a1], d1 = row.step[a1], b2 = row.base[a2], d2 = row.step[a2];
  const int m1 = g.max_corner[a1], m2 = g.max_corner[a2];
  const std::int32_t s1 = g.stride[a1], s2 = g.stride[a2];
  for (int c = plan.lo; c < plan.hi; ++c) {
    const float cf = float(c);
    const float x1 = b1 + cf * d1, x2 = b2 + cf * d2;
    const std::int32_t i1 = std::min(static_cast<std::int32_t>(x1), m1);
    const std::int32_t i2 = std::min(static_cast<std::int32_t>(x2), m2);
    plan.w1[c] = x1 - float(i1);
    plan.w2[c] = x2 - float(i2);
    plan.offset[c] = i1 * s1 + i2 * s2;
  }
  return true;
}

// Q_j over the plan's columns into q (columns floats).
void compute_line(const Grid& g, ColumnPlan& plan, int j, int row_axis, float* __restrict q) {
  const std::uint8_t* base = g.data + std::int64_t(j) * g.stride[row_axis];
  const int lo = plan.lo, hi = plan.hi;
  const int ahead = j + plan.prefetch_lines;
  const bool prefetch = plan.prefetch_lines != 0 && ahead >= 0 && ahead < g.size[row_axis];
  const std::ptrdiff_t ahead_offset = std::ptrdiff_t(plan.prefetch_lines) * g.stride[row_axis];
  if (plan.on_one_axis) {
    // Blend the two voxel lines (fixed axis lower / upper corner), then interpolate per column.
    const int a = plan.column_axis;
    const float we = plan.fixed_weight;
    const std::uint8_t* __restrict p0 = base + plan.fixed_offset + std::int64_t(plan.line_first) * g.stride[a];
    const std::uint8_t* __restrict p1 = p0 + g.step[plan.fixed_axis];
    // Line entries past the last voxel (1-voxel column axis) repeat it; their weight is 0.
    const int available = std::min(plan.line_length, g.size[a] - plan.line_first);
    float* __restrict line = plan.line.data();
    if (g.stride[a] == 1) {
      for (int t = 0; t < available; ++t) line[t] = float(p0[t]) + we * (float(p1[t]) - float(p0[t]));
    } else {
      const std::int32_t sa = g.stride[a];
      if (prefetch)
        for (int t = 0; t < available; ++t) {
          __builtin_prefetch(p0 + ahead_offset + std::int64_t(t) * sa);
          __builtin_prefetch(p1 + ahead_offset + std::int64_t(t) * sa);
        }
      for (int t = 0; t < available; ++t) {
        const float v0 = p0[std::int64_t(t) * sa], v1 = p1[std::int64_t(t) * sa];
        line[t] = v0 + we * (v1 - v0);
      }
    }
    for (int t = available; t < plan.line_length; ++t) line[t] = line[available - 1];
    const std::int32_t* __restrict entry = plan.entry.data();
    const float* __restrict weight = plan.weight.data();
    for (int c = lo; c < hi; ++c) {
      const float l0 = line[entry[c]], l1 = line[entry[c] + 1];
      q[c] = l0 + weight[c] * (l1 - l0);
    }
    return;
  }
  // Gather the 4 corners of each column into one word (scalar), then interpolate (vectorised).
  const std::int32_t* __restrict offset = plan.offset.data();
  std::uint32_t* __restrict packed = plan.packed.data();
  const std::int32_t o1 = g.step[plan.axis1], o2 = g.step[plan.axis2];
  if (o1 == 1) {
    // The axis1 corners are adjacent bytes: two 16-bit loads per column.
    if (prefetch)
      for (int c = lo; c < hi; ++c) {
        __builtin_prefetch(base + ahead_offset + offset[c]);
        __builtin_prefetch(base + ahead_offset + offset[c] + o2);
      }
    for (int c = lo; c < hi; ++c) {
      const std::uint8_t* p = base + offset[c];
      std::uint16_t lower, upper;
      std::memcpy(&lower, p, 2);
      std::memcpy(&upper, p + o2, 2);
      packed[c] = std::uint32_t(lower) | (std::uint32_t(upper) << 16);
    }
  } else {
    if (prefetch)
      for (int c = lo; c < hi; ++c) {
        __builtin_prefetch(base + ahead_offset + offset[c]);
        __builtin_prefetch(base + ahead_offset + offset[c] + o2);
      }
    for (int c = lo; c < hi; ++c) {
      const std::uint8_t* p = base + offset[c];
      packed[c] = std::uint32_t(p[0]) | (std::uint32_t(p[o1]) << 8) | (std::uint32_t(p[o2]) << 16) |
                  (std::uint32_t(p[o1 + o2]) << 24);
    }
  }
  const float* __restrict w1 = plan.w1.data();
  const float* __restrict w2 = plan.w2.data();
  for (int c = lo; c < hi; ++c) {
    const std::uint32_t v = packed[c];
    const float v00 = float(v & 0xffu), v10 = float((v >> 8) & 0xffu);
    const float v01 = float((v >> 16) & 0xffu), v11 = float(v >> 24);
    const float a0 = v00 + w1[c] * (v10 - v00);
    const float a1 = v01 + w1[c] * (v11 - v01);
    q[c] = a0 + w2[c] * (a1 - a0);
  }
}

const float* cached_line(const Grid& g, ColumnPlan& plan, int j, int keep, int row_axis) {
  if (plan.key[0] == j) return plan.q[0].data();
  if (plan.key[1] == j) return plan.q[1].data();
  const int slot = plan.key[0] == keep ? 1 : 0;
  compute_line(g, plan, j, row_axis, plan.q[slot].data());
  plan.key[slot] = j;
  return plan.q[slot].data();
}

// Where rows go. emit() takes a row summed over the planes; blend() writes a single-plane row
// straight from its two voxel lines (no accumulator pass); clear() blanks a row outside the volume.
struct U8Sink {
  std::uint8_t* out;
  int columns;
  float scale;  // 1 / planes
  // Samples are convex combinations of uint8 values: in [0, 255] up to rounding; round to nearest.
  static std::uint8_t to_u8(float v) {
    return static_cast<std::uint8_t>(static_cast<std::int32_t>(std::min(v + 0.5f, 255.0f)));
  }
  void emit(int r, const float* __restrict acc) const {
    std::uint8_t* __restrict dst = out + std::size_t(r) * columns;
    for (int c = 0; c < columns; ++c) dst[c] = to_u8(acc[c] * scale);
  }
  void blend(int r, const float* __restrict q0, const float* __restrict q1, float wy, int lo, int hi) const {
    std::uint8_t* __restrict dst = out + std::size_t(r) * columns;
    std::fill(dst, dst + lo, std::uint8_t(0));
    for (int c = lo; c < hi; ++c) dst[c] = to_u8(q0[c] + wy * (q1[c] - q0[c]));
    std::fill(dst + hi, dst + columns, std::uint8_t(0));
  }
  void clear(int r) const {
    std::fill(out + std::size_t(r) * columns, out + std::size_t(r + 1) * columns, std::uint8_t(0));
  }
};

struct F32Sink {
  float* out;
  int columns;
  float scale;
  void emit(int r, const float* __restrict acc) const {
    float* __restrict dst = out + std::size_t(r) * columns;
    for (int c = 0; c < columns; ++c) dst[c] = acc[c] * scale;
  }
  void blend(int r, const float* __restrict q0, const float* __restrict q1, float wy, int lo, int hi) const {
    float* __restrict dst = out + std::size_t(r) * columns;
    std::fill(dst, dst + lo, 0.0f);
    for (int c = lo; c < hi; ++c) dst[c] = q0[c] + wy * (q1[c] - q0[c]);
    std::fill(dst + hi, dst + columns, 0.0f);
  }
  void clear(int r) const { std::fill(out + std::size_t(r) * columns, out + std::size_t(r + 1) * columns, 0.0f); }
};

// Renders every row into `sink`; returns the coverage.
template <class Sink>
double render_rows(const Grid& g, const ProbeOptions& o, const Eigen::Isometry3d& pose, const Geometry& geometry,
                   const Sink& sink) {
  const Frame f = make_frame(geometry, o, pose);
  Scratch s(o.columns);
  std::size_t inside_samples = 0;
  if (f.row_axis >= 0) {
    const int b = f.row_axis;
    std::vector<ColumnPlan> plans(f.planes.size());
    std::vector<char> active(f.planes.size(), 0);
    for (std::size_t e = 0; e < f.planes.size(); ++e) active[e] = plan_columns(g, f, f.planes[e], o.columns, plans[e]);
    // Row r of plane e: the two voxel lines around it and the weight between them; false outside.
    auto lines = [&](std::size_t e, int r, const float*& q0, const float*& q1, float& wy) {
      if (!active[e]) return false;
      const float y = make_row(f.planes[e], r).base[b];
      if (!(y >= 0.0f && y <= g.upper[b])) return false;
      const int j0 = std::min(static_cast<int>(y), g.max_corner[b]);
      const int j1 = g.size[b] > 1 ? j0 + 1 : j0;
      wy = y - float(j0);
      q0 = cached_line(g, plans[e], j0, j1, b);
      q1 = cached_line(g, plans[e], j1, j0, b);
      inside_samples += plans[e].hi - plans[e].lo;
      return true;
    };
    const float* q0 = nullptr;
    const float* q1 = nullptr;
    float wy = 0.0f;
    if (f.planes.size() == 1) {
      for (int r = 0; r < o.rows; ++r) {
        if (lines(0, r, q0, q1, wy))
          sink.blend(r, q0, q1, wy, plans[0].lo, plans[0].hi);
        else
          sink.clear(r);
      }
    } else {
      for (int r = 0; r < o.rows; ++r) {
        float* __restrict acc = s.acc.data();
        std::fill(s.acc.begin(), s.acc.end(), 0.0f);
        for (std::size_t e = 0; e < f.planes.size(); ++e) {
          if (!lines(e, r, q0, q1, wy)) continue;
          for (int c = plans[e].lo; c < plans[e].hi; ++c) acc[c] += q0[c] + wy * (q1[c] - q0[c]);
        }
        sink.emit(r, s.acc.data());
      }
    }
  } else {
    const int prefetch_rows = 2;  // about two rows of work ahead
    const Eigen::Vector3d dv = f.planes[0].dv * prefetch_rows;
    const std::ptrdiff_t ahead = std::ptrdiff_t(std::lround(dv[0])) * g.stride[0] +
                                 std::ptrdiff_t(std::lround(dv[1])) * g.stride[1] +
                                 std::ptrdiff_t(std::lround(dv[2])) * g.stride[2];
    for (int r = 0; r < o.rows; ++r) {
      std::fill(s.acc.begin(), s.acc.end(), 0.0f);
      for (const Plane& p : f.planes) {
        const Row row = make_row(p, r);
        int lo = 0, hi = 0;
        row_interval(row, g, o.columns, lo, hi);
        if (lo < hi) trilinear_row(g, row, lo, hi, ahead, s);
        inside_samples += hi - lo;
      }
      sink.emit(r, s.acc.data());
    }
  }
  const double total = double(o.rows) * o.columns * f.planes.size();
  return inside_samples / total;
}

}  // namespace

Slicer::Slicer(const volume::VolumeU8& image, const ProbeOptions& options) : image_(image), options_(options) {
  check_probe_options(options_);
  make_grid(image_);  // validates the volume once, so render() reports no volume errors
}

RenderResult Slicer::render(const Eigen::Isometry3d& probe_to_world, std::uint8_t* out) const {
  const float scale = 1.0f / float(elevation_offsets_mm(options_).size());
  RenderResult result;
  result.coverage =
      render_rows(make_grid(image_), options_, probe_to_world, image_.geometry, U8Sink{out, options_.columns, scale});
  return result;
}

RenderResult Slicer::render(const Eigen::Isometry3d& probe_to_world, float* out) const {
  const float scale = 1.0f / float(elevation_offsets_mm(options_).size());
  RenderResult result;
  result.coverage =
      render_rows(make_grid(image_), options_, probe_to_world, image_.geometry, F32Sink{out, options_.columns, scale});
  return result;
}

RenderResult Slicer::render_labels(const volume::VolumeU8& labels, const ProbeOptions& options,
                                   const Eigen::Isometry3d& probe_to_world, std::uint8_t* out) {
  check_probe_options(options);
  const Grid g = make_grid(labels);
  // Labels are not averaged over the slab: the central plane only.
  ProbeOptions central = options;
  central.elevation_thickness_mm = 0.0;
  central.elevation_planes = 1;
  const Frame f = make_frame(labels.geometry, central, probe_to_world);
  const int columns = options.columns;
  const std::int32_t sy = g.stride[1], sz = g.stride[2];
  std::vector<std::int32_t> offset(columns);
  std::size_t inside_samples = 0;
  // Nearest voxel: round half up, at the same positions and with the same inside test as render().
  if (f.row_axis >= 0) {
    // Rows along one index axis: per column the nearest voxel in the other two axes, once per frame;
    // per row one voxel line.
    const int b = f.row_axis;
    ColumnPlan plan;  // only its column interval and prefetch direction are used
    const bool active = plan_columns(g, f, f.planes[0], columns, plan);
    const Row row0 = make_row(f.planes[0], 0);
    std::int32_t* __restrict off = offset.data();
    for (int c = plan.lo; c < plan.hi; ++c) {
      std::int32_t o = 0;
      for (int a = 0; a < 3; ++a)
        if (a != b) o += std::min(static_cast<std::int32_t>(index_at(row0, a, c) + 0.5f), g.size[a] - 1) * g.stride[a];
      off[c] = o;
    }
    for (int r = 0; r < options.rows; ++r) {
      std::uint8_t* __restrict dst = out + std::size_t(r) * columns;
      const float y = make_row(f.planes[0], r).base[b];
      if (!active || !(y >= 0.0f && y <= g.upper[b])) {
        std::fill(dst, dst + columns, std::uint8_t(0));
        continue;
      }
      const int j = std::min(static_cast<int>(y + 0.5f), g.size[b] - 1);
      const std::uint8_t* line = g.data + std::int64_t(j) * g.stride[b];
      if (plan.prefetch_lines != 0 && j + plan.prefetch_lines >= 0 && j + plan.prefetch_lines < g.size[b]) {
        const std::uint8_t* ahead = line + std::ptrdiff_t(plan.prefetch_lines) * g.stride[b];
        for (int c = plan.lo; c < plan.hi; ++c) __builtin_prefetch(ahead + off[c]);
      }
      std::fill(dst, dst + plan.lo, std::uint8_t(0));
      for (int c = plan.lo; c < plan.hi; ++c) dst[c] = line[off[c]];
      std::fill(dst + plan.hi, dst + columns, std::uint8_t(0));
      inside_samples += plan.hi - plan.lo;
    }
  } else {
    for (int r = 0; r < options.rows; ++r) {
      std::uint8_t* __restrict dst = out + std::size_t(r) * columns;
      const Row row = make_row(f.planes[0], r);
      int lo = 0, hi = 0;
      row_interval(row, g, columns, lo, hi);
      inside_samples += hi - lo;
      std::fill(dst, dst + lo, std::uint8_t(0));
      std::fill(dst + hi, dst + columns, std::uint8_t(0));
      std::int32_t* __restrict off = offset.data();
      for (int c = lo; c < hi; ++c) {
        const std::int32_t ix = std::min(static_cast<std::int32_t>(index_at(row, 0, c) + 0.5f), g.size[0] - 1);
        const std::int32_t iy = std::min(static_cast<std::int32_t>(index_at(row, 1, c) + 0.5f), g.size[1] - 1);
        const std::int32_t iz = std::min(static_cast<std::int32_t>(index_at(row, 2, c) + 0.5f), g.size[2] - 1);
        off[c] = ix + iy * sy + iz * sz;
      }
      for (int c = lo; c < hi; ++c) dst[c] = g.data[off[c]];
    }
  }
  RenderResult result;
  result.coverage = double(inside_samples) / (double(options.rows) * columns);
  return result;
}

std::vector<RenderResult> Slicer::render_batch(const std::vector<Eigen::Isometry3d>& poses, std::uint8_t* out,
                                               int threads) const {
  std::vector<RenderResult> results(poses.size());
  const std::size_t frame = std::size_t(options_.rows) * options_.columns;
  parallel_for(poses.size(), threads, [&](std::size_t i, int) { results[i] = render(poses[i], out + i * frame); });
  return results;
}

}  // namespace ragruss::sim
