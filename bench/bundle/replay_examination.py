#!/usr/bin/python3
"""Replay an evaluated examination through `ragruss ask --serve --policy` and compare every step.

`ragruss evaluate --save-frames` writes each step's frame I_t as <out>/<mode>/<subject>/frames/NNNN.png
beside steps.jsonl. This script starts one server with the same bundle and mode, sends those frames as
one examination, one request line per frame, the way a robot would, and checks that every reply names the
stage, the next API and the answer text evaluate logged for that step. It is also a small example of
a robot-side client: write a request line, read one reply line, execute reply["next_api"].

  ragruss evaluate --bundle B --subjects S --subject-ids vol_025 --modes rag@2+consistent+confirm-motion \\
                   --save-frames --out CL
  /usr/bin/python3 bench/bundle/replay_examination.py --binary build/apps/ragruss --bundle B \\
                   --run CL --mode rag@2+consistent+confirm-motion --subject vol_025

Prints one line per differing step and a JSON summary line last (steps, differing steps, seconds,
per-step round trip median / p95 in ms); exits 1 when a step differs. Standard library only.
"""
import argparse
import json
import os
import subprocess
import sys
import time


def percentile(values, p):
    if not values:
        return 0.0
    s = sorted(values)
    return s[min(len(s) - 1, max(0, int(round(p / 100.0 * len(s) + 0.5)) - 1))]


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--binary", default="build/apps/ragruss")
    p.add_argument("--bundle", required=True, help="the bundle folder evaluate used")
    p.add_argument("--run", required=True, help="evaluate's --out folder (run with --save-frames)")
    p.add_argument("--mode", required=True, help="one of the run's modes")
    p.add_argument("--subject", required=True, help="one of the run's subjects")
    p.add_argument("--max-new-tokens", type=int, default=48, help="as evaluate's --max-new-tokens")
    p.add_argument("--threads", type=int, default=0, help="--threads of the server (0: its default)")
    args = p.parse_args()

    folder = os.path.join(args.run, args.mode, args.subject)
    with open(os.path.join(folder, "steps.jsonl")) as f:
        steps = [json.loads(line) for line in f if line.strip()]
    frames = [os.path.abspath(os.path.join(folder, "frames", f"{t:04d}.png")) for t in range(len(steps))]
    missing = [f for f in frames if not os.path.exists(f)]
    if missing:
        sys.exit(f"{missing[0]}: no such frame (run evaluate with --save-frames)")

    cmd = [args.binary, "ask", "--serve", "--policy", args.mode, "--bundle", args.bundle, "--max-new-tokens",
           str(args.max_new_tokens), "--quiet"] + (["--threads", str(args.threads)] if args.threads else [])
    t0 = time.time()
    server = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    differing, round_trips = 0, []
    for t, frame in enumerate(frames):
        sent = time.time()
        server.stdin.write(json.dumps({"id": t, "examination": args.subject, "current": frame}) + "\n")
        server.stdin.flush()
        line = server.stdout.readline()
        while line and not line.startswith("{"):
            line = server.stdout.readline()
        if not line:
            sys.exit(f"the server ended at step {t} (exit {server.wait()})")
        round_trips.append(1000.0 * (time.time() - sent))
        reply = json.loads(line)
        want = steps[t]
        got = (reply.get("stage_number"), reply.get("next_api"), reply.get("answer"))
        if not reply.get("ok") or got != (want["stage"], want["api"], want["text"]):
            differing += 1
            print(f"step {t}: evaluate {(want['stage'], want['api'], want['text'])}, server "
                  f"{got if reply.get('ok') else reply.get('error')}")
        # A robot would now execute reply["next_api"] and render the next frame.
    server.stdin.close()
    code = server.wait()
    summary = {"steps": len(steps), "differing": differing, "seconds": round(time.time() - t0, 1),
               "round_trip_ms": {"median": round(percentile(round_trips, 50), 1),
                                 "p95": round(percentile(round_trips, 95), 1)},
               "mode": args.mode, "subject": args.subject, "server_exit": code}
    print(json.dumps(summary))
    return 0 if differing == 0 and code == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
