#pragma once
// Image preprocessing as transformers' CLIPImageProcessor does it: convert to RGB (grayscale
// replicated), resize the shorter side with PIL's resampling (reproduced here, including its 8-bit
// fixed-point arithmetic), centre crop (zero padding when the image is smaller), rescale, normalise.
#include <ATen/core/Tensor.h>

#include <cstdint>
#include <filesystem>
#include <vector>

#include "ragruss/vision/vision_config.h"

namespace ragruss::vision {

// One image: (H, W) or (H, W, C) uint8 with C in {1, 3, 4} (RGB(A)); returns (3, crop_h, crop_w)
// float32 (the crop size; the resized size when do_center_crop is false).
at::Tensor preprocess_image(const at::Tensor& image_u8, const PreprocessConfig& config);
// A batch of images as above; returns (N, 3, crop_h, crop_w) float32. Images may differ in size.
at::Tensor preprocess_images(const std::vector<at::Tensor>& images_u8, const PreprocessConfig& config);

// PIL's Image.resize for one 8-bit plane (row-major `src`, height x width): `pil_filter` 3 = bicubic
// (a = -0.5, support widened when downscaling, i.e. antialiased), 2 = bilinear.
std::vector<std::uint8_t> resize_plane_u8(const std::uint8_t* src, int height, int width, int out_height, int out_width,
                                          int pil_filter);

// Output size of the resize step for an input of height x width (transformers' rule: shorter side
// to shortest_edge, longer side int(shortest_edge * long / short)).
void resized_size(const PreprocessConfig& config, int height, int width, int& out_height, int& out_width);

// Reads an image file (PNG, JPEG, ...) as (H, W) uint8 when grayscale, else (H, W, 3) uint8 RGB.
// 16-bit images are rejected; unreadable files throw ragruss::Error naming the file.
at::Tensor read_image_u8(const std::filesystem::path& path);

}  // namespace ragruss::vision
