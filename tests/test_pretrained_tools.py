#!/usr/bin/env python3
"""The weight tools against PyTorch, offline, on random weights (ctest entry pretrained_tools):

- torch_to_safetensors.py: torchvision's resnet18 state dict converts exactly; a missing, extra
  or misshaped tensor is refused naming it; the committed golden file of tests/test_pretrained.cpp
  is what tools/gen_pretrained_golden.py writes.
- import_monodepth2.py: a Monodepth2-architecture model (tests/monodepth2_reference.py) saved
  in Monodepth2's four files, imported, gives through `vkdba infer` (DepthInference) the depth
  of Monodepth2's forward; with --ba prior the run also loads (the BA parts are what vkdba
  registers) and gives the same depth; its pose decoder lands in vkdba's (t, r) order.
- export_monodepth2.py: the export loads strictly into Monodepth2's networks, equals the
  imported files, and imports back to the identical checkpoint.
- export_onnx.py: the file passes onnx.checker, and the graph run by tests/onnx_eval.py gives
  vkdba's disparity, for the imported model and for a trained run of vkdba's own kind.
- `vkdba export --format monodepth2|onnx`: the main command's subcommand writes what the tools
  write (the four files load strictly into Monodepth2's networks with the expected keys; with
  --all-scales the ONNX graph's four disparities are vkdba's four heads).

usage: test_pretrained_tools.py VKDBA_BINARY   (needs python3-torch, -torchvision, -onnx)
"""
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import unittest
import zlib

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
TOOLS = os.path.join(os.path.dirname(HERE), "tools")
sys.path.insert(0, TOOLS)
sys.path.insert(0, HERE)

import torch  # noqa: E402

import monodepth2_reference as md2  # noqa: E402
import vkdba_weights as vw  # noqa: E402

VKDBA = None
H, W = 192, 640


def tool(name, *args, expect_ok=True):
    p = subprocess.run([sys.executable, os.path.join(TOOLS, name)] + [str(a) for a in args], capture_output=True,
                       text=True)
    if expect_ok and p.returncode != 0:
        raise AssertionError("%s %s failed:\n%s%s" % (name, " ".join(map(str, args)), p.stdout, p.stderr))
    return p


def write_png(path, rgb):
    rows = b"".join(b"\x00" + rgb[y].tobytes() for y in range(rgb.shape[0]))

    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))

    ihdr = struct.pack(">IIBBBBB", rgb.shape[1], rgb.shape[0], 8, 2, 0, 0, 0)
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b""))


def vkdba_depth(run, image, out):
    p = subprocess.run([VKDBA, "infer", "--run", run, "--out", out, image, "--no-progress"], capture_output=True, text=True)
    if p.returncode != 0:
        raise AssertionError("vkdba infer --run %s failed:\n%s%s" % (run, p.stdout, p.stderr))
    return np.load(os.path.join(out, os.path.splitext(os.path.basename(image))[0] + "_depth.npy"))


def vkdba_export(*args, expect_ok=True):
    p = subprocess.run([VKDBA, "export"] + [str(a) for a in args], capture_output=True, text=True)
    if expect_ok and p.returncode != 0:
        raise AssertionError("vkdba export %s failed:\n%s%s" % (" ".join(map(str, args)), p.stdout, p.stderr))
    return p


def md2_network(name):
    if name == "depth":
        return md2.DepthDecoder([64, 64, 128, 256, 512])
    if name == "pose":
        return md2.PoseDecoder([64, 64, 128, 256, 512])
    return md2.ResnetEncoder(2 if name == "pose_encoder" else 1)


def rel_error(got, want):
    return float(np.abs(np.asarray(got, np.float64) - want).max() / np.abs(want).max())


