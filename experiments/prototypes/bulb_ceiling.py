#!/usr/bin/python3
"""How much of the bulb's onset the true lumen area shows, and how much of it the frozen features carry.

1. Ceiling of the closed loop's bifurcation column for a detector that reads the true lumen mask: on each
   complete demonstration scan of the test subjects (RUN/demos/<subject>/frames.h5, forward phase), the
   baseline is the median lumen area of the scan's "Examine CCA distal" frames; the detector enters the
   bifurcation at the first "Examine bifurcation" frame whose area is at least T x the baseline (or whose
   lumen has split). The share of the stage's frames from there on is what the column could score with
   perfect timing otherwise. Printed per subject and averaged, for T in 1.03, 1.05, 1.10, 1.20.
2. How much of the lumen area the run's frozen CLS features carry: a ridge regression from CLS to
   log(area) over the forward frames of stages 1-3, fit on the training subjects and scored on the test
   subjects (R^2; RMSE overall and after removing each test subject's mean offset).

Needs frames.h5 with lumen_area_mm2 (`ragruss demos` since commit 6bf5180).

  /usr/bin/python3 experiments/prototypes/bulb_ceiling.py RUN [--features OTHER_RUN]

--features OTHER_RUN reads OTHER_RUN/features/features.h5 (a run of the same volunteers and demonstrations).
"""
import argparse

import h5py
import numpy as np

THRESHOLDS = (1.03, 1.05, 1.10, 1.20)
DISTAL, BIFURCATION = 2, 3  # 1-based stage numbers of configs/workflow/carotid.yaml


def ceiling(run, subjects):
    rows = []
    for s in subjects:
        f = h5py.File(f"{run}/demos/{s}/frames.h5", "r")
        stage, area, phase = f["stage"][:], f["lumen_area_mm2"][:], f["phase"][:]
        components = f["lumen_components"][:]
        kinds, first, count = f["scans/kind"][:], f["scans/first_frame"][:], f["scans/frame_count"][:]
        shares = []
        for k in range(len(kinds)):
            if kinds[k] not in (b"complete", "complete"):
                continue
            idx = np.arange(first[k], first[k] + count[k])
            idx = idx[phase[idx] == 0]
            base = np.median(area[idx[stage[idx] == DISTAL]])
            bulb = idx[stage[idx] == BIFURCATION]
            share = []
            for t in THRESHOLDS:
                seen = np.where((area[bulb] >= t * base) | (components[bulb] >= 2))[0]
                share.append((len(bulb) - (seen[0] if len(seen) else len(bulb))) / len(bulb))
            shares.append(share)
        rows.append(np.mean(shares, 0))
        print(f"  {s}: " + ", ".join(f"T {t:.2f} -> {100 * v:.0f}" for t, v in zip(THRESHOLDS, rows[-1])))
    print("  average: " + ", ".join(f"T {t:.2f} -> {100 * v:.1f}" for t, v in zip(THRESHOLDS, np.mean(rows, 0))))


def area_probe(run, features_run, ridge=1.0):
    fr = h5py.File(f"{run}/dataset/frames.h5", "r")
    area, phase, stage, split = fr["lumen_area_mm2"][:].astype(float), fr["phase"][:], fr["stage"][:], fr["split"][:]
    subject = fr["subject"][:]
    cls = h5py.File(f"{features_run}/features/features.h5", "r")["cls"][:].astype(float)
    assert cls.shape[0] == area.shape[0], "the features are of other frames"
    ok = (phase == 0) & (area > 0) & np.isin(stage, (1, 2, 3))
    tr, te = ok & (split == 0), ok & (split == 1)
    y = np.log(np.maximum(area, 1e-6))
    mu, sd = cls[tr].mean(0), cls[tr].std(0) + 1e-6
    z = (cls - mu) / sd
    w = np.linalg.solve(z[tr].T @ z[tr] + ridge * np.eye(z.shape[1]), z[tr].T @ (y[tr] - y[tr].mean()))
    p = z @ w + y[tr].mean()
    e = p[te] - y[te]
    within = np.concatenate([(p[te & (subject == s)] - y[te & (subject == s)]) -
                             (p[te & (subject == s)] - y[te & (subject == s)]).mean() for s in np.unique(subject[te])])
    r2 = 1 - np.sum(e ** 2) / np.sum((y[te] - y[te].mean()) ** 2)
    print(f"  CLS -> log(lumen area), forward stages 1-3, test subjects: R^2 {r2:.2f}, RMSE {np.sqrt(np.mean(e ** 2)):.3f}, "
          f"within subject {np.sqrt(np.mean(within ** 2)):.3f} (sd of log area {y[te].std():.3f})")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", help="a finished experiments/demo.yaml run folder")
    ap.add_argument("--features", help="another run of the same frames whose features to probe")
    args = ap.parse_args()
    fr = h5py.File(f"{args.run}/dataset/frames.h5", "r")
    names = [n.decode() if isinstance(n, bytes) else n for n in fr["subjects/name"][:]]
    test = [n for n, sp in zip(names, fr["subjects/split"][:]) if sp == 1]
    print(f"{args.run}: bifurcation frames from the first whose lumen area is >= T x the distal CCA's")
    ceiling(args.run, test)
    area_probe(args.run, args.features or args.run)


if __name__ == "__main__":
    main()
