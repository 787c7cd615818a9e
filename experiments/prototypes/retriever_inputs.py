#!/usr/bin/python3
"""Prototype: which extra retriever inputs raise Top@k on a finished `ragruss run` folder?

The retriever of the embedded default (configs/train/retriever_tiny.yaml: ResMLP 512 x 2 blocks -> 256,
triplet margin 0.75 with one of the 20 triplets per anchor per epoch, stage-proxy term 0.25 at scale 16,
AdamW lr 3e-4, weight decay 1e-5, batch 32, 20 epochs, cosine with 10 % warm-up) re-implemented in
PyTorch on the run's own files (dataset/frames.h5, dataset/a.h5, features/features.h5), so that an input
can be tried in minutes before it is built into lib/rag. It scores the test windows against the
training database by cosine top-2, macro-averaged over stages, as `ragruss eval-topk` does.

Inputs (--variant); every one ends with the previous stage's 16-d workflow embedding:
  base       [CLS(I_t), CLS(I_t-D)]                        the paper's input (DESIGN section 7)
  ref        base + CLS(I_ref)                             I_ref: the subject's first-waypoint frame (scan 0,
                                                           step 0), the closed loop's I_0
  diff       base + CLS(I_t) - CLS(I_ref)
  gated      base + (CLS(I_t) - CLS(I_ref)) while the previous stage is 1-3, zeros after
  hist4      base + CLS of the frame 4 steps before I_t-D in the same scan (clamped to its start)
  hist8      base + CLS of the frame 8 steps before I_t-D
  patchmean  base + the mean of the 49 second-last-layer patch tokens of I_t and of I_t-D
  patchgrid  base + 9 region means of I_t's and I_t-D's patch tokens (7 x 7 grid, 3 x 3 windows,
             stride 2, averaged over channels)
  oracle_win base + 10 log(area(I_t) / area(I_t-D)) and the lumen's component count of both frames, from
             the true lumen masks (frames.h5 lumen_area_mm2): an upper bound, not an input a deployed
             system has
  oracle_ref oracle_win + 10 log(area(I_t) / area(I_ref)): the dilation against the examination's own
             CCA (I_ref as for `ref`)

--boundary-triplets P: for an anchor whose current frame is at most 2 steps from a stage boundary of its
scan (experiments/prototypes/answer_errors.py's distance), with probability P per epoch the positive is a
window of its stage and the negative one of an adjacent stage, both from other subjects and both at most
2 steps from a boundary: hard pairs at the transitions, where the open-loop errors are.

--aux-dilation W: a linear head on the retriever's embedding regresses the window's log2 lumen-area ratio
(frames.h5 lumen_area_mm2, in units of 0.5 and clipped to [-1, 1], as pretrain-encoder's dilation term),
weight W, over the training windows whose two frames show lumen: asks the embedding, and so the cosine,
to keep the dilation that the features carry (experiments/history.md, the from-scratch dilation encoder).

The oracle variants need frames.h5 with lumen_area_mm2 (`ragruss demos` since commit 6bf5180);
--areas RUN takes it from another run of the same volunteers and demonstrations.

  /usr/bin/python3 experiments/prototypes/retriever_inputs.py runs/demo --variant patchmean --seed 1
prints one line: Top@1 / Top@2 average and per stage (Top@1 / Top@2), and Top@1 over the test windows whose
current frame is 1, 2 or 3+ steps from a stage boundary. One thread; about 3 minutes. Run it from this folder
(it imports answer_errors.py).
"""
import argparse
import math

import h5py
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

VARIANTS = ["base", "ref", "diff", "gated", "hist4", "hist8", "patchmean", "patchgrid", "oracle_win", "oracle_ref"]
STAGE_EMBEDDING = [0.1, 0.2, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]  # configs/workflow/carotid.yaml, all 16 entries
SHORT = ["prox", "dist", "bif", "TC", "RtB", "RC", "Rot", "LC"]


class Block(nn.Module):
    def __init__(self, w):
        super().__init__()
        self.norm, self.fc1, self.fc2 = nn.LayerNorm(w), nn.Linear(w, w), nn.Linear(w, w)

    def forward(self, x):
        return x + self.fc2(F.gelu(self.fc1(self.norm(x))))


