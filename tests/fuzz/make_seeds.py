#!/usr/bin/env python3
"""Writes the generated part of the fuzz seed corpora (tests/data/fuzz/<target>/): tiny valid
volumes, annotations, conversation records, safetensors files, torch.save zips and their pickles,
bundle.json files and `ask --serve` request lines, and malformed variants of each. The other seeds
are files of the tree, copied. Run with /usr/bin/python3 (h5py, numpy, torch) from the repository root."""
import gzip
import json
import os
import shutil
import zlib

import h5py
import numpy as np

ROOT = os.path.join("tests", "data", "fuzz")


def put(target, name, data):
    d = os.path.join(ROOT, target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data if isinstance(data, bytes) else data.encode())


def copy(target, src, name=None):
    os.makedirs(os.path.join(ROOT, target), exist_ok=True)
    shutil.copyfile(src, os.path.join(ROOT, target, name or os.path.basename(src)))


vox = bytes(range(24))  # 2 x 3 x 4 uint8


def mha(etype, data, extra="", dims="2 3 4"):
    return (f"ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n{extra}"
            f"TransformMatrix = 1 0 0 0 1 0 0 0 1\nOffset = 1.5 -2 0\nElementSpacing = 0.5 0.5 1\n"
            f"DimSize = {dims}\nElementType = {etype}\nElementDataFile = LOCAL\n").encode() + data


put("metaimage", "uchar.mha", mha("MET_UCHAR", vox))
put("metaimage", "short_zlib.mha", mha("MET_SHORT", zlib.compress(np.arange(24, dtype="<i2").tobytes()),
                                       "CompressedData = True\n"))
put("metaimage", "float.mha", mha("MET_FLOAT", np.linspace(0, 1, 24, dtype="<f4").tobytes()))
put("metaimage", "ushort_msb.mha", mha("MET_USHORT", np.arange(24, dtype=">u2").tobytes()).replace(
    b"BinaryDataByteOrderMSB = False", b"BinaryDataByteOrderMSB = True"))
put("metaimage", "huge_dims.mha", mha("MET_UCHAR", vox, dims="10000 10000 10000"))
put("metaimage", "truncated.mha", mha("MET_UCHAR", vox[:7]))

def nrrd(type_, data, enc="raw", extra=""):
    return (f"NRRD0004\n# comment\ntype: {type_}\ndimension: 3\nspace: left-posterior-superior\nsizes: 2 3 4\n"
            f"space directions: (0.5,0,0) (0,0.5,0) (0,0,1)\nspace origin: (1,2,3)\nkinds: domain domain domain\n"
            f"{extra}encoding: {enc}\n\n").encode() + data


put("nrrd", "uchar.nrrd", nrrd("uchar", vox))
put("nrrd", "short_gzip.nrrd", nrrd("short", gzip.compress(np.arange(24, dtype="<i2").tobytes()), "gzip",
                                    "endian: little\n"))
put("nrrd", "float_big.nrrd", nrrd("float", np.linspace(0, 1, 24, dtype=">f4").tobytes(), extra="endian: big\n"))
put("nrrd", "spacings.nrrd", b"NRRD0001\ntype: uint8\ndimension: 3\nsizes: 2 3 4\nspacings: 1 1 2\nencoding: raw\n\n" + vox)
put("nrrd", "huge_sizes.nrrd", nrrd("uchar", vox).replace(b"sizes: 2 3 4", b"sizes: 100000 100000 100000"))


def h5(name, dtype, compress=False, fmt="ragruss.volume"):
    d = os.path.join(ROOT, "hdf5_volume")
    os.makedirs(d, exist_ok=True)
    with h5py.File(os.path.join(d, name), "w", libver="earliest") as f:
        ds = f.create_dataset("volume", data=np.arange(24, dtype=dtype).reshape(4, 3, 2),
                              compression="gzip" if compress else None)
        ds.attrs["format"] = fmt
        ds.attrs["format_version"] = np.int32(1)
        ds.attrs["spacing_mm"] = np.array([0.5, 0.5, 1.0])
        ds.attrs["origin_mm"] = np.array([1.0, 2.0, 3.0])
        ds.attrs["direction"] = np.eye(3)


h5("uchar.h5", "u1")
h5("float_deflate.h5", "<f4", compress=True)
h5("wrong_format.h5", "<i2", fmt="other")

stages = ["Examine CCA proximal", "Examine CCA distal", "Examine bifurcation", "Transverse scan completed",
          "Return to carotid bulb", "Return completed", "Rotate to longitudinal view",
          "Longitudinal scan completed"]
