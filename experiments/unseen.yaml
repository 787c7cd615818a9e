# (ours) A finished run's bundle in the closed loop on 16 volunteers that no recipe trains, tests or
# pretrains on (phantom seed 11): four times the paper protocol's four test volunteers, so two recipes
# can be told apart. On four volunteers one early or late step (a stage entered one frame early, a stop
# one rotation short) moves the average by about 4 points, and the recipes here differ by less. This
# is beside the paper's table, not in its place: the paper's number is the run's own evaluate step.
#   ragruss run experiments/unseen.yaml --set steps.bundle.path=runs/demo/export --set name=unseen_demo
#   ragruss run experiments/unseen.yaml --set steps.bundle.path=runs/demo_seed5/export --set name=unseen_demo_seed5
# The volunteers are the same for every bundle (phantom seed 11 is nobody's cohort: 0 and 5 are the
# experiments', 1 the encoder's, 2 and 3 development's), so every run of this file scores on one set.
format: ragruss.experiment
format_version: 1
name: unseen
params:
  seed: 11                    # the unseen volunteers (phantom seed)
steps:
  phantom:
    command: phantom
    args: {subjects: 16, preset: default, seed: "${params.seed}"}
  bundle:
    path: runs/demo/export    # an export step's folder (it holds bundle/)
  evaluate:
    command: evaluate
    # (ours) the paper's mode, the two-answer confirmation, and stage-consistent answers with only the
    # changes of motion confirmed: the modes the recipes are ranked by.
    args: {bundle: "${bundle}/bundle", subjects: "${phantom}", modes: "rag@2,rag@2+confirm,rag@2+consistent+confirm-motion"}
