#!/usr/bin/env python3
"""TOGNet in numpy, written from the architecture with PyTorch's semantics.

An independent second implementation of the network in tog-core (`tognet::net`), used by
tog-core's test `tests/pytorch_layout.rs` to check that TOG's checkpoints are PyTorch
state dicts: every tensor under the name and in the layout `torch.nn` gives it
(`Conv2d.weight` `[out, in, kh, kw]`, `Linear.weight` `[out, in]`, `BatchNorm2d`
`weight`/`bias`/`running_mean`/`running_var` and an int64 `num_batches_tracked`,
`nn.Sequential` downsample as `downsample.0`/`downsample.1`), and that the function is
the same. It needs numpy only (no torch), so it runs in the simulation venv.

    tognet_reference.py forward WEIGHTS.safetensors INPUT.npz OUT.npz
        reads `x` [B, 6, S, S] (channels R, G, B, X, Y, Z) and writes the raw outputs
        `theta_logits` [B, 6], `theta_residual` [B, 6], `anchor_logits` [B, 6, 49],
        `anchor_reg` [B, 6, 49, 4] and the probabilities `theta_prob` (softmax) and
        `anchor_prob` (sigmoid), float64.
    tognet_reference.py init CONFIG.json SEED OUT.safetensors
        writes a randomly initialised checkpoint of the architecture CONFIG describes
        (tog-core's `TogNetConfig` JSON), laid out as
        `safetensors.torch.save_file(model.state_dict(), OUT, metadata={"tognet_config": CONFIG})`
        would write it, batch norm statistics and affine parameters drawn away from
        their identity values so that a layout mistake shows.
    --torch (with either command): the same with a real `torch.nn.Module` built from
        nn.Conv2d / nn.BatchNorm2d / nn.Linear / nn.Sequential: `forward` loads the file
        with `load_state_dict` (only `num_batches_tracked` may be missing, nothing may be
        unexpected) and runs it in float64, eval mode; `init` saves the module's own
        `state_dict()`. torch is not in the simulation venv (PyPI's Linux wheel pulls
        ~3 GB of CUDA libraries); `scripts/setup-cgn.sh`'s venv has torch 2.1.1.

The module tree (the names are PyTorch's attribute paths):

    stem.rgb  / stem.depth / stem.xy : Conv2d(c, m, 1, bias=False) + BatchNorm2d(m)
                                       on channels (R, G, B) / (Z) / (X, Y)
    relu(cat([rgb, depth, xy], 1))   ; rgb and xy only where the config uses them
    stem.fuse                        : Conv2d(branches * m, w, k, stride, pad) + BN, relu
                                       fast: k 4, stride 4, pad 0; rngnet: k 5, stride 1, pad 2
    layer1..layer4                   : two torchvision BasicBlocks each at widths
                                       w, 2w, 4w, 8w; first-block strides fast 1, 2, 2, 2,
                                       rngnet 2, 2, 2, 2; downsample = Sequential(Conv2d 1x1
                                       stride s, BN) where the stride or width changes
    mean over H, W; h = relu(coarse(x)); angle(h) -> 6 theta logits, 6 residuals
    e = relu(theta_embed(eye(6)))    ; one embedding per theta bin
    fine = cat(h, e_bin) per bin     ; orientation = fc2(relu(fc1(fine))) -> 49 logits
                                       position    = fc2(relu(fc1(fine))) -> 49 x 4
"""

import json
import struct
import sys

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

THETA_BINS = 6
NUM_ANCHORS = 49
BN_EPS = 1e-5  # torch.nn.BatchNorm2d's default

GEOMETRY = {
    # stem kind: (fusing kernel, its stride, its padding, first-block strides of the stages)
    "fast": (4, 4, 0, (1, 2, 2, 2)),
    "rngnet": (5, 1, 2, (2, 2, 2, 2)),
}

# the last layers are drawn smaller so that the logits stay O(1) and the probabilities
# (softmax, sigmoid) are not saturated: a saturated comparison would hide mistakes
OUTPUT_LAYERS = {"angle.weight", "orientation.fc2.weight", "position.fc2.weight"}

DTYPES = {"F32": np.float32, "F64": np.float64, "I64": np.int64}


def read_safetensors(path):
    with open(path, "rb") as f:
        data = f.read()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + n])
    meta = header.pop("__metadata__", {})
    body = data[8 + n :]
    tensors = {}
    for name, info in header.items():
        lo, hi = info["data_offsets"]
        dtype = np.dtype(DTYPES[info["dtype"]]).newbyteorder("<")
        tensors[name] = np.frombuffer(body[lo:hi], dtype=dtype).reshape(info["shape"])
    return tensors, meta


