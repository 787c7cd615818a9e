"""VTK's vtkImageReslice on the slicer benchmark's volume and poses, one thread.

Usage: /usr/bin/python3 slicer_vs_vtk.py FIXTURE_DIR [OURS_JSON]
FIXTURE_DIR comes from `bench_slicer --write-fixture DIR`; OURS_JSON is bench_slicer's
--benchmark_out JSON, printed side by side with VTK's frames/s; its rows BM_SlicerTransverse and
BM_SlicerOblique45 must each appear exactly once (matched by full name), or the script exits.
Also checks that VTK's frames equal ours to within rounding (max |difference| <= 1 grey level),
which validates our geometry (pixel centres, pose convention, interpolation) independently.
"""
import json
import sys
import time
from pathlib import Path

import numpy as np
import vtk
from vtk.util import numpy_support

MIN_SECONDS = 2.0      # timing window per pose kind, s
CHECK_FRAMES = 8       # frames per kind compared against ours
MAX_DIFF = 1           # allowed |VTK - ours| in grey levels (float rounding at .5)
MIN_EXACT = 0.99       # fraction of pixels that must match exactly


def load_fixture(d):
    lines = (d / "grid.txt").read_text().split("\n")
    size = [int(v) for v in lines[0].split()]
    spacing = [float(v) for v in lines[1].split()]
    origin = [float(v) for v in lines[2].split()]
    width_mm, depth_mm, cols, rows = lines[3].split()
    probe = (float(width_mm), float(depth_mm), int(cols), int(rows))
    voxels = np.fromfile(d / "volume.raw", dtype=np.uint8)
    assert voxels.size == size[0] * size[1] * size[2], "volume.raw does not match grid.txt"
    poses = {}
    for line in (d / "poses.txt").read_text().split("\n"):
        if not line.strip():
            continue
        parts = line.split()
        poses.setdefault(parts[0], []).append(np.array([float(v) for v in parts[1:]]).reshape(4, 4))
    frames = np.fromfile(d / "frames.raw", dtype=np.uint8).reshape(-1, probe[3], probe[2])
    return size, spacing, origin, probe, voxels, poses, frames


def make_reslice(size, spacing, origin, probe, voxels):
    image = vtk.vtkImageData()
    image.SetDimensions(*size)
    image.SetSpacing(*spacing)
    image.SetOrigin(*origin)
    array = numpy_support.numpy_to_vtk(voxels, deep=True, array_type=vtk.VTK_UNSIGNED_CHAR)
    image.GetPointData().SetScalars(array)
    width_mm, depth_mm, cols, rows = probe
    px, py = width_mm / cols, depth_mm / rows
    reslice = vtk.vtkImageReslice()
    reslice.SetInputData(image)
    reslice.SetInterpolationModeToLinear()
    reslice.SetOutputScalarType(vtk.VTK_UNSIGNED_CHAR)
    # Output coordinates are probe coordinates: the reslice axes are the probe->world pose, and
    # pixel (c, r) sits at x = (c + 0.5) px - width / 2, y = (r + 0.5) py, z = 0.
    reslice.SetOutputSpacing(px, py, 1.0)
    reslice.SetOutputOrigin(0.5 * px - 0.5 * width_mm, 0.5 * py, 0.0)
    reslice.SetOutputExtent(0, cols - 1, 0, rows - 1, 0, 0)
    reslice.SetBackgroundLevel(0.0)
    # No half-voxel border: the sampled region is [0, size - 1] as in ours.
    reslice.BorderOff()
    # One thread, as ours is measured.
    reslice.SetNumberOfThreads(1)
    if hasattr(reslice, "EnableSMPOff"):
        reslice.EnableSMPOff()
    return reslice


def to_vtk_matrix(m):
    out = vtk.vtkMatrix4x4()
    for r in range(4):
        for c in range(4):
            out.SetElement(r, c, float(m[r, c]))
    return out


