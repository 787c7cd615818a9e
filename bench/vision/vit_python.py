"""The bench_vit architecture in plain PyTorch (CLIP ViT-B/32 vision tower through hidden_states[-2]),
timed the same way, printed next to bench_vit's JSON results.

usage: vit_python.py THREADS BATCH OURS.json
"""
import json
import re
import sys
import time

import torch
import torch.nn as nn

D, LAYERS, HEADS, MLP, PATCH, IMAGE = 768, 12, 12, 3072, 32, 224
RUN_LAYERS = LAYERS - 1  # hidden_states[-2]
MIN_TIME_S = 5.0


class Layer(nn.Module):
    def __init__(self):
        super().__init__()
        self.layer_norm1, self.layer_norm2 = nn.LayerNorm(D), nn.LayerNorm(D)
        self.q, self.k, self.v, self.o = (nn.Linear(D, D) for _ in range(4))
        self.fc1, self.fc2 = nn.Linear(D, MLP), nn.Linear(MLP, D)

    def forward(self, x):
        b, t, _ = x.shape
        h = self.layer_norm1(x)
        hd = D // HEADS
        q = (self.q(h) * hd ** -0.5).view(b, t, HEADS, hd).transpose(1, 2)
        k = self.k(h).view(b, t, HEADS, hd).transpose(1, 2)
        v = self.v(h).view(b, t, HEADS, hd).transpose(1, 2)
        a = torch.softmax(q @ k.transpose(-1, -2), dim=-1) @ v
        x = x + self.o(a.transpose(1, 2).reshape(b, t, D))
        h = self.fc1(self.layer_norm2(x))
        h = h * torch.sigmoid(1.702 * h)  # quick_gelu
        return x + self.fc2(h)


class Vit(nn.Module):
    def __init__(self):
        super().__init__()
        self.patch_embedding = nn.Conv2d(3, D, PATCH, PATCH, bias=False)
        self.class_embedding = nn.Parameter(torch.randn(D))
        self.position_embedding = nn.Embedding((IMAGE // PATCH) ** 2 + 1, D)
        self.pre_layrnorm = nn.LayerNorm(D)
        self.layers = nn.ModuleList(Layer() for _ in range(LAYERS))

    def forward(self, x, layers=RUN_LAYERS):
        e = self.patch_embedding(x).flatten(2).transpose(1, 2)
        h = torch.cat([self.class_embedding.to(e.dtype).expand(x.shape[0], 1, -1), e], 1)
        h = self.pre_layrnorm(h + self.position_embedding.weight.to(e.dtype))
        for layer in self.layers[:layers]:
            h = layer(h)
        return h


def time_forward(model, x, layers=RUN_LAYERS, min_time=MIN_TIME_S):
    """(wall s, process CPU s) per forward pass."""
    model(x, layers)  # warm-up
    n, start, cpu_start = 0, time.perf_counter(), time.process_time()
    while True:
        model(x, layers)
        n += 1
        elapsed = time.perf_counter() - start
        if elapsed >= min_time:
            return elapsed / n, (time.process_time() - cpu_start) / n


def bf16_gemm_gflops():
    a, w = torch.randn(64, D, dtype=torch.bfloat16), torch.randn(D, D, dtype=torch.bfloat16)
    torch.nn.functional.linear(a, w)
    start = time.perf_counter()
    for _ in range(3):
        torch.nn.functional.linear(a, w)
    return 3 * 2 * 64 * D * D / (time.perf_counter() - start) / 1e9


# Google Benchmark appends the run's settings to the registered name:
# "BM_VitB32/fp32/min_time:5.000/process_time/real_time" was registered as "BM_VitB32/fp32".
SETTINGS = re.compile(r"/(min_time:[^/]*|min_warmup_time:[^/]*|iterations:\d+|repeats:\d+|threads:\d+|"
                      r"process_time|real_time|manual_time)(?=/|$)")


def read_ours(path, batch):
    """bench_vit's rows BM_VitB32/fp32 and BM_VitB32/bf16, each matched by its full registered name:
    precision -> (images/s, CPU s per image, label). Exits when a row is missing or appears twice."""
    with open(path) as f:
        rows = [b for b in json.load(f)["benchmarks"] if b.get("run_type", "iteration") == "iteration"]
    ours = {}
    for precision in ("fp32", "bf16"):
        name = f"BM_VitB32/{precision}"
        found = [b for b in rows if SETTINGS.sub("", b["name"]) == name]
        if len(found) != 1:
            sys.exit(f"vit_python: {len(found)} rows named {name} in {path} (expected exactly one; rows: "
                     f"{', '.join(b['name'] for b in rows) or 'none'})")
        b = found[0]
        # cpu_time: process CPU time per iteration (all threads), in the benchmark's time unit (ms).
        ours[precision] = (b["items_per_second"], b["cpu_time"] / 1000.0 / batch, b.get("label", ""))
    return ours


def main():
    threads, batch, ours_json = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
    ours = read_ours(ours_json, batch)  # before the minutes of Python timing
    torch.set_num_threads(threads)
    torch.manual_seed(11)
    rows = {}
    with torch.inference_mode():
        model = Vit().eval()
        x = torch.randn(batch, 3, IMAGE, IMAGE)
        wall, cpu = time_forward(model, x)
        rows["fp32"] = (batch / wall, cpu / batch, "")
        model = model.to(torch.bfloat16)
        if bf16_gemm_gflops() > 5.0:
            wall, cpu = time_forward(model, x.to(torch.bfloat16))
            rows["bf16"] = (batch / wall, cpu / batch, "")
        else:
            # libtorch's bf16 GEMM is a scalar fallback on this CPU (no AVX512): a full batch would take
            # minutes. Time a 2-image batch through 0 and 1 layers and extrapolate to RUN_LAYERS.
            xs = x[:2].to(torch.bfloat16)
            w0, c0 = time_forward(model, xs, 0, 1.0)
            w1, c1 = time_forward(model, xs, 1, 1.0)
            rows["bf16"] = (2 / (w0 + RUN_LAYERS * (w1 - w0)), (c0 + RUN_LAYERS * (c1 - c0)) / 2,
                            "extrapolated: 2 images, 1 layer")

    print(f"ViT-B/32 to hidden_states[-2], batch {batch}, {threads} threads")
    print("images/s (wall clock) and CPU seconds per image (all threads; fairer when the machine is shared)")
    print(f"{'precision':<10} {'C++ img/s':>10} {'Python img/s':>13} {'ratio':>6} {'C++ CPU s/img':>14} "
          f"{'Python CPU s/img':>17} {'ratio':>6}  notes")
    for p in ("fp32", "bf16"):
        c, py = ours[p], rows[p]
        print(f"{p:<10} {c[0]:>10.2f} {py[0]:>13.2f} {c[0] / py[0]:>5.2f}x {c[1]:>14.3f} {py[1]:>17.3f} "
              f"{py[1] / c[1]:>5.2f}x  C++: {c[2]}; Python: {py[2] or 'full batch'}")


if __name__ == "__main__":
    main()
