#include "ragruss/vision/preprocess.h"

#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "fixture.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"

namespace ragruss::vision {
namespace {

namespace fs = std::filesystem;
using test::expected_tensor;
using test::max_abs_diff;

using test::error_of;

PreprocessConfig fixture_config(const fs::path& fixture) {
  const auto j = nlohmann::json::parse(read_text_file(fixture / "preprocessor_config.json"));
  return preprocess_config_from_json(j, "preprocessor_config.json", PreprocessConfig::for_image_size(224));
}

TEST(Preprocess, ReproducesTransformersPixelValues) {
  RAGRUSS_REQUIRE_SHARED(fixture, test::kClipFixture);
  const at::Tensor image = expected_tensor(fixture, "image_u8");  // (224, 224) uint8
  const at::Tensor expected = expected_tensor(fixture, "pixel_values");
  const at::Tensor pixels = preprocess_images({image}, fixture_config(fixture));
  ASSERT_EQ(pixels.sizes(), expected.sizes());
  EXPECT_LT(max_abs_diff(pixels, expected), 1e-5);
  // Three identical channels, differently normalised.
  EXPECT_FALSE(pixels[0][0].equal(pixels[0][1]));
}

TEST(Preprocess, ReadsBothSizeSpellings) {
  const auto old_style =
      nlohmann::json::parse(R"({"size": 256, "crop_size": 240, "image_mean": 0.5, "image_std": [1, 2, 3]})");
  const PreprocessConfig a = preprocess_config_from_json(old_style, "p.json", PreprocessConfig{});
  EXPECT_EQ(a.shortest_edge, 256);
  EXPECT_EQ(a.crop_height, 240);
  EXPECT_EQ(a.crop_width, 240);
  EXPECT_DOUBLE_EQ(a.image_mean[2], 0.5);
  EXPECT_DOUBLE_EQ(a.image_std[1], 2.0);
  const auto new_style =
      nlohmann::json::parse(R"({"size": {"shortest_edge": 200}, "crop_size": {"height": 180, "width": 190}})");
  const PreprocessConfig b = preprocess_config_from_json(new_style, "p.json", PreprocessConfig{});
  EXPECT_EQ(b.shortest_edge, 200);
  EXPECT_EQ(b.crop_height, 180);
  EXPECT_EQ(b.crop_width, 190);
  auto err = [](const std::string& text) {
    return error_of([&] { preprocess_config_from_json(nlohmann::json::parse(text), "p.json", PreprocessConfig{}); });
  };
  EXPECT_NE(err(R"({"size": "big"})").find("p.json.size: expected an integer"), std::string::npos);
  EXPECT_NE(err(R"({"resample": 1})").find("PIL filter 1 is not supported"), std::string::npos);
  EXPECT_NE(err(R"({"image_std": [1, 0, 1]})").find("image_std"), std::string::npos);
  EXPECT_NE(err(R"({"do_resize": "yes"})").find("p.json.do_resize: expected true or false"), std::string::npos);
}

TEST(Preprocess, ResizeShorterSideAndCenterCrop) {
  PreprocessConfig c = PreprocessConfig::for_image_size(224);
  int h = 0, w = 0;
  resized_size(c, 300, 450, h, w);
  EXPECT_EQ(h, 224);
  EXPECT_EQ(w, 336);
  resized_size(c, 500, 301, h, w);
  EXPECT_EQ(w, 224);
  EXPECT_EQ(h, 372);  // int(224 * 500 / 301) = int(372.09)
  const at::Tensor image = at::randint(0, 256, {300, 450}, at::kByte);
  const at::Tensor p = preprocess_image(image, c);
  EXPECT_EQ(p.sizes(), (at::IntArrayRef{3, 224, 224}));
}

TEST(Preprocess, SmallerImageIsZeroPaddedAsTransformersDoes) {
  PreprocessConfig c = PreprocessConfig::for_image_size(8);
  c.do_resize = false;
  const at::Tensor image = at::full({5, 6}, 255, at::kByte);
  const at::Tensor p = preprocess_image(image, c);  // 5x6 -> crop 8x8: rows 2..6, cols 1..6 hold the image
  ASSERT_EQ(p.sizes(), (at::IntArrayRef{3, 8, 8}));
  const float zero =
      static_cast<float>((0.0f - static_cast<float>(c.image_mean[0])) / static_cast<float>(c.image_std[0]));
  const float full =
      static_cast<float>((static_cast<float>(255 * c.rescale_factor) - static_cast<float>(c.image_mean[0])) /
                         static_cast<float>(c.image_std[0]));
  EXPECT_FLOAT_EQ(p[0][0][0].item<float>(), zero);
  EXPECT_FLOAT_EQ(p[0][1][1].item<float>(), zero);  // top pad: ceil(3 / 2) = 2 rows
  EXPECT_FLOAT_EQ(p[0][2][1].item<float>(), full);
  EXPECT_FLOAT_EQ(p[0][6][6].item<float>(), full);
  EXPECT_FLOAT_EQ(p[0][7][7].item<float>(), zero);
  EXPECT_FLOAT_EQ(p[0][2][0].item<float>(), zero);  // left pad: ceil(2 / 2) = 1 column
}

TEST(Preprocess, RgbKeepsChannelsAndGreyReplicates) {
  PreprocessConfig c = PreprocessConfig::for_image_size(4);
  c.do_normalize = false;
  at::Tensor rgb = at::zeros({4, 4, 3}, at::kByte);
  rgb.select(2, 0).fill_(255);
  const at::Tensor p = preprocess_image(rgb, c);
  EXPECT_FLOAT_EQ(p[0].min().item<float>(), 1.0f);
  EXPECT_FLOAT_EQ(p[1].max().item<float>(), 0.0f);
  const at::Tensor g = preprocess_image(at::full({4, 4}, 51, at::kByte), c);
  EXPECT_TRUE(g[0].equal(g[2]));
  EXPECT_FLOAT_EQ(g[1][0][0].item<float>(), static_cast<float>(51.0 / 255.0));
  EXPECT_NE(error_of([&] { preprocess_image(at::zeros({4, 4}, at::kFloat), c); }).find("uint8"), std::string::npos);
  EXPECT_NE(error_of([&] {
              preprocess_image(at::zeros({4, 4, 2}, at::kByte), c);
            }).find("channels"),
            std::string::npos);
}

// Our PIL resampling against PIL itself, bit for bit.
TEST(Preprocess, ResizeMatchesPilExactly) {
  if (!test::python_has("PIL") || !test::python_has("numpy")) GTEST_SKIP() << "/usr/bin/python3 without PIL/numpy";
  test::TempDir tmp;
  const fs::path script = tmp / "resize.py";
  test::write_text(script,
                   "import sys\nimport numpy as np\nfrom PIL import Image\n"
                   "src, dst, h, w, oh, ow, f = sys.argv[1], sys.argv[2], *map(int, sys.argv[3:])\n"
                   "a = np.fromfile(src, dtype=np.uint8).reshape(h, w)\n"
                   "r = Image.fromarray(a).resize((ow, oh), resample=f)\n"
                   "open(dst, 'wb').write(np.asarray(r).tobytes())\n");
  struct Case {
    int h, w, oh, ow, filter;
  };
  const std::vector<Case> cases = {{100, 150, 224, 336, 3}, {300, 450, 224, 336, 3}, {37, 53, 224, 320, 3},
                                   {640, 480, 298, 224, 3}, {50, 224, 224, 1003, 3}, {120, 90, 60, 45, 2},
                                   {224, 224, 224, 224, 3}, {224, 300, 224, 224, 3}};
  for (std::size_t i = 0; i < cases.size(); ++i) {
    const Case& k = cases[i];
    // Smooth structure plus noise: exercises both rounding and clipping (overshoot at edges).
    at::Tensor image = at::randint(0, 256, {k.h, k.w}, at::kByte);
    image.narrow(1, 0, k.w / 2).fill_(255);
    image = image.contiguous();
    const fs::path in = tmp / ("in" + std::to_string(i) + ".raw"), out = tmp / ("out" + std::to_string(i) + ".raw");
    write_file_atomic(in, std::string(reinterpret_cast<const char*>(image.data_ptr<std::uint8_t>()),
                                      static_cast<std::size_t>(k.h) * k.w));
    std::ostringstream cmd;
    cmd << "/usr/bin/python3 " << script << " " << in << " " << out << " " << k.h << " " << k.w << " " << k.oh << " "
        << k.ow << " " << k.filter;
    const auto r = test::run_shell(cmd.str());
    ASSERT_EQ(r.exit_code, 0) << r.output;
    const std::string ref = read_text_file(out);
    const auto ours = resize_plane_u8(image.data_ptr<std::uint8_t>(), k.h, k.w, k.oh, k.ow, k.filter);
    ASSERT_EQ(ref.size(), ours.size()) << i;
    std::size_t differ = 0;
    for (std::size_t j = 0; j < ours.size(); ++j) differ += static_cast<std::uint8_t>(ref[j]) != ours[j];
    EXPECT_EQ(differ, 0u) << "case " << i << ": " << k.h << "x" << k.w << " -> " << k.oh << "x" << k.ow;
  }
}

TEST(Preprocess, ReadImageFiles) {
  test::TempDir tmp;
  cv::Mat grey(20, 30, CV_8UC1);
  for (int y = 0; y < 20; ++y)
    for (int x = 0; x < 30; ++x) grey.at<std::uint8_t>(y, x) = static_cast<std::uint8_t>(x * 8 + y);
  ASSERT_TRUE(cv::imwrite((tmp / "g.png").string(), grey));
  const at::Tensor g = read_image_u8(tmp / "g.png");
  ASSERT_EQ(g.sizes(), (at::IntArrayRef{20, 30}));
  EXPECT_EQ(g[3][5].item<int>(), 5 * 8 + 3);
  cv::Mat bgr(10, 12, CV_8UC3, cv::Scalar(10, 20, 30));  // B, G, R
  ASSERT_TRUE(cv::imwrite((tmp / "c.png").string(), bgr));
  const at::Tensor c = read_image_u8(tmp / "c.png");
  ASSERT_EQ(c.sizes(), (at::IntArrayRef{10, 12, 3}));
  EXPECT_EQ(c[0][0][0].item<int>(), 30);  // RGB order
  EXPECT_EQ(c[0][0][2].item<int>(), 10);
  test::write_text(tmp / "bad.png", "not an image");
  EXPECT_NE(error_of([&] { read_image_u8(tmp / "bad.png"); }).find("bad.png: cannot decode image"), std::string::npos);
  EXPECT_NE(error_of([&] { read_image_u8(tmp / "none.png"); }).find("none.png: image file not found"),
            std::string::npos);
  cv::Mat deep(4, 4, CV_16UC1, cv::Scalar(1000));
  ASSERT_TRUE(cv::imwrite((tmp / "d.png").string(), deep));
  EXPECT_NE(error_of([&] { read_image_u8(tmp / "d.png"); }).find("only 8-bit"), std::string::npos);
}

}  // namespace
}  // namespace ragruss::vision