def write_safetensors(path, tensors, meta):
    names = {np.dtype(v).newbyteorder("<"): k for k, v in DTYPES.items()}
    header, chunks, offset = {"__metadata__": meta}, [], 0
    for name in sorted(tensors):
        t = np.ascontiguousarray(tensors[name])
        t = t.astype(t.dtype.newbyteorder("<"), copy=False)
        raw = t.tobytes()
        header[name] = {
            "dtype": names[t.dtype],
            "shape": list(t.shape),
            "data_offsets": [offset, offset + len(raw)],
        }
        chunks.append(raw)
        offset += len(raw)
    head = json.dumps(header).encode()
    head += b" " * (-len(head) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(head)))
        f.write(head)
        for c in chunks:
            f.write(c)


def conv2d(x, w, stride, pad):
    """torch.nn.functional.conv2d(x, w, stride=stride, padding=pad), no bias."""
    if pad:
        x = np.pad(x, ((0, 0), (0, 0), (pad, pad), (pad, pad)))
    _, _, kh, kw = w.shape
    win = sliding_window_view(x, (kh, kw), axis=(2, 3))[:, :, ::stride, ::stride]
    return np.einsum("bchwij,ocij->bohw", win, w, optimize=True)


def batch_norm(x, p, name):
    """torch.nn.BatchNorm2d in eval mode (running statistics)."""
    shape = (1, -1, 1, 1)
    mean = p[name + ".running_mean"].reshape(shape)
    var = p[name + ".running_var"].reshape(shape)
    gamma = p[name + ".weight"].reshape(shape)
    beta = p[name + ".bias"].reshape(shape)
    return (x - mean) / np.sqrt(var + BN_EPS) * gamma + beta


def linear(x, p, name):
    """torch.nn.Linear: x @ weight.T + bias."""
    return x @ p[name + ".weight"].T + p[name + ".bias"]


def relu(x):
    return np.maximum(x, 0.0)


def basic_block(x, p, name, stride):
    y = relu(batch_norm(conv2d(x, p[name + ".conv1.weight"], stride, 1), p, name + ".bn1"))
    y = batch_norm(conv2d(y, p[name + ".conv2.weight"], 1, 1), p, name + ".bn2")
    if name + ".downsample.0.weight" in p:
        x = batch_norm(conv2d(x, p[name + ".downsample.0.weight"], stride, 0), p, name + ".downsample.1")
    return relu(y + x)


def forward(p, config, x):
    p = {k: v.astype(np.float64) for k, v in p.items() if not k.endswith("num_batches_tracked")}
    x = x.astype(np.float64)
    k, stride, pad, strides = GEOMETRY[config["stem"]]
    branches = []
    if config["use_rgb"]:
        branches.append(("stem.rgb", x[:, 0:3]))
    branches.append(("stem.depth", x[:, 5:6]))
    if config["use_xy"]:
        branches.append(("stem.xy", x[:, 3:5]))
    parts = [batch_norm(conv2d(v, p[n + ".conv.weight"], 1, 0), p, n + ".bn") for n, v in branches]
    f = relu(np.concatenate(parts, axis=1))
    f = relu(batch_norm(conv2d(f, p["stem.fuse.conv.weight"], stride, pad), p, "stem.fuse.bn"))
    for i, s in enumerate(strides):
        f = basic_block(f, p, f"layer{i + 1}.0", s)
        f = basic_block(f, p, f"layer{i + 1}.1", 1)
    h = relu(linear(f.mean(axis=(2, 3)), p, "coarse"))
    angle = linear(h, p, "angle")
    e = relu(linear(np.eye(THETA_BINS), p, "theta_embed"))
    b = h.shape[0]
    fine = np.concatenate(
        [np.broadcast_to(h[:, None, :], (b, THETA_BINS, h.shape[1])), np.broadcast_to(e[None], (b,) + e.shape)],
        axis=2,
    )
    anchor_logits = linear(relu(linear(fine, p, "orientation.fc1")), p, "orientation.fc2")
    anchor_reg = linear(relu(linear(fine, p, "position.fc1")), p, "position.fc2")
    theta_logits = angle[:, :THETA_BINS]
    z = np.exp(theta_logits - theta_logits.max(axis=1, keepdims=True))
    return {
        "theta_logits": theta_logits,
        "theta_residual": angle[:, THETA_BINS:],
        "anchor_logits": anchor_logits,
        "anchor_reg": anchor_reg.reshape(b, THETA_BINS, NUM_ANCHORS, 4),
        "theta_prob": z / z.sum(axis=1, keepdims=True),
        "anchor_prob": 1.0 / (1.0 + np.exp(-anchor_logits)),
    }


