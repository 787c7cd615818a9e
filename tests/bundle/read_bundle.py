"""Reads a ragruss bundle with the Python tools its users have (torch, numpy, h5py, hashlib) and checks
that its parts are in the layouts they expect: the LLM as a Hugging Face LLaMA folder, the projector
under LLaVA's mm_projector names, the adapter (if any) in the PEFT layout, the database in HDF5, and
bundle.json's sizes and SHA-256 of every file. safetensors files are parsed with numpy (8-byte
little-endian header length, JSON header, raw data), so the safetensors package is not needed.

    /usr/bin/python3 tests/bundle/read_bundle.py BUNDLE

Exits 1 with one message on the first check that fails; else prints one JSON line of what it read.
"""
import hashlib
import json
import os
import struct
import sys

import h5py
import numpy as np
import torch

DTYPES = {"F32": np.float32, "F16": np.float16, "F64": np.float64, "I64": np.int64, "I32": np.int32,
          "U8": np.uint8, "BF16": np.uint16}  # bf16 as its raw 16 bits


def fail(message):
    print("read_bundle: " + message, file=sys.stderr)
    sys.exit(1)


def check(condition, message):
    if not condition:
        fail(message)


def read_safetensors(path):
    """{name: numpy array} of a safetensors file, checking that the offsets tile the data exactly."""
    with open(path, "rb") as f:
        data = f.read()
    check(len(data) >= 8, f"{path}: shorter than the 8-byte header length")
    (n,) = struct.unpack("<Q", data[:8])
    check(8 + n <= len(data), f"{path}: header length {n} beyond the file")
    header = json.loads(data[8:8 + n].decode("utf-8"))
    header.pop("__metadata__", None)
    buffer = data[8 + n:]
    spans = sorted((v["data_offsets"][0], v["data_offsets"][1], k) for k, v in header.items())
    end = 0
    for begin, stop, name in spans:
        check(begin == end, f"{path}: {name}: data_offsets leave a hole or overlap")
        end = stop
    check(end == len(buffer), f"{path}: the tensors do not tile the data buffer")
    out = {}
    for name, v in header.items():
        dtype = DTYPES.get(v["dtype"])
        check(dtype is not None, f"{path}: {name}: dtype {v['dtype']}")
        begin, stop = v["data_offsets"]
        a = np.frombuffer(buffer[begin:stop], dtype=dtype)
        check(a.size == int(np.prod(v["shape"], dtype=np.int64)), f"{path}: {name}: bytes do not match the shape")
        out[name] = a.reshape(v["shape"])
    return out


