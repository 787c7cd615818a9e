// `ragruss features`: frozen CLIP ViT features (CLS + patch tokens) for every frame of a dataset.
#include <iostream>

#include "cli.h"
#include "ragruss/features/features.h"

namespace {

struct Args {
  std::string dataset, encoder;
};

void setup(ragruss::app::Command& cmd) {
  static Args args;
  cmd.add_input_dir("--dataset", args.dataset, "dataset folder (holds frames.h5)");
  cmd.app
      ->add_option("--encoder", args.encoder,
                   "Hugging Face CLIP folder (CLIPVisionModel or a full CLIPModel such as PubMedCLIP), or a YAML "
                   "architecture such as configs/models/tiny.yaml (seeded random weights)")
      ->required();
  cmd.add_out("features file to write (features.h5); work in progress lives in <out>.parts/ and resumes");
  cmd.app->footer("Options (--config/--set): configs/features/default.yaml");
  cmd.run = [&cmd] {
    ragruss::features::FeaturesRequest r;
    r.dataset_dir = args.dataset;
    r.encoder = args.encoder;
    r.out_file = cmd.common.out;
    r.options = cmd.options<ragruss::features::FeaturesOptions>();
    const auto s = ragruss::features::run_features(r);
    std::cout << "features: " << s.frames << " frames (" << s.encoded_now << " encoded now), D = " << s.dim
              << ", P = " << s.patches << " -> " << r.out_file.string() << "\n";
  };
}

const ragruss::app::Registration reg{
    "features", "encode every dataset frame with the frozen vision encoder (HDF5 cache)", setup, 40};

}  // namespace
