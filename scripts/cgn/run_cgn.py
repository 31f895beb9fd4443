#!/usr/bin/env python3
"""Contact-GraspNet (PyPI `cgn-pytorch==0.4.3`, MIT) as a peer baseline: depth image in,
graspnetAPI GraspGroup rows out, on CPU, from its own venv (scripts/setup-cgn.sh).

Usage
-----
  .venv-cgn/bin/python scripts/cgn/run_cgn.py --serve
      Loads the shipped checkpoint once, prints {"ready": true, "threads": n} on stdout,
      then reads one JSON object per line on stdin:
        {"depth": "/p/depth.png", "k": [[fx,0,cx],[0,fy,cy],[0,0,1]],
         "depth_scale": 1000.0, "out": "/p/grasps.npy", "seed": 0}
      optional keys:
        "cam_to_world": 4x4 T_world<-cam (OpenCV camera axes; GraspNet layout:
                        cam0_wrt_table @ camera_poses[ann]); only its rotation is used
        "frame": "auto" (default) | "camera" (feed camera-frame points, see Frames)
        "z_range": [0.2, 1.8]
        "width_margin": 0.0 (metres added to the predicted contact width, see below)
        "opening_width": null (metres; when set, every grasp opens to this width
                        instead of contact width + width_margin, e.g. 0.08 = the Panda
                        stroke, how the package's own inference() poses are used)
      and answers one JSON line per request on stdout (flushed):
        {"ok": true, "n": N, "ms": total_ms, "ms_net": network_ms, "points": cloud_size,
         "up": [table normal in camera coords], "plane_inliers": fraction (auto only)}
        or {"ok": false, "error": "..."}.  Nothing else is written to stdout (stray prints
        go to stderr). Threads: --threads N or TOG_CGN_THREADS (default 1), set before
        numpy/torch load (OMP/OpenBLAS/MKL and torch intra-op; inter-op 1).
      The same request and seed give bitwise-identical output (1 vs 2 threads: ~5e-5).
  .venv-cgn/bin/python scripts/cgn/run_cgn.py --depth D.png --camk camK.npy --out g.npy
      one image, same pipeline (for tests); --selftest checks the replacement ops.

What the package provides and how it is used
--------------------------------------------
cgn_pytorch.from_pretrained(device="cpu") builds CGN(config) from the shipped
checkpoints/config.yaml and loads checkpoints/current.pth (state_dict + optimizer).
cgn_pytorch.inference() (not called: it drops the widths and contact points, prints to
stdout, and caps widths at 4 cm, see below) does, and predict() below repeats, exactly:
  * if the cloud has more than 20000 points: random.sample(range(N - 1), 20000) (Python's
    `random`, seeded here with the request's seed; the range(N-1) quirk is kept);
  * fps(pcd, batch, ratio=2048/N) -> 2048 seed points (torch_geometric.nn.fps, random
    start from torch's RNG, seeded here);
  * cgn(pcd[:, 3:] (no features), pcd_poses=pcd, batch, idxs, gripper_depth=0.1034,
    gripper_width=...) -> points (2048 contact points), 4x4 grasps, confidence logits,
    widths;  confidence = sigmoid(logit).  All 2048 grasps are written, sorted by
    confidence (no threshold, no NMS).
Width is SIGNED: forward() clamps the raw width head to [-gripper_width, gripper_width/2],
builds the pose from that raw value (o = c - 0.1034 a + (w_raw/2) b, below) and returns
relu() of it. The training loss makes the sign meaningful: the ADD-S pose loss compares
the gripper's control points with the label AND its finger-swapped copy (rotation by 180
deg about the approach), so the network may predict the baseline b pointing away from the
other contact, and then only a negative w_raw puts the fingertip centre c + (w_raw/2) b
between the contacts; the width MSE acts on relu(w) and so gives a negative w_raw no
gradient at all. Checked: on the wheel's own labelled demo scenes the sign of w_raw
agrees with the sign of b . b_label in 72-80% of the confident grasps matched to a label
(chance: 50%), and |w_raw| is closer to the labelled contact distance than relu(w); on
our scenes b points into the object at c (b . n_out < 0) for every grasp with w_raw > 0
and out of it for w_raw < 0, and -b then points in. So relu(w) = 0 for ~35-60% of the
grasps is a decoding artefact, not a prediction of zero width. We therefore take the
raw width (load_model replaces the model's width_relu by the identity): the pose is the
package's own, the contact width is |w_raw|, capped symmetrically at gripper_width/2
(forward()'s lower clamp at -gripper_width lets saturated outputs reach 16 cm; a capped
grasp is re-centred at c + (w/2) b with the capped signed w). train.py called forward()
with the default gripper_width=0.16 (cap 0.08 m = the Panda stroke); inference() passes
0.08 (cap 0.04 m). We use the training-time 0.16 (--gripper-width to change).

Frames (read before comparing with other detectors)
---------------------------------------------------
This PyTorch port was trained on clouds in the WORLD frame (z up, table horizontal),
mean-centred: dataset.py maps the rendered camera cloud through camera_pose and subtracts
the mean, and the README says "put the pointcloud in the world frame and center it by
subtracting the mean". The shipped demo clouds (scenes/*.npz) confirm it: a horizontal
table, mean 0. The network is not rotation invariant (absolute positions feed its heads),
so a raw camera-frame cloud (z pointing down into the table) is off its training
distribution. So: camera points -> p_w = R_wc p_c, minus their mean -> network -> grasps
mapped back with the inverse. R_wc comes from "cam_to_world" when given; otherwise
("auto") from the dominant plane of the cloud (RANSAC, 5 mm, normal oriented towards the
camera) as z, with the camera x axis projected onto the plane as x (yaw is arbitrary in
training: random camera azimuths). "frame": "camera" skips the rotation (centring kept).

Back-projection
---------------
depth png (uint16, camera z in 1/depth_scale m) -> z = d/depth_scale; x = (u-cx) z/fx,
y = (v-cy) z/fy with integer pixel indices u (column), v (row), no +0.5 (graspnetAPI's
convention); keep 0 < z, and z_range[0] < z < z_range[1] (Contact-GraspNet's
extract_point_clouds default z_range [0.2, 1.8]).

Grasp convention conversion (CGN -> graspnetAPI), all in the camera frame, metres
-----------------------------------------------------------------------------------
CGN pose G (4x4), built in CGN.build_6d_grasps for contact point c, width w_raw:
  x_g = b (baseline / closing direction), z_g = a (approach), y_g = z_g x x_g,
  origin o = c - 0.1034 a + (w_raw/2) b   (0.1034 m = Panda base -> fingertip centre).
  So CGN's fingertip / contact-line centre is f = o + 0.1034 a = c + (w_raw/2) b: the
  jaws (at c and c + w_raw b) are symmetric about f along b.
graspnetAPI row [score, width, height, depth, R(9, row-major), t(3), object_id]:
  R columns = [approach (+x), closing direction (y, width axis), height (z)];
  fingertips at t + depth R[:,0]; jaws symmetric about that line along R[:,1].
Mapping:
  R = [a, b, a x b]   (right-handed: a x b = z x x = y_g, so R = G_rot @ P with
                       P = [[0,1,0],[0,0,1],[1,0,0]], det P = +1)
  depth = 0.02, height = 0.02 (graspnetAPI's usual values), object_id = -1
  t = f - depth a = o + (0.1034 - 0.02) a, so t + depth*approach lands on CGN's fingertip
      centre f exactly
  width = clip(|w| + width_margin, 0, 0.1) with w = CGN's signed raw width (see Width
      above): |w| is the distance between the two predicted contacts, and a
      parallel-jaw gripper opens wider than that before closing; "width_margin" (request
      key, default 0) is that extra opening, metres. tog-sim sends 0.02 (1 cm a side, the
      clearance of our own labels; graspnet-baseline scales GSNet's widths by 1.2 for
      the same reason). With 0, fingers placed exactly on the contacts collide with the
      evaluation's surface points. With "opening_width" set, width = clip(that, 0, 0.1)
      for every grasp (the pose, i.e. the fingertip centre, is unchanged).
  score = sigmoid(confidence logit) in [0, 1].
R is re-orthonormalised by SVD (it already is up to float32 rounding) and checked.

Replacement ops (monkey patch)
------------------------------
torch_geometric's fps / radius / knn call the compiled `torch_cluster` package, which
has no wheel on PyPI (sdist only: a long C++ build that needs torch headers). We install
no torch_cluster and set `torch_geometric.nn.pool.torch_cluster` (the object those three
wrappers call) to the pure-torch PureTorchCluster below, which follows torch_cluster's
CUDA kernels (the model was trained on a GPU):
  fps:    n = ceil(float32(deg) * float32(ratio)) per example; random start
          floor(rand * deg) (torch RNG) or 0; then repeatedly the point farthest
          (squared L2, float32) from the chosen set, first index on ties.
  radius: per query y, the FIRST max_num_neighbors source points x in index order with
          squared distance < r*r (strict); returns [y_idx, x_idx] ordered by y then x.
          (torch_cluster's CPU build takes an unordered KD-tree subset instead.)
  knn:    per query y, the k nearest x by squared distance, ties to the lower index,
          fewer than k if the example has fewer points; [y_idx, x_idx] ordered by y then
          distance.
Everything else (PointNetConv with its add_self_loops behaviour, knn_interpolate's
weights, global_max_pool, the model itself) is the packages' own code.
"""
import argparse
import contextlib
import json
import math
import os
import random
import sys
import time
import traceback