wps = "".join(f"  - {{stage: {s}, position_mm: [1.0, {2.0 * i}, 3.5], rotation_deg: {0 if i < 6 else 90}}}\n"
              for i, s in enumerate(stages))
ann = ("format: ragruss.annotation\nformat_version: 1\nsubject: vol_000\nworkflow: carotid\n"
       "labels: {lumen: 1, thyroid: 5, jugular: 2}\nwaypoints:\n" + wps +
       "centreline: [[0, 0, 0], [0, 1, 2.5]]\n")
put("annotation", "annotation.yaml", ann)
put("annotation", "missing_stage.yaml", ann.replace("  - {stage: Examine CCA distal", "  - {stage: Unknown"))
put("annotation", "bad_types.yaml", ann.replace("lumen: 1", "lumen: [1]").replace("rotation_deg: 0", "rotation_deg: x"))

b = {"id": "b_12", "split": "train", "subject": "vol_000", "frame": 12, "stage": "Examine CCA proximal",
     "image": ["frames/000012.png"],
     "conversations": [{"from": "human", "value": "<image>\nWhich stage is this?"},
                       {"from": "gpt", "value": "The common carotid artery, proximal."}]}
ctx = {"frames": [3, 7], "previous_stage": "No previous stage", "image": ["frames/000003.png", "frames/000007.png"],
       "conversations": [{"from": "human", "value": "<image>\n<image>\nStage?"}, {"from": "gpt", "value": "Examine CCA proximal"}]}
c = {"id": "c_train_0", "split": "train", "subject": "vol_000", "entry": 0, "frames": [10, 14],
     "image": ["frames/000010.png", "frames/000014.png"], "previous_stage": "No previous stage",
     "stage": "Examine CCA proximal", "next_api": "tracking forward",
     "conversations": [{"from": "human", "value": "<image>\n<image>\nStage after No previous stage?"},
                       {"from": "gpt", "value": "Examine CCA proximal"},
                       {"from": "human", "value": "Why?"}, {"from": "gpt", "value": "Because."}],
     "contexts": [ctx]}
put("conversations", "b.jsonl", json.dumps(b) + "\n" + json.dumps(dict(b, id="b_13")) + "\n")
put("conversations", "c.jsonl", json.dumps(c) + "\n\n" + json.dumps(dict(c, contexts=[])) + "\n")
put("conversations", "bad_turns.jsonl", json.dumps(dict(b, conversations=[{"from": "gpt", "value": 3}])) + "\n")
put("conversations", "bad_context.jsonl", json.dumps(dict(c, contexts=[{"frames": [1, 2], "previous_stage": "x"}])) + "\n")
put("conversations", "truncated.jsonl", json.dumps(c)[:150] + "\n")

copy("workflow", "configs/workflow/carotid.yaml")
put("workflow", "one_stage.yaml", "format: ragruss.workflow\n")
copy("recipe", "datasets/carotid.yaml")
copy("config_yaml", "configs/phantom/fast.yaml")
copy("config_yaml", "configs/probe/linear.yaml")
copy("config_yaml", "configs/models/tiny.yaml")
put("config_yaml", "sets.yaml", "#set probe.depth_mm=30\n#set vessels.cca_radius_mm.mean=[1, 2]\n#set =3\nprobe: {}\n")
copy("hf_config", "models/encoder_tiny/config.json")
copy("hf_config", "models/encoder_tiny/preprocessor_config.json")
put("hf_config", "clip_model.json", json.dumps({"vision_config": {"hidden_size": 64, "num_attention_heads": 3,
                                                                   "hidden_act": "gelu"}, "text_config": {}}))
put("hf_config", "wrong_types.json", json.dumps({"hidden_size": "768", "image_mean": [0.5, "x"], "size": {"height": 1.5}}))
copy("experiment", "experiments/mini.yaml")
copy("experiment", "experiments/demo.yaml")
put("experiment", "refs.yaml", "format: ragruss.experiment\nformat_version: 1\nname: t\nparams: {seed: 3}\n"
    "#set steps.b.args.seed=${params.seed}\nsteps:\n  a: {command: phantom, args: {subjects: 2, seed: \"${params.seed}\"}}\n"
    "  b: {command: demos, args: {volumes: \"${a}\", seed: \"${a:info.x}\"}}\n  c: {command: dataset, args: {demos: \"${c}\"}}\n")

