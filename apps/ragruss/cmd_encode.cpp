// `ragruss encode`: CLS and patch tokens of images through a CLIP vision encoder folder, for
// inspecting features (`ragruss features` does whole datasets).
#include <ATen/ATen.h>

#include <filesystem>
#include <string>
#include <vector>

#include "cli.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/log.h"
#include "ragruss/vision/encoder.h"
#include "ragruss/vision/preprocess.h"

namespace {

namespace fs = std::filesystem;

struct EncodeArgs {
  std::string encoder;
  std::vector<std::string> images;
  int layer = -2;
  std::string precision = "fp32";
};

void setup(ragruss::app::Command& cmd) {
  static EncodeArgs args;
  cmd.app
      ->add_option("--encoder", args.encoder,
                   "Hugging Face CLIP folder (config.json + weights; CLIPModel or CLIPVisionModel)")
      ->required();
  cmd.app->add_option("--image", args.images, "image file (PNG, JPEG, ...; grayscale or RGB), repeatable")->required();
  auto* layer_opt =
      cmd.app->add_option("--layer", args.layer, "hidden-state index as in HF hidden_states (negative from the end)")
          ->capture_default_str();
  auto* precision_opt = cmd.app->add_option("--precision", args.precision, "fp32 or bf16")
                            ->capture_default_str()
                            ->check(CLI::IsMember({"fp32", "bf16"}));
  cmd.add_out("output .safetensors: cls (N, D) and patches (N, P, D), float32");
  cmd.run = [&cmd, layer_opt, precision_opt] {
    // --config/--set give EncoderOptions (precision, bf16_matmul, layer, batch_size, shift_grid,
    // shift_step_px); flags win.
    ragruss::vision::EncoderOptions options = cmd.options<ragruss::vision::EncoderOptions>();
    if (layer_opt->count() > 0) options.layer = args.layer;
    if (precision_opt->count() > 0) options.precision = args.precision;
    const fs::path out = cmd.common.out;
    RAGRUSS_CHECK(out.extension() == ".safetensors",
                  "--out " << out.string() << ": the file name must end in .safetensors");

    const ragruss::vision::VisionEncoder encoder = ragruss::vision::VisionEncoder::load(args.encoder, options);
    std::vector<at::Tensor> images;
    for (const auto& path : args.images) images.push_back(ragruss::vision::read_image_u8(path));
    const ragruss::vision::EncodedImages encoded = encoder.encode_images(images, options.layer);

    ragruss::vision::write_encoded_images(out, encoded, encoder, args.encoder, options.layer, args.images);
    RAGRUSS_LOG(info, "encode: " << images.size() << " image(s), layer " << options.layer << ", "
                                 << encoder.precision_description() << ", D = " << encoder.config().hidden_size << ", "
                                 << encoder.config().num_patches() << " patches -> " << out.string());
  };
}

const ragruss::app::Registration reg{"encode", "CLS and patch tokens of images through a CLIP vision encoder", setup,
                                     35};

}  // namespace
