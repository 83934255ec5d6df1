#!/usr/bin/env python3
"""Sums a profiled step's Chrome trace (vkdba train --profile-step N writes profile_step_N.json)
per kernel: dispatches, milliseconds and share of the step's kernel time, largest first.

    /usr/bin/python3 tools/trace_summary.py RUN/profile_step_2.json [--top 25]
"""
import argparse
import collections
import json
import sys


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("trace")
    ap.add_argument("--top", type=int, default=25, help="rows to print (default 25)")
    a = ap.parse_args()
    try:
        with open(a.trace) as f:
            events = json.load(f)["traceEvents"]
    except (OSError, ValueError, KeyError) as e:
        sys.exit(f"trace_summary: {a.trace}: not a readable Chrome trace ({e})")
    ms = collections.Counter()
    count = collections.Counter()
    for e in events:
        if e.get("ph") == "X":
            ms[e["name"]] += e["dur"] / 1000.0
            count[e["name"]] += 1
    total = sum(ms.values())
    print(f"total {total:.1f} ms of kernels in {sum(count.values())} dispatches")
    for name, t in ms.most_common(a.top):
        print(f"{name:28s} {count[name]:5d} {t:9.1f} ms {100 * t / total:5.1f}%")


if __name__ == "__main__":
    main()