# ---- checkpoints (torch), bundle.json, `ask --serve` requests --------------------------------------
import base64
import collections
import hashlib
import io
import pickle
import struct
import zipfile

import torch


def safetensors(header, data=b"", pad=True):
    h = json.dumps(header).encode()
    if pad:
        h += b" " * ((8 - len(h) % 8) % 8)
    return struct.pack("<Q", len(h)) + h + data


f32 = np.arange(6, dtype="<f4").tobytes()
i64 = np.arange(2, dtype="<i8").tobytes()
put("safetensors", "f32_i64.safetensors", safetensors(
    {"__metadata__": {"format": "pt"}, "w": {"dtype": "F32", "shape": [2, 3], "data_offsets": [0, 24]},
     "n": {"dtype": "I64", "shape": [2], "data_offsets": [24, 40]}}, f32 + i64))
put("safetensors", "bf16_f16_bool_u8.safetensors", safetensors(
    {"b": {"dtype": "BF16", "shape": [2], "data_offsets": [0, 4]}, "h": {"dtype": "F16", "shape": [1], "data_offsets": [4, 6]},
     "m": {"dtype": "BOOL", "shape": [3], "data_offsets": [6, 9]}, "u": {"dtype": "U8", "shape": [1, 1], "data_offsets": [9, 10]},
     "e": {"dtype": "F32", "shape": [0, 4], "data_offsets": [10, 10]}}, b"\x80\x3f\x00\x40\x00\x3c\x01\x00\x01\x07"))
put("safetensors", "header_too_long.safetensors", struct.pack("<Q", 4096) + b'{"w": {}}')
put("safetensors", "offsets_beyond.safetensors", safetensors(
    {"w": {"dtype": "F32", "shape": [2, 3], "data_offsets": [0, 24]}}, f32[:16]))
put("safetensors", "unknown_dtype.safetensors", safetensors(
    {"w": {"dtype": "F8_E4M3", "shape": [4], "data_offsets": [0, 4]}}, b"\x01\x02\x03\x04"))
put("safetensors", "overlap.safetensors", safetensors(
    {"a": {"dtype": "F32", "shape": [4], "data_offsets": [0, 16]}, "b": {"dtype": "F32", "shape": [4], "data_offsets": [8, 24]}},
    f32))
put("safetensors", "shape_bytes_mismatch.safetensors", safetensors(
    {"w": {"dtype": "F32", "shape": [3, 3], "data_offsets": [0, 24]}}, f32))
put("safetensors", "header_claims_1e12.safetensors", struct.pack("<Q", 10**12) + b'{"w": {"dtype": "F32"}}')
put("safetensors", "tensor_claims_1e12.safetensors", safetensors(
    {"w": {"dtype": "U8", "shape": [10**6, 10**6], "data_offsets": [0, 10**12]}}, b"\0" * 8))


# torch.save state dicts; every storage is 4096 bytes, the size pickle_fuzz.cpp's loader returns.
def saved(obj, **kwargs):
    buf = io.BytesIO()
    torch.save(obj, buf, **kwargs)
    return buf.getvalue()


