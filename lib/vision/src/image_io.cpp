// Image files through OpenCV (kept out of the headers).
#include <ATen/ATen.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "ragruss/core/error.h"
#include "ragruss/vision/preprocess.h"

namespace ragruss::vision {

at::Tensor read_image_u8(const std::filesystem::path& path) {
  RAGRUSS_CHECK_FOUND(std::filesystem::is_regular_file(path), path.string() << ": image file not found");
  cv::Mat m;
  try {
    m = cv::imread(path.string(), cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    RAGRUSS_FAIL(path.string() << ": cannot decode image: " << e.what());
  }
  RAGRUSS_CHECK(!m.empty(), path.string() << ": cannot decode image (not a PNG/JPEG/... file, or corrupt)");
  RAGRUSS_CHECK(m.depth() == CV_8U, path.string()
                                        << ": only 8-bit images are supported (got OpenCV depth " << m.depth() << ")");
  const int channels = m.channels();
  RAGRUSS_CHECK(channels == 1 || channels == 3 || channels == 4, path.string()
                                                                     << ": unsupported channel count " << channels);
  const int h = m.rows, w = m.cols;
  at::Tensor out = channels == 1 ? at::empty({h, w}, at::kByte) : at::empty({h, w, 3}, at::kByte);
  std::uint8_t* o = out.data_ptr<std::uint8_t>();
  for (int y = 0; y < h; ++y) {
    const std::uint8_t* row = m.ptr<std::uint8_t>(y);
    for (int x = 0; x < w; ++x) {
      if (channels == 1) {
        o[static_cast<std::size_t>(y) * w + x] = row[x];
      } else {
        // OpenCV decodes BGR(A); the encoder expects RGB (alpha dropped).
        std::uint8_t* dst = o + (static_cast<std::size_t>(y) * w + x) * 3;
        const std::uint8_t* src = row + static_cast<std::size_t>(x) * channels;
        dst[0] = src[2];
        dst[1] = src[1];
        dst[2] = src[0];
      }
    }
  }
  return out;
}

}  // namespace ragruss::vision
