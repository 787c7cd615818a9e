#pragma once
// Shared by the VLM training commands: the process group from the torchrun-style environment.
#include <memory>

#include "ragruss/train/distributed.h"

namespace ragruss::app {

inline std::unique_ptr<train::ProcessGroup> make_group(const std::string& backend) {
  train::ProcessGroupOptions pg;
  pg.backend = train::parse_backend(backend, "train.backend");
  return std::make_unique<train::ProcessGroup>(train::DistributedEnv::from_environment(), pg);
}

}  // namespace ragruss::app
