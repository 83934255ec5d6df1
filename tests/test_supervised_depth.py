#!/usr/bin/env python3
"""tools/supervised_depth_torch.py, offline (ctest entry supervised_depth): a tiny vkdba run
generates its data and writes its starting weights (`--dump-batches`); the tool trains its depth
network on the generated exact depth and writes a run folder, and

- the loss falls: at lr 1e-3 the mean of the last 10 of 60 steps is under 0.6 of the first 10's
  (0.22 measured);
- `vkdba infer` of the written run gives the depth of the same weights in PyTorch (to 1e-3
  relative), so the trained tensors land where vkdba reads them;
- every tensor but the depth network's (the pose network, the BA layer's) is the run's own;
- a folder without split lists, or without exact depth, is refused naming the file.

usage: test_supervised_depth.py VKDBA_BINARY   (needs python3-torch)
"""
import json
import os
import shutil
import subprocess
import sys
import tempfile
import unittest

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
TOOLS = os.path.join(os.path.dirname(HERE), "tools")
TOOL = os.path.join(TOOLS, "supervised_depth_torch.py")
sys.path.insert(0, TOOLS)

import vkdba_weights as vw  # noqa: E402

VKDBA = None
STEPS = 60


def run(args):
    return subprocess.run(args, capture_output=True, text=True)


class SupervisedDepth(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.mkdtemp()
        cls.data, cls.run_dir = os.path.join(cls.tmp, "data"), os.path.join(cls.tmp, "run")
        cls.dump, cls.out = os.path.join(cls.tmp, "dump"), os.path.join(cls.tmp, "sup")
        p = run([VKDBA, "train", "--preset", "tiny", "--steps", "1", "--data", cls.data, "--run", cls.run_dir,
                 "--dump-batches", cls.dump, "--checkpoint-every", "0", "--picture-every", "0", "--val-every", "0",
                 "--no-progress"])
        if p.returncode != 0:
            raise AssertionError("vkdba train failed:\n" + p.stdout + p.stderr)
        cls.tool = run([sys.executable, TOOL, cls.data, "--like", cls.run_dir, "--start",
                        os.path.join(cls.dump, "start.safetensors"), "--steps", str(STEPS), "--lr", "1e-3",
                        "--out", cls.out])
        print("\n" + cls.tool.stdout, file=sys.stderr)
        if cls.tool.returncode != 0:
            raise AssertionError("supervised_depth_torch.py failed:\n" + cls.tool.stdout + cls.tool.stderr)

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp, ignore_errors=True)

    def test_loss_falls(self):
        with open(os.path.join(self.out, "log.jsonl")) as f:
            loss = [json.loads(line)["loss"] for line in f]
        self.assertEqual(len(loss), STEPS)
        first, last = np.mean(loss[:10]), np.mean(loss[-10:])
        print("\n  loss: first 10 steps %.4f, last 10 %.4f" % (first, last), file=sys.stderr)
        self.assertLess(last, 0.6 * first)

    def test_run_gives_the_networks_depth(self):
        import torch
        from PIL import Image
        t, meta = vw.read_safetensors(os.path.join(self.out, "checkpoint.safetensors"))
        cfg = vw.parse_config(meta, "the written run")
        net, sd = vw.depth_state(t, cfg)
        net.load_state_dict(sd)
        net.eval()
        image = sorted(os.path.join(r, f) for r, _, fs in os.walk(os.path.join(self.data, "2011_09_26"))
                       for f in fs if f.endswith(".png") and "image_02" in r)[0]
        x = np.asarray(Image.open(image).convert("RGB"), np.float32) / 255
        self.assertEqual(x.shape[:2], (cfg["height"], cfg["width"]))
        with torch.no_grad():
            disp = net(torch.from_numpy(x.transpose(2, 0, 1)[None].copy()))[0, 0].numpy().astype(np.float64)
        torch_depth = vw.disp_to_depth(disp, cfg)
        o = os.path.join(self.tmp, "infer")
        p = run([VKDBA, "infer", "--run", self.out, "--out", o, image, "--no-progress"])
        self.assertEqual(p.returncode, 0, p.stdout + p.stderr)
        depth = np.load(os.path.join(o, os.path.splitext(os.path.basename(image))[0] + "_depth.npy"))
        self.assertGreater(np.log(depth).std(), 1e-3)  # a map, not a constant
        worst = float(np.max(np.abs(depth - torch_depth) / torch_depth))
        print("\n  vkdba infer of the written run against PyTorch: %.1e relative" % worst, file=sys.stderr)
        self.assertLess(worst, 1e-3)

    def test_other_tensors_are_the_runs(self):
        t, _ = vw.read_safetensors(os.path.join(self.out, "checkpoint.safetensors"))
        like, _ = vw.read_safetensors(os.path.join(self.run_dir, "checkpoint.safetensors"))
        kept = [k for k in like if not k.startswith(("encoder.", "depth.", "optimizer.", "ema."))]
        self.assertTrue(any(k.startswith("pose") for k in kept))
        for k in kept:
            np.testing.assert_array_equal(t[k], like[k], err_msg=k)
        changed = [k for k in t if k.startswith("depth.") and not np.array_equal(t[k], like[k])]
        self.assertTrue(changed)

    def test_bad_data_names_the_file(self):
        empty = os.path.join(self.tmp, "empty")
        os.makedirs(empty, exist_ok=True)
        p = run([sys.executable, TOOL, empty, "--like", self.run_dir, "--lr", "1e-4", "--steps", "1"])
        self.assertNotEqual(p.returncode, 0)
        self.assertIn(os.path.join(empty, "splits", "train_files.txt"), p.stderr)
        # A dataset whose exact depth is gone (KITTI has none).
        copy = os.path.join(self.tmp, "noexact")
        shutil.copytree(os.path.join(self.data, "splits"), os.path.join(copy, "splits"))
        p = run([sys.executable, TOOL, copy, "--like", self.run_dir, "--lr", "1e-4", "--steps", "1"])
        self.assertNotEqual(p.returncode, 0)
        self.assertIn("train_files.txt line 1", p.stderr)
        self.assertIn("image_02", p.stderr)


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    VKDBA = os.path.abspath(sys.argv.pop(1))
    unittest.main(verbosity=2)
