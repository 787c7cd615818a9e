#pragma once
// Datasets A, B and C from expert demonstrations (DESIGN section 6). Building is split in two:
// build_index() turns frame metadata into windows, the split, triplets and texts (pure, tested on
// in-memory records), write_dataset() copies the frames into one deduplicated frame store and
// writes the tables. File layouts: datasets/README.md.
#include <array>
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "ragruss/dataset/prompt.h"
#include "ragruss/dataset/recipe.h"
#include "ragruss/demo/frames.h"

namespace ragruss::workflow {
class Workflow;
}

namespace ragruss::dataset {

inline constexpr const char* kFrameStoreFormat = "ragruss.frame_store";
inline constexpr int kFrameStoreFormatVersion = 1;
inline constexpr const char* kDatasetAFormat = "ragruss.dataset_a";
inline constexpr int kDatasetAFormatVersion = 1;
inline constexpr const char* kConversationFormat = "ragruss.conversations";
inline constexpr int kConversationFormatVersion = 1;

// unused: a subject in neither of two explicit recipe lists (it contributes nothing).
enum class Split : int { unused = -1, train = 0, test = 1 };
const char* split_name(Split s);  // "train", "test", "unused"

// Per subject (in the order given): its split. Explicit lists from the recipe, or a seeded shuffle.
// Throws Error for an unknown subject in a list, an empty split, or counts that do not add up.
std::vector<Split> resolve_split(const std::vector<std::string>& subjects, const SplitOptions& options,
                                 std::uint64_t seed);

// One row of the frame store.
struct StoreFrame {
  int subject = 0;     // index into DatasetIndex::subjects
  int source_row = 0;  // row in that subject's demos frames.h5
  demo::FrameRecord record;
};

// A sliding window of window_frames consecutive steps of one scan. Its labels are the frames' stage
// rules, except in the training split where Recipe::label_delay_steps holds a stage's first frames.
struct Window {
  std::int64_t first_frame = 0;  // frame store id of the first frame (I_{t-D})
  std::int64_t last_frame = 0;   // frame store id of the last frame (I_t)
  int previous_stage = 0;        // stage of the frame before the last
  int stage = 0;                 // stage of the last frame
  int next_api = 0;              // next API of the last frame (workflow API index)
  int subject = 0;
  int scan = 0;
  int start_step = 0;  // step of the first frame within its scan
};

struct TripletEntry {
  int stage = 0;
  int subject = 0;
  // Steps from the entry's current frame to the nearest frame of its scan with another stage (1: the
  // frame is the first or last of its stage in the scan; kNoBoundary: the scan has one stage).
  int boundary_distance = kNoBoundary;
  static constexpr int kNoBoundary = 1 << 30;
};
struct Triplet {
  std::int64_t positive = 0;  // entry index: same stage, another subject
  std::int64_t negative = 0;  // entry index: another stage, any subject
};

// Per frame of one scan (in step order), the steps to the nearest frame of another stage
// (TripletEntry::boundary_distance).
std::vector<int> boundary_distances(const std::vector<int>& stages);

// Recipe::label_delay_steps on one scan's labels (per frame, in step order; changed in place):
// where the stage rules' label enters a stage s (frame k's stage differs from frame k - 1's), frame k
// and the next delay_steps[s] - 1 frames still of s take frame k - 1's stage and next API.
// delay_steps is indexed by stage number (index 0 unused); stages beyond it have no delay.
void apply_label_delay(const std::vector<int>& delay_steps, std::vector<int>& stages, std::vector<int>& apis);

// per_entry triplets for every entry (entry i owns rows [i * per_entry, (i + 1) * per_entry)).
// Throws Error when a stage has entries from only one subject, or every entry has one stage.
std::vector<Triplet> sample_triplets(const std::vector<TripletEntry>& entries, const TripletOptions& options,
                                     std::uint64_t seed);

struct DatasetIndex {
  std::vector<std::string> subjects;  // sorted subject ids
  std::vector<Split> subject_split;
  std::vector<std::string> stage_names, api_names;
  int window_frames = 0;
  std::vector<StoreFrame> frames;   // the deduplicated frame store, frame id = row
  std::vector<Window> train, test;  // dataset A entries per split
  std::vector<Triplet> triplets;    // train.size() * per_entry, indices into `train`
  int triplets_per_entry = 0;
};

// Windows, split and triplets from the demos' frame metadata (images not needed). `demos` in any
// order; subjects are sorted by id. Throws Error for a window longer than a scan.
DatasetIndex build_index(const std::vector<demo::SubjectFrames>& demos, const Recipe& recipe,
                         const workflow::Workflow& wf, std::uint64_t seed);

// ---- conversations (datasets B and C) ---------------------------------------------------------
// The image file name of a frame, as used in the JSONL `image` lists and the LLaVA export.
std::string frame_image_name(std::int64_t frame_id);  // "frames/000123.png"

// Dataset B: one sample per frame of the store. Dataset C: one sample per dataset-A entry.
// JSON objects as documented in datasets/README.md.
nlohmann::ordered_json make_b_sample(const DatasetIndex& index, std::int64_t frame_id, const Recipe& recipe,
                                     std::uint64_t seed);
nlohmann::ordered_json make_c_sample(const DatasetIndex& index, Split split, std::size_t entry, const Recipe& recipe,
                                     const workflow::Workflow& wf, std::uint64_t seed);

// Checks one conversation sample (B or C): id, image list, `<image>` placeholders matching the
// images in order, human/gpt turns alternating from human, and for C a `contexts` list of at most
// `max_contexts` items each with two frames, a previous stage and its own conversation.
// Throws Error with `where` (file:line) and the key.
void validate_sample(const nlohmann::ordered_json& sample, const std::string& where, int max_contexts);
// Reads and validates a conversations JSONL file.
std::vector<nlohmann::ordered_json> read_conversations(const std::filesystem::path& path, int max_contexts = 64);
// A LLaVA record (id, image, conversations). A dataset-C sample reads as build_prompt() lays it out
// (prompt.h): the task and its first sample_k() contexts (answers included) are text of the first
// human turn, their images first, so `<image>` placeholders stay in order and only the sample's own
// answers are assistant turns.
nlohmann::ordered_json to_llava(const nlohmann::ordered_json& sample, const std::string& task,
                                const PromptOptions& options);

// ---- the `ragruss dataset` step -----------------------------------------------------------------
struct DatasetCounts {
  long frames = 0;
  long windows = 0;
  long train_windows = 0, test_windows = 0;
  long triplets = 0;
  int train_subjects = 0, test_subjects = 0;
};

struct DatasetRequest {
  std::filesystem::path demos_dir;
  std::filesystem::path recipe_file;
  std::vector<std::string> recipe_sets;  // --set overrides of the recipe
  std::filesystem::path out_dir;
  std::filesystem::path export_llava_dir;  // empty: no export
  // Only what the retriever reads: a.h5 (and the manifest), no frame store and no datasets B / C.
  // The folds of `ragruss cross-validate` are such folders; their frames are the full dataset's.
  bool retriever_only = false;
  bool seed_given = false;  // --seed given: overrides recipe.seed
  std::uint64_t seed = 0;
  int threads = 0;
};

// The subjects of a `ragruss demos` run (its manifest's, each with <demos>/<subject>/frames.h5), sorted.
std::vector<std::string> demo_subjects(const std::filesystem::path& demos_dir);

// Reads <demos>/<subject>/frames.h5 (every subject folder of the demos run), builds the index and
// writes frames.h5, a.h5, b_{train,test}.jsonl, c_{train,test}.jsonl, recipe.yaml, manifest.json
// (a.h5 and manifest.json only with retriever_only). a.h5 records the frame store's frame count.
DatasetCounts run_dataset(const DatasetRequest& request);

// Writes PNG files for every frame of a dataset folder plus LLaVA JSON lists (b_train.json, ...).
void export_llava(const std::filesystem::path& dataset_dir, const std::filesystem::path& out_dir, int threads);

}  // namespace ragruss::dataset
