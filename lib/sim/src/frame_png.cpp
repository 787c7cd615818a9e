#include "ragruss/sim/frame_png.h"

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <vector>

#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"

namespace ragruss::sim {

std::string encode_frame_png(const std::uint8_t* pixels, int rows, int columns) {
  RAGRUSS_CHECK(rows > 0 && columns > 0, "PNG frame: " << rows << " x " << columns << " pixels");
  // OpenCV does not read through a const pointer; the Mat only wraps the buffer.
  const cv::Mat frame(rows, columns, CV_8UC1, const_cast<std::uint8_t*>(pixels));
  std::vector<std::uint8_t> png;
  RAGRUSS_CHECK(cv::imencode(".png", frame, png), "PNG encoding failed");
  return std::string(reinterpret_cast<const char*>(png.data()), png.size());
}

void write_frame_png(const std::filesystem::path& path, const std::uint8_t* pixels, int rows, int columns) {
  ensure_output_dir(folder_of(path));
  write_file_atomic(path, encode_frame_png(pixels, rows, columns));
}

}  // namespace ragruss::sim
