"""FLOPs per training sample and hours per epoch of the paper-scale VLM steps (configs/models/paper.yaml:
Vicuna v1.5 7B, LoRA as configs/train/finetune.yaml, PubMedCLIP ViT-B/32 features, 768 -> 4096
projector). An estimate from model sizes, not a measurement: every assumption is printed with it.

FLOP model (matrix products, 2 FLOPs per multiply-add; the embedding is a lookup, the CLIP features are
cached once and cost nothing per epoch):
  frozen weights (the LLM in both steps): forward 2 N T + activation gradients 2 N T = 4 N T
  trained weights (projector, LoRA adapters; full training for comparison): 6 N T
  attention scores and values: 4 T^2 D per layer forward, 3x with backward

usage: paper_estimate.py [--cpu-gflops G --cpu-label TEXT] [--c-text-tokens N] [--b-text-tokens N]
       [--c-samples N] [--b-samples N] [--gpu-tflops T --gpu-utilisation U] [--epochs E]
"""
import argparse
import os

import yaml

HERE = os.path.dirname(os.path.abspath(__file__))
PAPER = os.path.join(HERE, "..", "..", "configs", "models", "paper.yaml")

ap = argparse.ArgumentParser()
ap.add_argument("--paper", default=PAPER)
# Text tokens (LLaMA-2 tokenizer) of one sample's conversation (Vicuna system prompt, the task with
# its stages and APIs, the contexts' text and answers, the questions and answers), placeholders
# excluded. Defaults: measured by tests/vlm/paper_path_test.cpp
# (PaperPath.Llama2TokenizerIsRefusedByTheFixtureVocabularyButCoversTheWorkflow prints them) on the
# test fixture's dataset C (k = 2, mean of 31 samples: 374.2) and B (129 samples: 95.3).
ap.add_argument("--c-text-tokens", type=int, default=374)
ap.add_argument("--b-text-tokens", type=int, default=95)
ap.add_argument("--c-contexts", type=int, default=2)
ap.add_argument("--c-samples", type=int, default=12937, help="dataset-C training samples per epoch")
ap.add_argument("--b-samples", type=int, default=12937, help="dataset-B training samples per epoch")
ap.add_argument("--epochs", type=int, default=5, help="the paper's schedule for both steps")
ap.add_argument("--gpu-tflops", type=float, default=400.0, help="dense bf16 peak assumed, TFLOP/s")
ap.add_argument("--gpu-utilisation", type=float, default=0.40)
ap.add_argument("--gpu-label", default="H100 (assumed ~400 TFLOP/s dense bf16)")
ap.add_argument("--cpu-gflops", type=float, default=0.0, help="a measured fp32 training rate, GFLOP/s")
ap.add_argument("--cpu-label", default="")
a = ap.parse_args()

with open(a.paper) as f:
    paper = yaml.safe_load(f)
lm, vis, lora, proj = paper["language"], paper["vision"], paper["lora"], paper["projector"]
d, f_, L, v = lm["hidden_size"], lm["intermediate_size"], lm["num_hidden_layers"], lm["vocab_size"]
patches = (vis["image_size"] // vis["patch_size"]) ** 2
dense = L * (4 * d * d + 3 * d * f_) + v * d  # projections + lm_head
total_params = dense + v * d + L * 2 * d + d  # + embedding + norms
r = lora["r"]
in_out = {"q_proj": (d, d), "k_proj": (d, d), "v_proj": (d, d), "o_proj": (d, d),
          "gate_proj": (d, f_), "up_proj": (d, f_), "down_proj": (f_, d)}
lora_params = L * sum(r * (i + o) for name, (i, o) in in_out.items() if name in lora["target_modules"])
hidden = proj["hidden_dim"] or proj["output_dim"]
proj_params = proj["input_dim"] * hidden + hidden * proj["output_dim"]


def attention(t):
    return 3 * 4 * t * t * d * L


def sample_flops(text, images, step):
    """(FLOPs, positions) of one training sample."""
    visual = images * patches
    t = text + visual
    fl = 4 * dense * t + attention(t) + 6 * proj_params * visual
    if step == "finetune":
        fl += 6 * lora_params * t
    elif step == "full":
        fl = 6 * dense * t + attention(t) + 6 * proj_params * visual
    return fl, t


c_images = 2 + 2 * a.c_contexts
rows = [("pretrain-projector (dataset B, LLM frozen)", a.b_text_tokens, 1, "projector", a.b_samples),
        ("finetune (dataset C, k=%d, projector + LoRA r %d)" % (a.c_contexts, r), a.c_text_tokens, c_images, "finetune",
         a.c_samples),
        ("  for comparison: full fine-tuning of the 7B", a.c_text_tokens, c_images, "full", a.c_samples)]
gpu = a.gpu_tflops * 1e12 * a.gpu_utilisation
print("Paper-scale estimate (configs/models/paper.yaml; a model of FLOPs, not a measurement)")
print(f"  LLM: {L} layers, width {d}, {total_params / 1e9:.2f} G parameters ({dense / 1e9:.2f} G in matrix products); "
      f"LoRA r {r} on {len(lora['target_modules'])} projections: {lora_params / 1e6:.0f} M; "
      f"projector {proj['input_dim']} -> {proj['output_dim']}: {proj_params / 1e6:.1f} M")
print(f"  per sample: dataset C {c_images} frames x {patches} visual + {a.c_text_tokens} text tokens; "
      f"dataset B 1 x {patches} visual + {a.b_text_tokens} text tokens (text: LLaMA-2 tokenizer on the "
      "synthetic datasets' prompts, tests/vlm/paper_path_test.cpp, unless given)")
print(f"  assumed samples per epoch: C {a.c_samples} (dataset A's 12,937 training windows), B {a.b_samples} "
      f"(about one per training frame); {a.epochs} epochs each (the paper's schedule)")
print(f"  GPU: {a.gpu_label} at {a.gpu_utilisation:.0%} utilisation = {gpu / 1e12:.0f} TFLOP/s")
if a.cpu_gflops > 0:
    print(f"  CPU: {a.cpu_gflops:.1f} GFLOP/s fp32 measured ({a.cpu_label})")
print(f"{'step':<52} {'positions':>9} {'TFLOP/sample':>12} {'GPU h/epoch':>11} {'GPU h total':>11}"
      + (f" {'CPU h/epoch':>12}" if a.cpu_gflops > 0 else ""))
for name, text, images, step, n in rows:
    fl, t = sample_flops(text, images, step)
    epoch = fl * n
    line = f"{name:<52} {t:>9} {fl / 1e12:>12.1f} {epoch / gpu / 3600:>11.2f} {a.epochs * epoch / gpu / 3600:>11.1f}"
    if a.cpu_gflops > 0:
        line += f" {epoch / (a.cpu_gflops * 1e9) / 3600:>12.0f}"
    print(line)
print("  (GPU memory is not modelled: bf16 weights alone are "
      f"{2 * total_params / 2**30:.1f} GiB; activations of a {sample_flops(a.c_text_tokens, c_images, 'finetune')[1]}-position "
      "sequence need gradient checkpointing or micro-batch 1-4.)")
