#!/usr/bin/env python3
"""abs_rel of depth predictions against the generator's exact depth, per band of image rows and
per band of exact depth.

Takes the float depth maps `vkdba infer` writes (<frame>_depth.npy) and the generated drive's
exact depth (exact/depth_02/<frame>.png, 16-bit, depth * 256), as pairs of folders, one pair per
drive. It scores the rows of the Garg crop and up to 80 m, median-scaled per image, and prints
each band's median exact and predicted depth: where in the image a model's depth is wrong; with
--by-depth also each band of exact depth's share of the pixels, abs_rel and median
predicted / exact ratio: at which distances.

    vkdba infer --run runs/default --out /tmp/pred runs/data/2011_09_26/<test drive>/image_02/data/<frames>
    /usr/bin/python3 tools/depth_error_by_row.py /tmp/pred runs/data/2011_09_26/<test drive>/exact/depth_02 [--band 6]
    # every test drive at once (infer keeps each input's drive folder under --out):
    vkdba infer --run runs/default --out /tmp/pred $(awk '{printf "runs/data/%s/image_02/data/%s.png\n", $1, $2}' runs/data/splits/test_files.txt)
    /usr/bin/python3 tools/depth_error_by_row.py --by-depth $(for d in $(cut -d' ' -f1 runs/data/splits/test_files.txt | sort -u); do
        echo /tmp/pred/$(basename $d)/image_02/data runs/data/$d/exact/depth_02; done)

Needs python3-numpy and python3-pil.
"""
import argparse
import glob
import os
import sys

import numpy as np
from PIL import Image


GARG_TOP = 0.40810811  # the Garg crop's first row, as a fraction of the height


def scaled_errors(pred, exact):
    """[N,H,W] predictions and exact depths -> (the predictions median-scaled per image, the mask of
    the Garg crop's rows with exact depth in (1e-3, 80) m, |pred - exact| / exact there)."""
    pred = np.array(pred, dtype=np.float64)
    exact = np.asarray(exact, dtype=np.float64)
    valid = (exact > 1e-3) & (exact < 80)
    valid[:, :int(GARG_TOP * exact.shape[1])] = False
    for i in range(len(pred)):
        pred[i] *= np.median(exact[i][valid[i]]) / np.median(pred[i][valid[i]])
    return pred, valid, np.abs(pred - exact) / np.where(valid, exact, 1.0)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dirs", nargs="+", metavar="PRED_DIR EXACT_DIR",
                    help="pairs: a folder of <frame>_depth.npy from vkdba infer, then the drive's exact/depth_02 folder")
    ap.add_argument("--band", type=int, default=6, help="rows per band (default 6)")
    ap.add_argument("--by-depth", action="store_true", help="also by band of exact depth (0-5-10-15-20-30-40-60-80 m)")
    a = ap.parse_args()
    if len(a.dirs) % 2:
        sys.exit(f"depth_error_by_row: {len(a.dirs)} folders given; they come in pairs PRED_DIR EXACT_DIR")
    P, G = [], []
    for pred_dir, exact_dir in zip(a.dirs[0::2], a.dirs[1::2]):
        preds = sorted(glob.glob(os.path.join(pred_dir, "*_depth.npy")))
        if not preds:
            sys.exit(f"depth_error_by_row: {pred_dir} holds no *_depth.npy")
        for p in preds:
            frame = os.path.basename(p)[: -len("_depth.npy")]
            gpath = os.path.join(exact_dir, frame + ".png")
            if not os.path.exists(gpath):
                sys.exit(f"depth_error_by_row: no exact depth {gpath} for {p}")
            g = np.asarray(Image.open(gpath), dtype=np.float64) / 256.0
            d = np.load(p).astype(np.float64)
            if d.shape != g.shape:
                sys.exit(f"depth_error_by_row: {p} is {d.shape}, its exact depth {gpath} is {g.shape}")
            P.append(d)
            G.append(g)
    P, G = np.array(P), np.array(G)
    h = G.shape[1]
    r0 = int(GARG_TOP * h)
    P, valid, err = scaled_errors(P, G)
    print(f"{len(P)} images, abs_rel over the crop's rows {r0}-{h - 1}: {err[valid].mean():.3f}")
    for r in range(r0, h, a.band):
        m = valid[:, r:r + a.band]
        if not m.any():
            continue
        print(f"  rows {r}-{min(r + a.band, h) - 1}: abs_rel {err[:, r:r + a.band][m].mean():.3f}, "
              f"exact {np.median(G[:, r:r + a.band][m]):.1f} m, predicted {np.median(P[:, r:r + a.band][m]):.1f} m")
    if a.by_depth:
        edges = [0, 5, 10, 15, 20, 30, 40, 60, 80]
        for lo, hi in zip(edges[:-1], edges[1:]):
            m = valid & (G >= lo) & (G < hi)
            if not m.any():
                continue
            print(f"  exact {lo}-{hi} m: {m.sum() / valid.sum():.3f} of the pixels, abs_rel {err[m].mean():.3f}, "
                  f"predicted / exact {np.median(P[m] / G[m]):.2f}")


if __name__ == "__main__":
    main()