base = torch.arange(1024, dtype=torch.float32)
zips = {
    "state_dict.pt": collections.OrderedDict([
        ("w", torch.linspace(-1, 1, 1024).reshape(32, 32)), ("h", torch.ones(2048, dtype=torch.float16)),
        ("b", torch.full((2048,), 0.5, dtype=torch.bfloat16)), ("n", torch.arange(512, dtype=torch.int64))]),
    "nested.pt": {"model": {"layer": {"weight": base.clone()}, "bias": torch.zeros(1024)}, "epoch": 3, "note": "x"},
    "views.pt": {"t": base.view(32, 32).t(), "s": base[100:200], "all": base},
    "parameter.pt": {"p": torch.nn.Parameter(torch.zeros(1024))},
    "bool.pt": {"mask": torch.arange(4096) % 2 == 0},
}
for name, obj in zips.items():
    data = saved(obj)
    put("torch_zip", name, data)
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        put("pickle", name.replace(".pt", ".pkl"), z.read([n for n in z.namelist() if n.endswith("/data.pkl")][0]))
plain = saved(zips["state_dict.pt"])
put("torch_zip", "truncated.pt", plain[: len(plain) // 2])
put("torch_zip", "legacy.pt", saved({"w": torch.zeros(4)}, _use_new_zipfile_serialization=False))
with zipfile.ZipFile(io.BytesIO(plain)) as z:
    pkl_name = [n for n in z.namelist() if n.endswith("/data.pkl")][0]
    pkl = z.read(pkl_name)
corrupt_pkl = bytearray(plain)
at = plain.find(pkl) + len(pkl) // 2
corrupt_pkl[at:at + 4] = b"\xff\xfe\xfd\xfc"
put("torch_zip", "corrupt_pickle.pt", bytes(corrupt_pkl))
corrupt_dir = bytearray(plain)
cd = plain.rfind(b"PK\x01\x02")
corrupt_dir[cd + 20:cd + 28] = b"\xff" * 8  # a central directory entry's sizes
# The zip64 marker without a zip64 field: libtorch's reader would allocate the claimed 4 GiB before
# reading; read_torch_zip's central-directory check refuses it first (found by this target).
put("torch_zip", "zip64_size_marker_oom.pt", bytes(corrupt_dir))

# Hand-made pickles: protocol 2 GLOBAL of a forbidden callable, nesting, memo bombs.
put("pickle", "forbidden_global.pkl", b"\x80\x02cos\nsystem\nq\x00X\x02\x00\x00\x00lsq\x01\x85q\x02Rq\x03.")
put("pickle", "forbidden_stack_global.pkl",
    b"\x80\x04\x8c\x08builtins\x94\x8c\x04eval\x94\x93\x94\x8c\x011\x94\x85\x94R\x94.")
nested = {}
for _ in range(100):
    nested = {"a": nested}
put("pickle", "deep_dicts.pkl", pickle.dumps(nested, protocol=2))
put("pickle", "deep_lists.pkl", b"\x80\x02" + b"]" * 20000 + b"a" * 19999 + b".")
put("pickle", "deep_marks.pkl", b"\x80\x02" + b"(" * 20000 + b"}.")
# d_i = {"a": d_(i-1), "b": d_(i-1)}, 60 levels: 2^60 paths through shared dicts.
bomb = b"\x80\x02}q\x000"  # each dict is popped once built, kept in the memo
for i in range(1, 61):
    bomb += b"}(U\x01ah" + bytes([i - 1]) + b"U\x01bh" + bytes([i - 1]) + b"uq" + bytes([i]) + (b"0" if i < 60 else b"")
put("pickle", "memo_bomb_dicts.pkl", bomb + b".")
# The same with a tensor at the bottom (d_0 = torch.save's {"p": tensor}, memo 0): 2^60 tensor entries.
with zipfile.ZipFile(io.BytesIO(saved({"p": torch.zeros(1024)}))) as z:
    leaf = z.read([n for n in z.namelist() if n.endswith("/data.pkl")][0])
bomb = leaf[:-1] + b"0"  # without STOP; d_0 popped, kept in memo 0
for i in range(1, 61):
    get = b"h\x00" if i == 1 else b"j" + struct.pack("<I", 1000 + i - 1)
    bomb += b"}(U\x01a" + get + b"U\x01b" + get + b"ur" + struct.pack("<I", 1000 + i) + (b"0" if i < 60 else b"")
put("pickle", "memo_bomb_tensors.pkl", bomb + b".")
# Billion laughs: l_i = [l_(i-1), l_(i-1)], 199 levels, then an empty state dict.
put("pickle", "memo_bomb_lists.pkl",
    b"\x80\x02]q\x00" + b"".join(b"](h" + bytes([i - 1]) + b"h" + bytes([i - 1]) + b"eq" + bytes([i]) + b"0"
                                 for i in range(1, 200)) + b"0}.")

# bundle.json beside the two files bundle_manifest_fuzz.cpp writes.
fixed = {"ask.yaml": b"window_frames: 5\n", "vlm/vlm.yaml": b"projector: mlp2x_gelu\n"}
listed = {k: {"size": len(v), "sha256": hashlib.sha256(v).hexdigest()} for k, v in fixed.items()}


def manifest(fix_hash=True, **over):
    j = {"format": "ragruss.bundle", "format_version": 2, "toolkit_version": "0.1.0", "git_hash": "2a0f54d",
         "created": "2026-12-18T08:00:00Z", "contexts": 12,
         "sources": {"encoder": "/runs/mini/encoder", "model": "/runs/mini/finetune"},
         "configs": {"ask": "window_frames: 5\n", "export": {"llm": "merged"}, "merged_adapters": []},
         "llm": {"packaging": "merged"}, "files": listed}
    j.update(over)
    j = {k: v for k, v in j.items() if v is not None}
    dump = lambda d: json.dumps(d, indent=2, sort_keys=True, ensure_ascii=False) + "\n"
    if fix_hash:
        j["bundle_sha256"] = hashlib.sha256(dump(j).encode()).hexdigest()
    return dump(j)


put("bundle_manifest", "bundle.json", manifest())
put("bundle_manifest", "adapter_base_missing.json",
    manifest(llm={"packaging": "adapter", "base": {"path": "/nonexistent/llm", "files": {"config.json": {"size": 2, "sha256": "00"}}}}))
put("bundle_manifest", "adapter_base_wrong_types.json",
    manifest(llm={"packaging": "adapter", "base": {"path": "/etc", "files": {"passwd": {"size": "12", "sha256": 3}}}}))
put("bundle_manifest", "stale_hash.json", manifest().replace('"contexts": 12', '"contexts": 13'))
put("bundle_manifest", "no_hash.json", manifest(fix_hash=False))
put("bundle_manifest", "version_1.json", manifest(format_version=1))
put("bundle_manifest", "other_format.json", manifest(format="ragruss.manifest"))
put("bundle_manifest", "not_listed.json", manifest(files={"ask.yaml": listed["ask.yaml"]}))
put("bundle_manifest", "outside.json", manifest(files=dict(listed, **{"../x": listed["ask.yaml"], "/etc/passwd": listed["ask.yaml"]})))
put("bundle_manifest", "size_mismatch.json", manifest(files=dict(listed, **{"ask.yaml": {"size": 3, "sha256": "ab"}})))
put("bundle_manifest", "file_types.json", manifest(files=dict(listed, **{"ask.yaml": {"size": "17", "sha256": None}})))
put("bundle_manifest", "packaging_unknown.json", manifest(llm={"packaging": "zip"}))
put("bundle_manifest", "malformed.json", manifest()[:200])


def gray_png(width, height, depth=8, colour=0):
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    px = (depth // 8) * (3 if colour == 2 else 1)
    rows = b"".join(b"\0" + bytes((x * 16 + y) % 256 for x in range(width * px)) for y in range(height))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, depth, colour, 0, 0, 0)) +
            chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b""))


