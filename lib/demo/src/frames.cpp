#include "ragruss/demo/frames.h"

#include <cmath>

#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/parallel.h"
#include "ragruss/h5/h5.h"

namespace fs = std::filesystem;

namespace ragruss::demo {

std::vector<int> SubjectFrames::stage_counts() const {
  std::vector<int> counts(stage_names.size(), 0);
  for (const auto& f : frames)
    if (f.stage >= 1 && f.stage <= static_cast<int>(counts.size())) ++counts[f.stage - 1];
  return counts;
}

bool SubjectFrames::has_lumen_area() const {
  if (frames.empty()) return false;
  for (const auto& f : frames)
    if (f.lumen_area_mm2 < 0) return false;
  return true;
}

bool SubjectFrames::has_lumen_shape() const {
  if (frames.empty()) return false;
  for (const auto& f : frames)
    if (f.lumen_components < 0) return false;
  return true;
}

void SubjectFrames::check_consistent() const {
  RAGRUSS_ASSERT(images.empty() || images.size() == frames.size() * frame_bytes());
  int next = 0;
  for (const auto& s : scans) {
    RAGRUSS_ASSERT(s.first_frame == next && s.frame_count > 0);
    next += s.frame_count;
  }
  RAGRUSS_ASSERT(next == static_cast<int>(frames.size()));
}

namespace {

template <class T, class F>
std::vector<T> column(const std::vector<FrameRecord>& frames, F&& get) {
  std::vector<T> out;
  out.reserve(frames.size());
  for (const auto& f : frames) out.push_back(static_cast<T>(get(f)));
  return out;
}

h5::DatasetOptions table_options(std::size_t rows, std::uint64_t row_elems = 1) {
  h5::DatasetOptions o;
  o.chunk = {std::max<std::uint64_t>(1, std::min<std::uint64_t>(rows, 4096))};
  if (row_elems > 1) o.chunk.push_back(row_elems);
  o.deflate_level = 4;
  return o;
}

}  // namespace

void write_subject_frames(const fs::path& path, const SubjectFrames& sf, const FramesWriteOptions& options) {
  sf.check_consistent();
  RAGRUSS_CHECK(options.deflate_level >= 1 && options.deflate_level <= 9,
                "deflate_level " << options.deflate_level << " is out of range [1, 9]");
  RAGRUSS_CHECK(!sf.images.empty(), path.string() << ": frames without images cannot be written");
  const std::size_t n = sf.frames.size();
  const std::size_t frame_bytes = sf.frame_bytes();
  // Compress frames on worker threads, write them in order: same file for any thread count.
  std::vector<std::vector<std::uint8_t>> chunks(n);
  parallel_for(n, options.threads, [&](std::size_t i, int) {
    chunks[i] = h5::deflate_chunk(sf.images.data() + i * frame_bytes, frame_bytes, options.deflate_level);
  });
  write_atomically(path, [&](const fs::path& tmp) {
    h5::File f = h5::File::create(tmp);
    f.set_attribute("/", "format", std::string(kFramesFormat));
    f.set_attribute("/", "format_version", std::int64_t{kFramesFormatVersion});
    f.set_attribute("/", "subject", sf.subject);
    f.set_attribute("/", "stage_names", sf.stage_names);
    f.set_attribute("/", "api_names", sf.api_names);
    std::vector<std::string> phases;
    for (int p = 0; p < kMotionPhaseCount; ++p) phases.push_back(phase_name(static_cast<MotionPhase>(p)));
    f.set_attribute("/", "phase_names", phases);

    h5::DatasetOptions img;
    img.chunk = {1, static_cast<std::uint64_t>(sf.rows), static_cast<std::uint64_t>(sf.columns)};
    img.deflate_level = options.deflate_level;
    h5::Dataset images = f.create_dataset(
        "images", h5::DType::u8, {n, static_cast<std::uint64_t>(sf.rows), static_cast<std::uint64_t>(sf.columns)}, img);
    if (images.one_row_chunks()) {
      for (std::size_t i = 0; i < n; ++i) images.write_chunk_raw(i, chunks[i]);
    } else if (n > 0) {
      images.write_rows(0, n, sf.images.data());
    }
    const auto& fr = sf.frames;
    f.write("scan", {n}, column<std::int32_t>(fr, [](const FrameRecord& r) { return r.scan; }), table_options(n));
    f.write("step", {n}, column<std::int32_t>(fr, [](const FrameRecord& r) { return r.step; }), table_options(n));
    f.write("stage", {n}, column<std::int32_t>(fr, [](const FrameRecord& r) { return r.stage; }), table_options(n));
    f.write("next_api", {n}, column<std::int32_t>(fr, [](const FrameRecord& r) { return r.next_api; }),
            table_options(n));
    f.write("phase", {n}, column<std::int32_t>(fr, [](const FrameRecord& r) { return static_cast<int>(r.phase); }),
            table_options(n));
    f.write("rotation_deg", {n}, column<double>(fr, [](const FrameRecord& r) { return r.rotation_deg; }),
            table_options(n));
    f.write("coverage", {n}, column<float>(fr, [](const FrameRecord& r) { return r.coverage; }), table_options(n));
    if (sf.has_lumen_shape()) {
      f.write("lumen_components", {n},
              column<std::int32_t>(fr, [](const FrameRecord& r) { return r.lumen_components; }), table_options(n));
      f.write("lumen_elongation", {n}, column<float>(fr, [](const FrameRecord& r) { return r.lumen_elongation; }),
              table_options(n));
      f.write("lumen_gap_mm", {n}, column<float>(fr, [](const FrameRecord& r) { return r.lumen_gap_mm; }),
              table_options(n));
    }
    if (sf.has_lumen_area())
      f.write("lumen_area_mm2", {n}, column<float>(fr, [](const FrameRecord& r) { return r.lumen_area_mm2; }),
              table_options(n));
    std::vector<double> pose, pos;
    for (const auto& r : fr) {
      pose.insert(pose.end(), r.probe_to_world.begin(), r.probe_to_world.end());
      pos.insert(pos.end(), r.position_mm.begin(), r.position_mm.end());
    }
    f.write("pose", {n, 4, 4}, pose, [&] {
      auto o = table_options(n, 4);
      o.chunk.push_back(4);
      return o;
    }());
    f.write("position_mm", {n, 3}, pos, table_options(n, 3));

    const std::size_t ns = sf.scans.size();
    std::vector<std::int32_t> sid, target, first, count, offset;
    std::vector<std::string> kind;
    for (const auto& s : sf.scans) {
      sid.push_back(s.id);
      kind.push_back(s.kind);
      target.push_back(s.target_stage);
      first.push_back(s.first_frame);
      count.push_back(s.frame_count);
      offset.push_back(s.offset_steps);
    }
    f.create_group("scans");
    f.write("scans/id", {ns}, sid);
    f.write_strings("scans/kind", kind);
    f.write("scans/target_stage", {ns}, target);
    f.write("scans/first_frame", {ns}, first);
    f.write("scans/frame_count", {ns}, count);
    f.write("scans/offset_steps", {ns}, offset);
    f.close();
  });
}

SubjectFrames read_subject_frames(const fs::path& path, bool with_images) {
  h5::File f = h5::File::open(path);
  f.require_format(kFramesFormat, kFramesFormatVersion);
  SubjectFrames sf;
  const std::string where = path.string();
  sf.subject = f.attribute_string("/", "subject");
  sf.stage_names = f.attribute_strings("/", "stage_names");
  sf.api_names = f.attribute_strings("/", "api_names");
  h5::Dataset images = f.open_dataset("images");
  RAGRUSS_CHECK(images.shape().size() == 3 && images.dtype() == h5::DType::u8,
                where << ": images: expected (N, rows, columns) uint8");
  const std::size_t n = images.shape()[0];
  sf.rows = static_cast<int>(images.shape()[1]);
  sf.columns = static_cast<int>(images.shape()[2]);
  auto col = [&](const char* name, auto tag) {
    using T = decltype(tag);
    std::vector<std::uint64_t> shape;
    auto v = f.read<T>(name, &shape);
    RAGRUSS_CHECK(!shape.empty() && shape[0] == n, where << ": " << name << ": expected " << n << " rows");
    return v;
  };
  const auto scan = col("scan", std::int32_t{});
  const auto step = col("step", std::int32_t{});
  const auto stage = col("stage", std::int32_t{});
  const auto next_api = col("next_api", std::int32_t{});
  const auto phase = col("phase", std::int32_t{});
  const auto rot = col("rotation_deg", double{});
  const auto cov = col("coverage", float{});
  const auto pose = col("pose", double{});
  const auto pos = col("position_mm", double{});
  // The lumen shape columns are optional (files written before they existed have none).
  const bool shape = f.exists("lumen_components");
  std::vector<std::int32_t> components;
  std::vector<float> elongation, gap;
  if (shape) {
    components = col("lumen_components", std::int32_t{});
    elongation = col("lumen_elongation", float{});
    gap = col("lumen_gap_mm", float{});
  }
  // So is the lumen area (added after them).
  const bool area = f.exists("lumen_area_mm2");
  const std::vector<float> area_mm2 = area ? col("lumen_area_mm2", float{}) : std::vector<float>{};
  RAGRUSS_CHECK(pose.size() == n * 16 && pos.size() == n * 3, where << ": pose/position_mm: wrong shape");
  sf.frames.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    FrameRecord& r = sf.frames[i];
    r.scan = scan[i];
    r.step = step[i];
    r.stage = stage[i];
    RAGRUSS_CHECK(r.stage >= 1 && r.stage <= static_cast<int>(sf.stage_names.size()),
                  where << ": stage[" << i << "] = " << r.stage << " is not a stage number");
    r.next_api = next_api[i];
    RAGRUSS_CHECK(r.next_api >= 0 && r.next_api < static_cast<int>(sf.api_names.size()),
                  where << ": next_api[" << i << "] = " << r.next_api << " is not an API index");
    RAGRUSS_CHECK(phase[i] >= 0 && phase[i] < kMotionPhaseCount, where << ": phase[" << i << "] out of range");
    r.phase = static_cast<MotionPhase>(phase[i]);
    r.rotation_deg = rot[i];
    r.coverage = cov[i];
    std::copy(pose.begin() + i * 16, pose.begin() + (i + 1) * 16, r.probe_to_world.begin());
    std::copy(pos.begin() + i * 3, pos.begin() + (i + 1) * 3, r.position_mm.begin());
    if (shape) {
      RAGRUSS_CHECK(components[i] >= 0 && elongation[i] >= 0 && gap[i] >= 0,
                    where << ": lumen_components/lumen_elongation/lumen_gap_mm[" << i << "] must be >= 0");
      r.lumen_components = components[i];
      r.lumen_elongation = elongation[i];
      r.lumen_gap_mm = gap[i];
    }
    if (area) {
      RAGRUSS_CHECK(area_mm2[i] >= 0 && std::isfinite(area_mm2[i]),
                    where << ": lumen_area_mm2[" << i << "] must be a finite value >= 0");
      r.lumen_area_mm2 = area_mm2[i];
    }
  }
  const auto sid = f.read<std::int32_t>("scans/id");
  const auto kind = f.read_strings("scans/kind");
  const auto target = f.read<std::int32_t>("scans/target_stage");
  const auto first = f.read<std::int32_t>("scans/first_frame");
  const auto count = f.read<std::int32_t>("scans/frame_count");
  const auto offset = f.read<std::int32_t>("scans/offset_steps");
  const std::size_t ns = sid.size();
  RAGRUSS_CHECK(
      kind.size() == ns && target.size() == ns && first.size() == ns && count.size() == ns && offset.size() == ns,
      where << ": scans/*: tables of different lengths");
  std::size_t next = 0;
  for (std::size_t s = 0; s < ns; ++s) {
    RAGRUSS_CHECK(first[s] == static_cast<int>(next) && count[s] > 0 && next + count[s] <= n,
                  where << ": scans: scan " << s << " frame range [" << first[s] << ", +" << count[s]
                        << ") does not tile the frames");
    for (int k = 0; k < count[s]; ++k)
      RAGRUSS_CHECK(sf.frames[first[s] + k].scan == sid[s],
                    where << ": scan[" << first[s] + k << "] disagrees with scans/id");
    next += count[s];
    sf.scans.push_back({sid[s], kind[s], target[s], first[s], count[s], offset[s]});
  }
  RAGRUSS_CHECK(next == n, where << ": scans cover " << next << " of " << n << " frames");
  if (with_images) {
    sf.images.resize(n * sf.frame_bytes());
    if (n > 0) images.read_rows(0, n, sf.images.data());
  }
  return sf;
}

}  // namespace ragruss::demo
