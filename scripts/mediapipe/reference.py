#!/usr/bin/env python3
"""Fixed test inputs and reference outputs of the MediaPipe Hands models, for the Rust tests.

    python scripts/mediapipe/reference.py [--out tog-plugins/tests/data/mediapipe]

Run it with .venv-mediapipe, after scripts/mediapipe/convert.py has written
models/mediapipe/*_lite.onnx. It
 1. draws a synthetic right hand, seen from the palm side, whose index finger points up and
    to the right (skin-coloured palm, index finger, curled fingers, thumb, forearm; tube
    shading, creases, blur) on a plain background: a 640x480 RGB image, deterministic (no
    randomness), saved as hand_scene.png;
 2. runs the MediaPipe Hands pipeline on it in Python (`pipeline`): letterbox to the 192x192
    palm-model input, palm detection (lite), anchor decoding, weighted NMS, detection -> ROI,
    rotated crop to the 224x224 landmark-model input, hand landmarks (lite), projection back
    to image pixels;
 3. saves the two model inputs as u8 PNGs: palm_input.png (the letterboxed scene) and
    landmark_input.png (the ROI crop), each rounded from the float warp;
 4. runs the lite .tflite models (ai-edge-litert, the reference) and the lite .onnx models
    (onnxruntime) on exactly those PNGs (float32, pixel/255, NHWC) and writes reference.json
    with both outputs, their max |onnx - tflite| and the pipeline result on the full image.

Warps (`warp`) are affine with pixel centres at i+0.5: output pixel (u, v) samples the
source at M @ (u+0.5, v+0.5, 1) - 0.5 (index space), bilinear; the palm letterbox uses a
zero border (MediaPipe: BORDER_ZERO), the landmark crop clamps (BORDER_REPLICATE).
"""

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
from PIL import Image, ImageFilter

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(HERE))
import convert  # noqa: E402  (wheel download + verified .tflite bytes)

SCENE_W, SCENE_H = 640, 480
PALM_SIZE = 192
LANDMARK_SIZE = 224
BACKGROUND = (92, 108, 134)
SKIN = np.array([226.0, 174.0, 144.0])

# MediaPipe's palm_detection_cpu graph (read from the wheel's embedded graph configs).
MIN_SCORE = 0.5
SCORE_CLIP = 100.0
NMS_IOU = 0.3
# palm_detection_detection_to_roi: rotation from keypoint 0 to keypoint 2, target 90 deg.
ROI_SCALE = 2.6
ROI_SHIFT_Y = -0.5
# hand_landmark_cpu: TensorsToLandmarks normalize_z.
NORMALIZE_Z = 0.4


# --------------------------------------------------------------------------- drawing


def _seg_dist(px, py, a, b):
    """Distance of every pixel to segment a-b, and the position t in [0,1] along it."""
    ax, ay = a
    bx, by = b
    dx, dy = bx - ax, by - ay
    t = ((px - ax) * dx + (py - ay) * dy) / max(dx * dx + dy * dy, 1e-9)
    t = np.clip(t, 0.0, 1.0)
    return np.hypot(px - (ax + t * dx), py - (ay + t * dy)), t


