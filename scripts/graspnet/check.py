#!/usr/bin/env python3
"""Loads a GraspNet-1Billion layout dataset with the real graspnetAPI and compares it with
the Rust reader's dump (and with a writer's expected.json).

For every scene/ann it
  (a) opens GraspNet(root, camera='realsense', split=...) and calls
      loadGrasp(sceneId, annId, format='6d', camera='realsense', fric_coef_thresh=fric);
      it also reads what graspnetAPI does not (meta .mat, via scipy.io.loadmat, the way
      graspnet-baseline does) and checks the layout's own consistency (xml ids =
      object_id_list, cls_indexes = id + 1, xml poses = meta poses, camK = meta K,
      camera_poses[0] = I, label values in {0} U cls_indexes, collision/grasp-label shapes),
      and recomputes loadGrasp's rows with plain numpy from the raw files;
  (b) unless --dump none, runs
      BIN --root DIR --scene S --ann A --camera realsense --fric F --out PREFIX
      which must write PREFIX_grasps.npy ((N,17) float64 GraspGroup rows in loadGrasp's
      order) and PREFIX.json (obj_ids, poses, meta_poses, intrinsics, meta_intrinsics,
      factor_depth, cls_indexes, camera_pose, cam0_wrt_table, depth_sum, depth_nonzero,
      rgb_sum, label_counts, grasps_per_object);
  (c) compares the dump with graspnetAPI (grasp columns and poses to --tol), and, with
      --expected, expected.json with graspnetAPI and with the dump (ints exactly, floats
      to --tol).
Exit status 1 on any mismatch, 2 on a usage or environment error.
"""
import argparse
import json
import logging
import os
import subprocess
import sys
import tempfile
import warnings

os.environ.setdefault("TQDM_DISABLE", "1")  # graspnetAPI's per-call progress bars
warnings.filterwarnings("ignore", category=DeprecationWarning)
logging.getLogger().setLevel(logging.ERROR)  # autolab_core's "no ROS" warnings

import numpy as np  # noqa: E402

# numpy >= 1.24 removed these aliases; graspnetAPI's bundled dex-net still uses them.
for _name, _type in (("int", int), ("float", float), ("bool", bool)):
    if not hasattr(np, _name):
        setattr(np, _name, _type)

import scipy.io  # noqa: E402

try:
    from graspnetAPI import GraspNet  # noqa: E402
    from graspnetAPI.utils.utils import parse_posevector  # noqa: E402
    from graspnetAPI.utils.xmlhandler import xmlReader  # noqa: E402
except ImportError as e:  # pragma: no cover
    sys.exit(f"check.py: cannot import graspnetAPI ({e}); run scripts/check-graspnet.sh "
             "or use .venv-graspnet/bin/python")

CAMERA = "realsense"
NUM_VIEWS = 300
COLUMN_GROUPS = [("score", slice(0, 1)), ("width", slice(1, 2)), ("height", slice(2, 3)),
                 ("depth", slice(3, 4)), ("rotation", slice(4, 13)),
                 ("translation", slice(13, 16)), ("object_id", slice(16, 17))]
# Dump/expected keys whose values must be integers and equal exactly.
INT_KEYS = {"obj_ids", "cls_indexes", "depth_sum", "depth_nonzero", "rgb_sum", "label_counts",
            "grasps_per_object", "num_grasps"}
DUMP_KEYS = ["obj_ids", "poses", "meta_poses", "intrinsics", "meta_intrinsics", "factor_depth",
             "cls_indexes", "camera_pose", "cam0_wrt_table", "depth_sum", "depth_nonzero",
             "rgb_sum", "label_counts", "grasps_per_object"]


class Failures:
    def __init__(self):
        self.items = []

    def add(self, where, msg):
        self.items.append(f"{where}: {msg}")


def parse_ints(text):
    return [int(x) for x in text.split(",") if x.strip() != ""]


