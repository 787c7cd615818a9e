"""bench_vlm's three training steps in plain PyTorch, on the same model, batch shapes, optimiser and
threads, timed the same way (one AdamW step per iteration, wall clock, at least MIN_TIME seconds).

  LmStep        causal LM over text, every weight trains                    batch 8 x 256 tokens
  ProjectorStep projector only (128 -> D, GELU after both layers), LLM frozen  batch 8 x (49 visual + 64 text)
  FinetuneStep  projector + LoRA r 16 / alpha 32 / dropout 0.05 on q,k,v,o,gate,up,down, LLM frozen
                                                                             batch 4 x (6 x 49 visual + 200 text)

The LLaMA is written here (RMSNorm, rotate_half rotary, causal attention with an fp32 softmax,
SwiGLU, bias-free projections, untied lm_head) as lib/llm computes it, sized by
configs/models/llm_tiny.yaml with vocab_size 680, as bench_vlm.cpp.

usage: vlm_step.py run STEP THREADS [MIN_TIME_S]  -> one JSON line on stdout
       vlm_step.py flops STEP                      -> model FLOPs of one training step (JSON)
       vlm_step.py compare RESULTS_DIR             -> the side-by-side table of vlm_vs_python.sh's
         files there (vlm_<STEP>_{ours,python}.{json,time}); exits 1 on a missing or ambiguous row
Run by /usr/bin/python3 (it has torch); bench/vlm/vlm_vs_python.sh calls it.
"""
import json
import math
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
CONFIG = os.path.join(HERE, "..", "..", "configs", "models", "llm_tiny.yaml")
VOCAB = 680          # bench_vlm.cpp: tiny_config().vocab_size
VISION_DIM = 128     # bench_vlm.cpp: projector input_dim
LORA_R, LORA_ALPHA, LORA_DROPOUT = 16, 32.0, 0.05
TARGETS = ("q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj")
# name: (batch, text tokens, visual tokens, trains: "all" | "projector" | "lora")
STEPS = {
    "LmStep": (8, 256, 0, "all"),
    "ProjectorStep": (8, 64, 49, "projector"),
    "FinetuneStep": (4, 200, 6 * 49, "lora"),
}


def read_config(path=CONFIG):
    """The flat `key: value` YAML of llm_tiny.yaml (comments dropped)."""
    out = {}
    with open(path) as f:
        for line in f:
            line = line.split("#", 1)[0].strip()
            if not line or ":" not in line:
                continue
            k, v = (s.strip() for s in line.split(":", 1))
            try:
                out[k] = int(v)
            except ValueError:
                try:
                    out[k] = float(v)
                except ValueError:
                    out[k] = v
    out["vocab_size"] = VOCAB
    return out


def step_flops(name, c=None):
    """Model FLOPs of one training step: matrix products only (2 per multiply-add), forward + backward.
    Full training: 6 x params x tokens; frozen weights: 4 x (forward + activation gradients, no weight
    gradients); trainable adapters/projector: 6 x. Attention scores and values: 4 T^2 D per layer and
    sequence forward, 3x that with backward."""
    c = c or read_config()
    batch, text, visual, trains = STEPS[name]
    t = text + visual
    d, f, layers, v = c["hidden_size"], c["intermediate_size"], c["num_hidden_layers"], c["vocab_size"]
    dense = layers * (4 * d * d + 3 * d * f) + v * d  # projections + lm_head (the embedding is a lookup)
    attention = 3 * 4 * t * t * d * layers * batch
    projector = (VISION_DIM * d + d * d) * visual * batch
    lora = layers * LORA_R * (4 * (d + d) + 2 * (d + f) + (f + d)) * t * batch
    if trains == "all":
        return 6 * dense * t * batch + attention
    total = 4 * dense * t * batch + attention + 6 * projector
    return total + 6 * lora if trains == "lora" else total