def check_llama(folder):
    """The Hugging Face LLaMA folder: config.json, model.safetensors with the shapes config.json implies."""
    config = json.load(open(os.path.join(folder, "config.json")))
    for key in ("model_type", "architectures", "vocab_size", "hidden_size", "intermediate_size",
                "num_hidden_layers", "num_attention_heads", "rms_norm_eps", "max_position_embeddings"):
        check(key in config, f"{folder}/config.json: no {key}")
    check(config["model_type"] == "llama" and "LlamaForCausalLM" in config["architectures"],
          f"{folder}/config.json: not a LlamaForCausalLM")
    check(os.path.isfile(os.path.join(folder, "tokenizer.model")), f"{folder}: no tokenizer.model")
    V, H, I = config["vocab_size"], config["hidden_size"], config["intermediate_size"]
    heads = config["num_attention_heads"]
    kv = config.get("num_key_value_heads", heads) * (H // heads)
    expected = {"model.embed_tokens.weight": (V, H), "model.norm.weight": (H,)}
    if not config.get("tie_word_embeddings", False):
        expected["lm_head.weight"] = (V, H)
    for i in range(config["num_hidden_layers"]):
        p = f"model.layers.{i}."
        expected.update({p + "self_attn.q_proj.weight": (H, H), p + "self_attn.k_proj.weight": (kv, H),
                         p + "self_attn.v_proj.weight": (kv, H), p + "self_attn.o_proj.weight": (H, H),
                         p + "mlp.gate_proj.weight": (I, H), p + "mlp.up_proj.weight": (I, H),
                         p + "mlp.down_proj.weight": (H, I), p + "input_layernorm.weight": (H,),
                         p + "post_attention_layernorm.weight": (H,)})
    tensors = read_safetensors(os.path.join(folder, "model.safetensors"))
    check(set(tensors) == set(expected),
          f"{folder}/model.safetensors: tensor names differ from LLaMA's: "
          f"{sorted(set(tensors) ^ set(expected))[:6]}")
    for name, shape in expected.items():
        check(tensors[name].shape == shape, f"{folder}/model.safetensors: {name}: {tensors[name].shape}, expected {shape}")
        check(np.isfinite(tensors[name].astype(np.float32)).all(), f"{name}: not finite")
    return config, len(tensors)


def main():
    check(len(sys.argv) == 2, "usage: read_bundle.py BUNDLE")
    bundle = sys.argv[1]
    manifest = json.load(open(os.path.join(bundle, "bundle.json")))
    check(manifest.get("format") == "ragruss.bundle", "bundle.json: not a ragruss bundle")
    for rel, meta in manifest["files"].items():
        with open(os.path.join(bundle, rel), "rb") as f:
            data = f.read()
        check(len(data) == meta["size"], f"{rel}: {len(data)} bytes, bundle.json says {meta['size']}")
        check(hashlib.sha256(data).hexdigest() == meta["sha256"], f"{rel}: SHA-256 differs from bundle.json's")
    listed = set(manifest["files"]) | {"bundle.json"}
    for root, _, names in os.walk(bundle):
        for name in names:
            rel = os.path.relpath(os.path.join(root, name), bundle)
            check(rel in listed, f"{rel}: not listed in bundle.json")
    rest = {k: v for k, v in manifest.items() if k != "bundle_sha256"}
    canonical = json.dumps(rest, indent=2, sort_keys=True, ensure_ascii=False) + "\n"
    check(hashlib.sha256(canonical.encode("utf-8")).hexdigest() == manifest["bundle_sha256"],
          "bundle.json: bundle_sha256 does not match its content")
    out = {"files_hashed": len(manifest["files"])}

    # The LLM: the bundle's merged folder, or the base by path (its files' hashes) plus the PEFT adapter.
    llm = manifest["llm"]
    if llm["packaging"] == "merged":
        folder = os.path.join(bundle, "llm")
    else:
        folder = llm["base"]["path"]
        for rel, meta in llm["base"]["files"].items():
            with open(os.path.join(folder, rel), "rb") as f:
                check(hashlib.sha256(f.read()).hexdigest() == meta["sha256"], f"base {rel}: SHA-256 differs")
    config, out["llm_tensors"] = check_llama(folder)
    H = config["hidden_size"]

    adapter = os.path.join(bundle, "vlm", "adapter")
    if os.path.isdir(adapter):
        ac = json.load(open(os.path.join(adapter, "adapter_config.json")))
        for key in ("peft_type", "r", "lora_alpha", "target_modules", "base_model_name_or_path", "task_type"):
            check(key in ac, f"adapter_config.json: no {key}")
        check(ac["peft_type"] == "LORA", "adapter_config.json: peft_type is not LORA")
        check(os.path.realpath(ac["base_model_name_or_path"]) == os.path.realpath(folder),
              "adapter_config.json: base_model_name_or_path is not the referenced base")
        ad = read_safetensors(os.path.join(adapter, "adapter_model.safetensors"))
        base = read_safetensors(os.path.join(folder, "model.safetensors"))
        for name, a in ad.items():
            check(name.startswith("base_model.model.") and (".lora_A.weight" in name or ".lora_B.weight" in name),
                  f"adapter_model.safetensors: {name}: not a PEFT LoRA name")
            target = name[len("base_model.model."):].replace(".lora_A.weight", ".weight").replace(".lora_B.weight", ".weight")
            check(target in base, f"adapter_model.safetensors: {name}: no base tensor {target}")
            out_dim, in_dim = base[target].shape
            want = (ac["r"], in_dim) if ".lora_A." in name else (out_dim, ac["r"])
            check(a.shape == want, f"adapter_model.safetensors: {name}: {a.shape}, expected {want}")
        out["adapter_tensors"] = len(ad)

    # The projector under LLaVA's names, equal to ours.
    mm = torch.load(os.path.join(bundle, "vlm", "mm_projector.bin"), map_location="cpu")
    ours = read_safetensors(os.path.join(bundle, "vlm", "projector.safetensors"))
    out["projector"] = sorted(mm)
    for name, t in mm.items():
        check(name.startswith("model.mm_projector."), f"mm_projector.bin: {name}: not an mm_projector name")
        check(np.array_equal(t.numpy(), ours[name[len("model.mm_projector."):]]), f"mm_projector.bin: {name} differs")
    check(mm["model.mm_projector.2.weight"].shape[0] == H, "mm_projector.bin: output width is not the LLM's")

    # The database in HDF5: embeddings, the contexts, their frames' patch tokens.
    with h5py.File(os.path.join(bundle, "database", "contexts.h5"), "r") as f:
        check(f.attrs["format"] == "ragruss.bundle_contexts", "contexts.h5: format")
        e = f["embeddings"][()]
        n = e.shape[0]
        check(e.dtype == np.float32 and e.ndim == 2, "contexts.h5: embeddings: expected (N, E) float32")
        check(np.allclose(np.linalg.norm(e, axis=1), 1.0, atol=1e-5), "contexts.h5: embeddings are not unit rows")
        for key in ("id", "subject", "frame_first", "frame_last", "previous_stage", "stage", "qa"):
            check(f[key].shape == (n,), f"contexts.h5: {key}: expected ({n},)")
        qa = [json.loads(s) for s in f["qa"].asstr()[()]]
        check(all({"stage", "explanation", "next_api"} <= set(q) for q in qa), "contexts.h5: qa lacks the answers")
        frames = set(f["frame_first"][()].tolist()) | set(f["frame_last"][()].tolist())
    with h5py.File(os.path.join(bundle, "database", "context_patches.h5"), "r") as f:
        ids = f["frame_id"][()]
        patches = f["patches"]
        check(patches.ndim == 3 and patches.shape[0] == ids.shape[0], "context_patches.h5: patches: expected (F, P, D)")
        check(frames <= set(ids.tolist()), "context_patches.h5: a context's frame has no patch tokens")
        out["context_patches"] = list(patches.shape)
        out["context_frames"] = int(ids.shape[0])
    out["contexts"] = int(n)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