class Canvas:
    """A float RGB image drawn at `ss`x supersampling, parts composited back to front."""

    def __init__(self, w, h, ss, background):
        self.ss = ss
        self.w, self.h = w * ss, h * ss
        self.rgb = np.empty((self.h, self.w, 3))
        self.rgb[:] = background
        ys, xs = np.mgrid[0 : self.h, 0 : self.w].astype(np.float64)
        self.px = (xs + 0.5) / ss  # in output pixels
        self.py = (ys + 0.5) / ss

    def _put(self, alpha, shade, colour):
        col = colour[None, None, :] * shade[..., None]
        a = alpha[..., None]
        self.rgb = self.rgb * (1.0 - a) + col * a

    def _light(self, nz, nx, ny):
        # Lambert plus a little ambient; light from the upper left and the viewer.
        lx, ly, lz = -0.35, -0.45, 0.82
        lam = np.clip(nx * lx + ny * ly + nz * lz, 0.0, 1.0)
        return 0.42 + 0.58 * lam

    def capsule(self, a, b, ra, rb, colour=SKIN):
        """A tapered cylinder from a (radius ra) to b (radius rb), shaded as a tube."""
        d, t = _seg_dist(self.px, self.py, a, b)
        r = ra + (rb - ra) * t
        alpha = np.clip((r - d) * self.ss / 1.5 + 0.5, 0.0, 1.0)
        q = np.clip(d / r, 0.0, 1.0)
        # normal: across the tube, towards the pixel from the axis
        ax, ay = a
        bx, by = b
        cx = ax + (bx - ax) * t
        cy = ay + (by - ay) * t
        nx = (self.px - cx) / np.maximum(d, 1e-6) * q
        ny = (self.py - cy) / np.maximum(d, 1e-6) * q
        nz = np.sqrt(np.clip(1.0 - q * q, 0.0, 1.0))
        m = alpha > 0
        shade = np.where(m, self._light(nz, nx, ny), 0.0)
        self._put(alpha, shade, np.asarray(colour, float))

    def blob(self, centre, right, up, half_w, half_h, power=3.0, colour=SKIN, flat=0.35):
        """A superellipse (rounded rectangle) in the frame (right, up), shaded as a dome."""
        rx = (self.px - centre[0]) * right[0] + (self.py - centre[1]) * right[1]
        uy = (self.px - centre[0]) * up[0] + (self.py - centre[1]) * up[1]
        q = (np.abs(rx / half_w) ** power + np.abs(uy / half_h) ** power) ** (1.0 / power)
        edge_px = (1.0 - q) * min(half_w, half_h) * self.ss
        alpha = np.clip(edge_px / 1.5 + 0.5, 0.0, 1.0)
        qq = np.clip(q, 0.0, 1.0)
        nz = np.sqrt(np.clip(1.0 - qq**4, 0.0, 1.0)) * (1 - flat) + flat
        gx = rx / half_w * qq  # outward direction in the local frame ...
        gy = uy / half_h * qq
        nx = gx * right[0] + gy * up[0]  # ... in the image
        ny = gx * right[1] + gy * up[1]
        n = np.sqrt(nx * nx + ny * ny + nz * nz)
        shade = self._light(nz / n, nx / n, ny / n)
        self._put(alpha, shade, np.asarray(colour, float))

    def ellipse(self, centre, right, up, half_w, half_h, colour, strength=1.0):
        """A soft flat-coloured ellipse (nail, crease), blended with `strength`."""
        rx = (self.px - centre[0]) * right[0] + (self.py - centre[1]) * right[1]
        uy = (self.px - centre[0]) * up[0] + (self.py - centre[1]) * up[1]
        q = np.sqrt((rx / half_w) ** 2 + (uy / half_h) ** 2)
        alpha = np.clip((1.0 - q) * min(half_w, half_h) * self.ss / 1.5 + 0.5, 0.0, 1.0) * strength
        a = alpha[..., None]
        self.rgb = self.rgb * (1 - a) + np.asarray(colour, float)[None, None, :] * a

    def image(self):
        ss = self.ss
        img = self.rgb.reshape(self.h // ss, ss, self.w // ss, ss, 3).mean(axis=(1, 3))
        return img


# Hand geometry in a local frame: origin at the wrist centre, +y towards the fingers,
# +x towards the thumb, units of scene pixels. It is a right hand seen from the palm side
# (thumb on the image right when the fingers point up): index finger extended, middle, ring
# and little finger curled, their middle phalanges folded down over the upper palm.
HAND = {
    "palm_centre": (0.0, 58.0),
    "palm_half": (52.0, 58.0),
    "forearm": ((0.0, 10.0), (0.0, -330.0), 41.0, 46.0),
    "thumb": [(34.0, 22.0), (60.0, 58.0), (70.0, 92.0), (66.0, 118.0)],
    "thumb_r": [16.0, 14.0, 12.5, 11.5],
    "index": [(33.0, 108.0), (37.0, 156.0), (39.0, 186.0), (40.0, 212.0)],
    "index_r": [12.5, 11.5, 10.5, 9.5],
    # curled fingers: (PIP knuckle on top, fingertip tucked on the palm, radius)
    "curled": [
        ((10.0, 124.0), (9.0, 80.0), 12.5),
        ((-12.0, 120.0), (-12.0, 80.0), 12.0),
        ((-33.0, 110.0), (-31.0, 76.0), 10.5),
    ],
}


def draw_hand_scene(w=SCENE_W, h=SCENE_H, wrist=(248.0, 404.0), tilt_deg=24.0, ss=3):
    """The synthetic scene as u8 RGB (h, w, 3). `tilt_deg` > 0 tilts the fingers right."""
    phi = math.radians(tilt_deg)
    up = (math.sin(phi), -math.cos(phi))  # local +y in the image
    right = (math.cos(phi), math.sin(phi))  # local +x in the image

    def P(p):
        return (wrist[0] + p[0] * right[0] + p[1] * up[0], wrist[1] + p[0] * right[1] + p[1] * up[1])

    c = Canvas(w, h, ss, BACKGROUND)
    fa, fb, ra, rb = HAND["forearm"]
    c.capsule(P(fa), P(fb), ra, rb, colour=SKIN * 0.97)
    c.blob(P(HAND["palm_centre"]), right, up, *HAND["palm_half"], power=3.2)
    # palm creases
    c.ellipse(P((-6.0, 88.0)), right, up, 40.0, 1.8, SKIN * 0.78, 0.45)
    c.ellipse(P((22.0, 45.0)), (up[0], up[1]), (-right[0], -right[1]), 34.0, 1.8, SKIN * 0.8, 0.35)
    # curled fingers, little finger first, over the palm
    for a, b, r in reversed(HAND["curled"]):
        c.capsule(P(a), P(b), r, r * 0.92)
        c.ellipse(P((a[0], a[1] - 14)), right, up, r * 0.7, 1.5, SKIN * 0.74, 0.5)
    # thumb
    pts, rs = HAND["thumb"], HAND["thumb_r"]
    for i in range(3):
        c.capsule(P(pts[i]), P(pts[i + 1]), rs[i], rs[i + 1])
    c.ellipse(P(pts[2]), right, up, rs[2] * 0.7, 1.5, SKIN * 0.74, 0.5)
    # index finger: three phalanges, joint creases
    pts, rs = HAND["index"], HAND["index_r"]
    for i in range(3):
        c.capsule(P(pts[i]), P(pts[i + 1]), rs[i], rs[i + 1])
    for j in (1, 2):
        c.ellipse(P(pts[j]), right, up, rs[j] * 0.75, 1.5, SKIN * 0.74, 0.55)
    img = c.image()
    pil = Image.fromarray(np.clip(np.rint(img), 0, 255).astype(np.uint8))
    pil = pil.filter(ImageFilter.GaussianBlur(1.2))
    return np.asarray(pil, dtype=np.uint8).copy()


# --------------------------------------------------------------------------- pipeline


def anchors():
    """(2016, 2) anchor centres, MediaPipe SsdAnchorsCalculator for palm detection:
    input 192, strides [8,16,16,16], aspect 1.0 + interpolated -> 2 anchors per layer,
    same-stride layers merged: 24x24x2 then 12x12x6, centre ((x+0.5)/g, (y+0.5)/g),
    fixed_anchor_size (w = h = 1)."""
    out = []
    strides = [8, 16, 16, 16]
    layer = 0
    while layer < len(strides):
        same = [i for i in range(layer, len(strides)) if strides[i] == strides[layer]]
        per_cell = 2 * len(same)
        g = math.ceil(PALM_SIZE / strides[layer])
        for y in range(g):
            for x in range(g):
                for _ in range(per_cell):
                    out.append(((x + 0.5) / g, (y + 0.5) / g))
        layer += len(same)
    return np.asarray(out, dtype=np.float64)


ANCHORS = anchors()
assert ANCHORS.shape == (2016, 2)


def warp(src, M, out_w, out_h, border):
    """Bilinear affine warp of float (H, W, C) `src`: output pixel (u, v) samples the
    source at M @ (u+0.5, v+0.5, 1) in continuous pixel coordinates (pixel i spans
    [i, i+1)). border: 'zero' or 'replicate'."""
    H, W = src.shape[:2]
    v, u = np.mgrid[0:out_h, 0:out_w].astype(np.float64)
    X = M[0, 0] * (u + 0.5) + M[0, 1] * (v + 0.5) + M[0, 2] - 0.5
    Y = M[1, 0] * (u + 0.5) + M[1, 1] * (v + 0.5) + M[1, 2] - 0.5
    x0 = np.floor(X).astype(np.int64)
    y0 = np.floor(Y).astype(np.int64)
    fx = (X - x0)[..., None]
    fy = (Y - y0)[..., None]

    def tap(yy, xx):
        if border == "zero":
            ok = ((xx >= 0) & (xx < W) & (yy >= 0) & (yy < H))[..., None]
            return np.where(ok, src[np.clip(yy, 0, H - 1), np.clip(xx, 0, W - 1)], 0.0)
        return src[np.clip(yy, 0, H - 1), np.clip(xx, 0, W - 1)]

    top = tap(y0, x0) * (1 - fx) + tap(y0, x0 + 1) * fx
    bot = tap(y0 + 1, x0) * (1 - fx) + tap(y0 + 1, x0 + 1) * fx
    return top * (1 - fy) + bot * fy


def letterbox(w, h, size=PALM_SIZE):
    """Affine output(px) -> image(px) of the centred letterbox, and the padding (px)."""
    side = max(w, h)
    pad_x, pad_y = (side - w) / 2.0, (side - h) / 2.0
    s = side / size
    M = np.array([[s, 0.0, -pad_x], [0.0, s, -pad_y]])
    return M, side, pad_x, pad_y


def decode(raw, logits):
    """MediaPipe TensorsToDetections for palm detection: scale 192, reverse_output_order,
    sigmoid of the logit clipped to +-100. Returns scores (N,), boxes (N, 4: cx, cy, w, h)
    and keypoints (N, 7, 2), normalised to the 192 input."""
    raw = raw.astype(np.float64).reshape(2016, 18)
    logits = logits.astype(np.float64).reshape(2016)
    scores = 1.0 / (1.0 + np.exp(-np.clip(logits, -SCORE_CLIP, SCORE_CLIP)))
    cx = raw[:, 0] / PALM_SIZE + ANCHORS[:, 0]
    cy = raw[:, 1] / PALM_SIZE + ANCHORS[:, 1]
    bw = raw[:, 2] / PALM_SIZE
    bh = raw[:, 3] / PALM_SIZE
    kp = raw[:, 4:].reshape(2016, 7, 2) / PALM_SIZE + ANCHORS[:, None, :]
    return scores, np.stack([cx, cy, bw, bh], 1), kp


def iou(a, b):
    """IoU of two (cx, cy, w, h) boxes."""
    ax0, ay0, ax1, ay1 = a[0] - a[2] / 2, a[1] - a[3] / 2, a[0] + a[2] / 2, a[1] + a[3] / 2
    bx0, by0, bx1, by1 = b[0] - b[2] / 2, b[1] - b[3] / 2, b[0] + b[2] / 2, b[1] + b[3] / 2
    iw = max(0.0, min(ax1, bx1) - max(ax0, bx0))
    ih = max(0.0, min(ay1, by1) - max(ay0, by0))
    inter = iw * ih
    union = a[2] * a[3] + b[2] * b[3] - inter
    return inter / union if union > 0 else 0.0


def weighted_nms(scores, boxes, kps, min_score=MIN_SCORE, iou_thresh=NMS_IOU):
    """MediaPipe NonMaxSuppressionCalculator, WEIGHTED, INTERSECTION_OVER_UNION: the best
    remaining detection absorbs every remaining one with IoU > 0.3 (itself included); its
    box corners and keypoints become the score-weighted mean, its score stays its own."""
    idx = [int(i) for i in np.argsort(-scores, kind="stable") if scores[i] >= min_score]
    out = []
    while idx:
        top = idx[0]
        cand = [i for i in idx if iou(boxes[top], boxes[i]) > iou_thresh]
        idx = [i for i in idx if i not in cand]
        w = scores[cand]
        x0 = boxes[cand, 0] - boxes[cand, 2] / 2
        x1 = boxes[cand, 0] + boxes[cand, 2] / 2
        y0 = boxes[cand, 1] - boxes[cand, 3] / 2
        y1 = boxes[cand, 1] + boxes[cand, 3] / 2
        t = w.sum()
        X0, X1, Y0, Y1 = (w @ x0) / t, (w @ x1) / t, (w @ y0) / t, (w @ y1) / t
        box = np.array([(X0 + X1) / 2, (Y0 + Y1) / 2, X1 - X0, Y1 - Y0])
        kp = np.einsum("n,nkc->kc", w, kps[cand]) / t
        out.append({"anchor": top, "score": float(scores[top]), "merged": cand, "box": box, "kp": kp})
    return out


def to_image(box, kp, side, pad_x, pad_y):
    """Letterbox removal: normalised-to-192 box/keypoints -> scene pixels."""
    b = np.array([box[0] * side - pad_x, box[1] * side - pad_y, box[2] * side, box[3] * side])
    k = np.stack([kp[:, 0] * side - pad_x, kp[:, 1] * side - pad_y], 1)
    return b, k


def normalize_radians(a):
    return a - 2 * math.pi * math.floor((a + math.pi) / (2 * math.pi))


def detection_to_roi(box_px, kp_px):
    """palm_detection_detection_to_roi, in image pixels: rotation = 90deg - atan2(-(y2-y0),
    x2-x0) with keypoints 0 (wrist) and 2 (middle-finger MCP); shift by -0.5 box heights
    along the rotated y axis; square of the long side; scale 2.6."""
    (x0, y0), (x2, y2) = kp_px[0], kp_px[2]
    rot = normalize_radians(math.pi / 2 - math.atan2(-(y2 - y0), x2 - x0))
    cx, cy, w, h = box_px
    cx += -h * ROI_SHIFT_Y * math.sin(rot)
    cy += h * ROI_SHIFT_Y * math.cos(rot)
    side = max(w, h) * ROI_SCALE
    return {"cx": cx, "cy": cy, "side": side, "rotation": rot}


def roi_matrix(roi, size=LANDMARK_SIZE):
    """Affine crop(px, 0..size) -> image(px) of the rotated square ROI."""
    c, s = math.cos(roi["rotation"]), math.sin(roi["rotation"])
    k = roi["side"] / size
    return np.array(
        [
            [c * k, -s * k, roi["cx"] - (c - s) * roi["side"] / 2],
            [s * k, c * k, roi["cy"] - (s + c) * roi["side"] / 2],
        ]
    )


def project_landmarks(lm, roi, size=LANDMARK_SIZE):
    """21x3 crop landmarks (px of 224, raw z) -> image px (z in px, MediaPipe's scaling:
    z/224/normalize_z * roi side)."""
    M = roi_matrix(roi, size)
    x, y, z = lm[:, 0], lm[:, 1], lm[:, 2]
    X = M[0, 0] * x + M[0, 1] * y + M[0, 2]
    Y = M[1, 0] * x + M[1, 1] * y + M[1, 2]
    Z = z / size / NORMALIZE_Z * roi["side"]
    return np.stack([X, Y, Z], 1)


def project_world(world, roi):
    c, s = math.cos(roi["rotation"]), math.sin(roi["rotation"])
    x, y, z = world[:, 0], world[:, 1], world[:, 2]
    return np.stack([c * x - s * y, s * x + c * y, z], 1)


# --------------------------------------------------------------------------- runtimes


class Tflite:
    def __init__(self, data):
        from ai_edge_litert.interpreter import Interpreter

        self.it = Interpreter(model_content=data)
        self.it.allocate_tensors()
        self.inp = self.it.get_input_details()[0]
        self.outs = self.it.get_output_details()

    def __call__(self, x):
        self.it.set_tensor(self.inp["index"], x.astype(np.float32))
        self.it.invoke()
        return {d["name"]: self.it.get_tensor(d["index"]).copy() for d in self.outs}


class Onnx:
    def __init__(self, path):
        import onnxruntime as ort

        self.sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        self.inp = self.sess.get_inputs()[0].name
        self.names = [o.name for o in self.sess.get_outputs()]

    def __call__(self, x):
        return dict(zip(self.names, self.sess.run(None, {self.inp: x.astype(np.float32)})))


def pipeline(scene_u8, palm, landmark):
    """The whole float pipeline on a u8 scene. `palm`, `landmark`: runtimes."""
    H, W = scene_u8.shape[:2]
    scene = scene_u8.astype(np.float64)
    Mlb, side, pad_x, pad_y = letterbox(W, H)
    palm_in = warp(scene, Mlb, PALM_SIZE, PALM_SIZE, "zero")
    po = palm((palm_in / 255.0)[None])
    scores, boxes, kps = decode(po["Identity"], po["Identity_1"])
    dets = weighted_nms(scores, boxes, kps)
    res = {
        "palm_input_float": palm_in,
        "scores": scores,
        "num_above_min_score": int((scores >= MIN_SCORE).sum()),
        "detections": dets,
    }
    if not dets:
        return res
    best = dets[0]
    box_px, kp_px = to_image(best["box"], best["kp"], side, pad_x, pad_y)
    roi = detection_to_roi(box_px, kp_px)
    crop = warp(scene, roi_matrix(roi), LANDMARK_SIZE, LANDMARK_SIZE, "replicate")
    lo = landmark((crop / 255.0)[None])
    lm = lo["Identity"].reshape(21, 3).astype(np.float64)
    world = lo["Identity_3"].reshape(21, 3).astype(np.float64)
    res.update(
        box_px=box_px,
        kp_px=kp_px,
        roi=roi,
        crop_float=crop,
        landmarks_crop=lm,
        landmarks_image=project_landmarks(lm, roi),
        presence=float(lo["Identity_1"].reshape(-1)[0]),
        handedness=float(lo["Identity_2"].reshape(-1)[0]),
        world=world,
        world_rotated=project_world(world, roi),
    )
    return res


# --------------------------------------------------------------------------- output


def fl(a):
    """JSON-friendly floats (float32 values printed exactly as float64)."""
    a = np.asarray(a, dtype=np.float64)
    return a.tolist() if a.ndim else float(a)


def to_u8(img):
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def load_png(path):
    return np.asarray(Image.open(path).convert("RGB"), dtype=np.uint8)


def palm_reference(tfl, onn, x, k=5):
    t, o = tfl(x), onn(x)
    logit_t = t["Identity_1"].reshape(2016)
    order = np.argsort(-logit_t, kind="stable")[:k]

    def entries(out):
        raw = out["Identity"].reshape(2016, 18)
        lg = out["Identity_1"].reshape(2016)
        return [
            {
                "anchor": int(i),
                "anchor_centre": fl(ANCHORS[i]),
                "raw": fl(raw[i]),
                "logit": fl(lg[i]),
                "score": fl(1 / (1 + math.exp(-max(-SCORE_CLIP, min(SCORE_CLIP, float(lg[i])))))),
            }
            for i in order
        ]

    diff = {n: fl(np.max(np.abs(t[n].astype(np.float64) - o[n]))) for n in ("Identity", "Identity_1")}
    return {"tflite_top5": entries(t), "onnx_top5": entries(o), "max_abs_diff": diff}


def landmark_reference(tfl, onn, x):
    t, o = tfl(x), onn(x)

    def entries(out):
        return {
            "landmarks": fl(out["Identity"].reshape(63)),
            "presence": fl(out["Identity_1"].reshape(())),
            "handedness": fl(out["Identity_2"].reshape(())),
            "world_landmarks": fl(out["Identity_3"].reshape(63)),
        }

    names = {"Identity": "landmarks", "Identity_1": "presence", "Identity_2": "handedness", "Identity_3": "world_landmarks"}
    diff = {v: fl(np.max(np.abs(t[k].astype(np.float64) - o[k]))) for k, v in names.items()}
    return {"tflite": entries(t), "onnx": entries(o), "max_abs_diff": diff}


def pipeline_json(r):
    dets = r["detections"]
    out = {
        "scene": "hand_scene.png",
        "image_size": [SCENE_W, SCENE_H],
        "num_scores_above_min_score": r["num_above_min_score"],
        "num_detections_after_nms": len(dets),
    }
    if not dets:
        return out
    best = dets[0]
    M = roi_matrix(r["roi"])
    out.update(
        {
            "palm": {
                "anchor": best["anchor"],
                "score": best["score"],
                "merged_anchors": best["merged"],
                "box_normalised_192": fl(best["box"]),
                "keypoints_normalised_192": fl(best["kp"]),
                "box_px": {"cx": fl(r["box_px"][0]), "cy": fl(r["box_px"][1]), "w": fl(r["box_px"][2]), "h": fl(r["box_px"][3])},
                "keypoints_px": fl(r["kp_px"]),
            },
            "roi": {
                "cx": r["roi"]["cx"],
                "cy": r["roi"]["cy"],
                "side": r["roi"]["side"],
                "rotation_rad": r["roi"]["rotation"],
                "rotation_deg": math.degrees(r["roi"]["rotation"]),
                "normalised": {
                    "x_center": r["roi"]["cx"] / SCENE_W,
                    "y_center": r["roi"]["cy"] / SCENE_H,
                    "width": r["roi"]["side"] / SCENE_W,
                    "height": r["roi"]["side"] / SCENE_H,
                },
                "crop_to_image_affine": fl(M),
            },
            "landmarks_crop_px": fl(r["landmarks_crop"]),
            "landmarks_image_px": fl(r["landmarks_image"]),
            "presence": r["presence"],
            "handedness": r["handedness"],
            "world_landmarks": fl(r["world"]),
            "world_landmarks_rotated": fl(r["world_rotated"]),
        }
    )
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "tog-plugins/tests/data/mediapipe")
    ap.add_argument("--models", type=Path, default=ROOT / "models/mediapipe")
    ap.add_argument("--cache", type=Path, default=Path.home() / ".cache/tog/mediapipe")
    ap.add_argument("--overlay", type=Path, help="also write a PNG with the result drawn on the scene")
    args = ap.parse_args()

    wheel = convert.fetch_wheel(args.cache)
    tfl_bytes, _ = convert.read_wheel(wheel, ["palm_detection_lite", "hand_landmark_lite"])
    palm_t, lm_t = Tflite(tfl_bytes["palm_detection_lite"]), Tflite(tfl_bytes["hand_landmark_lite"])
    palm_o = Onnx(args.models / "palm_detection_lite.onnx")
    lm_o = Onnx(args.models / "hand_landmark_lite.onnx")

    scene = draw_hand_scene()
    r_o = pipeline(scene, palm_o, lm_o)
    r_t = pipeline(scene, palm_t, lm_t)
    if not r_o["detections"]:
        sys.exit("error: no palm detected in the synthetic scene")

    args.out.mkdir(parents=True, exist_ok=True)
    files = {"scene": "hand_scene.png", "palm": "palm_input.png", "landmark": "landmark_input.png"}
    Image.fromarray(scene).save(args.out / files["scene"], optimize=True)
    Image.fromarray(to_u8(r_o["palm_input_float"])).save(args.out / files["palm"], optimize=True)
    Image.fromarray(to_u8(r_o["crop_float"])).save(args.out / files["landmark"], optimize=True)

    # Model references on exactly the PNG pixels.
    palm_x = (load_png(args.out / files["palm"]).astype(np.float32) / 255.0)[None]
    lm_x = (load_png(args.out / files["landmark"]).astype(np.float32) / 255.0)[None]
    palm_ref = palm_reference(palm_t, palm_o, palm_x)
    lm_ref = landmark_reference(lm_t, lm_o, lm_x)

    pj = pipeline_json(r_o)
    pj["runtime"] = "onnxruntime (models/mediapipe/*_lite.onnx)"
    pj["max_abs_diff_vs_tflite_pipeline"] = {
        "palm_score": abs(r_o["detections"][0]["score"] - r_t["detections"][0]["score"]),
        "roi_cx_cy_side_px": max(abs(r_o["roi"][k] - r_t["roi"][k]) for k in ("cx", "cy", "side")),
        "roi_rotation_rad": abs(r_o["roi"]["rotation"] - r_t["roi"]["rotation"]),
        "landmarks_image_px": float(np.max(np.abs(r_o["landmarks_image"] - r_t["landmarks_image"]))),
        "presence": abs(r_o["presence"] - r_t["presence"]),
    }
    pj["palm_input_png_vs_float_warp_max_abs_u8"] = float(
        np.max(np.abs(load_png(args.out / files["palm"]).astype(np.float64) - r_o["palm_input_float"]))
    )

    ref = {
        "about": (
            "MediaPipe Hands lite models (mediapipe 0.10.21, Apache-2.0) on synthetic inputs; "
            "written by scripts/mediapipe/reference.py. Model inputs: the PNG's u8 RGB as float32 "
            "pixel/255, NHWC [1,H,W,3]. tflite = ai-edge-litert interpreter on the wheel's .tflite; "
            "onnx = onnxruntime on models/mediapipe/*.onnx. Palm top5: the 5 anchors with the "
            "highest tflite logit, in that order, for both runtimes; raw = the 18 regressors "
            "(box dx, dy, w, h, 7 keypoints x, y; px of 192), logit = raw score. max_abs_diff: "
            "over the whole output tensors."
        ),
        "versions": versions(),
        "palm_detection_lite": {"input": files["palm"], "input_shape": [1, 192, 192, 3], **palm_ref},
        "hand_landmark_lite": {"input": files["landmark"], "input_shape": [1, 224, 224, 3], **lm_ref},
        "pipeline": {
            "conventions": {
                "letterbox": "scene centred in a square of side max(W,H) with zero padding, scaled to 192",
                "warp": "output pixel (u,v) samples the source bilinearly at M @ (u+0.5, v+0.5, 1) - 0.5",
                "palm_decode": "centre = raw[0..2]/192 + anchor, size = raw[2..4]/192, kp_k = raw[4+2k..6+2k]/192 + anchor; score = sigmoid(clip(logit, -100, 100)); min score 0.5",
                "nms": "weighted, IoU > 0.3, on the 192-normalised boxes",
                "roi": "rotation = 90deg - atan2(-(kp2.y-kp0.y), kp2.x-kp0.x) (image px); centre += (0.5*h*sin r, -0.5*h*cos r); side = 2.6*max(w,h)",
                "crop": "crop px (u,v) -> image px via crop_to_image_affine; replicate border",
                "landmarks_image_px": "crop landmarks through crop_to_image_affine; z = z_raw/224/0.4*side",
                "world_landmarks_rotated": "world x,y rotated by the ROI rotation (MediaPipe WorldLandmarkProjection)",
            },
            **pj,
        },
    }
    (args.out / "reference.json").write_text(json.dumps(ref, indent=1) + "\n")

    print(f"palm (pipeline, onnx): score {r_o['detections'][0]['score']:.4f} at anchor "
          f"{r_o['detections'][0]['anchor']}, {len(r_o['detections'])} detection(s) after NMS")
    print(f"palm (palm_input.png, tflite top-1): score {palm_ref['tflite_top5'][0]['score']:.4f} "
          f"anchor {palm_ref['tflite_top5'][0]['anchor']}")
    roi = r_o["roi"]
    print(f"roi: centre ({roi['cx']:.1f}, {roi['cy']:.1f}) side {roi['side']:.1f} rotation {math.degrees(roi['rotation']):.1f} deg")
    print(f"landmarks (pipeline, onnx): presence {r_o['presence']:.4f} handedness {r_o['handedness']:.4f}")
    print(f"landmarks (landmark_input.png, tflite): presence {lm_ref['tflite']['presence']:.4f} "
          f"handedness {lm_ref['tflite']['handedness']:.4f}")
    print("max |onnx - tflite| palm:", palm_ref["max_abs_diff"], "landmark:", lm_ref["max_abs_diff"])
    for f in list(files.values()) + ["reference.json"]:
        print(f"wrote {args.out / f} ({(args.out / f).stat().st_size} B)")
    if args.overlay:
        overlay(scene, r_o, args.overlay)


