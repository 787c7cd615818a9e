#pragma once
// Locates files shipped with ragruss (configs/, datasets/ recipes) for a build or an install:
// $RAGRUSS_HOME, then the folders above the running executable, then the source tree it was built from.
#include <filesystem>
#include <string>

namespace ragruss {

// `relative` such as "configs/workflow/carotid.yaml"; throws Error listing where it looked.
std::filesystem::path find_resource(const std::string& relative);

// Resolves a user-given path: as given if it exists, else as a shipped resource.
std::filesystem::path resolve_path(const std::string& path_or_resource);

}  // namespace ragruss
