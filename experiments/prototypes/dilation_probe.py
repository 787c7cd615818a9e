"""How well a run's frozen features encode the lumen's dilation within a retriever window.

A ridge regression from CLS(I_t) - CLS(I_t-D) to log2(area(I_t) / area(I_t-D)) (frames.h5
lumen_area_mm2), fit on dataset A's training windows and scored (R^2) on its test windows, over the
windows whose two frames are in a translating phase and show lumen; also R^2 on the test windows of
the forward stages 2-3 alone, where the bulb's onset is decided. Reads <run>/dataset/{a.h5,frames.h5}
and <run>/features/features.h5 (RUN:OTHER reads OTHER's features.h5 instead, for a run of the same
volunteers and demonstrations whose frames.h5 predates the lumen_area_mm2 column).

  /usr/bin/python3 experiments/prototypes/dilation_probe.py RUN[:OTHER] [RUN[:OTHER] ...]
"""
import sys

import h5py
import numpy as np


def windows(a, split, area, phase):
    first = a[split + "/first_frame"][:]
    last = a[split + "/last_frame"][:]
    stage = a[split + "/stage"][:]
    moving = np.isin(phase[first], (0, 1)) & np.isin(phase[last], (0, 1))
    ok = moving & (area[first] > 0) & (area[last] > 0)
    return first[ok], last[ok], stage[ok]


def r2(y, p):
    return 1.0 - np.sum((y - p) ** 2) / max(np.sum((y - y.mean()) ** 2), 1e-12)


def probe(run, features_run, ridge=1.0):
    frames = h5py.File(run + "/dataset/frames.h5", "r")
    area = frames["lumen_area_mm2"][:].astype(np.float64)
    phase = frames["phase"][:]
    cls = h5py.File(features_run + "/features/features.h5", "r")["cls"][:].astype(np.float64)
    assert cls.shape[0] == area.shape[0], "the features are of other frames"
    a = h5py.File(run + "/dataset/a.h5", "r")
    out = {}
    fit = None
    for split in ("train", "test"):
        first, last, stage = windows(a, split, area, phase)
        x = cls[last] - cls[first]
        y = np.log2(area[last] / area[first])
        if split == "train":
            mu = x.mean(0)
            sd = x.std(0) + 1e-6
            z = (x - mu) / sd
            w = np.linalg.solve(z.T @ z + ridge * np.eye(z.shape[1]), z.T @ (y - y.mean()))
            fit = (mu, sd, w, y.mean())
        mu, sd, w, y0 = fit
        p = ((x - mu) / sd) @ w + y0
        out[split] = r2(y, p)
        if split == "test":
            bulb = np.isin(stage, (2, 3))
            out["test stages 2-3"] = r2(y[bulb], p[bulb])
            out["test windows"] = int(len(y))
    return out


if __name__ == "__main__":
    for arg in sys.argv[1:]:
        run, _, other = arg.partition(":")
        result = probe(run, other or run)
        print(arg, {k: round(v, 3) if isinstance(v, float) else v for k, v in result.items()})
