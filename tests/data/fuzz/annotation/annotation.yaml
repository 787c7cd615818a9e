format: ragruss.annotation
format_version: 1
subject: vol_000
workflow: carotid
labels: {lumen: 1, thyroid: 5, jugular: 2}
waypoints:
  - {stage: Examine CCA proximal, position_mm: [1.0, 0.0, 3.5], rotation_deg: 0}
  - {stage: Examine CCA distal, position_mm: [1.0, 2.0, 3.5], rotation_deg: 0}
  - {stage: Examine bifurcation, position_mm: [1.0, 4.0, 3.5], rotation_deg: 0}
  - {stage: Transverse scan completed, position_mm: [1.0, 6.0, 3.5], rotation_deg: 0}
  - {stage: Return to carotid bulb, position_mm: [1.0, 8.0, 3.5], rotation_deg: 0}
  - {stage: Return completed, position_mm: [1.0, 10.0, 3.5], rotation_deg: 0}
  - {stage: Rotate to longitudinal view, position_mm: [1.0, 12.0, 3.5], rotation_deg: 90}
  - {stage: Longitudinal scan completed, position_mm: [1.0, 14.0, 3.5], rotation_deg: 90}
centreline: [[0, 0, 0], [0, 1, 2.5]]