def render(reslice, matrix, rows, cols):
    reslice.SetResliceAxes(matrix)
    reslice.Update()
    scalars = reslice.GetOutput().GetPointData().GetScalars()
    return numpy_support.vtk_to_numpy(scalars).reshape(rows, cols)


NAMES = {"transverse": "BM_SlicerTransverse", "oblique45": "BM_SlicerOblique45"}


def read_ours(path):
    """pose kind -> (frames/s by CPU time, frames/s by wall clock) from bench_slicer's JSON, each row
    matched by its full name. Exits when a row is missing or appears twice."""
    scale = {"ns": 1e9, "us": 1e6, "ms": 1e3, "s": 1.0}
    rows = [b for b in json.loads(Path(path).read_text())["benchmarks"] if b.get("run_type", "iteration") == "iteration"]
    ours = {}
    for kind, name in NAMES.items():
        found = [b for b in rows if b["name"] == name]
        if len(found) != 1:
            sys.exit(f"slicer_vs_vtk: {len(found)} rows named {name} in {path} (expected exactly one; rows: "
                     f"{', '.join(b['name'] for b in rows) or 'none'})")
        per_s = scale[found[0]["time_unit"]]
        ours[kind] = (per_s / found[0]["cpu_time"], per_s / found[0]["real_time"])
    return ours


def main():
    fixture = Path(sys.argv[1])
    ours = read_ours(sys.argv[2]) if len(sys.argv) > 2 else None  # before the VTK timing
    size, spacing, origin, probe, voxels, poses, frames = load_fixture(fixture)
    vtk.vtkMultiThreader.SetGlobalMaximumNumberOfThreads(1)
    reslice = make_reslice(size, spacing, origin, probe, voxels)
    cols, rows = probe[2], probe[3]
    ok = True
    offset = 0
    results = []
    for kind in ["transverse", "oblique45"]:
        matrices = [to_vtk_matrix(m) for m in poses[kind]]
        ours_frames = frames[offset:offset + len(matrices)]
        offset += len(matrices)
        worst, exact = 0, 1.0
        for i in np.linspace(0, len(matrices) - 1, CHECK_FRAMES).astype(int):
            theirs = render(reslice, matrices[i], rows, cols).astype(int)
            diff = np.abs(theirs - ours_frames[i].astype(int))
            worst = max(worst, int(diff.max()))
            exact = min(exact, float((diff == 0).mean()))
        agree = worst <= MAX_DIFF and exact >= MIN_EXACT
        ok = ok and agree
        print(f"{kind}: VTK vs ours on {CHECK_FRAMES} frames: max |diff| {worst}, exactly equal {100 * exact:.2f} % "
              f"-> {'OK' if agree else 'MISMATCH'}")
        # CPU time of this (single-threaded) process, as Google Benchmark's cpu_time for ours.
        count, cpu_start, wall_start = 0, time.process_time(), time.perf_counter()
        while True:
            for m in matrices:
                reslice.SetResliceAxes(m)
                reslice.Update()
            count += len(matrices)
            cpu = time.process_time() - cpu_start
            if cpu >= MIN_SECONDS:
                break
        wall = time.perf_counter() - wall_start
        results.append((kind, count / cpu, count / wall, ours[kind] if ours else None))
    print("frames/s, 224 x 224 uint8 linear, one thread; cpu = CPU time, wall = wall clock")
    print(f"{'poses':<12} {'VTK cpu':>9} {'ours cpu':>9} {'ratio':>6}   {'VTK wall':>9} {'ours wall':>9} {'ratio':>6}")
    for kind, theirs_cpu, theirs_wall, mine in results:
        if mine:
            print(f"{kind:<12} {theirs_cpu:9.0f} {mine[0]:9.0f} {mine[0] / theirs_cpu:6.2f}   "
                  f"{theirs_wall:9.0f} {mine[1]:9.0f} {mine[1] / theirs_wall:6.2f}")
        else:
            print(f"{kind:<12} {theirs_cpu:9.0f} {'-':>9} {'':>6}   {theirs_wall:9.0f}   (no OURS_JSON given)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
