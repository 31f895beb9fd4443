#!/usr/bin/env python3
"""Scores grasp dumps with graspnetAPI's own evaluation and compares the scene-level AP
with TOG's (bench_ap --per-image).

For every line of the per-image file (scene, ann, split, scene_ap) this runs what
`GraspNetEval.eval_scene` runs for one annId, line for line (eval_scene itself loops over
all 256 views of a scene, which our datasets do not have):
  models from annotation 0 (`get_scene_models`), voxel-sampled at 8 mm with Open3D;
  poses, camera pose and table of the view (`get_model_poses`, `create_table_points`);
  widths clipped to [0, 0.1]; `eval_grasp(..., TOP_K=50)` from
  graspnetAPI.utils.eval_utils; empty objects dropped, grasps merged and sorted by score;
  precision@k for k = 1..50 at mu in 0.2..1.2, divided by k.
A dump with no grasp scores 0 (graspnetAPI's eval_grasp would raise on it).

It prints per split graspnetAPI's scene AP, TOG's, and the difference, plus the largest
per-image difference, and exits 1 when a split differs by more than --tol AP points.
With --json the last line is a JSON object with those figures.
"""
import argparse
import json
import logging
import os
import sys
import warnings

os.environ.setdefault("TQDM_DISABLE", "1")
warnings.filterwarnings("ignore")
logging.getLogger().setLevel(logging.ERROR)

import numpy as np  # noqa: E402

for _name, _type in (("int", int), ("float", float), ("bool", bool)):
    if not hasattr(np, _name):
        setattr(np, _name, _type)

try:
    from graspnetAPI import GraspGroup, GraspNetEval  # noqa: E402
    from graspnetAPI.utils.config import get_config  # noqa: E402
    from graspnetAPI.utils.eval_utils import (  # noqa: E402
        create_table_points, eval_grasp, transform_points, voxel_sample_points)
except ImportError as e:  # pragma: no cover
    sys.exit(f"eval_check.py: cannot import graspnetAPI ({e}); run scripts/check-graspnet.sh")

CAMERA = "realsense"
TOP_K = 50
FRICTIONS = [0.2, 0.4, 0.6, 0.8, 1.0, 1.2]


def eval_view(ge, scene_id, ann_id, dump, models_cache, config, table, max_width=0.1):
    """eval_scene's body for one annId: the (50, 6) accuracy array."""
    key = scene_id
    if key not in models_cache:
        model_list, dexmodel_list, _ = ge.get_scene_models(scene_id, ann_id=0)
        sampled = [voxel_sample_points(m, 0.008) for m in model_list]
        models_cache[key] = (sampled, dexmodel_list)
    model_sampled_list, dexmodel_list = models_cache[key]
    path = os.path.join(dump, "scene_%04d" % scene_id, CAMERA, "%04d.npy" % ann_id)
    grasp_group = GraspGroup().from_npy(path)
    if len(grasp_group) == 0:
        return np.zeros((TOP_K, len(FRICTIONS)))
    _, pose_list, camera_pose, align_mat = ge.get_model_poses(scene_id, ann_id)
    table_trans = transform_points(table, np.linalg.inv(np.matmul(align_mat, camera_pose)))
    gg_array = grasp_group.grasp_group_array
    gg_array[gg_array[:, 1] < 0, 1] = 0
    gg_array[gg_array[:, 1] > max_width, 1] = max_width
    grasp_group.grasp_group_array = gg_array
    grasp_list, score_list, collision_mask_list = eval_grasp(
        grasp_group, model_sampled_list, dexmodel_list, pose_list, config, table=table_trans,
        voxel_size=0.008, TOP_K=TOP_K)
    grasp_list = [x for x in grasp_list if len(x) != 0]
    score_list = [x for x in score_list if len(x) != 0]
    if len(grasp_list) == 0:
        return np.zeros((TOP_K, len(FRICTIONS)))
    grasp_list, score_list = np.concatenate(grasp_list), np.concatenate(score_list)
    indices = np.argsort(-grasp_list[:, 0])
    score_list = score_list[indices]
    acc = np.zeros((TOP_K, len(FRICTIONS)))
    for fi, fric in enumerate(FRICTIONS):
        for k in range(TOP_K):
            head = score_list if k + 1 > len(score_list) else score_list[0:k + 1]
            acc[k, fi] = np.sum(((head <= fric) & (head > 0)).astype(int)) / (k + 1)
    return acc


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", required=True, help="dataset root")
    ap.add_argument("--dump", required=True, help="dump folder (scene_%%04d/realsense/%%04d.npy)")
    ap.add_argument("--per-image", required=True, help="bench_ap --per-image output")
    ap.add_argument("--tol", type=float, default=0.5, help="largest split-level |difference|")
    ap.add_argument("--seed", type=int, default=0, help="numpy's global seed (dex-net samples)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    np.random.seed(args.seed)

    with open(args.per_image) as f:
        rows = [json.loads(line) for line in f if line.strip()]
    if not rows:
        sys.exit("eval_check.py: the per-image file is empty")
    scenes = sorted({r["scene"] for r in rows})
    ge = GraspNetEval(args.root, CAMERA, split="custom")
    ge.sceneIds = scenes
    config = get_config()
    table = create_table_points(1.0, 1.0, 0.05, dx=-0.5, dy=-0.5, dz=-0.05, grid_size=0.008)
    cache = {}
    by_split = {}
    worst = (0.0, None)
    for r in rows:
        acc = eval_view(ge, r["scene"], r["ann"], args.dump, cache, config, table)
        theirs = 100.0 * float(np.mean(acc))
        d = theirs - r["scene_ap"]
        if abs(d) > abs(worst[0]):
            worst = (d, (r["scene"], r["ann"]))
        s = by_split.setdefault(r["split"], {"graspnetapi": [], "tog": []})
        s["graspnetapi"].append(theirs)
        s["tog"].append(r["scene_ap"])
        print(f"scene {r['scene']:04d} ann {r['ann']:04d}: graspnetAPI {theirs:7.3f}  "
              f"TOG {r['scene_ap']:7.3f}  diff {d:+.3f}", flush=True)
    detector = rows[0].get("detector", "?")
    summary = {"detector": detector, "images": len(rows), "max_image_diff": worst[0],
               "max_image_at": worst[1], "splits": {}}
    failed = False
    for split, s in sorted(by_split.items()):
        g, t = float(np.mean(s["graspnetapi"])), float(np.mean(s["tog"]))
        summary["splits"][split] = {"graspnetapi": g, "tog": t, "diff": g - t,
                                    "images": len(s["tog"])}
        ok = abs(g - t) <= args.tol
        failed |= not ok
        print(f"{detector} {split}: scene-level AP graspnetAPI {g:.3f}, TOG {t:.3f}, "
              f"diff {g - t:+.3f} ({'ok' if ok else 'FAIL'}, tol {args.tol})")
    print(f"{detector}: largest per-image difference {worst[0]:+.3f} at {worst[1]}")
    if args.json:
        print(json.dumps(summary))
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
