#!/usr/bin/env python3
"""Median, minimum and count of a run's step times (log.jsonl's step_ms) from step --from on:
the first steps compile pipelines, so docs/benchmarks.md quotes steps 3..N.

    vkdba train --steps 10 --checkpoint-every 0 --picture-every 0 --val-every 0 --run /tmp/st
    python3 tools/step_time.py /tmp/st [--from 3]
"""
import argparse
import json
import os
import statistics
import sys


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", help="run folder holding log.jsonl")
    ap.add_argument("--from", dest="first", type=int, default=3, help="first step counted (default 3)")
    a = ap.parse_args()
    path = os.path.join(a.run, "log.jsonl")
    if not os.path.exists(path):
        sys.exit(f"step_time: {path} does not exist")
    ms = []
    with open(path) as f:
        for n, line in enumerate(f, 1):
            try:
                r = json.loads(line)
            except json.JSONDecodeError as e:
                sys.exit(f"step_time: {path}:{n}: {e}")
            if "step_ms" in r and r.get("step", 0) >= a.first:
                ms.append(r["step_ms"])
    if not ms:
        sys.exit(f"step_time: {path} has no step_ms from step {a.first} on")
    print(f"{a.run}: median {statistics.median(ms):.0f} ms over {len(ms)} steps (min {min(ms):.0f})")


if __name__ == "__main__":
    main()
