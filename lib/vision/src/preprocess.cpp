#include "ragruss/vision/preprocess.h"

#include <ATen/ATen.h>

#include <algorithm>
#include <cmath>

#include "ragruss/core/error.h"

namespace ragruss::vision {

namespace {

double bicubic_filter(double x) {
  // PIL's bicubic kernel, a = -0.5.
  constexpr double a = -0.5;
  if (x < 0.0) x = -x;
  if (x < 1.0) return ((a + 2.0) * x - (a + 3.0)) * x * x + 1;
  if (x < 2.0) return (((x - 5) * x + 8) * x - 4) * a;
  return 0.0;
}

double bilinear_filter(double x) {
  if (x < 0.0) x = -x;
  if (x < 1.0) return 1.0 - x;
  return 0.0;
}

// PIL keeps 8-bit coefficients in fixed point with this many fractional bits.
constexpr int kPrecisionBits = 32 - 8 - 2;

struct Coefficients {
  int ksize = 0;
  std::vector<int> bounds;      // per output: first input index, count
  std::vector<std::int32_t> k;  // per output: ksize fixed-point weights
};

// PIL's precompute_coeffs + normalize_coeffs_8bpc for the axis [0, in_size) -> out_size.
Coefficients precompute(int in_size, int out_size, int pil_filter) {
  const double support_base = pil_filter == 3 ? 2.0 : 1.0;
  const double scale = static_cast<double>(static_cast<float>(in_size) - 0.0f) / out_size;
  const double filterscale = std::max(scale, 1.0);
  const double support = support_base * filterscale;
  Coefficients c;
  c.ksize = static_cast<int>(std::ceil(support)) * 2 + 1;
  c.bounds.resize(static_cast<std::size_t>(out_size) * 2);
  c.k.assign(static_cast<std::size_t>(out_size) * c.ksize, 0);
  std::vector<double> w(c.ksize);
  for (int xx = 0; xx < out_size; ++xx) {
    const double center = (xx + 0.5) * scale;
    const double ss = 1.0 / filterscale;
    int xmin = static_cast<int>(center - support + 0.5);
    if (xmin < 0) xmin = 0;
    int xmax = static_cast<int>(center + support + 0.5);
    if (xmax > in_size) xmax = in_size;
    xmax -= xmin;
    double ww = 0.0;
    for (int x = 0; x < xmax; ++x) {
      const double t = (x + xmin - center + 0.5) * ss;
      w[x] = pil_filter == 3 ? bicubic_filter(t) : bilinear_filter(t);
      ww += w[x];
    }
    for (int x = 0; x < xmax; ++x) {
      const double v = ww != 0.0 ? w[x] / ww : w[x];
      c.k[static_cast<std::size_t>(xx) * c.ksize + x] =
          v < 0 ? static_cast<std::int32_t>(-0.5 + v * (1 << kPrecisionBits))
                : static_cast<std::int32_t>(0.5 + v * (1 << kPrecisionBits));
    }
    c.bounds[2 * xx] = xmin;
    c.bounds[2 * xx + 1] = xmax;
  }
  return c;
}

std::uint8_t clip8(std::int64_t in) {
  if (in >= (static_cast<std::int64_t>(1) << kPrecisionBits << 8)) return 255;
  if (in <= 0) return 0;
  return static_cast<std::uint8_t>(in >> kPrecisionBits);
}

}  // namespace

std::vector<std::uint8_t> resize_plane_u8(const std::uint8_t* src, int height, int width, int out_height, int out_width,
                                          int pil_filter) {
  RAGRUSS_CHECK(pil_filter == 2 || pil_filter == 3, "resize: PIL filter " << pil_filter << " is not supported");
  RAGRUSS_CHECK(height > 0 && width > 0 && out_height > 0 && out_width > 0, "resize: sizes must be positive, got "
                                                                                << height << "x" << width << " -> "
                                                                                << out_height << "x" << out_width);
  std::vector<std::uint8_t> current(src, src + static_cast<std::size_t>(height) * width);
  int cur_h = height, cur_w = width;
  const Coefficients vert = precompute(height, out_height, pil_filter);
  const bool need_horizontal = out_width != width;
  const bool need_vertical = out_height != height;
  std::vector<int> vbounds = vert.bounds;
  if (need_horizontal) {
    // As PIL: the horizontal pass only covers the rows the vertical pass will read.
    const int ybox_first = need_vertical ? vbounds[0] : 0;
    const int ybox_last = need_vertical ? vbounds[2 * out_height - 2] + vbounds[2 * out_height - 1] : height;
    if (need_vertical)
      for (int i = 0; i < out_height; ++i) vbounds[2 * i] -= ybox_first;
    const Coefficients horiz = precompute(width, out_width, pil_filter);
    const int rows = ybox_last - ybox_first;
    std::vector<std::uint8_t> tmp(static_cast<std::size_t>(rows) * out_width);
    for (int yy = 0; yy < rows; ++yy) {
      const std::uint8_t* row = current.data() + static_cast<std::size_t>(yy + ybox_first) * cur_w;
      for (int xx = 0; xx < out_width; ++xx) {
        const int xmin = horiz.bounds[2 * xx], xmax = horiz.bounds[2 * xx + 1];
        const std::int32_t* k = horiz.k.data() + static_cast<std::size_t>(xx) * horiz.ksize;
        std::int64_t ss = 1 << (kPrecisionBits - 1);
        for (int x = 0; x < xmax; ++x) ss += static_cast<std::int64_t>(row[x + xmin]) * k[x];
        tmp[static_cast<std::size_t>(yy) * out_width + xx] = clip8(ss);
      }
    }
    current.swap(tmp);
    cur_h = rows;
    cur_w = out_width;
  }
  if (need_vertical) {
    std::vector<std::uint8_t> out(static_cast<std::size_t>(out_height) * cur_w);
    for (int yy = 0; yy < out_height; ++yy) {
      const int ymin = vbounds[2 * yy], ymax = vbounds[2 * yy + 1];
      const std::int32_t* k = vert.k.data() + static_cast<std::size_t>(yy) * vert.ksize;
      for (int xx = 0; xx < cur_w; ++xx) {
        std::int64_t ss = 1 << (kPrecisionBits - 1);
        for (int y = 0; y < ymax; ++y)
          ss += static_cast<std::int64_t>(current[static_cast<std::size_t>(y + ymin) * cur_w + xx]) * k[y];
        out[static_cast<std::size_t>(yy) * cur_w + xx] = clip8(ss);
      }
    }
    current.swap(out);
    cur_h = out_height;
  }
  RAGRUSS_ASSERT(cur_h == out_height && cur_w == out_width);
  return current;
}

void resized_size(const PreprocessConfig& config, int height, int width, int& out_height, int& out_width) {
  if (!config.do_resize) {
    out_height = height;
    out_width = width;
  } else if (config.resize_height > 0 && config.resize_width > 0) {
    out_height = config.resize_height;
    out_width = config.resize_width;
  } else {
    const int short_side = std::min(height, width), long_side = std::max(height, width);
    const int new_short = config.shortest_edge;
    // transformers: int(size * long / short), a float division truncated.
    const int new_long = static_cast<int>(static_cast<double>(new_short) * long_side / short_side);
    if (width <= height) {
      out_width = new_short;
      out_height = new_long;
    } else {
      out_height = new_short;
      out_width = new_long;
    }
  }
}

namespace {

std::int64_t floor_div(std::int64_t a, std::int64_t b) {
  std::int64_t q = a / b;
  if ((a % b != 0) && ((a < 0) != (b < 0))) --q;
  return q;
}

}  // namespace

at::Tensor preprocess_image(const at::Tensor& image_u8, const PreprocessConfig& config) {
  RAGRUSS_CHECK(
      image_u8.defined() && image_u8.scalar_type() == at::kByte && (image_u8.dim() == 2 || image_u8.dim() == 3),
      "preprocess: expected an (H, W) or (H, W, C) uint8 image, got "
          << (image_u8.defined() ? std::string(c10::toString(image_u8.scalar_type())) : "nothing")
          << (image_u8.defined() ? " of " + std::to_string(image_u8.dim()) + " dimensions" : ""));
  const at::Tensor image = image_u8.contiguous();
  const int height = static_cast<int>(image.size(0)), width = static_cast<int>(image.size(1));
  const int in_channels = image.dim() == 2 ? 1 : static_cast<int>(image.size(2));
  RAGRUSS_CHECK(in_channels == 1 || in_channels == 3 || in_channels == 4,
                "preprocess: images must have 1, 3 or 4 channels, got " << in_channels);
  RAGRUSS_CHECK(height > 0 && width > 0, "preprocess: empty image");
  RAGRUSS_CHECK(config.image_mean.size() == 3 && config.image_std.size() == 3,
                "preprocess: image_mean and image_std need 3 values (RGB), got " << config.image_mean.size() << " and "
                                                                                 << config.image_std.size());
  // RGB planes (grayscale: one plane used three times; alpha dropped as PIL's convert("RGB") does).
  const int planes = in_channels == 1 ? 1 : 3;
  std::vector<std::vector<std::uint8_t>> plane(planes,
                                               std::vector<std::uint8_t>(static_cast<std::size_t>(height) * width));
  const std::uint8_t* p = image.data_ptr<std::uint8_t>();
  for (std::size_t i = 0; i < static_cast<std::size_t>(height) * width; ++i)
    for (int c = 0; c < planes; ++c) plane[c][i] = p[i * in_channels + c];

  int rh = height, rw = width;
  resized_size(config, height, width, rh, rw);
  RAGRUSS_CHECK(rh > 0 && rw > 0,
                "preprocess: resize of a " << height << "x" << width << " image gives an empty image");
  if (rh != height || rw != width)
    for (auto& pl : plane) pl = resize_plane_u8(pl.data(), height, width, rh, rw, config.resample);

  const int oh = config.do_center_crop ? config.crop_height : rh;
  const int ow = config.do_center_crop ? config.crop_width : rw;
  // transformers' center_crop: top = (h - crop_h) // 2 (floor), zero padding where the crop leaves the image.
  const std::int64_t top = config.do_center_crop ? floor_div(rh - oh, 2) : 0;
  const std::int64_t left = config.do_center_crop ? floor_div(rw - ow, 2) : 0;

  // Value table per channel, in transformers' arithmetic: rescale in float64 then float32,
  // (x - mean) / std in float32.
  float table[3][256];
  for (int c = 0; c < 3; ++c)
    for (int v = 0; v < 256; ++v) {
      float x = config.do_rescale ? static_cast<float>(static_cast<double>(v) * config.rescale_factor)
                                  : static_cast<float>(v);
      if (config.do_normalize)
        x = (x - static_cast<float>(config.image_mean[c])) / static_cast<float>(config.image_std[c]);
      table[c][v] = x;
    }
  at::Tensor out = at::empty({3, oh, ow}, at::kFloat);
  float* o = out.data_ptr<float>();
  for (int c = 0; c < 3; ++c) {
    const std::vector<std::uint8_t>& pl = plane[planes == 1 ? 0 : c];
    for (int y = 0; y < oh; ++y)
      for (int x = 0; x < ow; ++x) {
        const std::int64_t sy = y + top, sx = x + left;
        const std::uint8_t v =
            (sy >= 0 && sy < rh && sx >= 0 && sx < rw) ? pl[static_cast<std::size_t>(sy) * rw + sx] : 0;
        o[(static_cast<std::size_t>(c) * oh + y) * ow + x] = table[c][v];
      }
  }
  return out;
}

at::Tensor preprocess_images(const std::vector<at::Tensor>& images_u8, const PreprocessConfig& config) {
  RAGRUSS_CHECK(!images_u8.empty(), "preprocess: no images");
  std::vector<at::Tensor> items;
  items.reserve(images_u8.size());
  for (std::size_t i = 0; i < images_u8.size(); ++i)
    items.push_back(with_context("image " + std::to_string(i), [&] { return preprocess_image(images_u8[i], config); }));
  return at::stack(items);
}

}  // namespace ragruss::vision
