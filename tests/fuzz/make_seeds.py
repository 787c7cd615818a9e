#!/usr/bin/env python3
"""Writes the generated part of the fuzz seed corpora (tests/data/fuzz/<target>/): tiny valid
volumes, annotations and conversation records, and a few malformed variants. The other seeds are
files of the tree, copied. Run with /usr/bin/python3 (h5py, numpy) from the repository root."""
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
