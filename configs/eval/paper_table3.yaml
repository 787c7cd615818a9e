# The paper's closed-loop results (Table III: 4 test volumes of real volunteers; stages 4, 6 and 8 pass /
# fail per volume, so multiples of 25; the average is over the six columns). `ragruss evaluate` prints
# each row beside our row of the same `mode`. Ours runs on synthetic volunteers: compare shape, not value.
format: ragruss.reference_table
format_version: 1
source: RAG-RUSS paper, Table III (4 real test volumes)
columns: [Examine CCA proximal, Examine CCA distal, Examine bifurcation, Transverse scan completed, Return completed,
          Longitudinal scan completed]
rows:
  - {mode: rag-only, label: RAG only, values: [96.5, 82.3, 84.3, 50.0, 25.0, 50.0], average: 64.7}
  - {mode: vlm-only, label: VLM only, values: [92.6, 93.3, 69.2, 75.0, 50.0, 50.0], average: 71.7}
  - {mode: rag@1, label: RAG-RUSS@1, values: [69.9, 92.1, 53.6, 50.0, 75.0, 75.0], average: 69.3}
  - {mode: rag@2, label: RAG-RUSS@2, values: [97.8, 95.0, 81.7, 100.0, 25.0, 75.0], average: 79.1}
