#pragma once
// The frames of one subject's expert demonstrations and their file, <demos>/<subject>/frames.h5
// (format "ragruss.demo_frames", documented in datasets/README.md).
#include <array>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "ragruss/demo/stages.h"

namespace ragruss::demo {

inline constexpr const char* kFramesFormat = "ragruss.demo_frames";
inline constexpr int kFramesFormatVersion = 1;

struct FrameRecord {
  int scan = 0;                                // scan id within the subject, 0-based
  int step = 0;                                // step within the scan, 0-based
  std::array<double, 16> probe_to_world{};     // 4x4 pose, row-major, mm
  std::array<double, 3> position_mm{0, 0, 0};  // footprint centre, world mm
  double rotation_deg = 0.0;                   // about the probe's depth axis
  int stage = 0;                               // workflow stage, 1-based
  int next_api = 0;                            // index into api_names
  MotionPhase phase = MotionPhase::forward;
  float coverage = 1.0f;  // fraction of pixels inside the volume
  // The lumen in the frame's label slice (LumenShape, expert.h); lumen_components -1 = not recorded
  // (frames.h5 written before these columns existed).
  int lumen_components = -1;
  float lumen_elongation = 0.0f;
  float lumen_gap_mm = 0.0f;
  float lumen_area_mm2 = -1.0f;  // -1 = not recorded (frames.h5 written before the column existed)
};

struct ScanInfo {
  int id = 0;
  std::string kind;      // "complete" or "short"
  int target_stage = 0;  // short scans: the stage they concentrate on; 0 for complete scans
  int first_frame = 0;   // index of its first frame in SubjectFrames::frames
  int frame_count = 0;
  int offset_steps = 0;  // short scans: index of their first step in the full trajectory they cut
};

struct SubjectFrames {
  std::string subject;
  int rows = 224, columns = 224;
  std::vector<std::string> stage_names;  // workflow stage names, stage s at index s - 1
  std::vector<std::string> api_names;    // workflow API names, in table order
  std::vector<ScanInfo> scans;
  std::vector<FrameRecord> frames;   // scans in order, steps in order
  std::vector<std::uint8_t> images;  // (frames, rows, columns) uint8, row-major; may be empty (metadata only)

  std::size_t frame_bytes() const { return static_cast<std::size_t>(rows) * columns; }
  // Frames per stage, index s - 1.
  std::vector<int> stage_counts() const;
  // Every frame records its lumen shape (lumen_components >= 0).
  bool has_lumen_shape() const;
  bool has_lumen_area() const;  // every frame's lumen_area_mm2 recorded
  // Throws InternalError when the tables disagree (scan ranges, image size).
  void check_consistent() const;
};

struct FramesWriteOptions {
  int deflate_level = 1;  // zlib level of the image chunks, [1, 9]
  int threads = 1;        // threads compressing image chunks (the file is the same for any count)
};

// Writes atomically (temporary + rename). Byte-identical for identical frames.
void write_subject_frames(const std::filesystem::path& path, const SubjectFrames& frames,
                          const FramesWriteOptions& options = {});
// Reads and validates a frames.h5; `with_images` false skips the images.
SubjectFrames read_subject_frames(const std::filesystem::path& path, bool with_images = true);

}  // namespace ragruss::demo
