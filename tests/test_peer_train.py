#!/usr/bin/env python3
"""vkdba's training against its PyTorch peer (tools/peer_train_torch.py), offline (ctest entry
peer_train): a tiny run with the BA layer off writes its starting checkpoint and batches
(`vkdba train --dump-batches`), the peer trains on them from the same weights, and

- the first step's loss, and each of its 8 terms, agree to float tolerance (1e-5 relative);
- the first step's whole gradient agrees (||g_peer - g_vkdba|| / ||g_vkdba|| under 5e-3: the
  per-pixel minimum's choice flips at a few near-tied pixels, which moves it by about 1e-3);
- the loss of steps 2 and 3 (after Adam steps on both sides) agrees to 2e-5, their gradient
  norms to 5e-3;
- the peer's weights, written as a run folder, give through `vkdba infer` the depth of vkdba's
  run after the same steps (to 1e-3 relative);
- a peer with twice the smoothness weight misses the first step's loss by far more than the
  tolerance, so the check tells such a change;
- without auto-masking (`--automask off`) the first step's loss, terms and gradient agree as
  well, and a peer that masks misses that loss.

usage: test_peer_train.py VKDBA_BINARY   (needs python3-torch)
"""
import os
import shutil
import subprocess
import sys
import tempfile
import unittest

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(HERE), "tools"))

import peer_train_torch as peer  # noqa: E402
import vkdba_weights as vw  # noqa: E402

VKDBA = None
STEPS = 3
TERMS = ["photometric_%d" % s for s in range(4)] + ["smoothness_%d" % s for s in range(4)]


def dumped_run(tmp, steps, *options):
    """A tiny BA-off vkdba run of `steps` steps in tmp/run, its batches dumped into tmp/dump."""
    run_dir, dump = os.path.join(tmp, "run"), os.path.join(tmp, "dump")
    p = subprocess.run([VKDBA, "train", "--preset", "tiny", "--ba", "off", "--steps", str(steps), "--data",
                        os.path.join(tmp, "data"), "--run", run_dir, "--dump-batches", dump,
                        "--checkpoint-every", "0", "--picture-every", "0", "--val-every", "0", "--no-progress",
                        *options], capture_output=True, text=True)
    if p.returncode != 0:
        raise AssertionError("vkdba train failed:\n" + p.stdout + p.stderr)
    return run_dir, dump


