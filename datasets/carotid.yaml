# Dataset recipe for the carotid examination (DESIGN section 6): `ragruss dataset --recipe datasets/carotid.yaml`.
# Stage names, explanations and next APIs come from the workflow file; this recipe adds the windowing,
# the split, triplet sampling, and the question phrasings and anatomical answers of datasets B and C
# (keyed by the workflow's exact stage names). Every key is documented in datasets/README.md.
format: ragruss.dataset_recipe
format_version: 1
name: carotid
workflow: configs/workflow/carotid.yaml
seed: 0                       # split, triplets and question choice; `--seed` overrides
window_frames: 5              # sliding window of N steps (ours: N = 5)
start_windows: false          # (ours) true: also the examination's first N - 1 steps as the closed loop queries
                              # them (earlier frame clamped to the scan's first; no previous stage at step 0)
label_delay_steps: {}         # (ours) stage name -> steps: in the training split, where a scan enters the stage its first
                              # `steps` frames keep the label (stage, next API) of the frame before; for the stages whose
                              # answer starts a motion that cannot be taken back, so the model calls them later, not early
label_delay_rule_previous: 0.0  # (ours) share of the training windows after a held entry frame that name the rules'
                              # previous stage (the held stage itself), as the test split and an on-time closed loop do
deflate_level: 1              # zlib level of the frame store images when not copied compressed from the demos
split:                        # by subject; test subjects never reach training or the retrieval database
  train_count: 28
  test_count: 4
  train_subjects: []          # explicit lists override the counts (test alone: train = the rest)
  test_subjects: []
triplets:
  per_entry: 20               # the paper: 20 triplets per dataset-A entry
  adjacent_negative_fraction: 0.0   # > 0: that share of negatives comes from the adjacent stages (harder)
  boundary_fraction: 0.0      # (ours) > 0: for windows within boundary_steps of a stage boundary, that share of
                              # triplets pairs a same-stage positive with an adjacent-stage negative, both near a boundary
  boundary_steps: 2

