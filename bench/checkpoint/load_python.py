"""Writes a ~200 MB ViT-like state dict as pytorch_model.bin (torch.save) and model.safetensors (an
independent struct+json writer: the safetensors module may be absent), then times Python's readers on
them: torch.load of the .bin, and a numpy memory-mapped safetensors read (zero-copy, like ours)
without and with touching every byte. Prints one line per measurement in MB/s of file."""
import json, mmap, os, struct, sys, time
import numpy as np
import torch

out = sys.argv[1]
layers, width, repeats = int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
torch.manual_seed(1)
sd = {}
for l in range(layers):
    p = f"encoder.layers.{l}."
    for n in ("q_proj", "k_proj", "v_proj", "out_proj"):
        sd[p + f"self_attn.{n}.weight"] = torch.randn(width, width)
        sd[p + f"self_attn.{n}.bias"] = torch.randn(width)
    sd[p + "mlp.fc1.weight"] = torch.randn(4 * width, width)
    sd[p + "mlp.fc2.weight"] = torch.randn(width, 4 * width)
    sd[p + "layer_norm1.weight"] = torch.ones(width)
sd["embeddings.position_ids"] = torch.arange(50)
bin_path = os.path.join(out, "pytorch_model.bin")
st_path = os.path.join(out, "model.safetensors")
torch.save(sd, bin_path)
names = {torch.float32: ("F32", "<f4"), torch.int64: ("I64", "<i8")}
header, off = {}, 0
for k in sorted(sd):
    n = sd[k].numel() * sd[k].element_size()
    header[k] = {"dtype": names[sd[k].dtype][0], "shape": list(sd[k].shape), "data_offsets": [off, off + n]}
    off += n
h = json.dumps(header).encode()
h += b" " * (-len(h) % 8)
with open(st_path, "wb") as f:
    f.write(struct.pack("<Q", len(h)) + h)
    for k in sorted(sd):
        f.write(sd[k].numpy().tobytes())

def best(fn):
    times = []
    for _ in range(repeats):
        t = time.perf_counter(); fn(); times.append(time.perf_counter() - t)
    return min(times)

def st_read(touch):
    with open(st_path, "rb") as f:
        m = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_COPY)
    n = struct.unpack("<Q", m[:8])[0]
    hd = json.loads(m[8:8 + n])
    base = 8 + n
    total = 0.0
    for k, v in hd.items():
        b, e = v["data_offsets"]
        a = torch.from_numpy(np.frombuffer(m, dtype=dict(F32="<f4", I64="<i8")[v["dtype"]],
                                           count=(e - b) // (4 if v["dtype"] == "F32" else 8), offset=base + b).reshape(v["shape"]))
        if touch:
            total += float(a.sum())
    return total

torch.set_num_threads(2)
for name, fn, path in [("python_torch_load_bin", lambda: torch.load(bin_path), bin_path),
                       ("python_safetensors_mmap_open", lambda: st_read(False), st_path),
                       ("python_safetensors_mmap_touch_all", lambda: st_read(True), st_path)]:
    t = best(fn)
    print(f"{name:40s} {t * 1e3:9.1f} ms  {os.path.getsize(path) / t / 1e6:10.0f} MB/s")
