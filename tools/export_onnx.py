#!/usr/bin/env python3
"""A vkdba run's depth network -> ONNX.

usage: export_onnx.py RUN OUT.onnx [--checkpoint FILE] [--ema] [--opset N] [--batch N] [--all-scales]

The graph takes `image` [N,3,H,W], RGB in [0,1] at the run's size, and gives `disparity`
[N,1,H,W], the finest sigmoid disparity (depth = 1 / (1/max + (1/min - 1/max) * disparity),
with the run's depth range, recorded in the model's metadata_props). With --all-scales it also
gives the three coarser heads' disparities, `disparity_1` .. `disparity_3`, each at its own size
(the decoder's maps at 1/2, 1/4 and 1/8, rounded up), as Monodepth2's outputs ("disp", s) are. The input normalisation
is inside the graph. Any of vkdba's depth networks exports (any preset's widths, decoder batch
norm, residual heads): the network is rebuilt in PyTorch with vkdba's parameter names
(tools/vkdba_weights.py depth_network) and traced by torch.onnx.export in evaluation mode, then
checked with onnx.checker. Needs python3-torch and python3-onnx.
"""
import argparse
import os
import sys
import warnings

import vkdba_weights as vw


def output_names(all_scales):
    return ["disparity"] + (["disparity_%d" % s for s in (1, 2, 3)] if all_scales else [])


def export(params, cfg, out, opset=13, batch=1, all_scales=False):
    import onnx
    import torch
    if opset < 13:
        raise vw.WeightError("--opset takes 13 or later, not %d" % opset)
    net, sd = vw.depth_state(params, cfg, all_scales)
    net.load_state_dict(sd, strict=True)
    net.eval()
    x = torch.rand(batch, 3, cfg["height"], cfg["width"])
    tmp = out + ".tmp"
    # The tracer's notes on the reflection pads' index arithmetic (left unfolded) are not problems.
    warnings.filterwarnings("ignore", category=UserWarning, module="torch.onnx")
    with torch.no_grad():
        torch.onnx.export(net, (x,), tmp, opset_version=opset, input_names=["image"], output_names=output_names(all_scales),
                          do_constant_folding=True)
    model = onnx.load(tmp)
    for k, v in (("min_depth", cfg["min_depth"]), ("max_depth", cfg["max_depth"]), ("input_norm", cfg["input_norm"]),
                 ("output", "sigmoid disparity; depth = 1 / (1/max_depth + (1/min_depth - 1/max_depth) * disparity)")):
        p = model.metadata_props.add()
        p.key, p.value = k, str(v)
    onnx.checker.check_model(model)
    onnx.save(model, tmp)
    os.replace(tmp, out)
    return model


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run")
    ap.add_argument("out")
    ap.add_argument("--checkpoint", help="checkpoint file (default RUN/checkpoint.safetensors)")
    ap.add_argument("--ema", action="store_true", help="the weights' moving average (a run trained with --ema)")
    ap.add_argument("--opset", type=int, default=13)
    ap.add_argument("--batch", type=int, default=1, help="the graph's fixed batch size")
    ap.add_argument("--all-scales", action="store_true", help="also the three coarser heads' disparities")
    a = ap.parse_args(argv[1:])
    path = a.checkpoint or os.path.join(a.run, "checkpoint.safetensors")
    try:
        if a.batch < 1:
            raise vw.WeightError("--batch takes a positive number, not %d" % a.batch)
        tensors, meta = vw.read_safetensors(path)
        cfg = vw.parse_config(meta, path)
        model = export(vw.weights_of(tensors, path, a.ema), cfg, a.out, a.opset, a.batch, a.all_scales)
    except vw.WeightError as e:
        print("export_onnx: %s" % e, file=sys.stderr)
        return 1
    print("wrote %s: opset %d, %d nodes, image [%d,3,%d,%d] -> %s" % (
        a.out, a.opset, len(model.graph.node), a.batch, cfg["height"], cfg["width"], ", ".join(output_names(a.all_scales))))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
