#!/usr/bin/env python3
"""Writes a tiny GraspNet-1Billion dataset with numpy, scipy.io and Pillow only.

It is an independent writer of the on-disk layout (see
shared/reference/graspnet-layout.md), so that the Rust reader is tested on files it did
not write, and graspnetAPI itself can confirm the layout (check.py --dump none).

What it writes under --out:

    scenes/scene_0100/object_id_list.txt          object ids, 0-based, one per line (3 then 0)
    scenes/scene_0100/realsense/rgb/%04d.png      8-bit RGB
    scenes/scene_0100/realsense/depth/%04d.png    16-bit grey, camera z in mm, with zeros
    scenes/scene_0100/realsense/label/%04d.png    8-bit grey, obj_id + 1, 0 = background
    scenes/scene_0100/realsense/meta/%04d.mat     poses, intrinsic_matrix, factor_depth, cls_indexes
    scenes/scene_0100/realsense/annotations/%04d.xml
    scenes/scene_0100/realsense/{camK,camera_poses,cam0_wrt_table}.npy
    scenes/scene_0101..0129/object_id_list.txt    empty stubs, so split='test_seen' opens
    grasp_label/000_labels.npz (np.savez), 003_labels.npz (np.savez_compressed)
    collision_label/scene_0100/collision_labels.npz
    expected.json                                 what an independent reader must find

Deliberate variations a reader must cope with (turn them off with --plain):
  - object_id_list is not sorted (3, 0): everything follows that order, not id order;
  - one grasp-label file is stored, one deflated;
  - meta 0000.mat is uncompressed with int32 cls_indexes, 0001.mat is zlib-compressed
    (savemat do_compression=True) with float64 cls_indexes;
  - in view 1 the xml quaternion of the second object has w < 0 (q and -q are the same
    rotation);
  - xml numbers carry 10 decimals and the quaternion is normalised only to that precision.

No models/ folder: graspnetAPI's loadGrasp does not read it (loadSceneModel and the eval do).
"""
import argparse
import json
import os
import sys

import numpy as np
import scipy.io
from PIL import Image

SCENE = 100
STUB_SCENES = range(101, 130)
CAMERA = "realsense"
WIDTH, HEIGHT = 1280, 720
# GraspNet-1Billion's RealSense D435 intrinsics at 1280x720.
CAM_K = np.array([[927.17, 0.0, 651.32], [0.0, 927.37, 349.62], [0.0, 0.0, 1.0]])
NUM_VIEWS, NUM_ANGLES, NUM_DEPTHS = 300, 12, 4
GRASP_HEIGHT = 0.02
FRIC_THRESHOLDS = (0.1, 0.4, 0.8)
SAMPLES_PER_OBJECT = 6

# Two models: a box and a cylinder (object frame at the centre; z up when placed).
MODELS = {
    0: {"shape": "box", "size": [0.06, 0.04, 0.05], "num_points": 5, "npz": "savez"},
    3: {"shape": "cylinder", "radius": 0.025, "height": 0.07, "num_points": 7,
        "npz": "savez_compressed"},
}
# object_id_list order (deliberately not sorted), with T_table<-obj placements.
SCENE_OBJECTS = [
    {"id": 3, "xy": (-0.06, 0.05), "yaw_deg": 20.0},
    {"id": 0, "xy": (0.05, -0.03), "yaw_deg": 35.0},
]
# Camera eyes in the table frame (m); both look at a point near the objects.
CAMERA_EYES = [(0.0, -0.38, 0.46), (0.30, -0.22, 0.40)]
CAMERA_TARGET = (0.0, 0.0, 0.02)


def rot_z(deg):
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def homogeneous(r, t):
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = t
    return m


def look_at(eye, target):
    """T_table<-cam for an OpenCV camera (x right, y down, z forward) at eye."""
    eye = np.asarray(eye, float)
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return homogeneous(np.stack([x, y, z], axis=1), eye)


def mat_to_quat_wxyz(r):
    """Unit quaternion (w, x, y, z) of a rotation matrix, w >= 0 (Shepperd's method)."""
    tr = np.trace(r)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def quat_wxyz_to_mat(q):
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def model_half_height(model):
    return model["size"][2] / 2 if model["shape"] == "box" else model["height"] / 2


