#include "contexts.h"

#include <torch/torch.h>

#include "ragruss/core/error.h"
#include "ragruss/h5/h5.h"

namespace fs = std::filesystem;

namespace ragruss::bundle {

void write_contexts(const fs::path& path, const at::Tensor& embeddings, const std::vector<rag::ContextItem>& items) {
  const at::Tensor e = embeddings.to(at::kFloat).contiguous();
  RAGRUSS_CHECK(e.dim() == 2 && e.size(0) == static_cast<std::int64_t>(items.size()),
                path.string() << ": " << items.size() << " contexts but embeddings " << e.sizes());
  const auto n = static_cast<std::uint64_t>(items.size());
  std::vector<std::string> id, subject, qa;
  std::vector<std::int64_t> first, last;
  std::vector<std::int32_t> prev, stage;
  for (const auto& it : items) {
    id.push_back(it.id);
    subject.push_back(it.subject);
    first.push_back(std::stoll(it.frame_first));
    last.push_back(std::stoll(it.frame_last));
    prev.push_back(it.prev_stage);
    stage.push_back(it.stage);
    qa.push_back(it.qa.dump());
  }
  auto f = h5::File::create(path);
  f.set_attribute("/", "format", kContextsFormat);
  f.set_attribute("/", "format_version", static_cast<std::int64_t>(kContextsFormatVersion));
  f.create_dataset("embeddings", h5::DType::f32, {n, static_cast<std::uint64_t>(e.size(1))})
      .write_rows(0, n, e.data_ptr<float>());
  f.write_strings("id", id);
  f.write_strings("subject", subject);
  f.write("frame_first", {n}, first);
  f.write("frame_last", {n}, last);
  f.write("previous_stage", {n}, prev);
  f.write("stage", {n}, stage);
  f.write_strings("qa", qa);
  f.close();
}

rag::ContextDatabase read_contexts(const fs::path& path) {
  return with_context("reading " + path.string(), [&] {
    auto f = h5::File::open(path);
    f.require_format(kContextsFormat, kContextsFormatVersion);
    auto d = f.open_dataset("embeddings");
    RAGRUSS_CHECK(d.shape().size() == 2, "embeddings: expected (N, E)");
    const auto n = d.shape()[0];
    at::Tensor e = torch::empty({static_cast<std::int64_t>(n), static_cast<std::int64_t>(d.shape()[1])});
    if (n) d.read_rows(0, n, e.data_ptr<float>());
    const auto id = f.read_strings("id"), subject = f.read_strings("subject"), qa = f.read_strings("qa");
    const auto first = f.read<std::int64_t>("frame_first"), last = f.read<std::int64_t>("frame_last");
    const auto prev = f.read<std::int32_t>("previous_stage"), stage = f.read<std::int32_t>("stage");
    for (std::size_t size :
         {id.size(), subject.size(), qa.size(), first.size(), last.size(), prev.size(), stage.size()})
      RAGRUSS_CHECK(size == n, "the per-context datasets differ in length from embeddings' " << n << " rows");
    std::vector<rag::ContextItem> items(n);
    for (std::size_t i = 0; i < n; ++i) {
      auto& it = items[i];
      it.id = id[i];
      it.subject = subject[i];
      it.frame_first = std::to_string(first[i]);
      it.frame_last = std::to_string(last[i]);
      it.prev_stage = prev[i];
      it.stage = stage[i];
      try {
        it.qa = nlohmann::json::parse(qa[i]);
      } catch (const nlohmann::json::exception& ex) {
        RAGRUSS_FAIL("qa row " << i << ": malformed JSON (" << ex.what() << ")");
      }
    }
    return rag::ContextDatabase(e, std::move(items));
  });
}

}  // namespace ragruss::bundle
