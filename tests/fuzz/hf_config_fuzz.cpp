// Hugging Face config.json / preprocessor_config.json of a CLIP vision tower: the typed readers of
// lib/vision/src/vision_config.cpp on any JSON document (bytes that are not JSON are rejected before them,
// as hf_folder.cpp does).
#include <nlohmann/json.hpp>

#include "fuzz_support.h"
#include "ragruss/vision/vision_config.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const nlohmann::json j = nlohmann::json::parse(data, data + size, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return 0;
  ragruss::fuzz::expect_clean([&] { ragruss::vision::vision_config_from_json(j, "config.json"); });
  ragruss::fuzz::expect_clean([&] {
    ragruss::vision::preprocess_config_from_json(j, "preprocessor_config.json",
                                                 ragruss::vision::PreprocessConfig::for_image_size(224));
  });
  return 0;
}