def run(name, threads, min_time):
    import torch
    import torch.nn as nn
    import torch.nn.functional as F

    torch.set_num_threads(threads)
    torch.manual_seed(1)
    c = read_config()
    d, heads, f = c["hidden_size"], c["num_attention_heads"], c["intermediate_size"]
    hd = d // heads
    eps, theta = c["rms_norm_eps"], c["rope_theta"]
    batch, text, visual, trains = STEPS[name]

    class RMSNorm(nn.Module):
        def __init__(self):
            super().__init__()
            self.weight = nn.Parameter(torch.ones(d))

        def forward(self, x):
            return self.weight * (x * torch.rsqrt(x.pow(2).mean(-1, keepdim=True) + eps))

    class Proj(nn.Module):
        """Bias-free projection, with an optional LoRA adapter (B starts at zero, as PEFT)."""

        def __init__(self, i, o):
            super().__init__()
            self.weight = nn.Parameter(torch.randn(o, i) / math.sqrt(i))
            self.lora_A = self.lora_B = None

        def add_lora(self):
            i, o = self.weight.shape[1], self.weight.shape[0]
            self.lora_A = nn.Parameter(torch.randn(LORA_R, i) / math.sqrt(i))
            self.lora_B = nn.Parameter(torch.zeros(o, LORA_R))

        def forward(self, x):
            y = F.linear(x, self.weight)
            if self.lora_A is None:
                return y
            xd = F.dropout(x, LORA_DROPOUT, self.training)
            return y + F.linear(F.linear(xd, self.lora_A), self.lora_B) * (LORA_ALPHA / LORA_R)

    def rotate_half(x):
        h = x.shape[-1] // 2
        return torch.cat([-x[..., h:], x[..., :h]], -1)

    class Layer(nn.Module):
        def __init__(self):
            super().__init__()
            self.input_layernorm, self.post_attention_layernorm = RMSNorm(), RMSNorm()
            self.q_proj, self.k_proj, self.v_proj, self.o_proj = (Proj(d, d) for _ in range(4))
            self.gate_proj, self.up_proj, self.down_proj = Proj(d, f), Proj(d, f), Proj(f, d)

        def forward(self, x, cos, sin, causal):
            b, t, _ = x.shape
            h = self.input_layernorm(x)
            q = self.q_proj(h).view(b, t, heads, hd).transpose(1, 2)
            k = self.k_proj(h).view(b, t, heads, hd).transpose(1, 2)
            v = self.v_proj(h).view(b, t, heads, hd).transpose(1, 2)
            q = q * cos + rotate_half(q) * sin
            k = k * cos + rotate_half(k) * sin
            s = (q @ k.transpose(-2, -1)) * hd ** -0.5
            a = torch.softmax(s.masked_fill(causal, float("-inf")).float(), -1) @ v
            x = x + self.o_proj(a.transpose(1, 2).reshape(b, t, d))
            h = self.post_attention_layernorm(x)
            return x + self.down_proj(F.silu(self.gate_proj(h)) * self.up_proj(h))

    class Llama(nn.Module):
        def __init__(self):
            super().__init__()
            self.embed_tokens = nn.Embedding(VOCAB, d, padding_idx=c["pad_token_id"])
            self.layers = nn.ModuleList(Layer() for _ in range(c["num_hidden_layers"]))
            self.norm = RMSNorm()
            self.lm_head = Proj(d, VOCAB)

        def forward(self, embeds):
            t = embeds.shape[1]
            pos = torch.arange(t, dtype=torch.float32)
            inv = 1.0 / theta ** (torch.arange(0, hd, 2, dtype=torch.float32) / hd)
            emb = torch.cat([pos[:, None] * inv] * 2, -1)
            causal = torch.ones(t, t, dtype=torch.bool).triu(1)
            h = embeds
            for layer in self.layers:
                h = layer(h, emb.cos(), emb.sin(), causal)
            return self.lm_head(self.norm(h))

    model = Llama()
    projector = nn.Sequential(nn.Linear(VISION_DIM, d), nn.GELU(), nn.Linear(d, d), nn.GELU())  # type "paper"
    if trains == "all":
        params = list(model.parameters())
    else:
        for p in model.parameters():
            p.requires_grad_(False)
        params = []
        if trains == "lora":
            for m in model.modules():
                if isinstance(m, Proj) and any(m is getattr(l, n) for l in model.layers for n in TARGETS):
                    m.add_lora()
                    params += [m.lora_A, m.lora_B]
        params += list(projector.parameters())
    model.train()
    opt = torch.optim.AdamW(params, lr=1e-4)  # libtorch's AdamW defaults: weight_decay 0.01, eps 1e-8
    t = text + visual
    ids = torch.randint(3, VOCAB, (batch, t))
    patches = torch.randn(batch, visual, VISION_DIM)

    def step():
        opt.zero_grad()
        if visual == 0:
            logits = model(model.embed_tokens(ids))
        else:
            emb = model.embed_tokens(ids[:, :text])
            logits = model(torch.cat([projector(patches), emb], 1))
        loss = F.cross_entropy(logits[:, :-1].reshape(-1, VOCAB).float(), ids[:, 1:].reshape(-1), ignore_index=-100)
        loss.backward()
        opt.step()

    start, cpu_start = time.perf_counter(), time.process_time()
    step()  # warm-up (AdamW state, allocator), timed apart
    first_ms, first_cpu_ms = 1e3 * (time.perf_counter() - start), 1e3 * (time.process_time() - cpu_start)
    n, start, cpu_start = 0, time.perf_counter(), time.process_time()
    while True:
        step()
        n += 1
        wall = time.perf_counter() - start
        if wall >= min_time and n >= 3:
            break
    cpu = time.process_time() - cpu_start
    return {"name": name, "iterations": n, "ms_per_step": 1e3 * wall / n, "cpu_ms_per_step": 1e3 * cpu / n,
            "tokens_per_s": batch * t * n / wall, "samples_per_s": batch * n / wall, "threads": threads,
            "first_step_ms": first_ms, "first_step_cpu_ms": first_cpu_ms,
            "torch": torch.__version__}