# Dataset B (projector alignment): one frame, a question, the stage's anatomical features.
# b_questions (ours): the paper's "a stage-specific question (several phrasings)" read two ways:
#   generic         each stage's `questions`, phrasings that do not name what the view shows (a recipe
#                   without the key reads this)
#   stage_specific  each stage's `specific_questions`, phrasings about that stage's own anatomy (shipped:
#                   it raised the stage and API answers and closed-loop rag@2 on two subject seeds)
# Dataset A and the frames do not depend on it (Top@k is the same bits); it changes what the projector
# pretrains on and the language model's text. The ablation is in experiments/README.md.
b_questions: stage_specific
dataset_b:
  Examine CCA proximal:
    questions:
      - What anatomical structures are visible in this ultrasound image?
      - Describe the anatomy shown in this transverse carotid ultrasound frame.
      - Which structures can you identify in this image of the neck?
      - What does this ultrasound frame show?
    specific_questions:      # b_questions: stage_specific
      - Describe the common carotid artery and the tissue beside it near the base of the neck in this frame.
      - Is the thyroid lobe in view next to the carotid lumen in this image, and what does the lumen look like?
      - What does the proximal common carotid artery look like in this transverse frame?
    answer: >-
      A transverse view of the proximal common carotid artery: a single round anechoic lumen with a bright
      vessel wall, and the homogeneous, finely echogenic thyroid lobe next to it on the medial side.
  Examine CCA distal:
    questions:
      - What anatomical structures are visible in this ultrasound image?
      - Describe the anatomy shown in this transverse carotid ultrasound frame.
      - Which structures can you identify in this image of the neck?
      - What does this ultrasound frame show?
    specific_questions:      # b_questions: stage_specific
      - Describe the common carotid artery below the bulb in this transverse frame.
      - Is the thyroid still in view beside the carotid lumen here, and what covers the artery?
      - What does the distal common carotid artery look like in this frame?
    answer: >-
      A transverse view of the distal common carotid artery: a single round anechoic lumen with a bright
      wall under the sternocleidomastoid muscle; the thyroid is no longer in view.
  Examine bifurcation:
    questions:
      - What anatomical structures are visible in this ultrasound image?
      - Describe the anatomy shown in this transverse carotid ultrasound frame.
      - Which structures can you identify in this image of the neck?
      - What does this ultrasound frame show?
    specific_questions:      # b_questions: stage_specific
      - Describe the carotid bulb in this transverse frame.
      - Has the carotid lumen started to widen or divide in this image?
      - What does the lumen look like where the common carotid artery begins to divide?
    answer: >-
      The carotid bulb: the lumen is dilated and becomes oval as it starts to divide toward the internal
      and external carotid arteries.
  Transverse scan completed:
    questions:
      - What anatomical structures are visible in this ultrasound image?
      - Describe the anatomy shown in this transverse carotid ultrasound frame.
      - Which structures can you identify in this image of the neck?
      - What does this ultrasound frame show?
    specific_questions:      # b_questions: stage_specific
      - Describe the internal and external carotid arteries above the flow divider in this frame.
      - How many lumens are in view in this image, and what separates them?
      - What do the carotid branches look like above the bifurcation in this transverse frame?
    answer: >-
      Two separate anechoic lumens, the internal and the external carotid artery, divided by a clear
      echogenic wall above the flow divider.
  Return to carotid bulb:
    questions:
      - What anatomical structures are visible in this ultrasound image?
      - Describe the anatomy shown in this transverse carotid ultrasound frame.
      - Which structures can you identify in this image of the neck?
      - What does this ultrasound frame show?
    specific_questions:      # b_questions: stage_specific
      - Describe the two carotid branches as the probe moves back toward the bifurcation.
      - Are the internal and external carotid lumens approaching each other in this image?
      - What do the carotid branches look like just above the bulb in this frame?
    answer: >-
      The internal and external carotid arteries close together, their lumens approaching each other
      toward the bifurcation.
  Return completed:
    questions:
      - What anatomical structures are visible in this ultrasound image?
      - Describe the anatomy shown in this transverse carotid ultrasound frame.
      - Which structures can you identify in this image of the neck?
      - What does this ultrasound frame show?
    specific_questions:      # b_questions: stage_specific
      - Describe the carotid bulb the probe has returned to in this frame.
      - Have the two branches merged into one lumen in this image?
      - What does the lumen look like at the bulb after the return?
    answer: >-
      The carotid bulb in transverse view: the two branches have merged into one wide oval lumen of the
      common carotid artery.
  Rotate to longitudinal view:
    questions:
      - What anatomical structures are visible in this ultrasound image?
      - Describe the anatomy shown in this ultrasound frame.
      - Which structures can you identify in this image of the neck?
      - What does this ultrasound frame show?
    specific_questions:      # b_questions: stage_specific
      - Describe how the carotid lumen is cut while the probe turns in this frame.
      - Is the carotid lumen round, or cut obliquely, in this image?
      - What does the artery look like in this oblique section?
    answer: >-
      An oblique section of the carotid artery: the lumen is cut at an angle and appears as an elongated
      ellipse that widens as the probe turns.
  Longitudinal scan completed:
    questions:
      - What anatomical structures are visible in this ultrasound image?
      - Describe the anatomy shown in this ultrasound frame.
      - Which structures can you identify in this image of the neck?
      - What does this ultrasound frame show?
    specific_questions:      # b_questions: stage_specific
      - Describe the carotid artery in this longitudinal section.
      - Do the carotid walls run across the image as two parallel lines in this frame?
      - What does the artery look like along its length in this view?
    answer: >-
      A longitudinal section of the carotid artery: the lumen runs across the image as a dark band between
      two bright parallel walls.

# Dataset C (instruction tuning): three turns over the window's two images (first, then last) and
# the previous stage. "{previous_stage}" is replaced by the previous stage's name.
dataset_c:
  stage_questions:
    - "These are two ultrasound images from a robotic carotid scan, the earlier one first. The previous stage was: {previous_stage}. What is the current stage?"
    - "You see an earlier and the current frame of a carotid ultrasound examination. Previous stage: {previous_stage}. Which stage of the examination is this?"
    - "Given the two frames and the previous stage ({previous_stage}), which workflow stage is the probe in now?"
  explanation_questions:
    - Why?
    - What in the image tells you that?
    - Explain your answer.
  api_questions:
    - What is the next API?
    - Which probe motion comes next?
    - What should the robot do next?
  no_previous_stage: No previous stage
  contexts_k: 2               # retrieved contexts per sample (filled later by the retriever)
