#!/usr/bin/env python3
"""A Python stand-in for the Rust `graspnet_dump` example (numpy, scipy.io, Pillow only).

Same CLI and output files as the Rust dumper that check.py drives, so it serves as the
executable spec of the dump format and lets check.py's --dump path be tested without Rust:

    reference_dump.py --root DIR --scene S --ann A --camera realsense --fric F --out PREFIX

writes PREFIX_grasps.npy ((N,17) float64 graspnet GraspGroup rows in loadGrasp's order) and
PREFIX.json (obj_ids, poses, meta_poses, intrinsics, meta_intrinsics, factor_depth,
cls_indexes, camera_pose, cam0_wrt_table, depth_sum, depth_nonzero, rgb_sum, label_counts,
grasps_per_object). It reads the files directly and never imports graspnetAPI.
"""
import argparse
import json
import os
import sys
import xml.etree.ElementTree as ET

import numpy as np
import scipy.io
from PIL import Image

sys.dont_write_bytecode = True  # no __pycache__ next to the scripts
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from write_replica import (GRASP_HEIGHT, NUM_VIEWS, generate_views,  # noqa: E402
                           gripper_rotations, kept_mask, quat_wxyz_to_mat)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", required=True)
    ap.add_argument("--scene", type=int, required=True)
    ap.add_argument("--ann", type=int, required=True)
    ap.add_argument("--camera", default="realsense", choices=["realsense", "kinect"])
    ap.add_argument("--fric", type=float, default=0.4)
    ap.add_argument("--out", required=True, help="output prefix")
    args = ap.parse_args(argv)
    scene_dir = os.path.join(args.root, "scenes", "scene_%04d" % args.scene)
    cam_dir = os.path.join(scene_dir, args.camera)

    # xml children are read by position, as graspnetAPI's xmlReader does.
    obj_ids, poses = [], []
    for obj in ET.parse(os.path.join(cam_dir, "annotations", "%04d.xml" % args.ann)).getroot():
        obj_ids.append(int(obj[0].text))
        m = np.eye(4)
        m[:3, :3] = quat_wxyz_to_mat([float(x) for x in obj[4].text.split()])
        m[:3, 3] = [float(x) for x in obj[3].text.split()]
        poses.append(m)
    meta = scipy.io.loadmat(os.path.join(cam_dir, "meta", "%04d.mat" % args.ann))
    mp = np.asarray(meta["poses"], dtype=np.float64)
    mp = mp[:, :, None] if mp.ndim == 2 else mp
    meta_poses = [np.vstack([mp[:, :, i], [0, 0, 0, 1]]).tolist() for i in range(mp.shape[2])]
    camera_poses = np.load(os.path.join(cam_dir, "camera_poses.npy"))
    depth = np.array(Image.open(os.path.join(cam_dir, "depth", "%04d.png" % args.ann)))
    rgb = np.array(Image.open(os.path.join(cam_dir, "rgb", "%04d.png" % args.ann)).convert("RGB"))
    label = np.array(Image.open(os.path.join(cam_dir, "label", "%04d.png" % args.ann)))

    coll = np.load(os.path.join(args.root, "collision_label", "scene_%04d" % args.scene,
                                "collision_labels.npz"))
    views = generate_views(NUM_VIEWS)
    blocks, per_obj = [], []
    for i, (oid, pose) in enumerate(zip(obj_ids, poses)):
        lab = np.load(os.path.join(args.root, "grasp_label", "%03d_labels.npz" % oid))
        points = lab["points"].astype(np.float32)
        offsets = lab["offsets"].astype(np.float32)
        scores = lab["scores"].astype(np.float32)
        mask = kept_mask(scores, coll["arr_%d" % i], args.fric)
        idx = np.nonzero(mask)
        off = offsets[mask].astype(np.float64)
        n = len(idx[0])
        r = pose[:3, :3] @ gripper_rotations(-views[idx[1]], off[:, 0])
        t = points[idx[0]].astype(np.float64) @ pose[:3, :3].T + pose[:3, 3]
        blocks.append(np.hstack([(1.1 - scores[mask].astype(np.float64))[:, None], off[:, 2:3],
                                 np.full((n, 1), GRASP_HEIGHT), off[:, 1:2], r.reshape(n, 9), t,
                                 np.full((n, 1), float(oid))]))
        per_obj.append(n)
    grasps = np.concatenate(blocks) if blocks else np.zeros((0, 17))
    np.save(args.out + "_grasps.npy", grasps.astype(np.float64))

    vals, counts = np.unique(label, return_counts=True)
    info = {
        "obj_ids": obj_ids,
        "poses": [p.tolist() for p in poses],
        "meta_poses": meta_poses,
        "intrinsics": np.load(os.path.join(cam_dir, "camK.npy")).tolist(),
        "meta_intrinsics": np.asarray(meta["intrinsic_matrix"], dtype=np.float64).tolist(),
        "factor_depth": float(np.asarray(meta["factor_depth"]).flatten()[0]),
        "cls_indexes": [int(c) for c in np.asarray(meta["cls_indexes"]).flatten()],
        "camera_pose": camera_poses[args.ann].tolist(),
        "cam0_wrt_table": np.load(os.path.join(cam_dir, "cam0_wrt_table.npy")).tolist(),
        "depth_sum": int(depth.astype(np.int64).sum()),
        "depth_nonzero": int(np.count_nonzero(depth)),
        "rgb_sum": [int(rgb[..., c].astype(np.int64).sum()) for c in range(3)],
        "label_counts": {str(int(a)): int(b) for a, b in zip(vals, counts)},
        "grasps_per_object": per_obj,
    }
    with open(args.out + ".json", "w") as f:
        json.dump(info, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
