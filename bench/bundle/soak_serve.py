#!/usr/bin/python3
"""Soak of `ragruss ask --serve`: N requests (default 100,000), a seeded mix of valid ones and a corpus
of malformed ones, through one server process; checks one reply line per request, an error line
({"ok": false}) for every malformed request and an answer for every valid one, and that resident memory
(VmRSS, sampled every --sample requests) drifts less than --max-drift % from the end of the warm-up
(--warmup requests) to the end.

  make soak                                # builds, makes the bundle (experiments/mini.yaml), runs this
  /usr/bin/python3 bench/bundle/soak_serve.py --binary build/apps/ragruss --bundle DIR --frames DIR

The bundle and frames: --bundle (a `ragruss export` folder) and --frames (PNG files); without them the
script runs experiments/mini.yaml into --work (skipped when done) and renders frames with
`ragruss slice` from its phantom. Malformed kinds: truncated JSON, binary garbage, not an object,
wrong types (k, mode, previous_stage, constrained, images), missing images, a corrupt PNG file,
corrupt base64, an unknown stage, an unknown mode, no images. Prints one JSON summary line last; exits
1 when a check fails. Standard library only.

With --policy MODE the server runs examinations (`ask --serve --policy MODE`): the valid requests are
frames of --examinations examinations in turn, with a "reset" now and then and an "end" followed by a new
examination, and the malformed kinds are those of an examination request (the keys of a single query,
wrong types, "end" with an image or for an examination that is not open, no image).
"""
import argparse
import base64
import json
import os
import random
import struct
import subprocess
import sys
import threading
import time
import zlib


def rss_kb(pid):
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return 0


def gray_png(width, height):
    """An 8-bit grayscale PNG (a gradient), from zlib alone."""
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    rows = b"".join(b"\0" + bytes((x * 16 + y) % 256 for x in range(width)) for y in range(height))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)) +
            chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b""))


