// Per-query latency of a bundle (what a robot waits for each closed-loop step), split into encode /
// retrieve / project / prefill / decode, median and p95 over a fixed set of frame pairs, per mode,
// with and without the prompt-prefix KV cache and the projected-frame cache (which starts empty in
// every case: cached_frames counts the context frames it supplied). Needs a bundle: RAGRUSS_BENCH_BUNDLE=DIR (ragruss
// export) and frames: RAGRUSS_BENCH_FRAMES=DIR of PNG files (e.g. a dataset's --export-llava frames/), taken in name
// order as (previous, current) pairs. Threads: RAGRUSS_BENCH_THREADS (default 2). Prints one line per (mode, cache) as
// JSON, not a Google Benchmark table: the split is the point.
#include <torch/torch.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <nlohmann/json.hpp>
#include <vector>

#include "ragruss/bundle/bundle.h"

namespace fs = std::filesystem;

namespace {

double quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(q * static_cast<double>(v.size() - 1) + 0.5)];
}

}  // namespace

int main() {
  const char* bundle = std::getenv("RAGRUSS_BENCH_BUNDLE");
  const char* frames = std::getenv("RAGRUSS_BENCH_FRAMES");
  if (!bundle || !frames) {
    std::cerr << "bench_ask: set RAGRUSS_BENCH_BUNDLE (a bundle) and RAGRUSS_BENCH_FRAMES (a folder of PNG frames)\n";
    return 0;  // nothing to measure: not an error for `make bench`
  }
  torch::set_num_threads(std::getenv("RAGRUSS_BENCH_THREADS") ? std::atoi(std::getenv("RAGRUSS_BENCH_THREADS")) : 2);
  auto assistant = ragruss::bundle::Assistant::load(bundle);
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(frames))
    if (e.path().extension() == ".png") files.push_back(e.path());
  std::sort(files.begin(), files.end());
  const std::size_t pairs = std::min<std::size_t>(32, files.size() / 2);
  std::vector<std::pair<at::Tensor, at::Tensor>> inputs;
  for (std::size_t i = 0; i < pairs; ++i)
    inputs.emplace_back(ragruss::bundle::read_grayscale_image(files[2 * i + 1]),
                        ragruss::bundle::read_grayscale_image(files[2 * i]));
  struct Case {
    const char* name;
    ragruss::bundle::Mode mode;
    int k;
    bool cache;
    bool constrained = false;
    bool frame_cache = true;
  };
  const std::vector<Case> cases = {{"rag@2", ragruss::bundle::Mode::rag, 2, true},
                                   {"rag@2 (no prefix cache)", ragruss::bundle::Mode::rag, 2, false},
                                   {"rag@2 (no frame cache)", ragruss::bundle::Mode::rag, 2, true, false, false},
                                   {"rag@2 (no caches)", ragruss::bundle::Mode::rag, 2, false, false, false},
                                   {"rag@2+constrained", ragruss::bundle::Mode::rag, 2, true, true},
                                   {"rag@1", ragruss::bundle::Mode::rag, 1, true},
                                   {"vlm-only", ragruss::bundle::Mode::vlm_only, 0, true},
                                   {"vlm-only (no prefix cache)", ragruss::bundle::Mode::vlm_only, 0, false},
                                   {"rag-only", ragruss::bundle::Mode::rag_only, 1, true}};
  for (const auto& c : cases) {
    assistant.set_prefix_cache(c.cache);
    assistant.set_frame_cache(c.frame_cache);
    const auto decoding = c.constrained ? ragruss::vlm::Decoding::constrained : ragruss::vlm::Decoding::free;
    assistant.ask(inputs[0].first, inputs[0].second, 1, c.k, c.mode, 48, decoding);  // warm-up (fills the prefix cache)
    std::vector<double> total, encode, retrieve, project, prefill, decode;
    std::int64_t cached = 0, context_frames = 0;
    for (std::size_t i = 0; i < inputs.size(); ++i) {
      const auto t0 = std::chrono::steady_clock::now();
      const auto a =
          assistant.ask(inputs[i].first, inputs[i].second, 1 + static_cast<int>(i % 3), c.k, c.mode, 48, decoding);
      total.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
      encode.push_back(a.encode_ms);
      retrieve.push_back(a.retrieve_ms);
      project.push_back(a.project_ms);
      prefill.push_back(a.prefill_ms);
      cached += a.cached_frames;
      context_frames += 2 * static_cast<std::int64_t>(a.contexts.size());
      decode.push_back(a.decode_ms);
    }
    nlohmann::json row{{"mode", c.name}, {"queries", inputs.size()}, {"threads", torch::get_num_threads()}};
    for (const auto& [name, v] : {std::pair<const char*, std::vector<double>*>{"total", &total},
                                  {"encode", &encode},
                                  {"retrieve", &retrieve},
                                  {"project", &project},
                                  {"prefill", &prefill},
                                  {"decode", &decode}})
      row[name] = {{"median_ms", quantile(*v, 0.5)}, {"p95_ms", quantile(*v, 0.95)}};
    row["context_frames"] = context_frames;
    row["cached_frames"] = cached;
    std::cout << row.dump() << std::endl;
  }
  return 0;
}
