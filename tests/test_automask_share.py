#!/usr/bin/env python3
"""tools/automask_share.py (ctest entry automask_share): on a small generated dataset

- the exact depth and poses warp the neighbours onto the middle frame: the warp's photometric
  error is under 0.6 of the unwarped frames' (0.51 measured);
- poses of the wrong frames (two apart instead of one) raise the warp's error by more than a
  tenth (1.31x measured here), so the check tells a wrong geometry;
- the pixels counted are the crop's rows with exact depth (the sky has none), and some but not
  all of them are masked;
- a drive without exact depth is refused naming the file.

usage: test_automask_share.py VKDBA_GENERATE_BINARY   (needs python3-torch)
"""
import os
import shutil
import subprocess
import sys
import tempfile
import unittest

HERE = os.path.dirname(os.path.abspath(__file__))
TOOLS = os.path.join(os.path.dirname(HERE), "tools")
sys.path.insert(0, TOOLS)

import automask_share as am  # noqa: E402

GENERATE = None


class AutomaskShare(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.mkdtemp()
        cls.data = os.path.join(cls.tmp, "data")
        p = subprocess.run([GENERATE, "--out", cls.data, "--drives", "2", "--frames", "5", "--test-drives", "1",
                            "--test-frames", "3", "--test-list", "1", "--odometry-sequences", "", "--no-lidar",
                            "--supersample", "1", "--quiet"], capture_output=True, text=True)
        if p.returncode != 0:
            raise AssertionError("vkdba_generate failed:\n" + p.stdout + p.stderr)
        cls.total, cls.masked, cls.rep, cls.ident = am.share(cls.data, 2)
        drives = sorted(os.listdir(os.path.join(cls.data, "2011_09_26")))
        drives = [d for d in drives if d.endswith("_sync")][:2]
        cls.snippets = sum(len(os.listdir(os.path.join(cls.data, "2011_09_26", d, "image_02", "data"))) - 2
                           for d in drives)

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp)

    def test_exact_geometry_aligns_the_frames(self):
        self.assertLess(self.rep, 0.6 * self.ident)

    def test_wrong_poses_are_told_apart(self):
        _, _, rep, _ = am.share(self.data, 2, pose_offset=1)
        self.assertGreater(rep, 1.1 * self.rep)

    def test_shares(self):
        crop = (64 - int(am.GARG_TOP * 64)) * 192
        self.assertTrue(0.5 * crop < self.total.sum() / self.snippets <= crop)
        self.assertTrue(0 < self.masked.sum() < self.total.sum())

    def test_missing_exact_depth_is_named(self):
        data = os.path.join(self.tmp, "broken")
        shutil.copytree(self.data, data)
        gone = os.path.join(data, "2011_09_26", "2011_09_26_drive_0001_sync", "exact", "depth_02", "0000000001.png")
        os.remove(gone)
        p = subprocess.run([sys.executable, os.path.join(TOOLS, "automask_share.py"), data, "--drives", "1"],
                           capture_output=True, text=True)
        self.assertNotEqual(p.returncode, 0)
        self.assertIn(gone, p.stderr)


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    GENERATE = os.path.abspath(sys.argv.pop(1))
    unittest.main(verbosity=2)