def _early_threads():
    """--threads / TOG_CGN_THREADS, read before numpy loads its BLAS."""
    n = os.environ.get("TOG_CGN_THREADS", "1")
    for i, a in enumerate(sys.argv):
        if a == "--threads" and i + 1 < len(sys.argv):
            n = sys.argv[i + 1]
        elif a.startswith("--threads="):
            n = a.split("=", 1)[1]
    return int(n)


for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = str(_early_threads())

import numpy as np  # noqa: E402

GRIPPER_DEPTH_CGN = 0.1034  # Panda: gripper base -> fingertip centre, along approach
GN_DEPTH = 0.02
GN_HEIGHT = 0.02
MAX_WIDTH = 0.1
NUM_INPUT_POINTS = 20000
NUM_SEED_POINTS = 2048
DEFAULT_Z_RANGE = (0.2, 1.8)
_P = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])  # G_rot @ P = [a, b, a x b]

torch = None  # imported in main() after the thread count is known


# ---------------------------------------------------------------------------------------
# Pure-torch replacements for torch_cluster.fps / radius / knn
# ---------------------------------------------------------------------------------------
def _paired_batches(x, y, batch_x, batch_y):
    """Flattened x, y and their batch pointers (radius / knn take two batched sets)."""
    x = x.view(x.size(0), -1)
    y = y.view(y.size(0), -1)
    px = _ptr_from_batch(batch_x, x.size(0))
    py = _ptr_from_batch(batch_y, y.size(0))
    if len(px) != len(py):
        raise ValueError("batch_x and batch_y hold different numbers of examples")
    return x, y, px, py


