// `ragruss encode` end to end on the tiny CLIP fixture, checked against the library call.
#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "fixture.h"
#include "ragruss/vision/encoder.h"
#include "ragruss/vision/preprocess.h"

namespace ragruss::vision {
namespace {

namespace fs = std::filesystem;

void write_png(const at::Tensor& image_u8, const fs::path& path) {
  const at::Tensor c = image_u8.contiguous();
  const cv::Mat m(static_cast<int>(c.size(0)), static_cast<int>(c.size(1)), CV_8UC1, c.data_ptr<std::uint8_t>());
  ASSERT_TRUE(cv::imwrite(path.string(), m));
}

TEST(EncodeCli, WritesTheLibrarysTokens) {
  RAGRUSS_REQUIRE_SHARED(fixture, test::kClipFixture);
  test::TempDir tmp;
  const at::Tensor image = test::expected_tensor(fixture, "image_u8");
  write_png(image, tmp / "a.png");
  // A second, non-square image exercises resize and crop.
  write_png(at::cat({image, image.flip({0})}, 0).narrow(0, 0, 300).contiguous(), tmp / "b.png");
  const auto r = test::run_ragruss("encode --encoder '" + fixture.string() + "' --image '" + (tmp / "a.png").string() +
                                   "' --image '" + (tmp / "b.png").string() + "' --layer -2 --out '" +
                                   (tmp / "out.safetensors").string() + "' -j 2");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto file = checkpoint::read_safetensors(tmp / "out.safetensors");
  ASSERT_EQ(file.tensors.count("cls"), 1u);
  ASSERT_EQ(file.tensors.count("patches"), 1u);
  const at::Tensor cls = file.tensors.at("cls"), patches = file.tensors.at("patches");
  EXPECT_EQ(cls.scalar_type(), at::kFloat);
  ASSERT_EQ(cls.sizes(), (at::IntArrayRef{2, 64}));
  ASSERT_EQ(patches.sizes(), (at::IntArrayRef{2, 49, 64}));
  EXPECT_EQ(file.metadata.at("format"), "ragruss.encoded_images");
  EXPECT_EQ(file.metadata.at("layer"), "-2");

  const VisionEncoder enc = VisionEncoder::load(fixture);
  const EncodedImages lib = enc.encode_images({read_image_u8(tmp / "a.png"), read_image_u8(tmp / "b.png")}, -2);
  EXPECT_LT(test::max_abs_diff(cls, lib.cls), 1e-5);
  EXPECT_LT(test::max_abs_diff(patches, lib.patches), 1e-5);
  // The first image is the fixture's: transformers' hidden_states[-2].
  const at::Tensor minus2 = test::expected_tensor(fixture, "hidden_states_minus2");
  EXPECT_LT(test::max_abs_diff(patches[0], minus2[0].narrow(0, 1, 49)), 1e-4);

  // Layer and precision flags reach the encoder.
  const auto r2 =
      test::run_ragruss("encode --encoder '" + fixture.string() + "' --image '" + (tmp / "a.png").string() +
                        "' --layer -1 --precision bf16 --out '" + (tmp / "last.safetensors").string() + "'");
  ASSERT_EQ(r2.exit_code, 0) << r2.output;
  const auto last = checkpoint::read_safetensors(tmp / "last.safetensors");
  EXPECT_EQ(last.metadata.at("layer"), "-1");
  EXPECT_NE(last.metadata.at("precision").find("bf16"), std::string::npos);
  const at::Tensor expected_last = test::expected_tensor(fixture, "last_hidden_state");
  EXPECT_LT(test::max_abs_diff(last.tensors.at("cls")[0], expected_last[0][0]),
            0.05 * expected_last.abs().max().item<double>());
}

TEST(EncodeCli, BadInputsAreOneLineErrors) {
  RAGRUSS_REQUIRE_SHARED(fixture, test::kClipFixture);
  test::TempDir tmp;
  test::write_text(tmp / "bad.png", "not a png");
  const auto bad_image =
      test::run_ragruss("encode --encoder '" + fixture.string() + "' --image '" + (tmp / "bad.png").string() +
                        "' --out '" + (tmp / "o.safetensors").string() + "'");
  EXPECT_EQ(bad_image.exit_code, 1) << bad_image.output;
  EXPECT_NE(bad_image.output.find("bad.png: cannot decode image"), std::string::npos) << bad_image.output;
  EXPECT_FALSE(fs::exists(tmp / "o.safetensors"));

  fs::create_directories(tmp / "empty");
  const auto bad_dir =
      test::run_ragruss("encode --encoder '" + (tmp / "empty").string() + "' --image '" + (tmp / "bad.png").string() +
                        "' --out '" + (tmp / "o.safetensors").string() + "'");
  EXPECT_EQ(bad_dir.exit_code, 1) << bad_dir.output;
  EXPECT_NE(bad_dir.output.find("ragruss encode: error: loading vision encoder"), std::string::npos) << bad_dir.output;

  const auto bad_layer =
      test::run_ragruss("encode --encoder '" + fixture.string() + "' --image '" + (tmp / "bad.png").string() +
                        "' --layer 9 --out '" + (tmp / "o.safetensors").string() + "'");
  EXPECT_EQ(bad_layer.exit_code, 1) << bad_layer.output;

  const auto bad_out = test::run_ragruss("encode --encoder '" + fixture.string() + "' --image '" +
                                         (tmp / "bad.png").string() + "' --out '" + (tmp / "o.h5").string() + "'");
  EXPECT_EQ(bad_out.exit_code, 1) << bad_out.output;
  EXPECT_NE(bad_out.output.find("must end in .safetensors"), std::string::npos) << bad_out.output;
}

}  // namespace
}  // namespace ragruss::vision
