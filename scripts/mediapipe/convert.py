#!/usr/bin/env python3
"""Fetch MediaPipe Hands' palm-detection and hand-landmark models and convert them to ONNX.

    python scripts/mediapipe/convert.py --out models/mediapipe [--variants lite,full] [--check]

Run it with the venv of scripts/mediapipe/requirements.txt (.venv-mediapipe). Steps:
 1. `pip download mediapipe==0.10.21 --no-deps` (the cp311 manylinux_2_28 wheel, the last
    one on PyPI that still ships the .tflite files) into --cache (default
    ~/.cache/tog/mediapipe), skipped when a wheel with the pinned sha256 is already there.
 2. Read the four .tflite files and the LICENSE out of the wheel (a zip) and verify every
    sha256 against the constants below.
 3. Convert each with tf2onnx (opset 13; NHWC float input like the tflite), then canonicalise
    the generated tensor names (see `canonicalise`) so the output is byte-deterministic, check
    the model with onnx.checker, and compare onnxruntime against the TFLite interpreter
    (ai-edge-litert) on a fixed input.
 4. Write <out>/{palm_detection,hand_landmark}_<variant>.onnx, LICENSE, NOTICE and
    SHA256SUMS (sha256 of every .onnx; lines of variants not converted in this run are kept).

With --check nothing is written: the files are regenerated in memory and their sha256 are
compared with <out>/SHA256SUMS (and with the files on disk); the exit status is 1 on any
mismatch. Byte comparison is sound because the canonicalised conversion is deterministic
(the raw tf2onnx output is not: its constant-folding pass numbers the folded constants
differently from run to run, even with a fixed PYTHONHASHSEED; values and graph are equal).
"""

import argparse
import hashlib
import logging
import os
import re
import subprocess
import sys
import tempfile
import warnings
import zipfile
from pathlib import Path

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
# tf2onnx reads the .tflite with tf.lite.Interpreter, which warns that it is deprecated.
warnings.filterwarnings("ignore", message=".*tf.lite.Interpreter is deprecated.*")

MEDIAPIPE_VERSION = "0.10.21"
WHEEL = f"mediapipe-{MEDIAPIPE_VERSION}-cp311-cp311-manylinux_2_28_x86_64.whl"
WHEEL_SHA256 = "05dc4a9e593655a79558d05d6227d31018c2537a4bd3362b51e230cf22aecfe3"
LICENSE_PATH = f"mediapipe-{MEDIAPIPE_VERSION}.dist-info/LICENSE"
LICENSE_SHA256 = "8707eef0533987efc5b155d64761eeb6e20793f50b9bd1a68dad1cf4719d0ed8"
# The wheel has no NOTICE file (nor does npm's @mediapipe/hands); NOTICE is written below.

# name -> (path in the wheel, bytes, sha256)
TFLITE = {
    "palm_detection_lite": (
        "mediapipe/modules/palm_detection/palm_detection_lite.tflite",
        1985440,
        "e9a4aaddf90dda56a87235303cf00e4c2d3fb28725f68fd88772997dac905c18",
    ),
    "hand_landmark_lite": (
        "mediapipe/modules/hand_landmark/hand_landmark_lite.tflite",
        2071597,
        "048edd3645c9bf7397d19a9f6e3a42957d6e414c9bea6598030a2e9b624156e6",
    ),
    "palm_detection_full": (
        "mediapipe/modules/palm_detection/palm_detection_full.tflite",
        2339846,
        "1b14e9422c6ad006cde6581a46c8b90dd573c07ab7f3934b5589e7cea3f89a54",
    ),
    "hand_landmark_full": (
        "mediapipe/modules/hand_landmark/hand_landmark_full.tflite",
        5478917,
        "11c272b891e1a99ab034208e23937a8008388cf11ed2a9d776ed3d01d0ba00e3",
    ),
}
OPSET = 13
# Max |onnxruntime - tflite| accepted on the fixed input (landmarks are in pixels of 224).
TOLERANCE = 1e-2

