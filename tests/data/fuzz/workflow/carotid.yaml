# The carotid examination workflow (DESIGN section 1): the one source of stage names, explanations,
# next APIs, stage embeddings and probe motions. A new examination is a new file of this shape.
format: ragruss.workflow
format_version: 1
name: carotid
embedding_dim: 16
no_previous_stage_fill: 0.0      # "No previous stage" (the first step) embeds as all zeros
apis:
  - name: tracking forward
    motion: translate
    direction: 1                 # +1 = cranial, along the vessel
    step_mm: 1.0
    first_step_mm: 1.0
  - name: tracking backward
    motion: translate
    direction: -1
    first_step_mm: 2.0           # first step of the return
    step_mm: 1.5
  - name: rotation clockwise
    motion: rotate
    step_deg: 10.0
    max_deg: 90.0
  - name: stop
    motion: stop
stages:
  - name: Examine CCA proximal
    explanation: Thyroid is near the CCA
    next_api: tracking forward
    phase: forward
    embedding_fill: 0.1
  - name: Examine CCA distal
    explanation: Thyroid is not visible
    next_api: tracking forward
    phase: forward
    embedding_fill: 0.2
  - name: Examine bifurcation
    explanation: The carotid bulb is reached and the lumen starts diverging into ECA and ICA
    next_api: tracking forward
    phase: forward
    embedding_fill: 0.4
  - name: Transverse scan completed
    explanation: The lumen is clearly divided into ICA and ECA
    next_api: tracking backward
    phase: forward
    embedding_fill: 0.5
  - name: Return to carotid bulb
    explanation: ICA and ECA gradually converge into a single lumen
    next_api: tracking backward
    phase: return
    embedding_fill: 0.6
  - name: Return completed
    explanation: ICA and ECA have converged into the CCA at the carotid bulb
    next_api: rotation clockwise
    phase: return
    embedding_fill: 0.7
  - name: Rotate to longitudinal view
    explanation: The cross-section changes from elliptical to elongated
    next_api: rotation clockwise
    phase: rotation
    embedding_fill: 0.8
  - name: Longitudinal scan completed
    explanation: The longitudinal section of the carotid artery is clearly visualized
    next_api: stop
    phase: longitudinal
    embedding_fill: 0.9
