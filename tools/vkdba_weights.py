"""Shared by the weight tools (torch_to_safetensors, import_monodepth2, export_monodepth2,
export_onnx) and the training peer (peer_train_torch): safetensors I/O, torchvision's ResNet-18
tensor list, the name maps between vkdba's parameters and Monodepth2's four state dicts, vkdba's
checkpoint metadata, and the networks in PyTorch with vkdba's parameter names
(host/model/networks.cpp).

numpy only at import time; the functions that build networks import torch themselves.
"""
import json
import os
import struct

import numpy as np


class WeightError(Exception):
    """A bad input: the message names the file and the tensor or key at fault."""


# ---- safetensors ----

_DTYPES = {"F32": np.float32, "F64": np.float64, "F16": np.float16, "I64": np.int64, "I32": np.int32, "U8": np.uint8}
_NAMES = {np.dtype(v): k for k, v in _DTYPES.items()}


def read_safetensors(path):
    """-> (dict name -> numpy array, metadata dict)."""
    try:
        with open(path, "rb") as f:
            blob = f.read()
    except OSError as e:
        raise WeightError("cannot read %s: %s" % (path, e.strerror))
    if len(blob) < 8:
        raise WeightError("%s: too short to be a safetensors file" % path)
    (n,) = struct.unpack("<Q", blob[:8])
    if n > len(blob) - 8:
        raise WeightError("%s: header length %d exceeds the file size" % (path, n))
    try:
        header = json.loads(blob[8:8 + n])
    except ValueError as e:
        raise WeightError("%s: header is not valid JSON: %s" % (path, e))
    meta = header.pop("__metadata__", {}) or {}
    data = memoryview(blob)[8 + n:]
    out = {}
    for name, h in header.items():
        if h.get("dtype") not in _DTYPES:
            raise WeightError("%s: tensor '%s' has unsupported dtype %s" % (path, name, h.get("dtype")))
        b0, b1 = h["data_offsets"]
        dt = np.dtype(_DTYPES[h["dtype"]])
        count = int(np.prod(h["shape"], dtype=np.int64))
        if b1 - b0 != count * dt.itemsize or b1 > len(data):
            raise WeightError("%s: tensor '%s' has a byte range that does not fit its shape or the file" % (path, name))
        out[name] = np.frombuffer(data[b0:b1], dtype=dt).reshape(h["shape"]).copy()
    return out, meta