NOTICE = f"""MediaPipe Hands models, converted to ONNX for TOG
================================================

palm_detection_lite.onnx, palm_detection_full.onnx, hand_landmark_lite.onnx and
hand_landmark_full.onnx are derived works of the MediaPipe Hands models
(palm detection and hand landmark), Copyright The MediaPipe Authors (Google LLC),
licensed under the Apache License, Version 2.0 (see LICENSE, copied from the wheel).

Source: PyPI package mediapipe {MEDIAPIPE_VERSION}, wheel {WHEEL}
(sha256 {WHEEL_SHA256}), files
  {TFLITE["palm_detection_lite"][0]}
  {TFLITE["palm_detection_full"][0]}
  {TFLITE["hand_landmark_lite"][0]}
  {TFLITE["hand_landmark_full"][0]}
Model card: "MediaPipe Hands" (Google), https://google.github.io/mediapipe/solutions/hands

Modifications: the TFLite files were converted to ONNX (opset {OPSET}) with tf2onnx 1.17.0;
the fp16 weights were expanded to fp32 and generated tensor names were renumbered. The
weights were not retrained or otherwise changed. The upstream wheel ships no NOTICE file;
this one was written by scripts/mediapipe/convert.py of TOG.
"""


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def fetch_wheel(cache: Path) -> Path:
    cache.mkdir(parents=True, exist_ok=True)
    wheel = cache / WHEEL
    if wheel.is_file() and sha256(wheel.read_bytes()) == WHEEL_SHA256:
        print(f"wheel: {wheel} (cached, sha256 ok)")
        return wheel
    print(f"wheel: pip download mediapipe=={MEDIAPIPE_VERSION} --no-deps -> {cache}")
    cmd = [
        sys.executable, "-m", "pip", "download", f"mediapipe=={MEDIAPIPE_VERSION}",
        "--no-deps", "--only-binary=:all:", "--python-version", "3.11",
        "--implementation", "cp", "--abi", "cp311",
        "--platform", "manylinux_2_28_x86_64", "-d", str(cache),
    ]
    subprocess.run(cmd, check=True)
    got = sha256(wheel.read_bytes())
    if got != WHEEL_SHA256:
        sys.exit(f"error: {wheel} has sha256 {got}, expected {WHEEL_SHA256}")
    return wheel


def read_wheel(wheel: Path, names):
    """The verified .tflite bytes of `names` and the LICENSE text from the wheel."""
    out = {}
    with zipfile.ZipFile(wheel) as z:
        for name in names:
            path, size, want = TFLITE[name]
            data = z.read(path)
            got = sha256(data)
            if len(data) != size or got != want:
                sys.exit(f"error: {path}: {len(data)} B sha256 {got}, expected {size} B {want}")
            print(f"  {path}: {size} B, sha256 ok")
            out[name] = data
        lic = z.read(LICENSE_PATH)
        if sha256(lic) != LICENSE_SHA256:
            sys.exit(f"error: {LICENSE_PATH} has sha256 {sha256(lic)}, expected {LICENSE_SHA256}")
    return out, lic


GENERATED = re.compile(r"__\d+")


def canonicalise(model):
    """Renumber the names tf2onnx generates (`…__<counter>`) in graph order, and sort the
    initializers by first use, so that equal graphs serialise to equal bytes."""
    import onnx

    g = model.graph
    ren = {}

    def visit(name):
        if name and name not in ren and GENERATED.search(name):
            ren[name] = f"{GENERATED.sub('', name)}__t{len(ren)}"

    for v in g.input:
        visit(v.name)
    for n in g.node:
        visit(n.name)
        for x in list(n.input) + list(n.output):
            visit(x)
    for t in g.initializer:
        visit(t.name)
    for v in g.output:
        visit(v.name)

    def r(s):
        return ren.get(s, s)

    inits = {t.name: t for t in g.initializer}
    order, seen = [], set()
    for n in g.node:
        for x in n.input:
            if x in inits and x not in seen:
                seen.add(x)
                order.append(x)
    order += [x for x in inits if x not in seen]
    new = []
    for x in order:
        t = onnx.TensorProto()
        t.CopyFrom(inits[x])
        t.name = r(x)
        new.append(t)
    del g.initializer[:]
    g.initializer.extend(new)
    for n in g.node:
        n.name = r(n.name)
        for j, x in enumerate(n.input):
            n.input[j] = r(x)
        for j, x in enumerate(n.output):
            n.output[j] = r(x)
    for v in list(g.value_info) + list(g.input) + list(g.output):
        v.name = r(v.name)
    return model


def convert(name: str, tflite: bytes) -> bytes:
    import onnx
    import tf2onnx

    tf2onnx.logging.set_level(logging.WARNING)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{name}.tflite"
        path.write_bytes(tflite)
        model, _ = tf2onnx.convert.from_tflite(str(path), opset=OPSET)
    model.graph.doc_string = (
        f"{name}: MediaPipe Hands (mediapipe {MEDIAPIPE_VERSION}, Apache-2.0), "
        f"converted from {name}.tflite with tf2onnx {tf2onnx.__version__}"
    )
    model = canonicalise(model)
    onnx.checker.check_model(model)
    return model.SerializeToString()


def fixed_input(shape):
    """A deterministic smooth RGB pattern in [0,1], NHWC."""
    import numpy as np

    _, h, w, c = shape
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    chans = [
        0.5 + 0.5 * np.sin(x / 9.0 + 0.7 * k) * np.cos(y / 13.0 - 0.4 * k) for k in range(c)
    ]
    return np.stack(chans, -1)[None].astype(np.float32)