class PeerTraining(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        peer.torch.set_num_threads(2)  # the peer's default (its float32 gradients are coarser on one thread)
        cls.tmp = tempfile.mkdtemp()
        cls.run_dir, cls.dump = dumped_run(cls.tmp, STEPS)
        cls.log = peer.vkdba_log(cls.run_dir)
        cls.recs, cls.model = peer.train(cls.dump)
        for r in cls.recs:
            v = cls.log[r["step"]]
            print("\n  step %d: loss %.7e / vkdba %.7e (%.1e), |g| %.6e / %.6e (%.1e)" % (
                r["step"], r["loss"], v["loss"], peer.rel(r["loss"], v["loss"]), r["grad_norm"], v["grad_norm"],
                peer.rel(r["grad_norm"], v["grad_norm"])), file=sys.stderr, end="")
        print("\n  step 1 gradient: %.1e relative" % cls.recs[0]["gradient_vs_vkdba"]["rel_diff"], file=sys.stderr)

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp)

    def test_dump_holds_the_run(self):
        names = sorted(os.listdir(self.dump))
        self.assertEqual(names, ["batch_%06d.safetensors" % s for s in range(1, STEPS + 1)] + ["start.safetensors"])
        t, meta = vw.read_safetensors(os.path.join(self.dump, "start.safetensors"))
        self.assertEqual(meta["state.step"], "0")
        self.assertEqual(meta["model.ba"], "off")
        for s in range(1, STEPS + 1):
            b, m = vw.read_safetensors(os.path.join(self.dump, "batch_%06d.safetensors" % s))
            self.assertEqual(m["step"], str(s))
            self.assertEqual(b["images"].shape, (2, 3, 3, 40, 48))
            self.assertEqual(b["images"].shape, b["images_aug"].shape)
            self.assertEqual(b["K"].shape, (2, 3, 3))
            self.assertEqual(any(k.startswith("grad.") for k in b), s == 1)  # the first step's gradient only
        self.assertEqual([r["step"] for r in self.recs], list(range(1, STEPS + 1)))

    def test_first_step_loss(self):
        r, v = self.recs[0], self.log[1]
        self.assertLess(peer.rel(r["loss"], v["loss"]), 1e-5)
        for k in TERMS:
            self.assertLess(peer.rel(r[k], v[k]), 1e-5, k)

    def test_first_step_gradient(self):
        g = self.recs[0]["gradient_vs_vkdba"]
        self.assertLess(g["rel_diff"], 5e-3, g["worst_tensor"])
        self.assertLess(peer.rel(self.recs[0]["grad_norm"], self.log[1]["grad_norm"]), 5e-3)

    def test_next_steps(self):
        for r in self.recs[1:]:
            v = self.log[r["step"]]
            self.assertLess(peer.rel(r["loss"], v["loss"]), 2e-5, r["step"])
            self.assertLess(peer.rel(r["grad_norm"], v["grad_norm"]), 5e-3, r["step"])

    def test_peer_run_is_a_vkdba_run(self):
        # The peer's weights after the 3 steps, as a run folder: vkdba infer reads it and gives
        # the depth of vkdba's own run after the same steps.
        out = os.path.join(self.tmp, "peer_run")
        peer.save_run(self.model, self.model.optimizer, self.recs, self.model.start_meta, self.run_dir, out)
        t, meta = vw.read_safetensors(os.path.join(out, "checkpoint.safetensors"))
        self.assertEqual(meta["state.step"], str(STEPS))
        data = os.path.join(self.tmp, "data")
        image = sorted(os.path.join(r, f) for r, _, fs in os.walk(data) for f in fs if f.endswith(".png"))[0]
        depth = {}
        for name, run in (("peer", out), ("vkdba", self.run_dir)):
            o = os.path.join(self.tmp, "infer_" + name)
            p = subprocess.run([VKDBA, "infer", "--run", run, "--out", o, image, "--no-progress"], capture_output=True,
                               text=True)
            self.assertEqual(p.returncode, 0, p.stdout + p.stderr)
            depth[name] = np.load(os.path.join(o, os.path.splitext(os.path.basename(image))[0] + "_depth.npy"))
        self.assertGreater(np.log(depth["vkdba"]).std(), 1e-3)  # a map, not a constant
        worst = float(np.max(np.abs(depth["peer"] - depth["vkdba"]) / depth["vkdba"]))
        print("\n  vkdba infer of the peer's run against vkdba's after %d steps: %.1e relative" % (STEPS, worst),
              file=sys.stderr)
        self.assertLess(worst, 1e-3)

    def test_a_different_loss_is_told_apart(self):
        t, meta = vw.read_safetensors(os.path.join(self.dump, "start.safetensors"))
        w = float(meta["model.smoothness_weight"])
        recs, _ = peer.train(self.dump, steps=1, overrides={"smoothness_weight": 2 * w})
        self.assertGreater(peer.rel(recs[0]["loss"], self.log[1]["loss"]), 1e-4)


class PeerTrainingWithoutAutomask(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        peer.torch.set_num_threads(2)
        cls.tmp = tempfile.mkdtemp()
        cls.run_dir, cls.dump = dumped_run(cls.tmp, 1, "--automask", "off")
        cls.log = peer.vkdba_log(cls.run_dir)
        cls.recs, _ = peer.train(cls.dump, steps=1)

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp)

    def test_first_step(self):
        r, v = self.recs[0], self.log[1]
        self.assertLess(peer.rel(r["loss"], v["loss"]), 1e-5)
        for k in TERMS:
            self.assertLess(peer.rel(r[k], v[k]), 1e-5, k)
        g = r["gradient_vs_vkdba"]
        self.assertLess(g["rel_diff"], 5e-3, g["worst_tensor"])

    def test_masking_is_told_apart(self):
        recs, _ = peer.train(self.dump, steps=1, overrides={"automask": True})
        self.assertGreater(peer.rel(recs[0]["loss"], self.log[1]["loss"]), 1e-4)


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    VKDBA = os.path.abspath(sys.argv.pop(1))
    unittest.main(verbosity=2)