def write_safetensors(path, tensors, metadata=None):
    """Float tensors as F32 (others keep their dtype), sorted by name; written to path.tmp, synced
    and renamed, so a crash leaves the old file or the new one."""
    header = {}
    if metadata:
        header["__metadata__"] = {str(k): str(v) for k, v in metadata.items()}
    blobs, off = [], 0
    for name in sorted(tensors):
        a = np.asarray(tensors[name])
        if a.dtype.kind == "f":
            a = a.astype(np.float32)
        if not a.flags.c_contiguous:  # (np.ascontiguousarray would make a 0-d array 1-d)
            a = a.copy(order="C")
        if a.dtype not in _NAMES:
            raise WeightError("tensor '%s' has dtype %s, which safetensors here does not take" % (name, a.dtype))
        b = a.tobytes()
        header[name] = {"dtype": _NAMES[a.dtype], "shape": list(a.shape), "data_offsets": [off, off + len(b)]}
        blobs.append(b)
        off += len(b)
    h = json.dumps(header).encode()
    h += b" " * ((8 - (len(h) + 8) % 8) % 8)
    parent = os.path.dirname(os.path.abspath(path))
    os.makedirs(parent, exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(struct.pack("<Q", len(h)))
        f.write(h)
        for b in blobs:
            f.write(b)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    fd = os.open(parent, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


# ---- torchvision's ResNet-18 ----

RESNET18 = (64, (64, 128, 256, 512))


def resnet18_shapes(in_channels=3, stem=64, stages=(64, 128, 256, 512), prefix=""):
    """The encoder's tensors in torchvision's names (without fc and the batch-norm counters) ->
    shapes, in state-dict order. The same list as host/model/pretrained.cpp."""
    out = {}

    def bn(name, c):
        for p in ("weight", "bias", "running_mean", "running_var"):
            out[prefix + name + "." + p] = (c,)

    out[prefix + "conv1.weight"] = (stem, in_channels, 7, 7)
    bn("bn1", stem)
    cin = stem
    for s, c in enumerate(stages):
        for b in range(2):
            blk = "layer%d.%d" % (s + 1, b)
            i = cin if b == 0 else c
            out[prefix + blk + ".conv1.weight"] = (c, i, 3, 3)
            bn(blk + ".bn1", c)
            out[prefix + blk + ".conv2.weight"] = (c, c, 3, 3)
            bn(blk + ".bn2", c)
            if b == 0 and (s > 0 or i != c):
                out[prefix + blk + ".downsample.0.weight"] = (c, i, 1, 1)
                bn(blk + ".downsample.1", c)
        cin = c
    return out


def resnet18_extras(prefix=""):
    """torchvision's resnet18 tensors the encoder does not use: the classifier, the counters."""
    out = {prefix + "fc.weight": (1000, 512), prefix + "fc.bias": (1000,)}
    for k in resnet18_shapes(prefix=prefix):
        if k.endswith(".running_var"):
            out[k[:-len("running_var")] + "num_batches_tracked"] = ()
    return out


def check_tensors(found, expected, source, optional=(), what="tensor"):
    """found: name -> array; expected: name -> shape. Raises WeightError naming the first missing,
    unexpected or misshapen tensor and the source. Names in `optional` may be present (any shape)."""
    for name in found:
        if name not in expected and name not in optional:
            raise WeightError("%s '%s' in %s is not expected here" % (what, name, source))
    for name, shape in expected.items():
        if name not in found:
            raise WeightError("%s '%s' missing in %s" % (what, name, source))
        got = tuple(np.shape(found[name]))
        if got != tuple(shape):
            raise WeightError("%s '%s' in %s has shape %s, expected %s" % (what, name, source, list(got), list(shape)))


def to_numpy_state_dict(sd):
    """A torch state dict -> name -> numpy array; non-tensor entries are returned apart."""
    import torch
    tensors, other = {}, {}
    for k, v in sd.items():
        if isinstance(v, torch.Tensor):
            tensors[k] = v.detach().cpu().numpy()
        else:
            other[k] = v
    return tensors, other


def load_pth(path):
    import torch
    if not os.path.exists(path):
        raise WeightError("%s does not exist" % path)
    try:
        sd = torch.load(path, map_location="cpu")
    except Exception as e:  # torch raises many kinds for a corrupt file
        raise WeightError("cannot load %s with torch.load: %s" % (path, e))
    if not isinstance(sd, dict):
        raise WeightError("%s holds a %s, not a state dict" % (path, type(sd).__name__))
    return sd


# ---- Monodepth2's four state dicts <-> vkdba's parameter names ----

MD2_DECODER = (16, 32, 64, 128, 256)
MD2_POSE_CHANNELS = 256
# vkdba's pose 6-vector is (t, r); Monodepth2's (axis-angle, t): the same permutation both ways.
POSE_PERM = [3, 4, 5, 0, 1, 2]


def md2_depth_names():
    """vkdba's depth decoder parameter -> Monodepth2's DepthDecoder key (its ModuleList order:
    upconv (4,0), (4,1), ..., (0,1), then dispconv 0..3)."""
    m, k = {}, 0
    for i in range(4, -1, -1):
        for j in (0, 1):
            for p in ("weight", "bias"):
                m["depth.upconv_%d_%d.conv.%s" % (i, j, p)] = "decoder.%d.conv.conv.%s" % (k, p)
            k += 1
    for s in range(4):
        for p in ("weight", "bias"):
            m["depth.dispconv_%d.%s" % (s, p)] = "decoder.%d.conv.%s" % (10 + s, p)
    return m


def md2_pose_names():
    m = {}
    for k, n in enumerate(("squeeze", "pose_0", "pose_1", "pose_2")):
        for p in ("weight", "bias"):
            m["pose.%s.%s" % (n, p)] = "net.%d.%s" % (k, p)
    return m


def md2_depth_shapes():
    enc = (64,) + RESNET18[1]
    dec = MD2_DECODER
    out = {}
    for i in range(4, -1, -1):
        cin = enc[-1] if i == 4 else dec[i + 1]
        out["depth.upconv_%d_0.conv.weight" % i] = (dec[i], cin, 3, 3)
        out["depth.upconv_%d_0.conv.bias" % i] = (dec[i],)
        cin = dec[i] + (enc[i - 1] if i > 0 else 0)
        out["depth.upconv_%d_1.conv.weight" % i] = (dec[i], cin, 3, 3)
        out["depth.upconv_%d_1.conv.bias" % i] = (dec[i],)
    for s in range(4):
        out["depth.dispconv_%d.weight" % s] = (1, dec[s], 3, 3)
        out["depth.dispconv_%d.bias" % s] = (1,)
    return out


def md2_pose_shapes(frames_predicted):
    c = MD2_POSE_CHANNELS
    return {"net.0.weight": (c, 512, 1, 1), "net.0.bias": (c,), "net.1.weight": (c, c, 3, 3), "net.1.bias": (c,),
            "net.2.weight": (c, c, 3, 3), "net.2.bias": (c,),
            "net.3.weight": (6 * frames_predicted, c, 1, 1), "net.3.bias": (6 * frames_predicted,)}


# ---- vkdba's checkpoint ----

BA_HIDDEN = 128  # kernels/ba_options.h kBAHidden


def ba_mlp_init(C, seed):
    """kernels/ba_ref.cpp ba_mlp_init: the BA layer's damping MLP as the op initialises it
    (splitmix64 draws, bit for bit)."""
    M = (1 << 64) - 1
    st = [(seed * 0x9E3779B97F4A7C15 + 1) & M]

    def uni():
        st[0] = (st[0] + 0x9E3779B97F4A7C15) & M
        z = st[0]
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & M
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & M
        return float((z ^ (z >> 31)) >> 11) / 9007199254740992.0

    H = BA_HIDDEN
    a0, a1 = 1.0 / np.sqrt(float(C)), 1.0 / np.sqrt(float(H))
    p = [a0 * (2 * uni() - 1) for _ in range(H * C)]
    p += [0.1] * H
    p += [a1 * (2 * uni() - 1) for _ in range(H * H)]
    p += [0.1] * H
    p += [0.002 * uni() for _ in range(H)]
    p += [0.1]
    return np.array(p, dtype=np.float64).astype(np.float32)


def _f32(v):
    # ModelConfig::to_metadata writes floats through a double at 9 significant digits.
    return "%.9g" % float(np.float32(v))


def paper_metadata(ba="off", batch=4, input_norm="monodepth2"):
    """ModelConfig::to_metadata() of `vkdba --preset paper --ba BA --batch N` (the command line's
    defaults otherwise): the keys a checkpoint must match for eval, infer and --resume."""
    if ba not in ("off", "on", "prior"):
        raise WeightError("--ba takes off, on or prior, not '%s'" % ba)
    enc = "64;64,128,256,512"
    return {
        "model.preset": "paper", "model.height": "192", "model.width": "640", "model.batch": str(batch),
        "model.sources": "2", "model.encoder": enc + ("" if input_norm == "monodepth2" else ";%s-input" % input_norm),
        "model.decoder": "16,32,64,128,256", "model.pose_encoder": enc, "model.pose_channels": "256",
        "model.feature_channels": "128", "model.ba": ba, "model.ba.levels": "3", "model.ba.iterations": "6",
        "model.ba.prior_weight": "%.9g" % 10.0, "model.depth_range": _f32(0.1) + "," + _f32(100.0),
        "model.init_depth": _f32(-1.0), "model.synthesis_depth": "refined", "model.scales": "4",
        "model.translation_scale": _f32(0.01), "model.depth_norm": "depth", "model.smoothness_weight": _f32(1e-3),
        "model.smoothness_order": "1", "model.photometric": "min;automask;alpha=" + _f32(0.85),
    }


def trainable(name):
    return not (name.endswith(".running_mean") or name.endswith(".running_var"))


def write_checkpoint(path, params, metadata, seed=0, lr=2e-4):
    """A checkpoint at step 0 in host/train/checkpoint.cpp's format: the weights, zero Adam
    moments and the train state, so eval and infer read it and `vkdba train --resume` starts
    training from it."""
    t = dict(params)
    for k, v in params.items():
        if trainable(k):
            t["optimizer.exp_avg." + k] = np.zeros_like(v)
            t["optimizer.exp_avg_sq." + k] = np.zeros_like(v)
    meta = dict(metadata)
    meta.update({"format": "vkdba-checkpoint-1", "train.seed": str(seed), "state.step": "0", "state.epoch": "0",
                 "state.samples_in_epoch": "0", "state.lr": repr(float(lr)), "state.best_val": "1e+30",
                 "state.bad_vals": "0", "state.train_seconds": "0"})
    write_safetensors(path, t, meta)


def parse_config(meta, source):
    """The parts of a checkpoint's model.* metadata the network needs."""
    def get(k):
        if k not in meta:
            raise WeightError("%s lacks the metadata key '%s' (not a vkdba checkpoint?)" % (source, k))
        return meta[k]

    def encoder(k):
        parts = get(k).split(";")
        return int(parts[0]), tuple(int(x) for x in parts[1].split(",")), parts[2:]

    stem, stages, extra = encoder("model.encoder")
    pstem, pstages, _ = encoder("model.pose_encoder")
    dec = get("model.decoder").split(";")
    norm = "monodepth2"
    for e in extra:
        if e.endswith("-input"):
            norm = e[:-len("-input")]
    lo, hi = (float(x) for x in get("model.depth_range").split(","))
    return {"height": int(get("model.height")), "width": int(get("model.width")), "encoder": (stem, stages),
            "pose_encoder": (pstem, pstages), "decoder": tuple(int(x) for x in dec[0].split(",")),
            "decoder_bn": "bn" in dec[1:], "residual_heads": "residual" in dec[1:], "input_norm": norm,
            "pose_channels": int(get("model.pose_channels")), "ba": get("model.ba").split(";")[0],
            "min_depth": lo, "max_depth": hi}


def weights_of(tensors, source, average=False):
    """A checkpoint's parameters (without the Adam moments): the last step's, or with average
    the moving average's ("ema.<name>", a run trained with --ema)."""
    if average:
        out = {k[4:]: v for k, v in tensors.items() if k.startswith("ema.")}
        if not out:
            raise WeightError("%s has no weight average: its run was trained without --ema" % source)
        return out
    return {k: v for k, v in tensors.items() if not k.startswith(("ema.", "optimizer."))}


IMAGE_NORM = {"monodepth2": ((0.45, 0.45, 0.45), (0.225, 0.225, 0.225)),
              "imagenet": ((0.485, 0.456, 0.406), (0.229, 0.224, 0.225))}


# ---- the networks in PyTorch, with vkdba's parameter names ----

_MODULES = None


def torch_modules():
    """The layers of host/model/networks.cpp as torch.nn.Module classes, whose state-dict keys are
    vkdba's parameter names: Encoder(cin, stem, stages) -> its five maps; DepthDecoder(enc, dec,
    with_bn, residual)(feats, sizes) -> the sigmoid disparities of scales 0..3; PoseDecoder(cin,
    ch)(feat) -> [N, 6]. Built on first use, so importing this module needs no torch."""
    global _MODULES
    if _MODULES is not None:
        return _MODULES
    import torch
    import torch.nn as nn
    import torch.nn.functional as F

    def bn(c):
        return nn.BatchNorm2d(c, eps=1e-5)

    class Block(nn.Module):
        def __init__(self, cin, cout, stride):
            super().__init__()
            self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
            self.bn1 = bn(cout)
            self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
            self.bn2 = bn(cout)
            self.downsample = None
            if stride != 1 or cin != cout:
                self.downsample = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, 0, bias=False), bn(cout))

        def forward(self, x):
            y = F.relu(self.bn1(self.conv1(x)))
            y = self.bn2(self.conv2(y))
            return F.relu(y + (x if self.downsample is None else self.downsample(x)))

    class Encoder(nn.Module):
        def __init__(self, cin, stem, stages):
            super().__init__()
            self.conv1 = nn.Conv2d(cin, stem, 7, 2, 3, bias=False)
            self.bn1 = bn(stem)
            c = stem
            for i, s in enumerate(stages):
                setattr(self, "layer%d" % (i + 1), nn.Sequential(Block(c, s, 1 if i == 0 else 2), Block(s, s, 1)))
                c = s

        def forward(self, x):
            f = [F.relu(self.bn1(self.conv1(x)))]
            y = F.max_pool2d(f[0], 3, 2, 1)
            for i in range(4):
                y = getattr(self, "layer%d" % (i + 1))(y)
                f.append(y)
            return f

    class ConvBlock(nn.Module):
        def __init__(self, cin, cout, with_bn):
            super().__init__()
            self.conv = nn.Conv2d(cin, cout, 3, 1, 1, padding_mode="reflect")
            self.bn = bn(cout) if with_bn else None

        def forward(self, x):
            y = self.conv(x)
            return F.elu(y if self.bn is None else self.bn(y))

    class DepthDecoder(nn.Module):
        def __init__(self, enc, dec, with_bn, residual):
            super().__init__()
            self.residual = residual
            for i in range(4, -1, -1):
                setattr(self, "upconv_%d_0" % i, ConvBlock(enc[-1] if i == 4 else dec[i + 1], dec[i], with_bn))
                setattr(self, "upconv_%d_1" % i, ConvBlock(dec[i] + (enc[i - 1] if i > 0 else 0), dec[i], with_bn))
            for s in range(4):
                setattr(self, "dispconv_%d" % s, nn.Conv2d(dec[s], 1, 3, 1, 1, padding_mode="reflect"))

        def forward(self, feats, sizes):
            # sizes[i]: the map size after level i's upsampling (the skip's, level 0 the input's), as
            # plain ints so an exported graph has constant Resize sizes.
            x, coarse, disps = feats[4], None, [None] * 4
            for i in range(4, -1, -1):
                x = getattr(self, "upconv_%d_0" % i)(x)
                x = F.interpolate(x, size=sizes[i], mode="nearest")
                if i > 0:
                    x = torch.cat([x, feats[i - 1]], 1)
                x = getattr(self, "upconv_%d_1" % i)(x)
                if i < 4:
                    logit = getattr(self, "dispconv_%d" % i)(x)
                    if self.residual and i < 3:
                        logit = logit + F.interpolate(coarse, size=sizes[i], mode="bilinear", align_corners=False)
                    coarse = logit
                    disps[i] = torch.sigmoid(logit)
            return disps

    class PoseDecoder(nn.Module):
        def __init__(self, cin, ch):
            super().__init__()
            self.squeeze = nn.Conv2d(cin, ch, 1)
            self.pose_0 = nn.Conv2d(ch, ch, 3, 1, 1)
            self.pose_1 = nn.Conv2d(ch, ch, 3, 1, 1)
            self.pose_2 = nn.Conv2d(ch, 6, 1)

        def forward(self, feat):
            y = F.relu(self.squeeze(feat))
            y = F.relu(self.pose_0(y))
            y = F.relu(self.pose_1(y))
            return self.pose_2(y).mean((2, 3))

    _MODULES = {"Encoder": Encoder, "DepthDecoder": DepthDecoder, "PoseDecoder": PoseDecoder}
    return _MODULES


