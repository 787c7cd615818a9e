#!/usr/bin/python3
"""Where a finished run's open-loop stage errors lie: how far each answered window is from a stage boundary.

For every eval-answers prompt (RUN/eval_answers/generations.jsonl), the window's current frame (the second
of its `frames` in RUN/icl/c_test.jsonl) is placed on its demonstration scan (RUN/dataset/frames.h5: subject,
scan, step, stage), and its distance is the number of steps to the nearest frame of that scan with another
stage (1: the frame is the first or last of its stage in the scan). Prints, per row of answers.md (k and
decoding), the windows and the stage accuracy at distance 1, 2 and 3 or more, and where the errors are.

  /usr/bin/python3 experiments/prototypes/answer_errors.py RUN [RUN ...] [--answers DIR]

--answers DIR reads generations.jsonl from DIR instead of RUN/eval_answers (one RUN only).
"""
import argparse
import collections
import json

import h5py
import numpy as np


def boundary_distance(frames_file):
    f = h5py.File(frames_file, "r")
    subject, scan, step, stage = f["subject"][:], f["scan"][:], f["step"][:], f["stage"][:]
    dist = np.full(len(stage), 99, dtype=np.int64)
    groups = collections.defaultdict(list)
    for i in range(len(stage)):
        groups[(subject[i], scan[i])].append(i)
    for rows in groups.values():
        rows = sorted(rows, key=lambda i: step[i])
        st = stage[rows]
        change = [j for j in range(1, len(rows)) if st[j] != st[j - 1]]  # boundary between j - 1 and j
        for j, i in enumerate(rows):
            d = [j - c + 1 if j >= c else c - j for c in change]
            if d:
                dist[i] = min(d)
    return dist


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", help="finished experiments/demo.yaml run folders")
    ap.add_argument("--answers", help="an eval-answers output folder to read instead of RUN/eval_answers")
    args = ap.parse_args()
    for run in args.runs:
        dist = boundary_distance(f"{run}/dataset/frames.h5")
        current = {}
        for line in open(f"{run}/icl/c_test.jsonl"):
            s = json.loads(line)
            current[s["id"]] = s["frames"][1]
        tally = collections.defaultdict(lambda: collections.Counter())
        for line in open(f"{args.answers or run + '/eval_answers'}/generations.jsonl"):
            g = json.loads(line)
            row = str(g["k"]) + ("" if g["decoding"] == "free" else "+" + g["decoding"])
            d = min(int(dist[current[g["id"]]]), 3)
            tally[row][(d, "n")] += 1
            tally[row][(d, "right")] += g["parsed_stage"] == g["stage"]
        print(run)
        for row, t in tally.items():
            n = sum(t[(d, "n")] for d in (1, 2, 3))
            wrong = n - sum(t[(d, "right")] for d in (1, 2, 3))
            cells = []
            for d, name in ((1, "1"), (2, "2"), (3, "3+")):
                m = t[(d, "n")]
                acc = 100.0 * t[(d, "right")] / m if m else float("nan")
                cells.append(f"{name}: {m} windows, {acc:.1f} % right, {m - t[(d, 'right')]} wrong")
            print(f"  k = {row}: {n} windows, {wrong} wrong | " + " | ".join(cells))


if __name__ == "__main__":
    main()