def is_int(x):
    return isinstance(x, (int, np.integer)) and not isinstance(x, bool)


def as_list(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    return list(x) if isinstance(x, (list, tuple)) else x


def compare(a, b, path, tol, fails, int_exact=False, a_name="a", b_name="b"):
    """Recursive comparison of JSON-like values; returns the max abs float difference."""
    worst = 0.0
    if isinstance(a, dict) or isinstance(b, dict):
        if not (isinstance(a, dict) and isinstance(b, dict)):
            fails.add(path, f"{a_name} is {type(a).__name__}, {b_name} is {type(b).__name__}")
            return worst
        if set(a) != set(b):
            fails.add(path, f"keys differ: {a_name} {sorted(a)} vs {b_name} {sorted(b)}")
        for k in sorted(set(a) & set(b)):
            worst = max(worst, compare(a[k], b[k], f"{path}[{k!r}]", tol, fails, int_exact,
                                       a_name, b_name))
        return worst
    if isinstance(a, (list, tuple, np.ndarray)) or isinstance(b, (list, tuple, np.ndarray)):
        a_l, b_l = as_list(a), as_list(b)
        if not (isinstance(a_l, list) and isinstance(b_l, list)) or len(a_l) != len(b_l):
            fails.add(path, f"shape differs: {a_name} {np.shape(a)} vs {b_name} {np.shape(b)}")
            return worst
        for i, (x, y) in enumerate(zip(a_l, b_l)):
            worst = max(worst, compare(x, y, f"{path}[{i}]", tol, fails, int_exact, a_name, b_name))
        return worst
    if int_exact:
        if not (is_int(a) and is_int(b)):
            fails.add(path, f"expected integers, got {a_name}={a!r} and {b_name}={b!r}")
        elif int(a) != int(b):
            fails.add(path, f"{a_name}={a} != {b_name}={b}")
        return worst
    try:
        d = abs(float(a) - float(b))
    except (TypeError, ValueError):
        fails.add(path, f"not numbers: {a_name}={a!r}, {b_name}={b!r}")
        return worst
    if not d <= tol:  # also catches NaN
        fails.add(path, f"{a_name}={float(a):.9g} vs {b_name}={float(b):.9g} (|diff| {d:.3g} > {tol:g})")
    return max(worst, d if d == d else float("inf"))


def compare_dicts(a, b, keys, where, tol, fails, a_name, b_name):
    worst = 0.0
    for k in keys:
        if k not in a or k not in b:
            missing = a_name if k not in a else b_name
            fails.add(where, f"{missing} has no {k!r}")
            continue
        worst = max(worst, compare(a[k], b[k], f"{where} {k}", tol, fails, k in INT_KEYS,
                                   a_name, b_name))
    return worst


# --- independent numpy recomputation of loadGrasp (documents the formula) -----------------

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
    ax = towards / np.linalg.norm(towards, axis=-1, keepdims=True)
    ay = np.stack([-towards[:, 1], towards[:, 0], np.zeros(len(towards))], axis=-1)
    ay[np.linalg.norm(ay, axis=-1) == 0] = [0.0, 1.0, 0.0]
    ay /= np.linalg.norm(ay, axis=-1, keepdims=True)
    r2 = np.stack([ax, ay, np.cross(ax, ay)], axis=-1)
    c, s = np.cos(angles), np.sin(angles)
    o, z = np.ones_like(c), np.zeros_like(c)
    return r2 @ np.stack([o, z, z, z, c, -s, z, s, c], axis=-1).reshape(-1, 3, 3)


def quat_pose_from_xml(path):
    """[(obj_id, T_cam<-obj float64)] straight from the xml text, quaternion normalised."""
    import xml.etree.ElementTree as ET
    out = []
    for obj in ET.parse(path).getroot():
        oid = int(obj[0].text)
        t = np.array([float(x) for x in obj[3].text.split()])
        w, x, y, z = np.array([float(v) for v in obj[4].text.split()])
        n = np.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w / n, x / n, y / n, z / n
        m = np.eye(4)
        m[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
        m[:3, 3] = t
        out.append((oid, m))
    return out


def kept_mask(scores, collision, fric):
    return (scores <= np.float32(fric)) & (scores > 0) & ~collision


def recompute_grasps(objs, grasp_labels, collisions, fric):
    views = generate_views(NUM_VIEWS)
    blocks = []
    for i, (oid, pose) in enumerate(objs):
        points, offsets, scores = grasp_labels[oid]
        mask = kept_mask(scores, collisions[i], fric)
        idx = np.nonzero(mask)
        off = offsets[mask].astype(np.float64)
        n = len(idx[0])
        r = pose[:3, :3] @ gripper_rotations(-views[idx[1]], off[:, 0])
        t = points[idx[0]].astype(np.float64) @ pose[:3, :3].T + pose[:3, 3]
        blocks.append(np.hstack([(1.1 - scores[mask].astype(np.float64))[:, None], off[:, 2:3],
                                 np.full((n, 1), 0.02), off[:, 1:2], r.reshape(n, 9), t,
                                 np.full((n, 1), float(oid))]))
    return np.concatenate(blocks) if blocks else np.zeros((0, 17))


def column_diffs(a, b):
    if len(a) == 0:
        return {name: 0.0 for name, _ in COLUMN_GROUPS}
    d = np.abs(a - b)
    d[np.isnan(d)] = np.inf
    return {name: float(d[:, sl].max()) for name, sl in COLUMN_GROUPS}


def fmt_diffs(d):
    return ", ".join(f"{k} {v:.2g}" for k, v in d.items())


# --- graspnetAPI's view of one scene/ann ---------------------------------------------------

class SceneData:
    def __init__(self, g, root, scene):
        self.scene = scene
        self.dir = os.path.join(root, "scenes", "scene_%04d" % scene)
        with open(os.path.join(self.dir, "object_id_list.txt")) as f:
            self.obj_list = [int(line.strip()) for line in f if line.strip()]
        self.grasp_labels = g.loadGraspLabels(objIds=sorted(set(self.obj_list)))
        self.collision_labels = g.loadCollisionLabels(scene)
        self.collisions = self.collision_labels["scene_%04d" % scene]
        self.table_poses = {}  # the first ann's T_table<-obj, for cross-view consistency


def reference(g, sd, ann, fric, pose_tol, tol, fails):
    """graspnetAPI's own reading, in the dump's keys, plus layout checks."""
    where = f"scene {sd.scene} ann {ann} (dataset)"
    cam_dir = os.path.join(sd.dir, CAMERA)
    xml_path = os.path.join(cam_dir, "annotations", "%04d.xml" % ann)
    api = [parse_posevector(v) for v in xmlReader(xml_path).getposevectorlist()]
    obj_ids = [int(o) for o, _ in api]
    poses = [m.astype(np.float64) for _, m in api]
    meta = scipy.io.loadmat(os.path.join(cam_dir, "meta", "%04d.mat" % ann))
    mposes = np.asarray(meta["poses"], dtype=np.float64)
    if mposes.ndim == 2:  # a single object: savemat/loadmat drop the trailing axis
        mposes = mposes[:, :, None]
    meta_poses = [np.vstack([mposes[:, :, i], [0, 0, 0, 1]]) for i in range(mposes.shape[2])]
    cls = np.asarray(meta["cls_indexes"]).flatten()
    cam_k = np.load(os.path.join(cam_dir, "camK.npy"))
    camera_poses = np.load(os.path.join(cam_dir, "camera_poses.npy"))
    cam0 = np.load(os.path.join(cam_dir, "cam0_wrt_table.npy"))
    depth = g.loadDepth(sd.scene, CAMERA, ann)
    rgb = g.loadRGB(sd.scene, CAMERA, ann)
    mask = g.loadMask(sd.scene, CAMERA, ann)

    # Layout consistency.
    if obj_ids != sd.obj_list:
        fails.add(where, f"xml obj ids {obj_ids} != object_id_list {sd.obj_list}")
    if np.any(cls != np.round(cls)) or [int(c) for c in cls] != [i + 1 for i in obj_ids]:
        fails.add(where, f"meta cls_indexes {cls.tolist()} != xml ids + 1 {[i + 1 for i in obj_ids]}")
    if len(meta_poses) != len(poses):
        fails.add(where, f"meta has {len(meta_poses)} poses, xml {len(poses)}")
    else:
        d = max((float(np.abs(a - b).max()) for a, b in zip(poses, meta_poses)), default=0.0)
        if d > pose_tol:
            fails.add(where, f"xml poses differ from meta poses by {d:.3g} > {pose_tol:g}")
    mk = np.asarray(meta["intrinsic_matrix"], dtype=np.float64)
    if mk.shape != (3, 3) or np.abs(mk - cam_k).max() > tol:
        fails.add(where, f"meta intrinsic_matrix {mk.tolist()} != camK.npy {cam_k.tolist()}")
    fd = np.asarray(meta["factor_depth"], dtype=np.float64).flatten()
    if fd.size != 1 or fd[0] != 1000.0:
        fails.add(where, f"meta factor_depth {fd.tolist()} != [[1000]]")
    if camera_poses.ndim != 3 or camera_poses.shape[1:] != (4, 4) or len(camera_poses) <= ann:
        fails.add(where, f"camera_poses.npy has shape {camera_poses.shape}")
    elif np.abs(camera_poses[0] - np.eye(4)).max() > tol:
        fails.add(where, "camera_poses[0] is not the identity")
    if cam0.shape != (4, 4):
        fails.add(where, f"cam0_wrt_table.npy has shape {cam0.shape}")
    elif camera_poses.ndim == 3 and len(camera_poses) > ann:
        # Every view must place the objects at the same table pose:
        # T_table<-obj = cam0_wrt_table @ camera_poses[ann] @ T_cam_ann<-obj. loadGrasp cannot
        # see a wrong camera_poses (it cancels), the eval's table and align=True clouds can.
        table = [cam0 @ camera_poses[ann] @ p for p in poses]
        first = sd.table_poses.setdefault("ann", (ann, table))
        if first[0] != ann and len(first[1]) == len(table):
            d = max((float(np.abs(a - b).max()) for a, b in zip(first[1], table)), default=0.0)
            if d > pose_tol:
                fails.add(where, f"objects' table poses differ from ann {first[0]}'s by {d:.3g} "
                                 f"> {pose_tol:g} (camera_poses / cam0_wrt_table inconsistent "
                                 "with the xml poses)")
    if depth is None or rgb is None or mask is None:
        fails.add(where, "cv2 could not read rgb/depth/label png")
        return None
    if depth.dtype != np.uint16 or depth.ndim != 2:
        fails.add(where, f"depth png is {depth.dtype} {depth.shape}, want uint16 HxW")
    if mask.dtype != np.uint8 or mask.ndim != 2:
        fails.add(where, f"label png is {mask.dtype} {mask.shape}, want uint8 HxW")
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        fails.add(where, f"rgb png is {rgb.dtype} {rgb.shape}, want uint8 HxWx3")
    if not (depth.shape[:2] == rgb.shape[:2] == mask.shape[:2]):
        fails.add(where, f"image sizes differ: rgb {rgb.shape} depth {depth.shape} label {mask.shape}")
    stray = sorted(set(np.unique(mask).tolist()) - {0} - {int(c) for c in cls})
    if stray:
        fails.add(where, f"label values {stray} are neither 0 nor a cls_index")
    if len(sd.collisions) != len(obj_ids):
        fails.add(where, f"{len(sd.collisions)} collision arrays for {len(obj_ids)} objects")
        return None
    for i, oid in enumerate(obj_ids):
        shape = sd.grasp_labels[oid][2].shape
        if sd.collisions[i].shape != shape or sd.collisions[i].dtype != np.bool_:
            fails.add(where, f"collision arr_{i} is {sd.collisions[i].dtype} "
                             f"{sd.collisions[i].shape}; want bool and the grasp-label shape "
                             f"of object {oid}, {shape}")
            return None

    try:
        gg = g.loadGrasp(sceneId=sd.scene, annId=ann, format="6d", camera=CAMERA,
                         grasp_labels=sd.grasp_labels, collision_labels=sd.collision_labels,
                         fric_coef_thresh=fric)
    except Exception as e:  # noqa: BLE001 - graspnetAPI's failure is the finding
        fails.add(where, f"graspnetAPI loadGrasp raised {type(e).__name__}: {e}")
        return None
    arr = gg.grasp_group_array
    if arr.dtype != np.float64 or arr.ndim != 2 or arr.shape[1] != 17:
        fails.add(where, f"loadGrasp returned {arr.dtype} {arr.shape}")
        return None
    per_obj = [int(kept_mask(sd.grasp_labels[o][2], sd.collisions[i], fric).sum())
               for i, o in enumerate(obj_ids)]
    if sum(per_obj) != len(arr):
        fails.add(where, f"loadGrasp kept {len(arr)} grasps, numpy mask {sum(per_obj)}")
    else:
        runs = np.repeat(obj_ids, per_obj).astype(np.float64)
        if len(arr) and np.any(arr[:, 16] != runs):
            fails.add(where, "loadGrasp's object_id column is not in xml order")
    recomputed = recompute_grasps(quat_pose_from_xml(xml_path), sd.grasp_labels, sd.collisions, fric)
    formula = {}
    if recomputed.shape == arr.shape:
        formula = column_diffs(recomputed, arr)
        if max(formula.values(), default=0.0) > tol:
            fails.add(where, f"numpy recomputation differs from loadGrasp: {fmt_diffs(formula)}")

    vals, counts = np.unique(mask, return_counts=True)
    ref = {
        "obj_ids": obj_ids,
        "poses": [p.tolist() for p in poses],
        "meta_poses": [p.tolist() for p in meta_poses],
        "intrinsics": cam_k.tolist(),
        "meta_intrinsics": mk.tolist(),
        "factor_depth": float(fd[0]) if fd.size else float("nan"),
        "cls_indexes": [int(c) for c in cls],
        "camera_pose": camera_poses[ann].tolist() if len(camera_poses) > ann else None,
        "cam0_wrt_table": cam0.tolist(),
        "depth_sum": int(depth.astype(np.int64).sum()),
        "depth_nonzero": int(np.count_nonzero(depth)),
        "rgb_sum": [int(rgb[..., c].astype(np.int64).sum()) for c in range(3)],
        "label_counts": {str(int(a)): int(b) for a, b in zip(vals, counts)},
        "grasps_per_object": per_obj,
        "num_grasps": len(arr),
    }
    return ref, arr, formula


def run_dump(binary, root, scene, ann, fric, tmp, fails):
    where = f"scene {scene} ann {ann} (dump)"
    prefix = os.path.join(tmp, f"s{scene}_a{ann}")
    # A .py dumper (reference_dump.py) runs under this interpreter.
    cmd = ([sys.executable] if binary.endswith(".py") else []) + [binary, "--root", root, "--scene", str(scene), "--ann", str(ann), "--camera", CAMERA,
           "--fric", repr(fric), "--out", prefix]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        fails.add(where, f"`{' '.join(cmd)}` exited {p.returncode}:\n{p.stderr.strip()[-2000:]}")
        return None
    try:
        arr = np.load(prefix + "_grasps.npy")
        with open(prefix + ".json") as f:
            info = json.load(f)
    except (OSError, ValueError) as e:
        fails.add(where, f"cannot read the dump: {e}")
        return None
    if arr.dtype != np.float64 or arr.ndim != 2 or arr.shape[1] != 17:
        fails.add(where, f"{prefix}_grasps.npy is {arr.dtype} {arr.shape}, want float64 (N,17)")
        arr = np.asarray(arr, dtype=np.float64).reshape(-1, 17) if arr.size % 17 == 0 else None
    return arr, info


def expected_for(expected, scene, ann, fric, where, fails):
    """The expected.json entry in the dump's keys (grasp counts picked for --fric)."""
    try:
        e = expected["scenes"][str(scene)]["anns"][str(ann)]
    except KeyError:
        fails.add(where, f"expected.json has no scene {scene} ann {ann}")
        return None, None
    out = {k: e[k] for k in DUMP_KEYS if k in e}
    key = f"{fric:g}"
    samples = None
    if key in e.get("grasps_per_object_by_fric", {}):
        out["grasps_per_object"] = e["grasps_per_object_by_fric"][key]
        out["num_grasps"] = e["num_grasps_by_fric"][key]
        samples = e.get("grasp_samples_by_fric", {}).get(key)
    else:
        print(f"  note: expected.json has no grasp counts for fric {key}; not compared")
    return out, samples


def check_samples(samples, arr, where, tol, fails):
    idx = np.asarray(samples["index"], dtype=np.int64)
    rows = np.asarray(samples["rows"], dtype=np.float64)
    if len(idx) and idx.max() >= len(arr):
        fails.add(where, f"sample index {idx.max()} beyond {len(arr)} grasps")
        return {}
    d = column_diffs(rows, arr[idx]) if len(idx) else {}
    if max(d.values(), default=0.0) > tol:
        fails.add(where, f"sampled grasp rows differ: {fmt_diffs(d)}")
    return d


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", required=True, help="dataset root (GraspNet layout)")
    ap.add_argument("--dump", required=True,
                    help="Rust dumper binary (graspnet_dump; a .py file such as reference_dump.py "
                         "runs under this python), or 'none' to check only graspnetAPI against "
                         "the dataset and --expected")
    ap.add_argument("--scenes", default="100", help="comma-separated scene ids (default 100)")
    ap.add_argument("--split", default="test_seen",
                    choices=["all", "train", "test", "test_seen", "test_similar", "test_novel",
                             "custom"],
                    help="GraspNet split to open; 'custom' opens exactly --scenes")
    ap.add_argument("--anns", default="0,1", help="comma-separated ann ids (default 0,1)")
    ap.add_argument("--fric", type=float, default=0.4, help="fric_coef_thresh (default 0.4)")
    ap.add_argument("--expected", help="expected.json of a writer (write_replica.py)")
    ap.add_argument("--tol", type=float, default=1e-6, help="float tolerance (default 1e-6)")
    ap.add_argument("--pose-tol", type=float, default=1e-6,
                    help="allowed xml-vs-meta and view-to-view table pose difference (official "
                         "GraspNet xmls have 4 decimals: use 1e-3 there)")
    args = ap.parse_args(argv)

    root = os.path.abspath(args.root)
    scenes, anns = parse_ints(args.scenes), parse_ints(args.anns)
    if not scenes or not anns:
        ap.error("--scenes and --anns need at least one id")
    binary = None
    if args.dump != "none":
        binary = os.path.abspath(args.dump)
        if not (os.path.isfile(binary) and (binary.endswith(".py") or os.access(binary, os.X_OK))):
            print(f"check.py: dumper {binary} is not an executable file (build it with cargo "
                  "build --release --example graspnet_dump)", file=sys.stderr)
            return 2
    expected = None
    if args.expected:
        with open(args.expected) as f:
            expected = json.load(f)

    if args.split == "custom":
        g = GraspNet(root, camera=CAMERA, split="custom", sceneIds=scenes)
    else:
        g = GraspNet(root, camera=CAMERA, split=args.split)
        outside = [s for s in scenes if s not in g.sceneIds]
        if outside:
            print(f"  note: scenes {outside} are not in split {args.split}; loaded anyway")

    total, failed = 0, 0
    with tempfile.TemporaryDirectory(prefix="graspnet-check-") as tmp:
        for scene in scenes:
            try:
                sd = SceneData(g, root, scene)
            except Exception as e:  # noqa: BLE001
                total += len(anns)
                failed += len(anns)
                print(f"scene {scene}: cannot load object_id_list/grasp/collision labels: "
                      f"{type(e).__name__}: {e} FAIL")
                continue
            for ann in anns:
                total += 1
                fails = Failures()
                where = f"scene {scene} ann {ann}"
                try:
                    got = reference(g, sd, ann, args.fric, args.pose_tol, args.tol, fails)
                except Exception as e:  # noqa: BLE001 - a missing or malformed file
                    fails.add(where, f"reading the dataset raised {type(e).__name__}: {e}")
                    got = None
                parts = []
                if got is not None:
                    ref, arr, formula = got
                    parts.append(f"{len(arr)} grasps")
                    if formula:
                        parts.append(f"numpy-vs-loadGrasp max |Δ| {max(formula.values()):.2g}")
                    dump = run_dump(binary, root, scene, ann, args.fric, tmp, fails) if binary else None
                    if dump is not None:
                        darr, info = dump
                        if darr is not None and darr.shape != arr.shape:
                            fails.add(where, f"dump has {len(darr)} grasps, loadGrasp {len(arr)}")
                        elif darr is not None:
                            d = column_diffs(darr, arr)
                            worst = max(d.values(), default=0.0)
                            if worst > args.tol:
                                fails.add(where, f"grasp columns differ: {fmt_diffs(d)}")
                            else:
                                parts.append(f"dump max |Δ| {worst:.2g}")
                            if len(darr):
                                print(f"  {where} dump max |Δ| per column: {fmt_diffs(d)}")
                        compare_dicts(ref, info, DUMP_KEYS, f"{where} dump-vs-graspnetAPI",
                                      args.tol, fails, "graspnetAPI", "dump")
                    if expected is not None:
                        exp, samples = expected_for(expected, scene, ann, args.fric, where, fails)
                        if exp is not None:
                            keys = [k for k in DUMP_KEYS + ["num_grasps"] if k in exp]
                            missing = [k for k in DUMP_KEYS if k not in exp
                                       and k != "grasps_per_object"]
                            if missing:
                                fails.add(where, f"expected.json lacks {missing}")
                            compare_dicts(exp, ref, keys, f"{where} expected-vs-graspnetAPI",
                                          args.tol, fails, "expected", "graspnetAPI")
                            if samples is not None:
                                check_samples(samples, arr, f"{where} expected-vs-loadGrasp",
                                              args.tol, fails)
                            if dump is not None:
                                compare_dicts(exp, dump[1], [k for k in DUMP_KEYS if k in exp],
                                              f"{where} expected-vs-dump", args.tol, fails,
                                              "expected", "dump")
                                if samples is not None and dump[0] is not None:
                                    check_samples(samples, dump[0], f"{where} expected-vs-dump",
                                                  args.tol, fails)
                            parts.append("expected.json compared")
                status = "OK" if not fails.items else "FAIL"
                print(f"scene {scene} ann {ann}: {', '.join(parts) or 'unreadable'} {status}")
                for item in fails.items[:40]:
                    print(f"    {item}")
                if len(fails.items) > 40:
                    print(f"    ... and {len(fails.items) - 40} more")
                failed += bool(fails.items)
    mode = "graspnetAPI-only (--dump none)" if binary is None else "dump vs graspnetAPI"
    if failed:
        print(f"graspnet check: {failed} of {total} comparisons FAILED ({mode})")
        return 1
    print(f"graspnet check: {total} comparisons OK ({mode})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