def sample_surface_points(model, n, rng):
    """n points on the model's surface, object frame, float32."""
    pts = []
    if model["shape"] == "box":
        half = np.array(model["size"]) / 2
        for _ in range(n):
            axis = rng.integers(3)
            p = rng.uniform(-half, half)
            p[axis] = half[axis] * rng.choice([-1.0, 1.0])
            pts.append(p)
    else:
        r, h = model["radius"], model["height"]
        for _ in range(n):
            a = rng.uniform(0, 2 * np.pi)
            pts.append([r * np.cos(a), r * np.sin(a), rng.uniform(-h / 2, h / 2)])
    return np.asarray(pts, dtype=np.float32)


def make_grasp_labels(model, rng):
    n = model["num_points"]
    points = sample_surface_points(model, n, rng)
    offsets = np.zeros((n, NUM_VIEWS, NUM_ANGLES, NUM_DEPTHS, 3), dtype=np.float32)
    offsets[..., 0] = (np.arange(NUM_ANGLES) * np.pi / 12)[None, None, :, None]
    offsets[..., 1] = (0.01 * (np.arange(NUM_DEPTHS) + 1))[None, None, None, :]
    offsets[..., 2] = rng.uniform(0.01, 0.1, size=(n, NUM_VIEWS, NUM_ANGLES, NUM_DEPTHS))
    # Friction coefficients: -1 (invalid), 0 (also invalid for loadGrasp), 0.1 .. 1.2.
    values = np.array([-1.0, 0.0] + [k / 10 for k in range(1, 13)], dtype=np.float32)
    probs = np.array([0.25, 0.05] + [0.70 / 12] * 12)
    scores = rng.choice(values, size=(n, NUM_VIEWS, NUM_ANGLES, NUM_DEPTHS), p=probs)
    return points, offsets, scores.astype(np.float32)


def generate_views(n):
    """graspnetAPI.utils.generate_views(n), bit for bit: it runs in float32 (numpy 1.23).

    The angle 2*i*pi*phi reaches ~1160 rad, so its float32 rounding moves the views by up to
    7e-5 from a float64 lattice; a reader must round each product to f32 like this to match
    loadGrasp's rotations to 1e-6. Explicit float32 scalars keep numpy 2 on the same path.
    """
    phi = np.float32((np.sqrt(5) - 1) / 2)
    i = np.arange(n, dtype=np.float32)
    z = (np.float32(2) * i + np.float32(1)) / np.float32(n) - np.float32(1)
    r = np.sqrt(np.float32(1) - z * z)
    a = np.float32(2) * i * np.float32(np.pi) * phi
    return np.stack([r * np.cos(a), r * np.sin(a), z], axis=1).astype(np.float64)


def gripper_rotations(towards, angles):
    """Rotation with x = towards (approach), in-plane angle about x (graspnet convention)."""
    ax = towards / np.linalg.norm(towards, axis=-1, keepdims=True)
    ay = np.stack([-towards[:, 1], towards[:, 0], np.zeros(len(towards))], axis=-1)
    ay[np.linalg.norm(ay, axis=-1) == 0] = [0.0, 1.0, 0.0]
    ay /= np.linalg.norm(ay, axis=-1, keepdims=True)
    az = np.cross(ax, ay)
    r2 = np.stack([ax, ay, az], axis=-1)
    c, s = np.cos(angles), np.sin(angles)
    o, z = np.ones_like(c), np.zeros_like(c)
    r1 = np.stack([o, z, z, z, c, -s, z, s, c], axis=-1).reshape(-1, 3, 3)
    return r2 @ r1


def kept_mask(scores, collision, thresh):
    # graspnetAPI compares the float32 array with a Python float, which numpy does in float32.
    t = np.float32(thresh)
    return (scores <= t) & (scores > 0) & ~collision


def grasp_rows(points, offsets, scores, collision, pose, obj_id, thresh):
    """(n,17) graspnet GraspGroup rows loadGrasp keeps for one object, float64, C order."""
    mask = kept_mask(scores, collision, thresh)
    idx = np.nonzero(mask)
    p = points[idx[0]].astype(np.float64)
    views = generate_views(NUM_VIEWS)[idx[1]]
    off = offsets[mask].astype(np.float64)
    r = pose[:3, :3] @ gripper_rotations(-views, off[:, 0])
    t = p @ pose[:3, :3].T + pose[:3, 3]
    n = len(p)
    return np.hstack([
        (1.1 - scores[mask].astype(np.float64))[:, None], off[:, 2:3],
        np.full((n, 1), GRASP_HEIGHT), off[:, 1:2], r.reshape(n, 9), t,
        np.full((n, 1), float(obj_id)),
    ])