def state_dict_shapes(config):
    """Every tensor of the module tree, name -> shape, as `model.state_dict()` lists them."""
    w, m = config["width"], config["modality_width"]
    hidden, embed = config["hidden"], config["theta_embed"]
    k, _, _, strides = GEOMETRY[config["stem"]]
    shapes = {}

    def conv(name, o, i, kk):
        shapes[name + ".weight"] = (o, i, kk, kk)

    def bn(name, c):
        for t in ("weight", "bias", "running_mean", "running_var"):
            shapes[f"{name}.{t}"] = (c,)
        shapes[name + ".num_batches_tracked"] = ()

    def lin(name, o, i):
        shapes[name + ".weight"] = (o, i)
        shapes[name + ".bias"] = (o,)

    branches = [("rgb", 3)] * config["use_rgb"] + [("depth", 1)] + [("xy", 2)] * config["use_xy"]
    for n, c in branches:
        conv(f"stem.{n}.conv", m, c, 1)
        bn(f"stem.{n}.bn", m)
    conv("stem.fuse.conv", w, len(branches) * m, k)
    bn("stem.fuse.bn", w)
    c = w
    for i, s in enumerate(strides):
        o = w << i
        for j, (ci, sj) in enumerate([(c, s), (o, 1)]):
            name = f"layer{i + 1}.{j}"
            conv(name + ".conv1", o, ci, 3)
            bn(name + ".bn1", o)
            conv(name + ".conv2", o, o, 3)
            bn(name + ".bn2", o)
            if sj != 1 or ci != o:
                conv(name + ".downsample.0", o, ci, 1)
                bn(name + ".downsample.1", o)
        c = o
    lin("coarse", hidden, c)
    lin("angle", 2 * THETA_BINS, hidden)
    lin("theta_embed", embed, THETA_BINS)
    for head, out in (("orientation", NUM_ANCHORS), ("position", 4 * NUM_ANCHORS)):
        lin(head + ".fc1", hidden, hidden + embed)
        lin(head + ".fc2", out, hidden)
    return shapes


def init(config, seed):
    rng = np.random.default_rng(seed)
    tensors = {}
    for name, shape in state_dict_shapes(config).items():
        if name.endswith("num_batches_tracked"):
            tensors[name] = np.array(int(rng.integers(1, 10_000)), dtype=np.int64)
        elif name.endswith("running_var"):
            tensors[name] = rng.uniform(0.5, 2.0, shape).astype(np.float32)
        elif name.endswith("running_mean") or name.endswith(".bias"):
            tensors[name] = rng.normal(0.0, 0.2, shape).astype(np.float32)
        elif len(shape) == 1:  # batch norm's weight (gamma)
            tensors[name] = rng.uniform(0.5, 1.5, shape).astype(np.float32)
        else:  # He-style scale keeps the activations O(1) through the depth
            fan_in = int(np.prod(shape[1:]))
            scale = np.sqrt(2.0 / fan_in) * (0.2 if name in OUTPUT_LAYERS else 1.0)
            tensors[name] = rng.normal(0.0, scale, shape).astype(np.float32)
    return tensors