b64 = lambda data: base64.b64encode(data).decode()
valid = {"id": 1, "current": "frames/cur.png", "previous": {"path": "frames/prev.png"}}
serve = {
    "paths.json": valid,
    "base64.json": {"id": "q2", "current": {"base64": b64(gray_png(8, 8))}, "previous": {"base64": b64(gray_png(8, 8))},
                    "previous_stage": "Examine CCA proximal", "k": 0, "mode": "rag-only", "constrained": True},
    "unknown_keys.json": dict(valid, extra={"a": [1, 2]}, temperature=0.7),
    "wrong_k.json": dict(valid, k="two"),
    "k_float.json": dict(valid, k=1.5),
    "k_negative.json": dict(valid, k=-1),
    "k_huge.json": dict(valid, k=10**12),
    "k_wraps.json": dict(valid, k=2**32 + 2),
    "wrong_mode.json": dict(valid, mode=7),
    "unknown_mode.json": dict(valid, mode="telepathy"),
    "wrong_stage.json": dict(valid, previous_stage=["Examine CCA proximal"]),
    "unknown_stage.json": dict(valid, previous_stage="Examine the left ear"),
    "wrong_constrained.json": dict(valid, constrained="yes"),
    "wrong_consistent.json": dict(valid, consistent=1),
    "consistent.json": dict(valid, previous_stage="Examine bifurcation", k=2, mode="rag", consistent=True),
    "wrong_image.json": dict(valid, current=5),
    "image_without_path.json": dict(valid, previous={"file": "frames/prev.png"}),
    "bad_base64.json": dict(valid, current={"base64": "!!not base64!!"}),
    "base64_not_png.json": dict(valid, current={"base64": b64(b"hello, not a PNG")}),
    "base64_colour.json": dict(valid, current={"base64": b64(gray_png(4, 4, colour=2))}),
    "base64_16bit.json": dict(valid, current={"base64": b64(gray_png(4, 4, depth=16))}),
    "base64_truncated_png.json": dict(valid, current={"base64": b64(gray_png(8, 8)[:40])}),
    "no_current.json": {"id": 9, "previous": "frames/prev.png"},
}
for name, req in serve.items():
    put("serve_request", name, json.dumps(req))
put("serve_request", "truncated.json", json.dumps(serve["base64.json"])[:70])
put("serve_request", "not_an_object.json", "[1, 2, 3]")
put("serve_request", "garbage.bin", bytes((i * 97 + 13) % 256 for i in range(300)))
