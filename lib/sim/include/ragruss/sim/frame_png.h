#pragma once
// A probe frame as a PNG file: what `ragruss slice` writes, phantom's preview frames and dataset's
// exported frame images.
#include <cstdint>
#include <filesystem>
#include <string>

namespace ragruss::sim {

// The PNG bytes of an 8-bit grayscale frame (rows x columns, row-major).
std::string encode_frame_png(const std::uint8_t* pixels, int rows, int columns);
// Writes them atomically (write_file_atomic: the folder is created; a failed write leaves nothing).
void write_frame_png(const std::filesystem::path& path, const std::uint8_t* pixels, int rows, int columns);

}  // namespace ragruss::sim