class ResNetConversion(unittest.TestCase):
    def setUp(self):
        import torchvision
        self.tmp = tempfile.mkdtemp()
        torch.manual_seed(3)
        self.sd = torchvision.models.resnet18().state_dict()

    def tearDown(self):
        shutil.rmtree(self.tmp)

    def convert(self, sd, expect_ok=True):
        src, dst = os.path.join(self.tmp, "in.pth"), os.path.join(self.tmp, "out.safetensors")
        torch.save(sd, src)
        return tool("torch_to_safetensors.py", src, dst, expect_ok=expect_ok), dst

    def test_exact(self):
        _, dst = self.convert(self.sd)
        back, _ = vw.read_safetensors(dst)
        self.assertEqual(set(back), set(self.sd))
        for k, v in self.sd.items():
            np.testing.assert_array_equal(back[k], v.numpy(), err_msg=k)

    def test_refusals(self):
        bad = dict(self.sd)
        del bad["layer4.1.bn2.running_mean"]
        p, _ = self.convert(bad, expect_ok=False)
        self.assertEqual(p.returncode, 1)
        self.assertIn("tensor 'layer4.1.bn2.running_mean' missing in", p.stderr)
        bad = dict(self.sd)
        bad["layer5.0.conv1.weight"] = torch.zeros(1)
        p, _ = self.convert(bad, expect_ok=False)
        self.assertIn("tensor 'layer5.0.conv1.weight' in", p.stderr)
        self.assertIn("is not expected here", p.stderr)
        bad = dict(self.sd)
        bad["layer1.0.conv1.weight"] = torch.zeros(64, 64, 1, 1)
        p, _ = self.convert(bad, expect_ok=False)
        self.assertIn("tensor 'layer1.0.conv1.weight' in", p.stderr)
        self.assertIn("has shape [64, 64, 1, 1], expected [64, 64, 3, 3]", p.stderr)

    def test_golden_is_current(self):
        out = os.path.join(self.tmp, "golden.safetensors")
        subprocess.run([sys.executable, os.path.join(TOOLS, "gen_pretrained_golden.py"), out], check=True,
                       capture_output=True)
        new, _ = vw.read_safetensors(out)
        old, _ = vw.read_safetensors(os.path.join(HERE, "data", "pretrained_golden.safetensors"))
        self.assertEqual(set(new), set(old))
        for k in new:
            self.assertLess(rel_error(new[k], old[k].astype(np.float64)), 1e-6, k)