def make_inputs(args):
    """The bundle and a list of frame PNGs: given, or made from experiments/mini.yaml in --work."""
    work = os.path.abspath(args.work)
    os.makedirs(work, exist_ok=True)
    mini = os.path.join(work, "runs", "mini")
    if not args.bundle or not (args.frames or args.subject):
        subprocess.run([args.binary, "run", os.path.join(args.source, "experiments", "mini.yaml"), "--runs-dir",
                        os.path.join(work, "runs"), "-q"], check=True, stdout=subprocess.DEVNULL)
    bundle = args.bundle or os.path.join(mini, "export", "bundle")
    if args.frames:
        return bundle, sorted(os.path.join(args.frames, f) for f in os.listdir(args.frames) if f.endswith(".png"))
    subject = args.subject or os.path.join(mini, "phantom", "vol_002")
    frames_dir = os.path.join(work, "frames")
    os.makedirs(frames_dir, exist_ok=True)
    frames = []
    for z in range(10, 10 + 2 * args.distinct_frames, 2):
        out = os.path.join(frames_dir, f"z{z:03d}.png")
        if not os.path.exists(out):
            subprocess.run([args.binary, "slice", "--subject", subject, "--z", str(z), "--out", out, "-q"], check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        frames.append(out)
    return bundle, frames


def corpus(frames, work, rng):
    """Malformed request makers: kind -> f(id) -> line (str or bytes)."""
    corrupt_png = os.path.join(work, "corrupt.png")
    with open(frames[0], "rb") as f:
        png = f.read()
    with open(corrupt_png, "wb") as f:
        f.write(png[: len(png) // 3])  # a PNG cut short
    garbage_png = os.path.join(work, "garbage.png")
    with open(garbage_png, "wb") as f:
        f.write(bytes(rng.getrandbits(8) for _ in range(4096)))
    small_png = os.path.join(work, "small.png")
    with open(small_png, "wb") as f:
        f.write(gray_png(8, 8))  # a readable frame of the wrong size
    cur, prev = frames[0], frames[1]

    def valid(i):
        return {"id": i, "current": cur, "previous": prev}

    def dump(req):
        return json.dumps(req)

    def truncated(i):
        text = dump(valid(i) | {"k": 2, "mode": "rag-only"})
        return text[: rng.randrange(1, len(text) - 1)]

    def garbage(i):
        n = rng.randrange(1, 400)
        return bytes(rng.choice([b for b in range(256) if b not in (10,)]) for _ in range(n)) + b" x"

    def with_(**fields):  # a callable value is drawn anew for every request
        return lambda i: dump(valid(i) | {k: v() if callable(v) else v for k, v in fields.items()})

    def without(key):
        def f(i):
            r = valid(i)
            del r[key]
            return dump(r)
        return f

    return {
        "truncated JSON": truncated,
        "binary garbage": garbage,
        "not an object": lambda i: rng.choice(["[1, 2, 3]", "42", "\"current\"", "null", "true", "{}"]),
        "wrong type: k": with_(k=lambda: rng.choice(["two", 1.5, [2], None, -1, 10**12])),
        "wrong type: mode": with_(mode=7),
        "wrong type: previous_stage": with_(previous_stage=["Examine CCA proximal"]),
        "wrong type: constrained": with_(constrained="yes"),
        "wrong type: image": with_(current=5),
        "image object without path": with_(previous={"file": prev}),
        "missing image file": with_(current=os.path.join(work, "no_such_frame.png")),
        "corrupt image: truncated PNG": with_(current=corrupt_png),
        "corrupt image: random bytes": with_(previous=garbage_png),
        "image of the wrong size": with_(current=small_png),
        "corrupt base64": with_(current={"base64": "!!not base64!!"}),
        "base64 of no image": with_(current={"base64": base64.b64encode(b"hello, not a PNG").decode()}),
        "unknown stage": with_(previous_stage="Examine the left ear"),
        "unknown mode": with_(mode="telepathy"),
        "no images": without("current"),
    }


def examination_corpus(frames, work, rng):
    """Malformed `--serve --policy` request makers: kind -> f(id) -> line."""
    base = corpus(frames, work, rng)
    cur = frames[0]

    def with_(**fields):
        return lambda i: json.dumps({"id": i, "examination": "s0", "current": cur} | fields)

    return {
        "truncated JSON": base["truncated JSON"],
        "binary garbage": base["binary garbage"],
        "not an object": base["not an object"],
        "query key: previous": with_(previous=frames[1]),
        "query key: previous_stage": with_(previous_stage="Examine CCA proximal"),
        "query key: k": with_(k=2),
        "query key: mode": with_(mode="rag"),
        "wrong type: examination": with_(examination=[1]),
        "wrong type: reset": with_(reset="yes"),
        "end with an image": with_(end=True),
        "end of an examination not open": lambda i: json.dumps({"id": i, "examination": "never opened", "end": True}),
        "missing image file": with_(current=os.path.join(work, "no_such_frame.png")),
        "corrupt base64": with_(current={"base64": "!!not base64!!"}),
        "image of the wrong size": with_(current=os.path.join(work, "small.png")),
        "no image": lambda i: json.dumps({"id": i, "examination": "s1"}),
    }


def examination_plan(args, frames, rng):
    """(line bytes, expected ok, kind) for `--serve --policy`: frames of --examinations examinations in turn."""
    kinds = examination_corpus(frames, args.work, rng)
    names = sorted(kinds)
    plan, step = [], {}
    for i in range(args.requests):
        if rng.random() < args.malformed:
            kind = rng.choice(names)
            line = kinds[kind](i)
            plan.append((line if isinstance(line, bytes) else line.encode(), False, kind))
            continue
        examination = f"s{i % args.examinations}"
        if step.get(examination, 0) >= 200 and rng.random() < 0.02:  # an examination ends; the next starts anew
            plan.append((json.dumps({"id": i, "examination": examination, "end": True}).encode(), True, "valid end"))
            step[examination] = 0
            continue
        req = {"id": i, "examination": examination, "current": frames[step.get(examination, 0) % len(frames)]}
        if rng.random() < 0.005:
            req["reset"] = True
        step[examination] = step.get(examination, 0) + 1
        plan.append((json.dumps(req).encode(), True, "valid frame"))
    return plan


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--binary", default="build/apps/ragruss")
    p.add_argument("--source", default=os.path.dirname(os.path.dirname(here)), help="repository root")
    p.add_argument("--bundle", help="bundle folder (default: made from experiments/mini.yaml)")
    p.add_argument("--frames", help="folder of PNG frames (default: rendered from --subject)")
    p.add_argument("--subject", help="subject folder the frames are sliced from (default: the mini phantom's vol_002)")
    p.add_argument("--work", default="build/soak", help="scratch folder")
    p.add_argument("--requests", type=int, default=100000)
    p.add_argument("--malformed", type=float, default=0.4, help="fraction of malformed requests")
    p.add_argument("--llm-every", type=int, default=50, help="every n-th valid request is mode rag (the LLM)")
    p.add_argument("--distinct-frames", type=int, default=40, help="frames rendered (valid requests pick pairs)")
    p.add_argument("--warmup", type=int, default=10000, help="requests before the reference RSS")
    p.add_argument("--sample", type=int, default=1000, help="RSS sampled every n replies")
    p.add_argument("--max-drift", type=float, default=5.0, help="allowed RSS drift after warm-up, %%")
    p.add_argument("--seed", type=int, default=23)
    p.add_argument("--threads", type=int, default=1, help="--threads of the server")
    p.add_argument("--policy", help="run examinations: `ask --serve --policy POLICY` (e.g. rag-only@2+confirm)")
    p.add_argument("--examinations", type=int, default=8, help="with --policy: examinations open at once (at most 64)")
    args = p.parse_args()

    rng = random.Random(args.seed)
    bundle, frames = make_inputs(args)
    os.makedirs(args.work, exist_ok=True)
    kinds = corpus(frames, args.work, rng)
    kind_names = sorted(kinds)

    # The request stream: (line bytes, expected ok, kind).
    plan = examination_plan(args, frames, rng) if args.policy else []
    n_valid = 0
    for i in range(0 if args.policy else args.requests):
        if rng.random() < args.malformed:
            kind = rng.choice(kind_names)
            line = kinds[kind](i)
            plan.append((line if isinstance(line, bytes) else line.encode(), False, kind))
        else:
            n_valid += 1
            a, b = rng.sample(frames, 2)
            mode = "rag" if n_valid % args.llm_every == 0 else "rag-only"
            req = {"id": i, "current": a, "previous": b, "mode": mode, "k": rng.choice([0, 1, 2]),
                   "previous_stage": rng.choice(["", "Examine CCA proximal", "Examine CCA distal"]),
                   "constrained": rng.random() < 0.5}
            if rng.random() < 0.1:
                with open(a, "rb") as f:
                    req["current"] = {"base64": base64.b64encode(f.read()).decode()}
            plan.append((json.dumps(req).encode(), True, "valid " + mode))

    cmd = [args.binary, "ask", "--serve", "--bundle", bundle, "--max-new-tokens", "8", "--quiet", "--threads",
           str(args.threads)] + (["--policy", args.policy] if args.policy else [])
    t0 = time.time()
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)

    def feed():
        try:
            for line, _, _ in plan:
                proc.stdin.write(line + b"\n")
            proc.stdin.close()
        except BrokenPipeError:
            pass

    writer = threading.Thread(target=feed, daemon=True)
    writer.start()

    failures = []
    samples = []  # (replies so far, rss kB)
    replies = errors = 0
    per_kind = {}
    rss_warm = None
    for raw in proc.stdout:
        if not raw.startswith(b"{"):
            continue  # not a reply (the server prints nothing else on stdout with --quiet)
        if replies >= len(plan):
            failures.append("more replies than requests")
            break
        _, want_ok, kind = plan[replies]
        try:
            reply = json.loads(raw)
            ok = reply.get("ok")
        except ValueError:
            failures.append(f"request {replies}: reply is not JSON: {raw[:200]!r}")
            ok = None
        c = per_kind.setdefault(kind, [0, 0])
        c[0] += 1
        if ok is False:
            errors += 1
            c[1] += 1
            if not isinstance(reply.get("error"), str) or not reply["error"]:
                failures.append(f"request {replies} ({kind}): error line without a message")
        if ok is not want_ok and len(failures) < 50:
            failures.append(f"request {replies} ({kind}): expected ok={want_ok}, got {raw[:300]!r}")
        replies += 1
        if replies % args.sample == 0 or replies == args.warmup:
            r = rss_kb(proc.pid)
            samples.append((replies, r))
            if replies == args.warmup:
                rss_warm = r
    rss_end = samples[-1][1] if samples else 0
    code = proc.wait()
    seconds = time.time() - t0
    writer.join(timeout=5)
    if code != 0:
        failures.append(f"the server exited {code}")
    if replies != len(plan):
        failures.append(f"{replies} replies to {len(plan)} requests")
    expected_errors = sum(1 for _, ok, _ in plan if not ok)
    if errors != expected_errors:
        failures.append(f"{errors} error lines for {expected_errors} malformed requests")
    drift = 100.0 * (rss_end - rss_warm) / rss_warm if rss_warm else float("nan")
    if not rss_warm or drift >= args.max_drift:
        failures.append(f"RSS drift {drift:.2f} % after warm-up (bound {args.max_drift} %)")

    for kind in sorted(per_kind):
        n, e = per_kind[kind]
        print(f"  {kind:32s} {n:7d} requests {e:7d} error lines")
    print("  RSS (kB) every %d replies: %s" % (args.sample, " ".join(str(r) for _, r in samples)))
    summary = {"requests": len(plan), "replies": replies, "error_lines": errors, "malformed": expected_errors,
               "rss_warmup_kb": rss_warm, "rss_end_kb": rss_end, "rss_max_kb": max((r for _, r in samples), default=0),
               "drift_percent": round(drift, 3), "warmup_requests": args.warmup, "seconds": round(seconds, 1),
               "requests_per_second": round(len(plan) / seconds, 1), "bundle": bundle, "policy": args.policy,
               "ok": not failures}
    for f in failures:
        print("FAIL:", f)
    print(json.dumps(summary))
    return 0 if not failures else 1


if __name__ == "__main__":
    sys.exit(main())