def run_both(tflite: bytes, onnx_bytes: bytes):
    """Outputs of TFLite (ai-edge-litert) and onnxruntime on `fixed_input`, by output name."""
    import onnxruntime as ort
    from ai_edge_litert.interpreter import Interpreter

    it = Interpreter(model_content=tflite)
    it.allocate_tensors()
    inp = it.get_input_details()[0]
    x = fixed_input(inp["shape"])
    it.set_tensor(inp["index"], x)
    it.invoke()
    ref = {d["name"]: it.get_tensor(d["index"]).copy() for d in it.get_output_details()}
    sess = ort.InferenceSession(onnx_bytes, providers=["CPUExecutionProvider"])
    names = [o.name for o in sess.get_outputs()]
    got = dict(zip(names, sess.run(None, {sess.get_inputs()[0].name: x})))
    return {k: (ref[k], got[k]) for k in names}


def describe(onnx_bytes: bytes) -> str:
    import onnx

    m = onnx.load_from_string(onnx_bytes)
    init = {t.name for t in m.graph.initializer}

    def fmt(v):
        dims = [d.dim_value if d.HasField("dim_value") else d.dim_param for d in v.type.tensor_type.shape.dim]
        return f"{v.name} {onnx.TensorProto.DataType.Name(v.type.tensor_type.elem_type).lower()}{dims}"

    ins = [fmt(v) for v in m.graph.input if v.name not in init]
    outs = [fmt(v) for v in m.graph.output]
    return f"in: {', '.join(ins)}; out: {', '.join(outs)}"


def read_sums(path: Path):
    sums = {}
    if path.is_file():
        for line in path.read_text().splitlines():
            if line.strip():
                digest, fname = line.split(maxsplit=1)
                sums[fname.lstrip("*")] = digest
    return sums


def main():
    import numpy as np

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("models/mediapipe"))
    ap.add_argument("--variants", default="lite,full", help="comma list of lite,full")
    ap.add_argument("--cache", type=Path, default=Path.home() / ".cache/tog/mediapipe")
    ap.add_argument("--check", action="store_true",
                    help="regenerate in memory and compare sha256 with <out>/SHA256SUMS; write nothing")
    args = ap.parse_args()
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    for v in variants:
        if v not in ("lite", "full"):
            sys.exit(f"error: unknown variant {v!r} (lite, full)")
    names = [f"{kind}_{v}" for v in variants for kind in ("palm_detection", "hand_landmark")]

    wheel = fetch_wheel(args.cache)
    tflites, license_text = read_wheel(wheel, names)

    results = {}
    for name in names:
        print(f"{name}: converting with tf2onnx (opset {OPSET}) ...", flush=True)
        data = convert(name, tflites[name])
        outs = run_both(tflites[name], data)
        diffs = {k: float(np.max(np.abs(a.astype(np.float64) - b))) for k, (a, b) in outs.items()}
        print(f"  {len(data)} B sha256 {sha256(data)}")
        print(f"  {describe(data)}")
        print("  max |onnx - tflite| on the fixed input: "
              + ", ".join(f"{k} {d:.3g}" for k, d in diffs.items()))
        if not all(d <= TOLERANCE for d in diffs.values()):
            sys.exit(f"error: {name}: onnxruntime differs from tflite by more than {TOLERANCE}")
        results[f"{name}.onnx"] = data

    sums_path = args.out / "SHA256SUMS"
    if args.check:
        pinned = read_sums(sums_path)
        bad = 0
        for fname, data in results.items():
            want = pinned.get(fname)
            got = sha256(data)
            on_disk = args.out / fname
            disk = sha256(on_disk.read_bytes()) if on_disk.is_file() else None
            ok = want == got
            print(f"check {fname}: regenerated {got[:16]}, SHA256SUMS {str(want)[:16]}, "
                  f"on disk {str(disk)[:16] if disk else 'missing'}: {'ok' if ok else 'MISMATCH'}")
            if disk is not None and disk != want:
                print(f"  note: {on_disk} does not match SHA256SUMS")
                ok = False
            bad += not ok
        for fname, text in (("LICENSE", license_text), ("NOTICE", NOTICE.encode())):
            p = args.out / fname
            if not p.is_file() or p.read_bytes() != text:
                print(f"check {fname}: MISMATCH (missing or different)")
                bad += 1
        if bad:
            sys.exit(f"check failed: {bad} mismatch(es)")
        print("check: all regenerated files match")
        return

    args.out.mkdir(parents=True, exist_ok=True)
    for fname, data in results.items():
        (args.out / fname).write_bytes(data)
        print(f"wrote {args.out / fname}")
    (args.out / "LICENSE").write_bytes(license_text)
    (args.out / "NOTICE").write_text(NOTICE)
    sums = read_sums(sums_path)
    sums.update({fname: sha256(data) for fname, data in results.items()})
    order = [f"{n}.onnx" for n in TFLITE]
    lines = [f"{sums[f]}  {f}\n" for f in order if f in sums]
    sums_path.write_text("".join(lines))
    print(f"wrote {args.out / 'LICENSE'}, {args.out / 'NOTICE'}, {sums_path}")


if __name__ == "__main__":
    main()