class Monodepth2RoundTrip(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.mkdtemp()
        cls.nets, cls.states = md2.random_model(0, H, W)
        cls.model_dir = os.path.join(cls.tmp, "md2")
        os.makedirs(cls.model_dir)
        for name, sd in cls.states.items():
            torch.save(sd, os.path.join(cls.model_dir, name + ".pth"))
        rng = np.random.default_rng(1)
        cls.pixels = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
        cls.image_path = os.path.join(cls.tmp, "frame.png")
        write_png(cls.image_path, cls.pixels)
        cls.image = torch.from_numpy(cls.pixels.astype(np.float32) / 255).permute(2, 0, 1)[None]
        with torch.no_grad():
            cls.disp = cls.nets["depth"](cls.nets["encoder"](cls.image))[("disp", 0)].double().numpy()[0, 0]
        cls.depth = md2.disp_to_depth(cls.disp)[1]
        cls.run_dir = os.path.join(cls.tmp, "run")
        tool("import_monodepth2.py", cls.model_dir, "--run", cls.run_dir)
        cls.vk_depth = vkdba_depth(cls.run_dir, cls.image_path, os.path.join(cls.tmp, "infer"))

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp)

    def test_import_reproduces_monodepth2_depth(self):
        self.assertEqual(self.vk_depth.shape, (H, W))
        self.assertGreater(self.disp.std(), 0.02)  # a map with structure, not a constant
        self.assertLess(rel_error(self.vk_depth, self.depth), 1e-4)
        print("\n  vkdba infer vs Monodepth2's forward: depth differs by at most %.1e relative, pixel by pixel"
              % float(np.max(np.abs(self.vk_depth - self.depth) / self.depth)), file=sys.stderr)

    def test_import_with_ba_loads_and_keeps_the_depth(self):
        run = os.path.join(self.tmp, "run_ba")
        tool("import_monodepth2.py", self.model_dir, "--run", run, "--ba", "prior")
        with open(os.path.join(run, "options.txt")) as f:
            self.assertEqual(f.read(), "--preset paper\n--ba prior\n")
        self.assertEqual(os.path.getsize(os.path.join(run, "log.jsonl")), 0)
        t, _ = vw.read_safetensors(os.path.join(run, "checkpoint.safetensors"))
        np.testing.assert_array_equal(t["ba.level2.mlp"], vw.ba_mlp_init(128, 17))
        depth = vkdba_depth(run, self.image_path, os.path.join(self.tmp, "infer_ba"))
        np.testing.assert_array_equal(depth, self.vk_depth)

    def test_pose_decoder_order(self):
        # Monodepth2's frame-0 6-vector is (axis-angle, translation); vkdba's pose_vec reads (t, r).
        t, _ = vw.read_safetensors(os.path.join(self.run_dir, "checkpoint.safetensors"))
        b = self.states["pose"]["net.3.bias"].numpy()
        np.testing.assert_array_equal(t["pose.pose_2.bias"], np.concatenate([b[3:6], b[0:3]]))
        self.assertEqual(t["pose.pose_2.weight"].shape, (6, 256, 1, 1))

    def test_refuses_other_sizes_and_missing_files(self):
        d = os.path.join(self.tmp, "md2_big")
        shutil.copytree(self.model_dir, d)
        enc = dict(self.states["encoder"], height=320, width=1024)
        torch.save(enc, os.path.join(d, "encoder.pth"))
        p = tool("import_monodepth2.py", d, "--run", os.path.join(self.tmp, "big"), expect_ok=False)
        self.assertEqual(p.returncode, 1)
        self.assertIn("encoder.pth was trained at 320x1024", p.stderr)
        os.remove(os.path.join(d, "pose.pth"))
        p = tool("import_monodepth2.py", d, "--run", os.path.join(self.tmp, "big"), expect_ok=False)
        self.assertIn("pose.pth does not exist", p.stderr)
        depth = dict(self.states["depth"])
        del depth["decoder.12.conv.bias"]
        torch.save(depth, os.path.join(d, "depth.pth"))
        p = tool("import_monodepth2.py", d, "--run", os.path.join(self.tmp, "big"), expect_ok=False)
        self.assertIn("tensor 'decoder.12.conv.bias' missing in", p.stderr)

    def test_export_and_back_is_exact(self):
        out = os.path.join(self.tmp, "exported")
        tool("export_monodepth2.py", self.run_dir, out)
        for name, orig in self.states.items():
            sd = torch.load(os.path.join(out, name + ".pth"))
            net = {"encoder": md2.ResnetEncoder(1), "pose_encoder": md2.ResnetEncoder(2)}.get(name)
            if name == "depth":
                net = md2.DepthDecoder([64, 64, 128, 256, 512])
            elif name == "pose":
                net = md2.PoseDecoder([64, 64, 128, 256, 512])
            net.load_state_dict({k: v for k, v in sd.items() if k not in ("height", "width", "use_stereo")}, strict=True)
            self.assertEqual(set(sd), set(orig), name)
            for k, v in orig.items():
                if not isinstance(v, torch.Tensor):
                    self.assertEqual(sd[k], v, k)
                elif ".fc." in k or k.endswith("num_batches_tracked"):
                    continue  # not kept by vkdba: written as zeros
                elif name == "pose" and k.startswith("net.3."):
                    torch.testing.assert_close(sd[k][:6], v[:6], rtol=0, atol=0)  # frame 0, the one used
                else:
                    torch.testing.assert_close(sd[k], v, rtol=0, atol=0, msg=k)
        back = os.path.join(self.tmp, "back")
        tool("import_monodepth2.py", out, "--run", back)
        a, ma = vw.read_safetensors(os.path.join(self.run_dir, "checkpoint.safetensors"))
        b, mb = vw.read_safetensors(os.path.join(back, "checkpoint.safetensors"))
        self.assertEqual(set(a), set(b))
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
        ma.pop("imported_from"), mb.pop("imported_from")
        self.assertEqual(ma, mb)

    def test_export_command_writes_monodepth2s_files(self):
        out, ref = os.path.join(self.tmp, "cmd_md2"), os.path.join(self.tmp, "tool_md2")
        p = vkdba_export("--run", self.run_dir, "--format", "monodepth2", out)
        self.assertIn("wrote depth.pth, encoder.pth, pose.pth, pose_encoder.pth into", p.stdout)
        tool("export_monodepth2.py", self.run_dir, ref)
        self.assertEqual(sorted(os.listdir(out)), ["depth.pth", "encoder.pth", "pose.pth", "pose_encoder.pth"])
        for name, orig in self.states.items():
            sd = torch.load(os.path.join(out, name + ".pth"))
            self.assertEqual(set(sd), set(orig), name)
            md2_network(name).load_state_dict({k: v for k, v in sd.items() if k not in ("height", "width", "use_stereo")},
                                              strict=True)
            want = torch.load(os.path.join(ref, name + ".pth"))
            for k, v in want.items():
                if isinstance(v, torch.Tensor):
                    torch.testing.assert_close(sd[k], v, rtol=0, atol=0, msg=k)
                else:
                    self.assertEqual(sd[k], v, k)
        self.assertEqual((sd_h := torch.load(os.path.join(out, "encoder.pth")))["height"], H)
        self.assertEqual(sd_h["width"], W)

    def test_export_refuses_other_architectures(self):
        t, meta = vw.read_safetensors(os.path.join(self.run_dir, "checkpoint.safetensors"))
        meta["model.decoder"] = "8,16,32,64,128"
        ck = os.path.join(self.tmp, "narrow.safetensors")
        vw.write_safetensors(ck, {"x": np.zeros(1)}, meta)
        p = tool("export_monodepth2.py", self.run_dir, os.path.join(self.tmp, "no"), "--checkpoint", ck, expect_ok=False)
        self.assertEqual(p.returncode, 1)
        self.assertIn("is not Monodepth2's architecture: decoder widths (8, 16, 32, 64, 128)", p.stderr)

    def test_onnx_matches_vkdba(self):
        import onnx
        import onnx_eval
        path = os.path.join(self.tmp, "depth.onnx")
        tool("export_onnx.py", self.run_dir, path)
        model = onnx.load(path)
        onnx.checker.check_model(model)
        self.assertGreaterEqual(model.opset_import[0].version, 13)
        self.assertEqual([i.name for i in model.graph.input], ["image"])
        out = onnx_eval.run(model, {"image": self.image.numpy()})["disparity"]
        self.assertEqual(out.shape, (1, 1, H, W))
        lo, hi = 1 / 100.0, 1 / 0.1
        vk_disp = (1 / self.vk_depth.astype(np.float64) - lo) / (hi - lo)
        self.assertLess(rel_error(out[0, 0], vk_disp), 1e-4)
        self.assertLess(rel_error(out[0, 0], self.disp), 1e-4)
        print("\n  ONNX graph vs vkdba: disparity differs by at most %.1e" % float(np.abs(out[0, 0] - vk_disp).max()),
              file=sys.stderr)