def _ptr_from_batch(batch, n):
    if batch is None:
        return [0, n]
    batch = batch.to(torch.long)
    if n == 0:
        return [0, 0]
    counts = torch.bincount(batch, minlength=int(batch.max()) + 1)
    ptr = [0]
    for c in counts.tolist():
        ptr.append(ptr[-1] + c)
    if not bool((batch[1:] >= batch[:-1]).all()):
        raise ValueError("batch vector must be sorted (as torch_cluster assumes)")
    return ptr


def _sqdist(y, x):
    """(Q,N) float squared distances, accumulated per coordinate as ((d0^2 + d1^2) + d2^2),
    the order of torch_cluster's kernels."""
    d = y[:, 0:1] - x[None, :, 0]
    d.mul_(d)
    t = torch.empty_like(d)
    for c in range(1, x.size(1)):
        torch.sub(y[:, c:c + 1], x[None, :, c], out=t)
        t.mul_(t)
        d.add_(t)
    return d


class _SqdistCache:
    """CGN's three multi-scale-grouping modules of a level call radius() with the same
    points and centres and different radii: the distance matrix is computed once."""
    key = None
    d2 = None

    @classmethod
    def get(cls, y, x):
        key = (x.data_ptr(), x._version, tuple(x.shape), tuple(y.shape),
               hash(y.detach().cpu().numpy().tobytes()))
        if key != cls.key:
            cls.key, cls.d2 = None, None  # free the old one first
            cls.d2 = _sqdist(y, x)
            cls.key = key
        return cls.d2