def disp_to_depth(disp, cfg):
    """A sigmoid disparity head's depth, as vkdba computes it: 1 / (1/max + (1/min - 1/max) disp)."""
    lo, hi = cfg["min_depth"], cfg["max_depth"]
    return 1 / (1 / hi + (1 / lo - 1 / hi) * disp)


def map_sizes(h, w):
    """The sizes the depth decoder upsamples to at input size h x w: level 0 the input's, level i
    the encoder's map i-1 (7x7/2 stem, 3x3/2 max pool, stride-2 stages, all padded: halved,
    rounded up)."""
    sizes = [(h, w)]
    for _ in range(4):
        h, w = (h + 1) // 2, (w + 1) // 2
        sizes.append((h, w))
    return sizes


def depth_network(cfg, all_scales=False):
    """torch.nn.Module: image [N,3,H,W] in [0,1] -> finest sigmoid disparity [N,1,H,W], as
    DepthInference computes it (normalisation, ResNet-18 encoder, decoder); with all_scales the
    four heads' disparities, finest first, each at its own size ([N,1,H/2^s,W/2^s] rounded up).
    load_state_dict takes the checkpoint's encoder.* and depth.* tensors as they are."""
    import torch
    import torch.nn as nn
    m = torch_modules()

    class DepthNet(nn.Module):
        def __init__(self):
            super().__init__()
            stem, stages = cfg["encoder"]
            self.encoder = m["Encoder"](3, stem, stages)
            self.depth = m["DepthDecoder"]((stem,) + tuple(stages), cfg["decoder"], cfg["decoder_bn"],
                                           cfg["residual_heads"])
            mean, std = IMAGE_NORM[cfg["input_norm"]]
            self.register_buffer("mean", torch.tensor(mean).reshape(1, 3, 1, 1), persistent=False)
            self.register_buffer("std", torch.tensor(std).reshape(1, 3, 1, 1), persistent=False)
            self.sizes = map_sizes(cfg["height"], cfg["width"])

        def forward(self, image):
            x = (image - self.mean) / self.std
            disps = self.depth(self.encoder(x), self.sizes)
            return tuple(disps) if all_scales else disps[0]

    return DepthNet()


def depth_state(params, cfg, all_scales=False):
    """The checkpoint's tensors the depth network takes, as torch tensors."""
    import torch
    net = depth_network(cfg, all_scales)
    want = net.state_dict()
    sd = {}
    for k, v in want.items():
        if k.endswith("num_batches_tracked"):
            sd[k] = v
            continue
        if k not in params:
            raise WeightError("the checkpoint has no tensor '%s'" % k)
        sd[k] = torch.from_numpy(np.asarray(params[k], dtype=np.float32))
    return net, sd