class OnnxOfAnyRun(unittest.TestCase):
    """A run of vkdba's own kind (tiny preset widths, decoder batch norm, residual heads, batch-norm
    statistics moved by training) exports too, and its ONNX graph gives vkdba's disparity."""

    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.mkdtemp()
        cls.run_dir = os.path.join(cls.tmp, "run")
        p = subprocess.run([VKDBA, "train", "--preset", "tiny", "--ba", "off", "--decoder-bn", "on", "--disp-heads",
                            "residual", "--steps", "1", "--data", os.path.join(cls.tmp, "data"), "--run", cls.run_dir,
                            "--no-progress"], capture_output=True, text=True)
        if p.returncode != 0:
            raise AssertionError("vkdba train failed:\n" + p.stdout + p.stderr)
        cls.pixels = np.random.default_rng(2).integers(0, 256, (40, 48, 3), dtype=np.uint8)
        cls.image = os.path.join(cls.tmp, "img.png")
        write_png(cls.image, cls.pixels)
        cls.x = (cls.pixels.astype(np.float32) / 255).transpose(2, 0, 1)[None]

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp)

    def vkdba_disparity(self, head=0):
        """vkdba infer's disparity of the image (head > 0: that head's, upsampled to the input size)."""
        out = os.path.join(self.tmp, "out_%d" % head)
        extra = ["--depth-head", str(head)] if head else []
        p = subprocess.run([VKDBA, "infer", "--run", self.run_dir, "--out", out, self.image, "--no-progress"] + extra,
                           capture_output=True, text=True)
        if p.returncode != 0:
            raise AssertionError("vkdba infer failed:\n" + p.stdout + p.stderr)
        depth = np.load(os.path.join(out, "img_depth.npy")).astype(np.float64)
        lo, hi = 1 / 100.0, 1 / 0.1
        return (1 / depth - lo) / (hi - lo)

    def test_trained_tiny_run(self):
        import onnx
        import onnx_eval
        path = os.path.join(self.tmp, "tiny.onnx")
        tool("export_onnx.py", self.run_dir, path)
        model = onnx.load(path)
        onnx.checker.check_model(model)
        want = self.vkdba_disparity()
        got = onnx_eval.run(model, {"image": self.x})
        self.assertGreater(want.std(), 0.01)
        self.assertLess(rel_error(got["disparity"][0, 0], want), 1e-4)
        p = tool("export_monodepth2.py", self.run_dir, os.path.join(self.tmp, "md2"), expect_ok=False)
        self.assertIn("is not Monodepth2's architecture: encoders (4, (4, 8, 8, 8))", p.stderr)

    def test_export_command_all_scales(self):
        import onnx
        import onnx_eval
        import torch.nn.functional as F
        path = os.path.join(self.tmp, "all.onnx")
        p = vkdba_export("--run", self.run_dir, "--format", "onnx", path, "--all-scales")
        self.assertIn("disparity, disparity_1, disparity_2, disparity_3", p.stdout)
        model = onnx.load(path)
        onnx.checker.check_model(model)
        self.assertGreaterEqual(model.opset_import[0].version, 13)
        names = ["disparity", "disparity_1", "disparity_2", "disparity_3"]
        self.assertEqual([o.name for o in model.graph.output], names)
        got = onnx_eval.run(model, {"image": self.x})
        for s, name in enumerate(names):
            self.assertEqual(got[name].shape, (1, 1, -(-40 // 2 ** s), -(-48 // 2 ** s)), name)
            # vkdba infer --depth-head s upsamples head s bilinearly (align_corners=False) to the input.
            up = F.interpolate(torch.from_numpy(np.array(got[name])), (40, 48), mode="bilinear", align_corners=False)
            want = self.vkdba_disparity(s)
            self.assertGreater(want.std(), 1e-3, name)
            self.assertLess(rel_error(up.numpy()[0, 0], want), 1e-4, name)
        p = vkdba_export("--run", self.run_dir, "--format", "monodepth2", os.path.join(self.tmp, "md2c"), expect_ok=False)
        self.assertEqual(p.returncode, 1)
        self.assertIn("is not Monodepth2's architecture", p.stderr)


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    VKDBA = os.path.abspath(sys.argv.pop(1))
    unittest.main(verbosity=2)