def versions():
    import importlib.metadata as md

    return {p: md.version(p) for p in ("ai-edge-litert", "onnxruntime", "numpy", "pillow")} | {
        "mediapipe_wheel": convert.WHEEL
    }


HAND_EDGES = [(0, 1), (1, 2), (2, 3), (3, 4), (0, 5), (5, 6), (6, 7), (7, 8), (5, 9), (9, 10), (10, 11),
              (11, 12), (9, 13), (13, 14), (14, 15), (15, 16), (13, 17), (0, 17), (17, 18), (18, 19), (19, 20)]


def overlay(scene, r, path):
    from PIL import ImageDraw

    im = Image.fromarray(scene).convert("RGB")
    d = ImageDraw.Draw(im)
    roi = r["roi"]
    M = roi_matrix(roi)
    corners = [(0, 0), (224, 0), (224, 224), (0, 224), (0, 0)]
    d.line([tuple(M @ np.array([u, v, 1.0])) for u, v in corners], fill=(255, 255, 0), width=1)
    b = r["box_px"]
    d.rectangle([b[0] - b[2] / 2, b[1] - b[3] / 2, b[0] + b[2] / 2, b[1] + b[3] / 2], outline=(0, 255, 255))
    for x, y in r["kp_px"]:
        d.ellipse([x - 2, y - 2, x + 2, y + 2], fill=(0, 255, 255))
    lm = r["landmarks_image"]
    for a, c in HAND_EDGES:
        d.line([tuple(lm[a, :2]), tuple(lm[c, :2])], fill=(255, 0, 0), width=1)
    for i, (x, y, _) in enumerate(lm):
        d.ellipse([x - 2, y - 2, x + 2, y + 2], fill=(0, 255, 0) if i != 8 else (255, 0, 255))
    im.save(path)


if __name__ == "__main__":
    main()
