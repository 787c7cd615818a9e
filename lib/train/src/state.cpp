#include "ragruss/train/state.h"

#include <torch/torch.h>

#include <cerrno>
#include <fstream>
#include <functional>
#include <sstream>

#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/write_error.h"

namespace fs = std::filesystem;

namespace ragruss::train {

void save_state(const fs::path& dir, torch::nn::Module& model, torch::optim::Optimizer& optimizer,
                const TrainProgress& progress) {
  ensure_output_dir(dir);
  // Into memory first, then written atomically: libtorch's zip writer finishes the archive in its
  // destructor, and a file stream that fails there (a full disk) makes it throw from the destructor,
  // which aborts the process and leaves the temporary behind. A memory stream cannot fail, and
  // write_file_atomic gives the full disk its one-line error. Through a stream, not a file name:
  // saved to a file name, the zip's records sit under a folder named after the file, and the
  // temporary's name holds the pid, so two runs that reach the same state wrote different bytes.
  // From a stream the folder is always "archive".
  auto archive_bytes = [](const std::function<void(std::ostream&)>& save) {
    std::ostringstream out(std::ios::binary);
    save(out);
    return out.str();
  };
  write_file_atomic(dir / "model.pt", archive_bytes([&](std::ostream& out) {
                      torch::serialize::OutputArchive archive;
                      model.save(archive);
                      archive.save_to(out);
                    }));
  write_file_atomic(dir / "optimizer.pt", archive_bytes([&](std::ostream& out) { torch::save(optimizer, out); }));
  nlohmann::json j;
  j["format"] = kStateFormat;
  j["format_version"] = kStateFormatVersion;
  j["step"] = progress.step;
  j["epoch"] = progress.epoch;
  j["extra"] = progress.extra;
  std::int64_t parameter_count = 0;
  for (const auto& p : model.parameters()) parameter_count += p.numel();
  j["parameter_count"] = parameter_count;
  write_file_atomic(dir / "state.json", j.dump(2) + "\n");
}

std::optional<TrainProgress> load_state(const fs::path& dir, torch::nn::Module& model,
                                        torch::optim::Optimizer& optimizer) {
  if (!fs::exists(dir / "state.json")) return std::nullopt;
  return with_context("resuming from " + dir.string(), [&]() -> std::optional<TrainProgress> {
    nlohmann::json j;
    try {
      j = nlohmann::json::parse(read_text_file(dir / "state.json"));
    } catch (const nlohmann::json::exception& e) {
      throw Error("state.json: malformed JSON: " + std::string(e.what()));
    }
    RAGRUSS_CHECK(j.value("format", "") == kStateFormat && j.value("format_version", 0) == kStateFormatVersion,
                  "state.json: not a " << kStateFormat << " v" << kStateFormatVersion << " checkpoint");
    std::int64_t parameter_count = 0;
    for (const auto& p : model.parameters()) parameter_count += p.numel();
    RAGRUSS_CHECK(j.value("parameter_count", std::int64_t(-1)) == parameter_count,
                  "checkpoint holds " << j.value("parameter_count", std::int64_t(-1)) << " parameters, the model has "
                                      << parameter_count << " (different model options?)");
    try {
      torch::serialize::InputArchive archive;
      archive.load_from((dir / "model.pt").string());
      model.load(archive);
      torch::load(optimizer, (dir / "optimizer.pt").string());
    } catch (const c10::Error& e) {
      throw Error(std::string("cannot read model/optimizer state: ") + e.what_without_backtrace());
    }
    TrainProgress p;
    p.step = j.at("step").get<std::int64_t>();
    p.epoch = j.at("epoch").get<std::int64_t>();
    p.extra = j.value("extra", nlohmann::json::object());
    return p;
  });
}

MetricsLog::MetricsLog(fs::path path, bool enabled) : path_(std::move(path)), enabled_(enabled) {}

void MetricsLog::write(const nlohmann::json& record) {
  if (!enabled_) return;
  errno = 0;
  std::ofstream out(path_, std::ios::app);
  if (!out) throw_write_error(path_.string() + ": cannot open metrics log for writing", errno);
  out << record.dump() << "\n";
  out.flush();
  if (!out) throw_write_error(path_.string() + ": cannot append to the metrics log", errno);
}

void MetricsLog::truncate_after(std::int64_t step) {
  if (!enabled_ || !fs::exists(path_)) return;
  std::istringstream in(read_text_file(path_));
  std::string kept;
  for (std::string line; std::getline(in, line);) {
    if (line.empty()) continue;
    const auto j = nlohmann::json::parse(line, nullptr, false);
    // An unreadable line is the record a killed run was writing: it goes too.
    if (!j.is_discarded() && j.value("step", std::int64_t(0)) <= step) kept += line + "\n";
  }
  write_file_atomic(path_, kept);
}

}  // namespace ragruss::train