def torch_module(config):
    """The same network as a real `torch.nn.Module` (for `--torch`; needs torch)."""
    import torch
    from torch import nn

    k, stride, pad, strides = GEOMETRY[config["stem"]]
    w, m = config["width"], config["modality_width"]
    hidden, embed = config["hidden"], config["theta_embed"]

    class ConvBn(nn.Module):
        def __init__(self, i, o, kk, st, p):
            super().__init__()
            self.conv = nn.Conv2d(i, o, kk, st, p, bias=False)
            self.bn = nn.BatchNorm2d(o)

        def forward(self, x):
            return self.bn(self.conv(x))

    class BasicBlock(nn.Module):
        def __init__(self, i, o, st):
            super().__init__()
            self.conv1 = nn.Conv2d(i, o, 3, st, 1, bias=False)
            self.bn1 = nn.BatchNorm2d(o)
            self.conv2 = nn.Conv2d(o, o, 3, 1, 1, bias=False)
            self.bn2 = nn.BatchNorm2d(o)
            self.downsample = None
            if st != 1 or i != o:
                self.downsample = nn.Sequential(nn.Conv2d(i, o, 1, st, bias=False), nn.BatchNorm2d(o))

        def forward(self, x):
            y = torch.relu(self.bn1(self.conv1(x)))
            y = self.bn2(self.conv2(y))
            return torch.relu(y + (x if self.downsample is None else self.downsample(x)))

    class Stem(nn.Module):
        def __init__(self):
            super().__init__()
            self.rgb = ConvBn(3, m, 1, 1, 0) if config["use_rgb"] else None
            self.depth = ConvBn(1, m, 1, 1, 0)
            self.xy = ConvBn(2, m, 1, 1, 0) if config["use_xy"] else None
            branches = 1 + bool(config["use_rgb"]) + bool(config["use_xy"])
            self.fuse = ConvBn(branches * m, w, k, stride, pad)

        def forward(self, x):
            parts = [] if self.rgb is None else [self.rgb(x[:, 0:3])]
            parts.append(self.depth(x[:, 5:6]))
            if self.xy is not None:
                parts.append(self.xy(x[:, 3:5]))
            return torch.relu(self.fuse(torch.relu(torch.cat(parts, 1))))

    class Mlp(nn.Module):
        def __init__(self, i, h, o):
            super().__init__()
            self.fc1 = nn.Linear(i, h)
            self.fc2 = nn.Linear(h, o)

        def forward(self, x):
            return self.fc2(torch.relu(self.fc1(x)))

    class TogNet(nn.Module):
        def __init__(self):
            super().__init__()
            self.stem = Stem()
            c = w
            for i, st in enumerate(strides):
                o = w << i
                setattr(self, f"layer{i + 1}", nn.Sequential(BasicBlock(c, o, st), BasicBlock(o, o, 1)))
                c = o
            self.coarse = nn.Linear(c, hidden)
            self.angle = nn.Linear(hidden, 2 * THETA_BINS)
            self.theta_embed = nn.Linear(THETA_BINS, embed)
            self.orientation = Mlp(hidden + embed, hidden, NUM_ANCHORS)
            self.position = Mlp(hidden + embed, hidden, 4 * NUM_ANCHORS)

        def forward(self, x):
            f = self.stem(x)
            for i in range(4):
                f = getattr(self, f"layer{i + 1}")(f)
            h = torch.relu(self.coarse(f.mean(dim=(2, 3))))
            angle = self.angle(h)
            e = torch.relu(self.theta_embed(torch.eye(THETA_BINS, dtype=h.dtype)))
            b = h.shape[0]
            fine = torch.cat([h[:, None, :].expand(b, THETA_BINS, -1), e[None].expand(b, -1, -1)], 2)
            logits = self.orientation(fine)
            theta_logits = angle[:, :THETA_BINS]
            return {
                "theta_logits": theta_logits,
                "theta_residual": angle[:, THETA_BINS:],
                "anchor_logits": logits,
                "anchor_reg": self.position(fine).reshape(b, THETA_BINS, NUM_ANCHORS, 4),
                "theta_prob": torch.softmax(theta_logits, 1),
                "anchor_prob": torch.sigmoid(logits),
            }

    return TogNet()


def torch_forward(tensors, config, x):
    import torch

    model = torch_module(config).double().eval()
    state = {k: torch.from_numpy(np.array(v)) for k, v in tensors.items()}
    missing, unexpected = model.load_state_dict(state, strict=False)
    # tog-core does not write BatchNorm's counters; everything else must match exactly
    missing = [k for k in missing if not k.endswith("num_batches_tracked")]
    assert not missing and not unexpected, f"missing {missing}, unexpected {unexpected}"
    with torch.no_grad():
        out = model(torch.from_numpy(x.astype(np.float64)))
    return {k: v.numpy() for k, v in out.items()}


def torch_init(config, seed):
    import torch

    torch.manual_seed(seed)
    model = torch_module(config)
    rng = np.random.default_rng(seed)
    with torch.no_grad():
        for name, mod in model.named_modules():
            if isinstance(mod, torch.nn.BatchNorm2d):
                n = mod.num_features
                mod.running_mean.copy_(torch.from_numpy(rng.normal(0.0, 0.2, n)))
                mod.running_var.copy_(torch.from_numpy(rng.uniform(0.5, 2.0, n)))
                mod.weight.copy_(torch.from_numpy(rng.uniform(0.5, 1.5, n)))
                mod.bias.copy_(torch.from_numpy(rng.normal(0.0, 0.2, n)))
                mod.num_batches_tracked.fill_(int(rng.integers(1, 10_000)))
            elif name + ".weight" in OUTPUT_LAYERS:
                mod.weight.mul_(0.2)
    return {k: v.numpy() for k, v in model.state_dict().items()}


def main(argv):
    use_torch = "--torch" in argv
    argv = [a for a in argv if a != "--torch"]
    if len(argv) == 4 and argv[0] == "forward":
        tensors, meta = read_safetensors(argv[1])
        config = json.loads(meta["tognet_config"])
        x = np.load(argv[2])["x"]
        np.savez(argv[3], **(torch_forward if use_torch else forward)(tensors, config, x))
        return 0
    if len(argv) == 4 and argv[0] == "init":
        with open(argv[1]) as f:
            config_json = f.read()
        tensors = (torch_init if use_torch else init)(json.loads(config_json), int(argv[2]))
        write_safetensors(argv[3], tensors, {"tognet_config": config_json})
        return 0
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
