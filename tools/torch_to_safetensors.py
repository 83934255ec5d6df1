#!/usr/bin/env python3
"""torchvision ResNet-18 state dict (.pth) -> safetensors, for vkdba's pretrained encoders.

usage: torch_to_safetensors.py IN.pth OUT.safetensors

IN is what torch.save(torchvision.models.resnet18(...).state_dict()) writes (torchvision's
downloaded resnet18-*.pth is one). Every tensor is checked against ResNet-18's names and shapes:
a missing, unexpected or misshapen one is an error naming it. The classifier (fc.*) and the
batch-norm counters are kept in the output (vkdba ignores them). Needs python3-torch.
"""
import sys

import numpy as np

import vkdba_weights as vw


def convert(src, dst):
    sd = vw.load_pth(src)
    if "state_dict" in sd and isinstance(sd["state_dict"], dict):
        sd = sd["state_dict"]
    tensors, other = vw.to_numpy_state_dict(sd)
    for k in other:
        raise vw.WeightError("entry '%s' in %s is not a tensor: not a ResNet-18 state dict" % (k, src))
    vw.check_tensors(tensors, vw.resnet18_shapes(), src, optional=vw.resnet18_extras())
    for k, v in tensors.items():
        if v.dtype.kind == "f" and not np.all(np.isfinite(v)):
            raise vw.WeightError("tensor '%s' in %s has non-finite values" % (k, src))
    vw.write_safetensors(dst, tensors, {"format": "torchvision-resnet18", "source": src.split("/")[-1]})
    return len(tensors)


def main(argv):
    if len(argv) != 3 or argv[1] in ("-h", "--help"):
        print(__doc__.strip(), file=sys.stderr)
        return 2
    try:
        n = convert(argv[1], argv[2])
    except vw.WeightError as e:
        print("torch_to_safetensors: %s" % e, file=sys.stderr)
        return 1
    print("wrote %s: %d tensors" % (argv[2], n))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
