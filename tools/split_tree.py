#!/usr/bin/env python3
"""Builds a KITTI raw tree holding every file a split's snippets need, each a hard link to one
image (one copy per drive: a file takes at most 65,000 links), with one date's calibration copied into every date folder: the files the index asks for,
at the split's real count, for timing `vkdba train --dataset kitti` without the dataset.

    python3 tools/split_tree.py OUT IMAGE CALIB_DATE_DIR SPLIT_FILE... [--stride 1]
"""
import argparse
import os
import shutil


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("image", help="the image every frame links to")
    ap.add_argument("calib", help="a date folder holding the three calibration files")
    ap.add_argument("splits", nargs="+")
    ap.add_argument("--stride", type=int, default=1, help="frames between a snippet's neighbours")
    a = ap.parse_args()
    need, dates = set(), set()
    for split in a.splits:
        for line in open(split):
            if not line.strip():
                continue
            folder, frame, side = line.split()
            cam = "image_02" if side == "l" else "image_03"
            for f in (int(frame) - a.stride, int(frame), int(frame) + a.stride):
                if f >= 0:
                    need.add((folder, cam, f))
            dates.add(folder.split("/")[0])
    for folder, cam, f in sorted(need):
        d = os.path.join(a.out, folder, cam, "data")
        os.makedirs(d, exist_ok=True)
        source = os.path.join(a.out, folder, "linked.png")
        if not os.path.exists(source):
            shutil.copy(a.image, source)
        p = os.path.join(d, "%010d.png" % f)
        if not os.path.exists(p):
            os.link(source, p)
    for date in dates:
        for name in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt", "calib_imu_to_velo.txt"):
            shutil.copy(os.path.join(a.calib, name), os.path.join(a.out, date, name))
    print("%d files in %d date folders under %s" % (len(need), len(dates), a.out))


if __name__ == "__main__":
    main()