def project(k, p):
    return k[0, 0] * p[0] / p[2] + k[0, 2], k[1, 1] * p[1] / p[2] + k[1, 2]


def render_view(k, t_table_cam, cam_poses_objs, obj_ids, view, rng):
    """Plausible-looking images: table plane depth, discs for objects, holes of zero depth."""
    u, v = np.meshgrid(np.arange(WIDTH), np.arange(HEIGHT))
    # Table plane z=0: ray through integer pixel (u, v), depth = camera z (mm).
    rays = np.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], np.ones_like(u, float)], -1)
    dirs = rays @ t_table_cam[:3, :3].T
    eye = t_table_cam[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        zc = -eye[2] / dirs[..., 2]
    hit = eye + dirs * zc[..., None]
    on_table = (zc > 0) & (np.abs(hit[..., 0]) <= 0.5) & (np.abs(hit[..., 1]) <= 0.5)
    depth_m = np.where(on_table, zc, 0.0)
    label = np.zeros((HEIGHT, WIDTH), dtype=np.uint8)
    for oid, pose in zip(obj_ids, cam_poses_objs):
        c = pose[:3, 3]
        cu, cv = project(k, c)
        model = MODELS[oid]
        radius_m = np.linalg.norm(model["size"]) / 2 if model["shape"] == "box" else \
            np.hypot(model["radius"], model["height"] / 2)
        rad_px = k[0, 0] * radius_m / c[2] * 0.8
        disc = (u - cu) ** 2 + (v - cv) ** 2 <= rad_px ** 2
        front = disc & ((label == 0) | (depth_m > c[2]))
        label[front] = oid + 1
        depth_m[front] = c[2] - 0.3 * radius_m
    depth = np.round(depth_m * 1000.0).astype(np.uint16)
    # Sensor holes: a block and sparse dropouts (zeros, as in real RealSense depth).
    y0, x0 = 80 + 40 * view, 900 - 60 * view
    depth[y0:y0 + 60, x0:x0 + 90] = 0
    depth[rng.random(depth.shape) < 0.01] = 0
    rgb = np.zeros((HEIGHT, WIDTH, 3), dtype=np.uint8)
    rgb[..., 0] = (u * 255 // (WIDTH - 1)).astype(np.uint8)
    rgb[..., 1] = (v * 255 // (HEIGHT - 1)).astype(np.uint8)
    rgb[..., 2] = np.where(((u // 40 + v // 40) % 2) == 0, 200, 40).astype(np.uint8)
    rgb[label > 0, 0] = (label[label > 0].astype(np.int32) * 60 + 20 * view).astype(np.uint8)
    return rgb, depth, label


def xml_text(obj_ids, poses, flip_sign_of):
    """annotations/%04d.xml in the layout graspnetAPI's xmlWriter writes (read by position)."""
    lines = ['<?xml version="1.0" ?>', "<scene>"]
    for i, (oid, pose) in enumerate(zip(obj_ids, poses)):
        q = mat_to_quat_wxyz(pose[:3, :3])
        if i in flip_sign_of:
            q = -q
        t = pose[:3, 3]
        lines += [
            "    <obj>",
            f"        <obj_id>{oid}</obj_id>",
            f"        <obj_name>{oid:03d}.ply</obj_name>",
            f"        <obj_path>models/{oid:03d}/nontextured.ply</obj_path>",
            "        <pos_in_world>{:.10f} {:.10f} {:.10f}</pos_in_world>".format(*t),
            "        <ori_in_world>{:.10f} {:.10f} {:.10f} {:.10f}</ori_in_world>".format(*q),
            "    </obj>",
        ]
    lines.append("</scene>")
    return "\n".join(lines) + "\n"


def xml_pose_as_read(line_t, line_q):
    """The pose an exact reader gets back from the written text (quaternion normalised)."""
    t = np.array([float(x) for x in line_t.split()])
    q = np.array([float(x) for x in line_q.split()])
    return homogeneous(quat_wxyz_to_mat(q), t)


def rows(m):
    return np.asarray(m, dtype=np.float64).tolist()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="dataset root to create")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--plain", action="store_true",
                    help="no deliberate variations (all meta uncompressed int32, no q sign flip)")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    root = args.out
    scene_dir = os.path.join(root, "scenes", "scene_%04d" % SCENE)
    cam_dir = os.path.join(scene_dir, CAMERA)
    for sub in ("rgb", "depth", "label", "meta", "annotations"):
        os.makedirs(os.path.join(cam_dir, sub), exist_ok=True)
    for s in STUB_SCENES:
        d = os.path.join(root, "scenes", "scene_%04d" % s)
        os.makedirs(d, exist_ok=True)
        open(os.path.join(d, "object_id_list.txt"), "w").close()

    obj_ids = [o["id"] for o in SCENE_OBJECTS]
    with open(os.path.join(scene_dir, "object_id_list.txt"), "w") as f:
        f.write("".join(f"{i}\n" for i in obj_ids))

    # Grasp labels, one file stored and one deflated.
    os.makedirs(os.path.join(root, "grasp_label"), exist_ok=True)
    labels = {}
    for oid in sorted(MODELS):
        model = MODELS[oid]
        points, offsets, scores = make_grasp_labels(model, rng)
        labels[oid] = (points, offsets, scores)
        save = np.savez if (model["npz"] == "savez" or args.plain) else np.savez_compressed
        save(os.path.join(root, "grasp_label", "%03d_labels.npz" % oid),
             points=points, offsets=offsets, scores=scores)

    # Collision labels in object_id_list order (~20 % True).
    collisions = [rng.random(labels[oid][2].shape) < 0.2 for oid in obj_ids]
    cdir = os.path.join(root, "collision_label", "scene_%04d" % SCENE)
    os.makedirs(cdir, exist_ok=True)
    np.savez_compressed(os.path.join(cdir, "collision_labels.npz"), *collisions)

    # Frames: T_table<-obj, T_table<-cam_i, camera_poses[i] = T_cam0<-cam_i.
    t_table_obj = []
    for o in SCENE_OBJECTS:
        m = MODELS[o["id"]]
        t_table_obj.append(homogeneous(rot_z(o["yaw_deg"]),
                                       [o["xy"][0], o["xy"][1], model_half_height(m)]))
    t_table_cam = [look_at(e, CAMERA_TARGET) for e in CAMERA_EYES]
    # Roll camera 1 a little about its optical axis so the views differ in all axes.
    t_table_cam[1][:3, :3] = t_table_cam[1][:3, :3] @ rot_z(7.0)
    cam0_wrt_table = t_table_cam[0]
    camera_poses = np.stack([np.linalg.inv(cam0_wrt_table) @ t for t in t_table_cam])
    camera_poses[0] = np.eye(4)
    np.save(os.path.join(cam_dir, "camK.npy"), CAM_K)
    np.save(os.path.join(cam_dir, "camera_poses.npy"), camera_poses)
    np.save(os.path.join(cam_dir, "cam0_wrt_table.npy"), cam0_wrt_table)

    expected_anns = {}
    for view in range(len(CAMERA_EYES)):
        t_cam_table = np.linalg.inv(cam0_wrt_table @ camera_poses[view])
        poses = [t_cam_table @ t for t in t_table_obj]  # T_cam_i<-obj

        flip = set() if (args.plain or view == 0) else {1}
        text = xml_text(obj_ids, poses, flip)
        with open(os.path.join(cam_dir, "annotations", "%04d.xml" % view), "w") as f:
            f.write(text)
        tl = [ln.split(">")[1].split("<")[0] for ln in text.splitlines() if "pos_in_world" in ln]
        ql = [ln.split(">")[1].split("<")[0] for ln in text.splitlines() if "ori_in_world" in ln]
        xml_poses = [xml_pose_as_read(a, b) for a, b in zip(tl, ql)]

        compressed = (view == 1) and not args.plain
        cls = np.array([[i + 1 for i in obj_ids]], dtype=np.float64 if compressed else np.int32)
        meta = {
            "poses": np.stack([p[:3, :] for p in poses], axis=-1),  # (3,4,n)
            "intrinsic_matrix": CAM_K.copy(),
            "factor_depth": np.array([[1000.0]]),
            "cls_indexes": cls,
        }
        scipy.io.savemat(os.path.join(cam_dir, "meta", "%04d.mat" % view), meta,
                         do_compression=compressed)

        rgb, depth, label = render_view(CAM_K, t_table_cam[view], poses, obj_ids, view, rng)
        Image.fromarray(rgb, "RGB").save(os.path.join(cam_dir, "rgb", "%04d.png" % view))
        Image.fromarray(depth).save(os.path.join(cam_dir, "depth", "%04d.png" % view))
        Image.fromarray(label, "L").save(os.path.join(cam_dir, "label", "%04d.png" % view))

        vals, counts = np.unique(label, return_counts=True)
        ann = {
            "obj_ids": obj_ids,
            "poses": [rows(p) for p in xml_poses],
            "meta_poses": [rows(p) for p in poses],
            "intrinsics": rows(CAM_K),
            "meta_intrinsics": rows(CAM_K),
            "factor_depth": 1000.0,
            "cls_indexes": [i + 1 for i in obj_ids],
            "camera_pose": rows(camera_poses[view]),
            "cam0_wrt_table": rows(cam0_wrt_table),
            "depth_sum": int(depth.astype(np.int64).sum()),
            "depth_nonzero": int(np.count_nonzero(depth)),
            "rgb_sum": [int(rgb[..., c].astype(np.int64).sum()) for c in range(3)],
            "label_counts": {str(int(a)): int(b) for a, b in zip(vals, counts)},
            "grasps_per_object_by_fric": {},
            "num_grasps_by_fric": {},
            "grasp_samples_by_fric": {},
        }
        for thresh in FRIC_THRESHOLDS:
            key = f"{thresh:g}"
            per_obj, all_rows = [], []
            for i, oid in enumerate(obj_ids):
                pts, off, sc = labels[oid]
                r = grasp_rows(pts, off, sc, collisions[i], xml_poses[i], oid, thresh)
                per_obj.append(int(kept_mask(sc, collisions[i], thresh).sum()))
                all_rows.append(r)
            all_rows = np.concatenate(all_rows)
            picks, start = [], 0
            for n in per_obj:  # first, last and a few random grasps of every object
                if n:
                    picks += [start, start + n - 1]
                    picks += list(rng.integers(start, start + n, SAMPLES_PER_OBJECT - 2))
                start += n
            picks = sorted(set(int(p) for p in picks))
            ann["grasps_per_object_by_fric"][key] = per_obj
            ann["num_grasps_by_fric"][key] = int(sum(per_obj))
            ann["grasp_samples_by_fric"][key] = {
                "index": picks, "rows": all_rows[picks].tolist()}
        expected_anns[str(view)] = ann

    expected = {
        "generator": "scripts/graspnet/write_replica.py",
        "seed": args.seed,
        "plain": args.plain,
        "camera": CAMERA,
        "fric_thresholds": list(FRIC_THRESHOLDS),
        "notes": "poses = T_cam<-obj from the xml text (quaternion normalised), meta_poses = "
                 "the float64 poses in meta.mat; grasp rows are graspnet GraspGroup rows "
                 "[score, width, height, depth, R(9, row-major), t(3), object_id] in loadGrasp "
                 "order; a grasp is kept when (fric <= thresh) & (fric > 0) & ~collision, "
                 "compared in float32.",
        "models": {str(k): v for k, v in MODELS.items()},
        "scenes": {str(SCENE): {
            "obj_ids": obj_ids,
            "camera_poses": [rows(p) for p in camera_poses],
            "cam0_wrt_table": rows(cam0_wrt_table),
            "anns": expected_anns,
        }},
    }
    with open(os.path.join(root, "expected.json"), "w") as f:
        json.dump(expected, f, indent=1)
    counts = {k: a["num_grasps_by_fric"]["0.4"] for k, a in expected_anns.items()}
    print(f"write_replica: wrote scene {SCENE} ({len(CAMERA_EYES)} {CAMERA} views, objects "
          f"{obj_ids}) + {len(STUB_SCENES)} stub scenes to {root}; grasps at fric 0.4 per view: "
          f"{counts}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