def time_v(path):
    """Peak RSS (MiB), CPU seconds (user + sys) and wall seconds of a /usr/bin/time -v report."""
    vals = {}
    with open(path) as f:
        for line in f:
            k, _, v = line.strip().rpartition(": ")
            vals[k] = v
    wall = 0.0
    for part in vals["Elapsed (wall clock) time (h:mm:ss or m:ss)"].split(":"):
        wall = wall * 60 + float(part)
    cpu = float(vals["User time (seconds)"]) + float(vals["System time (seconds)"])
    return int(vals["Maximum resident set size (kbytes)"]) / 1024.0, cpu, wall


def one(rows, name, what):
    found = [r for r in rows if r["name"] == name]
    if len(found) != 1:
        sys.exit(f"vlm_vs_python: {len(found)} rows named {name} in {what} (expected exactly one)")
    return found[0]


def compare(results):
    print(f"{'step':<14} {'':>6} {'tokens/s':>9} {'samples/s':>9} {'ms/step':>8} {'GFLOP/s':>8} "
          f"{'CPU ms/step':>11} {'peak RSS MiB':>12} {'cores busy':>10}")
    summary = {}
    for name in STEPS:
        ours_file = os.path.join(results, f"vlm_{name}_ours.json")
        with open(ours_file) as f:
            doc = json.load(f)
        # Google Benchmark names are "LmStep/min_time:2.000/real_time": the step is the full first part.
        rows = [dict(b, name=b["name"].split("/")[0]) for b in doc["benchmarks"] if b.get("run_type") != "aggregate"]
        c = one(rows, name, ours_file)
        py_file = os.path.join(results, f"vlm_{name}_python.json")
        with open(py_file) as f:
            p = one([json.loads(l) for l in f if l.strip()], name, py_file)
        flops = step_flops(name)
        unit = {"ns": 1e-6, "us": 1e-3, "ms": 1.0, "s": 1e3}[c["time_unit"]]
        c_ms = c["real_time"] * unit
        for who, tok, smp, ms, cpu_ms, tfile in (
                ("C++", c["tokens_per_s"], c["samples_per_s"], c_ms, c["cpu_time"] * unit, f"vlm_{name}_ours.time"),
                ("Python", p["tokens_per_s"], p["samples_per_s"], p["ms_per_step"], p["cpu_ms_per_step"],
                 f"vlm_{name}_python.time")):
            rss, cpu, wall = time_v(os.path.join(results, tfile))
            print(f"{name:<14} {who:>6} {tok:>9.0f} {smp:>9.2f} {ms:>8.1f} {flops / ms / 1e6:>8.1f} "
                  f"{cpu_ms:>11.1f} {rss:>12.0f} {cpu / wall:>10.2f}")
            summary[f"{name}/{who}"] = {"tokens_per_s": tok, "samples_per_s": smp, "ms_per_step": ms,
                                        "gflops": flops / ms / 1e6, "cpu_ms_per_step": cpu_ms,
                                        "gflops_per_cpu_s": flops / cpu_ms / 1e6, "peak_rss_mib": rss,
                                        "cores_busy": cpu / wall}
        print(f"{name:<14} {'ratio':>6} {c['tokens_per_s'] / p['tokens_per_s']:>8.2f}x  (C++ / Python tokens/s; "
              f"model FLOPs per step {flops / 1e9:.2f} G; timed steps after warm-up: C++ {c['iterations']}, "
              f"Python {p['iterations']}; Python's first step: {p['first_step_ms']:.0f} ms, "
              f"{p['first_step_cpu_ms']:.0f} CPU ms)")
    print("GFLOP/s: model FLOPs per step (vlm_step.py step_flops) / wall time. CPU ms/step: Python's process CPU "
          "time in the timed loop; C++'s is Google Benchmark's cpu_time, the main thread's only (all of it with "
          "RAGRUSS_BENCH_THREADS=1, the fair comparison on a shared machine). cores busy: (user + sys) / wall of "
          "the whole process (set-up, warm-up and Google Benchmark's iteration estimate included).")
    with open(os.path.join(results, "vlm_vs_python.json"), "w") as f:
        json.dump(summary, f, indent=1)
    return summary


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "compare":
        compare(sys.argv[2])
        sys.exit(0)
    if len(sys.argv) >= 4 and sys.argv[1] == "run" and sys.argv[2] in STEPS:
        print(json.dumps(run(sys.argv[2], int(sys.argv[3]), float(sys.argv[4]) if len(sys.argv) > 4 else 2.0)))
    elif len(sys.argv) == 3 and sys.argv[1] == "flops" and sys.argv[2] in STEPS:
        print(json.dumps({"name": sys.argv[2], "flops": step_flops(sys.argv[2])}))
    else:
        sys.exit(__doc__)
