"""A small ONNX interpreter for the tests (no ONNX runtime is packaged for Debian 12): it runs a
graph node by node with torch's tensor ops, for the operators the depth network's
export uses, and fails naming any other. The graph's structure, attributes and weights are what
is exercised, independently of the PyTorch module that was traced.
"""
import numpy as np
import onnx
import torch
import torch.nn.functional as F
from onnx import numpy_helper


def _attrs(node):
    return {a.name: onnx.helper.get_attribute_value(a) for a in node.attribute}


def _np(t):
    return t.numpy() if isinstance(t, torch.Tensor) else np.asarray(t)


def _t(a):
    return torch.from_numpy(np.array(np.asarray(a)))


def _sym_pads(pads, name):
    n = len(pads) // 2
    if list(pads[:n]) != list(pads[n:]):
        raise ValueError("%s: asymmetric pads %s are not supported here" % (name, pads))
    return tuple(pads[:n])


def _resize_nearest(x, sizes, a, name):
    if a.get("coordinate_transformation_mode", b"half_pixel") != b"asymmetric" or a.get("nearest_mode") != b"floor":
        raise ValueError("%s: only asymmetric / floor nearest resizing is supported here" % name)
    H, W = x.shape[2:]
    oh, ow = int(sizes[2]), int(sizes[3])
    iy = torch.clamp(torch.floor(torch.arange(oh, dtype=torch.float64) * (H / oh)).long(), max=H - 1)
    ix = torch.clamp(torch.floor(torch.arange(ow, dtype=torch.float64) * (W / ow)).long(), max=W - 1)
    return x[:, :, iy][:, :, :, ix]


def _linear_weights(n_in, n_out, mode):
    """Source indices and weights of a linear resize along one axis (half_pixel, or PyTorch's,
    which maps a length-1 output to 0)."""
    o = torch.arange(n_out, dtype=torch.float64)
    x = (o + 0.5) * (n_in / n_out) - 0.5
    if mode == b"pytorch_half_pixel" and n_out == 1:
        x = torch.zeros(1, dtype=torch.float64)
    x = torch.clamp(x, min=0)
    i0 = torch.clamp(torch.floor(x).long(), max=n_in - 1)
    i1 = torch.clamp(i0 + 1, max=n_in - 1)
    return i0, i1, (x - i0).clamp(max=1)


def _resize_linear(x, sizes, a, name):
    mode = a.get("coordinate_transformation_mode", b"half_pixel")
    if mode not in (b"half_pixel", b"pytorch_half_pixel"):
        raise ValueError("%s: linear resizing with %s coordinates is not supported here" % (name, mode))
    i0, i1, w = _linear_weights(x.shape[2], int(sizes[2]), mode)
    w = w.to(x.dtype).reshape(1, 1, -1, 1)
    x = x[:, :, i0] * (1 - w) + x[:, :, i1] * w
    i0, i1, w = _linear_weights(x.shape[3], int(sizes[3]), mode)
    w = w.to(x.dtype).reshape(1, 1, 1, -1)
    return x[:, :, :, i0] * (1 - w) + x[:, :, :, i1] * w


def run(model, inputs):
    """model: onnx.ModelProto; inputs: name -> numpy array. Returns name -> numpy array of the
    graph's outputs."""
    env = {i.name: _t(numpy_helper.to_array(i)) for i in model.graph.initializer}
    env.update({k: _t(v) for k, v in inputs.items()})
    env[""] = None
    for node in model.graph.node:
        a, x, op = _attrs(node), [env.get(i) for i in node.input], node.op_type
        name = node.name or op
        if op == "Constant":
            y = _t(numpy_helper.to_array(a["value"]))
        elif op == "Shape":
            y = torch.tensor(list(x[0].shape), dtype=torch.int64)
        elif op == "ConstantOfShape":
            v = numpy_helper.to_array(a["value"]) if "value" in a else np.zeros(1, np.float32)
            y = _t(np.full([int(s) for s in _np(x[0])], v.reshape(-1)[0], dtype=v.dtype))
        elif op == "Concat":
            y = torch.cat(x, a["axis"])
        elif op == "Reshape":
            shape = [int(s) for s in _np(x[1])]
            shape = [x[0].shape[i] if s == 0 else s for i, s in enumerate(shape)]
            y = x[0].reshape(shape)
        elif op == "Slice":
            d = _np(x[0])
            starts, ends = _np(x[1]), _np(x[2])
            axes = _np(x[3]) if len(x) > 3 and x[3] is not None else range(len(starts))
            steps = _np(x[4]) if len(x) > 4 and x[4] is not None else [1] * len(starts)
            idx = [slice(None)] * d.ndim
            for s, e, ax, st in zip(starts, ends, axes, steps):
                n = d.shape[ax]
                s, e = int(s), int(e)
                if st < 0:  # ONNX clamps like Python for negative steps, with INT_MIN meaning "past the start"
                    e = None if e < -n else e
                idx[int(ax)] = slice(s, e, int(st))
            y = _t(np.ascontiguousarray(d[tuple(idx)]))
        elif op == "Transpose":
            y = x[0].permute(*a["perm"])
        elif op == "Cast":
            y = _t(_np(x[0]).astype(onnx.mapping.TENSOR_TYPE_TO_NP_TYPE[a["to"]]))
        elif op == "Pad":
            pads = [int(p) for p in _np(x[1])]
            n = len(pads) // 2
            if a.get("mode", b"constant") != b"reflect" or any(pads[:n - 2]) or any(pads[n:2 * n - 2]):
                raise ValueError("%s: only reflection padding of the last two dims is supported here" % name)
            y = F.pad(x[0], (pads[n - 1], pads[2 * n - 1], pads[n - 2], pads[2 * n - 2]), mode="reflect")
        elif op == "Conv":
            y = F.conv2d(x[0], x[1], x[2] if len(x) > 2 else None, a.get("strides", [1, 1]),
                         _sym_pads(a.get("pads", [0, 0, 0, 0]), name), a.get("dilations", [1, 1]), a.get("group", 1))
        elif op == "MaxPool":
            y = F.max_pool2d(x[0], a["kernel_shape"], a.get("strides"), _sym_pads(a.get("pads", [0, 0, 0, 0]), name),
                             ceil_mode=bool(a.get("ceil_mode", 0)))
        elif op == "Relu":
            y = torch.relu(x[0])
        elif op == "Elu":
            y = F.elu(x[0], a.get("alpha", 1.0))
        elif op == "Sigmoid":
            y = torch.sigmoid(x[0])
        elif op in ("Add", "Sub", "Mul", "Div"):
            y = {"Add": torch.add, "Sub": torch.sub, "Mul": torch.mul, "Div": torch.div}[op](x[0], x[1])
        elif op == "Resize":
            sizes = x[3] if len(x) > 3 else None
            if sizes is None:
                raise ValueError("%s: only resizing to given sizes is supported here" % name)
            mode = a.get("mode", b"nearest")
            if mode == b"nearest":
                y = _resize_nearest(x[0], _np(sizes), a, name)
            elif mode == b"linear":
                y = _resize_linear(x[0], _np(sizes), a, name)
            else:
                raise ValueError("%s: %s resizing is not supported here" % (name, mode))
        else:
            raise ValueError("operator %s (node %s) is not supported by this interpreter" % (op, name))
        env[node.output[0]] = y
    return {o.name: _np(env[o.name]) for o in model.graph.output}