class ResMlp(nn.Module):
    def __init__(self, d):
        super().__init__()
        self.inp, self.blocks, self.out = nn.Linear(d, 512), nn.Sequential(Block(512), Block(512)), nn.Linear(512, 256)

    def forward(self, x):
        return F.normalize(self.out(F.gelu(self.blocks(self.inp(x)))), dim=1)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", help="a finished run folder of experiments/demo.yaml (holds dataset/ and features/)")
    ap.add_argument("--variant", choices=VARIANTS, default="base")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--epochs", type=int, default=20)
    ap.add_argument("--boundary-triplets", type=float, default=0.0, metavar="P")
    ap.add_argument("--areas", help="a run of the same frames whose dataset/frames.h5 has lumen_area_mm2")
    ap.add_argument("--ensemble", type=int, default=1, metavar="N",
                    help="train N retrievers (seeds seed .. seed + N - 1) and rank by their mean cosine; each "
                         "member's own Top@1 / Top@2 is printed too")
    ap.add_argument("--aux-dilation", type=float, default=0.0, metavar="W")
    args = ap.parse_args()
    variant = args.variant
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)

    fr = h5py.File(f"{args.run}/dataset/frames.h5", "r")
    a = h5py.File(f"{args.run}/dataset/a.h5", "r")
    feat = h5py.File(f"{args.run}/features/features.h5", "r")
    cls = torch.from_numpy(feat["cls"][:])
    extra = None
    if variant.startswith("patch"):
        patches = torch.from_numpy(feat["patches"][:])  # (frames, 49, width)
        if variant == "patchmean":
            extra = patches.mean(1)
        else:
            grid = patches.view(-1, 7, 7, patches.shape[2]).permute(0, 3, 1, 2)
            extra = F.avg_pool2d(grid, 3, 2).mean(1).flatten(1)
        del patches
    subj, scan, step = fr["subject"][:], fr["scan"][:], fr["step"][:]
    # frames.h5 with lumen_area_mm2 (the oracle variants, --aux-dilation)
    af = h5py.File(f"{args.areas or args.run}/dataset/frames.h5", "r")
    if variant.startswith("oracle"):
        assert af["lumen_area_mm2"].shape[0] == len(subj), "the areas are of other frames"
        log_area = torch.from_numpy(np.log(np.maximum(af["lumen_area_mm2"][:].astype(np.float32), 1e-3)))
        components = torch.from_numpy(af["lumen_components"][:].astype(np.float32))
    ref_of_subject = {s: np.where((subj == s) & (scan == 0) & (step == 0))[0][0] for s in np.unique(subj)}
    frame_at = {(subj[i], scan[i], step[i]): i for i in range(len(subj))}
    emb = torch.zeros(9, 16)  # row 0: no previous stage
    for i, v in enumerate(STAGE_EMBEDDING):
        emb[i + 1] = v

    def inputs(split):
        g = a[split]
        last, first = g["last_frame"][:], g["first_frame"][:]
        prev = torch.from_numpy(g["previous_stage"][:]).long()
        ref = np.array([ref_of_subject[subj[i]] for i in last])
        parts = [cls[last], cls[first]]
        if variant.startswith("hist"):
            back, start, sc = int(variant[4:]), g["start_step"][:], g["scan"][:]
            far = np.array([frame_at[(subj[l], sc[i], max(0, start[i] - back))] for i, l in enumerate(last)])
            parts.append(cls[far])
        if variant == "ref":
            parts.append(cls[ref])
        if extra is not None:
            parts += [extra[last], extra[first]]
        if variant == "diff":
            parts.append(cls[last] - cls[ref])
        if variant.startswith("oracle"):
            parts.append(torch.stack([10 * (log_area[last] - log_area[first]), components[last], components[first]], 1))
        if variant == "oracle_ref":
            parts.append(10 * (log_area[last] - log_area[ref]).unsqueeze(1))
        if variant == "gated":
            parts.append((cls[last] - cls[ref]) * (prev <= 3).float().unsqueeze(1))
        parts.append(emb[prev])
        return torch.cat(parts, 1), torch.from_numpy(g["stage"][:]).long()

    xtr, ytr = inputs("train")
    if args.aux_dilation > 0:
        area = af["lumen_area_mm2"][:].astype(np.float64)
        lf, ff = a["train/last_frame"][:], a["train/first_frame"][:]
        shown = (area[lf] > 0) & (area[ff] > 0)
        ratio = np.log2(np.maximum(area[lf], 1e-6) / np.maximum(area[ff], 1e-6)) / 0.5
        dil_target = torch.from_numpy(np.clip(ratio, -1, 1).astype(np.float32))
        dil_mask = torch.from_numpy(shown.astype(np.float32))
    xte, yte = inputs("test")
    trip = torch.from_numpy(a["train/triplets"][:])
    if args.boundary_triplets > 0:
        from answer_errors import boundary_distance
        dist = boundary_distance(f"{args.run}/dataset/frames.h5")[a["train/last_frame"][:]]
        tsub = a["train/subject"][:]
        near = np.where(dist <= 2)[0]
        pools = {k: near[ytr.numpy()[near] == k] for k in range(1, 9)}
    def train_member(member_seed):
        torch.manual_seed(member_seed)
        rng = np.random.default_rng(member_seed)
        model = ResMlp(xtr.shape[1])
        proxies = nn.Parameter(torch.randn(8, 256) * 0.1)
        head = nn.Linear(256, 1, bias=False)
        params = list(model.parameters()) + [proxies] + (list(head.parameters()) if args.aux_dilation > 0 else [])
        opt = torch.optim.AdamW(params, lr=3e-4, weight_decay=1e-5)
        n, bs = xtr.shape[0], 32
        total = (n // bs) * args.epochs
        warm = int(0.1 * total)

        def lr_at(t):
            if t < warm:
                return 3e-4 * (t + 1) / warm
            return 3e-4 * 0.5 * (1 + math.cos(math.pi * (t - warm) / max(1, total - warm)))

        t = 0
        for _ in range(args.epochs):
            perm = torch.from_numpy(rng.permutation(n))
            pick = torch.from_numpy(rng.integers(0, trip.shape[1], n))
            for b in range(n // bs):
                idx = perm[b * bs:(b + 1) * bs]
                tp = trip[idx, pick[idx]].clone()
                if args.boundary_triplets > 0:
                    for j, i in enumerate(idx.tolist()):
                        if dist[i] > 2 or rng.random() >= args.boundary_triplets:
                            continue
                        st_i = int(ytr[i])
                        pos = pools[st_i][tsub[pools[st_i]] != tsub[i]]
                        neg = np.concatenate([pools.get(st_i - 1, near[:0]), pools.get(st_i + 1, near[:0])])
                        neg = neg[tsub[neg] != tsub[i]]
                        if len(pos) and len(neg):
                            tp[j, 0] = int(rng.choice(pos))
                            tp[j, 1] = int(rng.choice(neg))
                ea, ep, en = model(xtr[idx]), model(xtr[tp[:, 0]]), model(xtr[tp[:, 1]])
                loss = F.relu((ea - ep).norm(dim=1) - (ea - en).norm(dim=1) + 0.75).mean()
                loss = loss + 0.25 * F.cross_entropy(16 * ea @ F.normalize(proxies, dim=1).t(), ytr[idx] - 1)
                if args.aux_dilation > 0:
                    err = F.smooth_l1_loss(head(ea).squeeze(1), dil_target[idx], reduction="none")
                    loss = loss + args.aux_dilation * (err * dil_mask[idx]).sum() / dil_mask[idx].sum().clamp(min=1)
                for group in opt.param_groups:
                    group["lr"] = lr_at(t)
                opt.zero_grad()
                loss.backward()
                opt.step()
                t += 1
        model.eval()
        with torch.no_grad():
            return model(xte) @ model(xtr).t()

    sims = []
    for m in range(args.ensemble):
        sims.append(train_member(args.seed + m))
        if args.ensemble > 1:
            one = ytr[sims[-1].topk(2, dim=1).indices]
            p1 = np.mean([(one[:, 0] == yte)[yte == k].float().mean().item() * 100 for k in range(1, 9)])
            p2 = np.mean([((one[:, 0] == yte) | (one[:, 1] == yte))[yte == k].float().mean().item() * 100
                          for k in range(1, 9)])
            print(f"  member seed {args.seed + m}: Top@1 {p1:.1f} Top@2 {p2:.1f}", flush=True)
    sim = torch.stack(sims).mean(0)
    st = ytr[sim.topk(2, dim=1).indices]
    top1 = st[:, 0] == yte
    top2 = top1 | (st[:, 1] == yte)
    per = [(top1[yte == k].float().mean().item() * 100, top2[yte == k].float().mean().item() * 100) for k in range(1, 9)]
    from answer_errors import boundary_distance
    test_dist = np.minimum(boundary_distance(f"{args.run}/dataset/frames.h5")[a["test/last_frame"][:]], 3)
    near = " ".join(f"d{d}{'+' if d == 3 else ''} {top1[torch.from_numpy(test_dist == d)].float().mean().item() * 100:.1f}"
                    for d in (1, 2, 3))
    print(f"{variant} seed {args.seed} ensemble {args.ensemble} epochs {args.epochs} boundary triplets {args.boundary_triplets} "
          f"aux dilation {args.aux_dilation}: "
          f"Top@1 {np.mean([p[0] for p in per]):.1f} Top@2 {np.mean([p[1] for p in per]):.1f} | " +
          " ".join(f"{name} {p[0]:.0f}/{p[1]:.0f}" for name, p in zip(SHORT, per)) +
          f" | Top@1 over windows by steps to a boundary: {near}", flush=True)


if __name__ == "__main__":
    main()
