#pragma once
// database/contexts.h5 (format ragruss.bundle_contexts v1): the bundle's context database in HDF5,
// so that h5py reads it as it is (one row per context, the retriever database's order):
//   embeddings      (N, E) float32   L2-normalised retriever embeddings
//   id, subject     (N) strings      dataset A entry id ("train_<row>"), subject name
//   frame_first     (N) int64        frame id of I_t-D (a row of context_patches.h5's frame_id)
//   frame_last      (N) int64        frame id of I_t
//   previous_stage  (N) int32        1-based, 0 = none
//   stage           (N) int32        1-based
//   qa              (N) strings      JSON: the context's answers as the prompt shows them
// Private to lib/bundle: export writes it, Assistant reads it.
#include <filesystem>
#include <vector>

#include "ragruss/rag/database.h"

namespace ragruss::bundle {

inline constexpr const char* kContextsFormat = "ragruss.bundle_contexts";
inline constexpr int kContextsFormatVersion = 1;

// embeddings: (N, E) float32; items.size() == N, frame ids numeric.
void write_contexts(const std::filesystem::path& path, const at::Tensor& embeddings,
                    const std::vector<rag::ContextItem>& items);
rag::ContextDatabase read_contexts(const std::filesystem::path& path);

}  // namespace ragruss::bundle
