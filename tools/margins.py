#!/usr/bin/env python3
"""Summarises the margins the tests record (observed error / tolerance of every check).

Run the suite once per condition with VKDBA_MARGINS pointing at one folder per condition, e.g.

    for t in 1 2 4; do
      (cd build && LP_NUM_THREADS=$t VKDBA_MARGINS=$PWD/margins/threads-$t ctest -j2)
    done
    python3 tools/margins.py build/margins/threads-* --grep 'Gradient|FiniteDiff|Golden|PyTorch'

Each folder name is a condition; within it, files written by the subgroup-size-4 twins (vector
width 128) are a condition of their own. Prints a Markdown table: per test, its worst margin, the
check (file:line) and the condition where it was seen, and its worst margin under each condition.
A margin above 0.5 is fragile: the check passes by less than twice its error.
"""
import argparse
import collections
import glob
import math
import os
import re
import sys


def read(folders):
    # worst[(test)][condition] = (margin, site)
    worst = collections.defaultdict(dict)
    conditions = []
    for folder in folders:
        base = os.path.basename(os.path.normpath(folder))
        for path in sorted(glob.glob(os.path.join(folder, "*.tsv"))):
            m = re.search(r"-w([^-]+)-\d+\.tsv$", path)
            width = m.group(1) if m else "native"
            cond = f"{base}, width {width}"
            if cond not in conditions:
                conditions.append(cond)
            with open(path) as f:
                for line in f:
                    parts = line.rstrip("\n").split("\t")
                    if len(parts) != 4:
                        continue
                    test, site, obs, tol = parts
                    obs, tol = float(obs), float(tol)
                    if tol <= 0:
                        continue  # exact checks have no margin
                    margin = obs / tol if math.isfinite(obs) else math.inf
                    prev = worst[test].get(cond)
                    if prev is None or margin > prev[0]:
                        worst[test][cond] = (margin, site)
    return worst, conditions


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folders", nargs="+", help="one VKDBA_MARGINS folder per condition")
    ap.add_argument("--grep", default="", help="only tests whose name matches this regular expression")
    ap.add_argument("--min", type=float, default=0.0, help="only tests whose worst margin is at least this")
    a = ap.parse_args()
    worst, conditions = read(a.folders)
    if not worst:
        sys.exit("margins: no records in " + ", ".join(a.folders))
    rx = re.compile(a.grep) if a.grep else None
    rows = []
    for test, by_cond in worst.items():
        if rx and not rx.search(test):
            continue
        m, site = max(by_cond.values())
        cond = max(by_cond, key=lambda c: by_cond[c][0])
        if m >= a.min:
            rows.append((m, test, site, cond, by_cond))
    rows.sort(reverse=True)
    short = [c.replace(", width ", "/") for c in conditions]
    print("| test | worst margin | check | where | " + " | ".join(short) + " |")
    print("|---|---|---|---|" + "---|" * len(conditions))
    for m, test, site, cond, by_cond in rows:
        cells = [f"{by_cond[c][0]:.3f}" if c in by_cond else "-" for c in conditions]
        print(f"| {test} | {m:.3f} | {site} | {cond.replace(', width ', '/')} | " + " | ".join(cells) + " |")
    fragile = [r for r in rows if r[0] > 0.5]
    print(f"\n{len(rows)} tests, {len(fragile)} with a margin above 0.5", file=sys.stderr)


if __name__ == "__main__":
    main()