class PureTorchCluster:
    """The subset of torch_cluster's Python API that torch_geometric.nn.pool calls."""

    @staticmethod
    def fps(src, batch=None, ratio=0.5, random_start=True, batch_size=None):
        src = src.view(src.size(0), -1)
        ptr = _ptr_from_batch(batch, src.size(0))
        ratio32 = torch.tensor(float(ratio), dtype=torch.float32)
        out = []
        for b in range(len(ptr) - 1):
            s, e = ptr[b], ptr[b + 1]
            deg = e - s
            if deg == 0:
                continue
            n = int(torch.ceil(torch.tensor(float(deg), dtype=torch.float32) * ratio32).item())
            n = min(max(n, 0), deg)
            if n == 0:
                continue
            y = src[s:e]
            cols = [y[:, c].contiguous() for c in range(y.size(1))]
            vals = y.tolist()
            if random_start:
                start = int((torch.rand(1) * float(deg)).to(torch.long).item())
                start = min(start, deg - 1)
            else:
                start = 0
            idx = [start]
            dist = torch.empty(deg, dtype=y.dtype)
            buf = torch.empty(deg, dtype=y.dtype)

            def sq_to(j, out):
                torch.sub(cols[0], vals[j][0], out=out)
                out.mul_(out)
                for c in range(1, len(cols)):
                    torch.sub(cols[c], vals[j][c], out=buf2)
                    buf2.mul_(buf2)
                    out.add_(buf2)

            buf2 = torch.empty(deg, dtype=y.dtype)
            sq_to(start, dist)
            for _ in range(1, n):
                j = int(torch.argmax(dist))  # first index of the maximum
                idx.append(j)
                sq_to(j, buf)
                torch.minimum(dist, buf, out=dist)
            out.append(torch.tensor(idx, dtype=torch.long) + s)
        if not out:
            return torch.empty(0, dtype=torch.long)
        return torch.cat(out)

    @staticmethod
    def radius(x, y, r, batch_x=None, batch_y=None, max_num_neighbors=32, num_workers=1,
               batch_size=None):
        x, y, px, py = _paired_batches(x, y, batch_x, batch_y)
        r2 = torch.tensor(r * r, dtype=x.dtype)
        rows, cols = [], []
        single = len(px) == 2 and x.size(0) * y.size(0) <= (1 << 26)
        chunk = max(1, (1 << 24) // max(1, x.size(0)))
        for b in range(len(px) - 1):
            xs, xe, ys, ye = px[b], px[b + 1], py[b], py[b + 1]
            if xe == xs or ye == ys:
                continue
            xb = x[xs:xe]
            step = ye - ys if single else chunk
            for q0 in range(ys, ye, step):
                q1 = min(ye, q0 + step)
                d2 = _SqdistCache.get(y, x) if single else _sqdist(y[q0:q1], xb)
                m = d2 < r2
                qi, xi = torch.nonzero(m, as_tuple=True)  # row-major: by query, then x
                counts = torch.bincount(qi, minlength=q1 - q0)
                starts = torch.cumsum(counts, 0) - counts
                rank = torch.arange(qi.numel()) - starts[qi]
                keep = rank < max_num_neighbors  # the first ones in index order
                rows.append(qi[keep] + q0)
                cols.append(xi[keep] + xs)
        if not rows:
            e = torch.empty(0, dtype=torch.long)
            return torch.stack([e, e], 0)
        return torch.stack([torch.cat(rows), torch.cat(cols)], 0)

    @staticmethod
    def knn(x, y, k, batch_x=None, batch_y=None, cosine=False, num_workers=1,
            batch_size=None):
        if cosine:
            raise NotImplementedError("cosine knn is not used by cgn_pytorch")
        x, y, px, py = _paired_batches(x, y, batch_x, batch_y)
        rows, cols = [], []
        for b in range(len(px) - 1):
            xs, xe, ys, ye = px[b], px[b + 1], py[b], py[b + 1]
            nx = xe - xs
            if nx == 0 or ye == ys:
                continue
            kk = min(k, nx)
            xb = x[xs:xe]
            chunk = max(1, (1 << 24) // nx)
            for q0 in range(ys, ye, chunk):
                q1 = min(ye, q0 + chunk)
                d2 = _sqdist(y[q0:q1], xb)
                # exact k smallest with ties to the lower index: everything strictly below
                # the k-th value, then the lowest-index points equal to it
                kth = torch.topk(d2, kk, dim=1, largest=False, sorted=True).values[:, -1:]
                lt = d2 < kth
                eq = d2 == kth
                need = kk - lt.sum(1, keepdim=True)
                sel = lt | eq
                tied = torch.nonzero(eq.sum(1, keepdim=True) > need, as_tuple=True)[0]
                if tied.numel():  # more points at the k-th distance than places left
                    eq_t = eq[tied]
                    sel[tied] = lt[tied] | (eq_t & (torch.cumsum(eq_t, 1) <= need[tied]))
                qi, xi = torch.nonzero(sel, as_tuple=True)
                xi = xi.view(-1, kk)  # each row has exactly kk entries, in index order
                dv = torch.gather(d2, 1, xi)
                order = torch.sort(dv, dim=1, stable=True).indices  # by distance, then index
                xi = torch.gather(xi, 1, order)
                rows.append(torch.arange(q0, q1).repeat_interleave(kk))
                cols.append(xi.reshape(-1) + xs)
        if not rows:
            e = torch.empty(0, dtype=torch.long)
            return torch.stack([e, e], 0)
        return torch.stack([torch.cat(rows), torch.cat(cols)], 0)


def install_patches():
    """Route torch_geometric's fps/radius/knn to PureTorchCluster (see module docstring)."""
    import torch_geometric.nn.pool as pool
    import torch_geometric.typing as tgt

    if tgt.WITH_TORCH_CLUSTER:
        print("run_cgn: torch_cluster is installed; replacing it anyway for reproducibility",
              file=sys.stderr)
    tgt.WITH_TORCH_CLUSTER_BATCH_SIZE = False  # the wrappers then call the 4/7/7-arg forms
    pool.torch_cluster = PureTorchCluster


# ---------------------------------------------------------------------------------------
# Model
# ---------------------------------------------------------------------------------------
def load_model():
    install_patches()
    with contextlib.redirect_stdout(sys.stderr):  # from_pretrained prints
        import cgn_pytorch

        model, _optim, config = cgn_pytorch.from_pretrained(device="cpu")
    model.eval()
    # forward() returns relu(raw width); the raw width is signed (module docstring, Width)
    model.width_relu = torch.nn.Identity()
    return model, config


def backproject(depth_path, K, depth_scale, z_range):
    from PIL import Image

    with Image.open(depth_path) as im:
        d = np.asarray(im).astype(np.float64)
    if d.ndim != 2:
        raise ValueError(f"{depth_path}: expected a single-channel depth image, got {d.shape}")
    K = np.asarray(K, dtype=np.float64)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    z = d / float(depth_scale)
    v, u = np.nonzero((z > 0) & (z > z_range[0]) & (z < z_range[1]))
    z = z[v, u]
    x = (u - cx) * z / fx
    y = (v - cy) * z / fy
    return np.stack([x, y, z], axis=1)


def estimate_up(pts, seed, iters=200, thresh=0.005, sample=20000):
    """Normal of the dominant plane (RANSAC + SVD refit), pointing towards the camera."""
    rng = np.random.default_rng(seed)
    p = pts if len(pts) <= sample else pts[rng.choice(len(pts), sample, replace=False)]
    best_n, best_d, best_count = None, None, -1
    for _ in range(iters):
        a, b, c = p[rng.choice(len(p), 3, replace=False)]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n)
        if norm < 1e-12:
            continue
        n /= norm
        dd = -n @ a
        count = int((np.abs(p @ n + dd) < thresh).sum())
        if count > best_count:
            best_n, best_d, best_count = n, dd, count
    inl = p[np.abs(p @ best_n + best_d) < thresh]
    centroid = inl.mean(0)
    n = np.linalg.svd(inl - centroid, full_matrices=False)[2][2]
    if n @ (-centroid) < 0:  # the camera (origin) lies above the table
        n = -n
    return n / np.linalg.norm(n), best_count / len(p)


def world_rotation(up):
    """R_wc whose rows are world x, y, z in camera coordinates, z = up."""
    ez = up / np.linalg.norm(up)
    ex = np.array([1.0, 0.0, 0.0]) - ez[0] * ez
    if np.linalg.norm(ex) < 1e-6:
        ex = np.array([0.0, 1.0, 0.0]) - ez[1] * ez
    ex /= np.linalg.norm(ex)
    ey = np.cross(ez, ex)
    return np.stack([ex, ey, ez], 0)


def predict(model, pts_net, seed, gripper_width):
    """The package's inference() preprocessing + forward, on an (N,3) cloud already in the
    network's frame. Returns contact points (M,3), 4x4 poses (M,4,4), scores (M,), widths
    (M,) as float64, M = 2048, in that frame. The widths are what the model's width_relu
    returns: signed raw widths once load_model has replaced it by the identity."""
    random.seed(seed)
    torch.manual_seed(seed)
    pcd = torch.tensor(pts_net, dtype=torch.float32)
    if pcd.shape[0] > NUM_INPUT_POINTS:
        keep = np.array(random.sample(range(pcd.shape[0] - 1), NUM_INPUT_POINTS))
        pcd = pcd[keep]
    elif pcd.shape[0] < NUM_SEED_POINTS:
        # the package would fail (fps ratio > 1); pad with duplicates like the original
        # Contact-GraspNet's regularize_pc_point_count
        extra = np.array([random.randrange(pcd.shape[0])
                          for _ in range(NUM_SEED_POINTS - pcd.shape[0])])
        pcd = torch.cat([pcd, pcd[extra]], 0)
    import torch_geometric.nn as tgnn

    batch = torch.zeros(pcd.shape[0], dtype=torch.int64)
    with torch.no_grad():
        fps_idxs = tgnn.fps(pcd, batch, NUM_SEED_POINTS / pcd.shape[0])
        points, grasps, conf, widths, _, _ = model(
            pcd[:, 3:], pcd_poses=pcd[:, :3], batch=batch, idxs=fps_idxs,
            gripper_depth=GRIPPER_DEPTH_CGN, gripper_width=gripper_width)
        conf = torch.sigmoid(conf).reshape(-1)
    f64 = lambda t: t.detach().cpu().numpy().astype(np.float64)  # noqa: E731
    return (f64(points.reshape(-1, 3)), f64(grasps.reshape(-1, 4, 4)), f64(conf),
            f64(widths.reshape(-1)))


def to_graspnet_rows(G_cam, scores, widths, width_margin=0.0, opening_width=None):
    """CGN 4x4 poses (camera frame) -> (N,17) graspnetAPI rows (see module docstring);
    widths: contact widths (a negative, signed raw width counts as its magnitude)."""
    n = G_cam.shape[0]
    R = G_cam[:, :3, :3] @ _P  # columns [a, b, a x b]
    U, _, Vt = np.linalg.svd(R)
    D = np.ones((n, 3))
    D[:, 2] = np.sign(np.linalg.det(U @ Vt))
    R = U @ (D[:, :, None] * Vt)
    fingertip = G_cam[:, :3, 3] + GRIPPER_DEPTH_CGN * G_cam[:, :3, 2]
    t = fingertip - GN_DEPTH * R[:, :, 0]
    rows = np.zeros((n, 17), dtype=np.float64)
    rows[:, 0] = scores
    if opening_width is None:
        rows[:, 1] = np.clip(np.abs(widths) + width_margin, 0.0, MAX_WIDTH)
    else:
        rows[:, 1] = np.clip(float(opening_width), 0.0, MAX_WIDTH)
    rows[:, 2] = GN_HEIGHT
    rows[:, 3] = GN_DEPTH
    rows[:, 4:13] = R.reshape(n, 9)
    rows[:, 13:16] = t
    rows[:, 16] = -1
    order = np.argsort(-rows[:, 0], kind="stable")
    return rows[order], fingertip[order]


def run_request(model, req, gripper_width):
    t0 = time.perf_counter()
    K = np.asarray(req["k"], dtype=np.float64).reshape(3, 3)
    z_range = tuple(req.get("z_range", DEFAULT_Z_RANGE))
    pts = backproject(req["depth"], K, float(req.get("depth_scale", 1000.0)), z_range)
    if len(pts) < 3:
        raise ValueError(f"{req['depth']}: only {len(pts)} valid depth points")
    seed = int(req.get("seed", 0))
    frame = req.get("frame", "auto")
    info = {}
    if frame == "camera":
        R_wc = np.eye(3)
    elif req.get("cam_to_world") is not None:
        R_wc = np.asarray(req["cam_to_world"], dtype=np.float64).reshape(4, 4)[:3, :3]
        info["up"] = R_wc[2].tolist()
    elif frame == "auto":
        up, frac = estimate_up(pts, seed)
        R_wc = world_rotation(up)
        info["up"] = up.tolist()
        info["plane_inliers"] = round(frac, 4)
    else:
        raise ValueError(f"unknown frame {frame!r}")
    pw = pts @ R_wc.T
    mean = pw.mean(0)
    t1 = time.perf_counter()
    _c, G, scores, widths = predict(model, pw - mean, seed, gripper_width)
    # symmetric cap of the signed width; re-centre the (few) capped grasps
    capped = np.clip(widths, -gripper_width / 2, gripper_width / 2)
    G[:, :3, 3] += ((capped - widths) / 2)[:, None] * G[:, :3, 0]
    widths = capped
    t2 = time.perf_counter()
    # back to the camera frame: p_c = R_wc^T (p_n + mean)
    G_cam = np.empty_like(G)
    G_cam[:] = np.eye(4)
    G_cam[:, :3, :3] = R_wc.T @ G[:, :3, :3]
    G_cam[:, :3, 3] = (G[:, :3, 3] + mean) @ R_wc
    opening = req.get("opening_width")
    rows, _ = to_graspnet_rows(G_cam, scores, widths, float(req.get("width_margin", 0.0)),
                               None if opening is None else float(opening))
    out = req["out"]
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    np.save(out, rows)
    t3 = time.perf_counter()
    info.update({"ok": True, "n": int(rows.shape[0]), "ms": round(1000 * (t3 - t0), 1),
                 "ms_net": round(1000 * (t2 - t1), 1), "points": int(len(pts))})
    return info, rows, pts


def check_rows(rows, cloud=None):
    R = rows[:, 4:13].reshape(-1, 3, 3)
    orth = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max()
    det = np.linalg.det(R)
    out = {"max_|RtR-I|": float(orth), "det_min": float(det.min()), "det_max": float(det.max()),
           "width_min": float(rows[:, 1].min()), "width_max": float(rows[:, 1].max()),
           "score_max": float(rows[:, 0].max()), "score_median": float(np.median(rows[:, 0])),
           "n_score_gt_0.5": int((rows[:, 0] > 0.5).sum())}
    if cloud is not None:
        from scipy.spatial import cKDTree

        tips = rows[:, 13:16] + rows[:, 3:4] * R[:, :, 0]
        d, _ = cKDTree(cloud).query(tips)
        out["median_tip_to_cloud_m"] = float(np.median(d))
        out["p90_tip_to_cloud_m"] = float(np.percentile(d, 90))
        top = rows[:, 0] > 0.5
        if top.any():
            out["median_tip_to_cloud_m_score_gt_0.5"] = float(np.median(d[top]))
        # approach direction vs camera view (+z): fraction approaching away from camera
        out["frac_approach_away_from_camera"] = float((R[:, 2, 0] > 0).mean())
    return out


def selftest():
    """Checks PureTorchCluster against brute-force Python loops of the CUDA semantics."""
    g = torch.Generator().manual_seed(0)
    x = torch.rand(300, 3, generator=g)
    x[7] = x[3]  # a duplicate, for ties
    bx = torch.cat([torch.zeros(180, dtype=torch.long), torch.ones(120, dtype=torch.long)])
    by = torch.cat([torch.zeros(25, dtype=torch.long), torch.ones(15, dtype=torch.long)])
    y = torch.cat([x[:180][:25], x[180:][:15]]) + 0.01
    ok = True
    # radius
    e = PureTorchCluster.radius(x, y, 0.3, bx, by, max_num_neighbors=5)
    ref = []
    for i in range(len(y)):
        cnt = 0
        for j in range(len(x)):
            if bx[j] != by[i]:
                continue
            if float(((x[j] - y[i]) ** 2).sum()) < 0.3 * 0.3 and cnt < 5:
                ref.append((i, j))
                cnt += 1
    ok &= ref == list(zip(e[0].tolist(), e[1].tolist()))
    # knn
    e = PureTorchCluster.knn(x, y, 3, bx, by)
    ref = []
    for i in range(len(y)):
        cand = [(float(((x[j] - y[i]) ** 2).sum()), j) for j in range(len(x)) if bx[j] == by[i]]
        ref += [(i, j) for _, j in sorted(cand)[:3]]
    ok &= ref == list(zip(e[0].tolist(), e[1].tolist()))
    e = PureTorchCluster.knn(x[:2], y[:4], 3)  # k > available points
    ok &= e.shape[1] == 8
    # fps (no random start), per example
    idx = PureTorchCluster.fps(x, bx, 0.1, random_start=False)
    ref = []
    for s, n in ((0, 180), (180, 120)):
        pts = x[s:s + n]
        m = math.ceil(np.float32(n) * np.float32(0.1))
        chosen = [0]
        dist = ((pts - pts[0]) ** 2).sum(1)
        for _ in range(1, m):
            j = int(torch.argmax(dist))
            chosen.append(j)
            dist = torch.minimum(dist, ((pts - pts[j]) ** 2).sum(1))
        ref += [s + c for c in chosen]
    ok &= ref == idx.tolist()
    n20k = int(torch.ceil(torch.tensor(20000.0) * torch.tensor(2048 / 20000)).item())
    ok &= n20k == 2048
    print(json.dumps({"selftest_ok": bool(ok)}))
    return 0 if ok else 1


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--serve", action="store_true")
    ap.add_argument("--selftest", action="store_true")
    ap.add_argument("--threads", type=int, default=int(os.environ.get("TOG_CGN_THREADS", "1")))
    ap.add_argument("--gripper-width", type=float, default=0.16,
                    help="forward()'s gripper_width; widths are capped at half of it")
    ap.add_argument("--depth")
    ap.add_argument("--camk")
    ap.add_argument("--cam-to-world", help=".npy 4x4 T_world<-cam (optional)")
    ap.add_argument("--frame", default="auto", choices=["auto", "camera"])
    ap.add_argument("--out")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--depth-scale", type=float, default=1000.0)
    ap.add_argument("--width-margin", type=float, default=0.0,
                    help='request key "width_margin" (tog-sim sends 0.02)')
    ap.add_argument("--opening-width", type=float, default=None,
                    help='request key "opening_width"')
    args = ap.parse_args()

    global torch
    import torch as _torch

    torch = _torch
    torch.set_num_threads(args.threads)
    torch.set_num_interop_threads(1)
    if args.selftest:
        return selftest()
    model, _ = load_model()
    if args.serve:
        proto, sys.stdout = sys.stdout, sys.stderr  # stray prints must not reach the protocol
        # greeting once the network is loaded (tog-sim's eval/cgn.rs waits for it)
        proto.write(json.dumps({"ready": True, "threads": args.threads}) + "\n")
        proto.flush()
        for line in sys.stdin:
            line = line.strip()
            if not line:
                continue
            try:
                req = json.loads(line)
                info, _, _ = run_request(model, req, args.gripper_width)
            except Exception as e:  # noqa: BLE001
                traceback.print_exc(file=sys.stderr)
                info = {"ok": False, "error": f"{type(e).__name__}: {e}"}
            proto.write(json.dumps(info) + "\n")
            proto.flush()
        return 0
    if not (args.depth and args.camk and args.out):
        ap.error("--depth, --camk and --out are needed without --serve/--selftest")
    req = {"depth": args.depth, "k": np.load(args.camk).tolist(), "out": args.out,
           "seed": args.seed, "depth_scale": args.depth_scale, "frame": args.frame,
           "width_margin": args.width_margin, "opening_width": args.opening_width}
    if args.cam_to_world:
        req["cam_to_world"] = np.load(args.cam_to_world).tolist()
    info, rows, cloud = run_request(model, req, args.gripper_width)
    info["check"] = check_rows(rows, cloud)
    print(json.dumps(info))
    return 0


if __name__ == "__main__":
    sys.exit(main())
