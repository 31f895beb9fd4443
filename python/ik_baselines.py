#!/usr/bin/env python3
"""Open-source IK baselines for TOG's IK benchmark: pink (QP differential IK on Pinocchio)
and ikpy (SciPy least squares), run on a list of target poses of one robot.

    python ik_baselines.py --input FILE.json --solver pink|ikpy [--qp-solver NAME]

Needs the venv of scripts/setup-ik-baselines.sh (python/requirements-ik.txt).

Input JSON:
    urdf                 absolute path of the robot URDF
    base_link, tip_link  targets are poses of tip_link in base_link's frame
    joint_names          the arm joints, in the order of q0 and of the reported q; every other
                         movable joint (e.g. gripper fingers) is locked at 0
    q0                   start configuration of joint_names (rad); every solve starts from it
    targets              [[x, y, z, qw, qx, qy, qz], ...]
    position_tolerance   m      (default 1e-3)
    angle_tolerance      rad    (default 0.5 deg)
    max_iterations       pink's iteration cap (default 300)
    dt                   s, pink integrates velocity * dt per iteration (default 0.1)
    orientation_weight   pink FrameTask orientation_cost, position_cost being 1 (default 0.3)
    posture_weight       pink PostureTask cost towards q0; 0 = no posture task (default 1e-6)

Output: one JSON line on stdout
    {"solver", "version", "qp_solver" (pink only, else null), "q": [[...] per target],
     "ms": [solve wall time per target], "iterations": [per target]}
    iterations: pink = QP steps taken (0 if q0 already meets the tolerances, max_iterations if
    it never did); ikpy = Jacobian evaluations of scipy's least_squares (its trust-region
    iterations), -1 if they could not be read.
Everything else (progress, the sanity success count from the solver's own FK) goes to stderr.

Timing: time.perf_counter around each solve only (start configuration + iterations), not
around model loading. One untimed warm-up solve of the first target runs before the timed
ones so that lazy imports and first-call costs of the libraries are not charged to target 0.

Exit codes: 0 ok, 2 bad input (unreadable file, missing link/joint, bad field) or missing
package, 1 unexpected failure.
"""

import argparse
import copy
import json
import math
import os
import sys
import tempfile
import time
import types
import xml.etree.ElementTree as ET
from importlib import metadata

import numpy as np

DEFAULTS = {
    "base_link": "base_link",
    "tip_link": "tcp",
    "position_tolerance": 1e-3,
    "angle_tolerance": math.radians(0.5),
    "max_iterations": 300,
    "dt": 0.1,
    "orientation_weight": 0.3,
    "posture_weight": 1e-6,
}
# pink's QP backend unless --qp-solver says otherwise (fastest of the installed ones on this
# 6-dof problem, see python/requirements-ik.txt).
DEFAULT_QP_SOLVER = "daqp"


class InputError(Exception):
    """Bad input: reported on stderr, exit code 2."""


def log(*args):
    print("ik_baselines:", *args, file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- input

def load_input(path):
    try:
        with open(path) as f:
            spec = json.load(f)
    except OSError as e:
        raise InputError(f"cannot read input {path}: {e.strerror}")
    except json.JSONDecodeError as e:
        raise InputError(f"input {path} is not valid JSON: {e}")
    if not isinstance(spec, dict):
        raise InputError("input must be a JSON object")
    for key in ("urdf", "joint_names", "q0", "targets"):
        if key not in spec:
            raise InputError(f"input lacks the field '{key}'")
    spec = {**DEFAULTS, **spec}

    if not os.path.isfile(spec["urdf"]):
        raise InputError(f"urdf file not found: {spec['urdf']}")
    names = spec["joint_names"]
    if not (isinstance(names, list) and names and all(isinstance(n, str) for n in names)):
        raise InputError("joint_names must be a non-empty list of strings")
    if len(set(names)) != len(names):
        raise InputError("joint_names has duplicates")
    q0 = spec["q0"]
    if not (isinstance(q0, list) and len(q0) == len(names)):
        raise InputError(f"q0 must be a list of {len(names)} numbers (one per joint_names entry)")
    spec["q0"] = np.array(q0, dtype=float)
    if not np.all(np.isfinite(spec["q0"])):
        raise InputError("q0 must be finite")

    targets = []
    for i, t in enumerate(spec["targets"]):
        if not (isinstance(t, list) and len(t) == 7):
            raise InputError(f"targets[{i}] must be [x, y, z, qw, qx, qy, qz]")
        t = np.array(t, dtype=float)
        norm = np.linalg.norm(t[3:])
        if not np.all(np.isfinite(t)) or norm < 1e-9:
            raise InputError(f"targets[{i}] has a non-finite value or a zero quaternion")
        targets.append((t[:3], quat_wxyz_to_matrix(t[3:] / norm)))
    if not targets:
        raise InputError("targets is empty")
    spec["targets"] = targets

    for key in ("position_tolerance", "angle_tolerance", "dt"):
        if not float(spec[key]) > 0:
            raise InputError(f"{key} must be > 0")
    if int(spec["max_iterations"]) < 1:
        raise InputError("max_iterations must be >= 1")
    if float(spec["orientation_weight"]) < 0 or float(spec["posture_weight"]) < 0:
        raise InputError("orientation_weight and posture_weight must be >= 0")
    return spec


def quat_wxyz_to_matrix(q):
    """Rotation matrix of a unit quaternion [w, x, y, z]."""
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def pose_errors(p, R, p_target, R_target):
    """(position error norm in m, rotation angle of R vs R_target in rad)."""
    cos = (np.trace(R_target.T @ R) - 1.0) / 2.0
    return float(np.linalg.norm(p - p_target)), float(math.acos(min(1.0, max(-1.0, cos))))


# ----------------------------------------------------------------------------- URDF helpers

def parse_urdf(path):
    try:
        return ET.parse(path)
    except ET.ParseError as e:
        raise InputError(f"urdf {path} is not valid XML: {e}")


def urdf_chain(root, base_link, tip_link):
    """Joint elements on the path base_link -> tip_link, base first."""
    links = {l.get("name") for l in root.findall("link")}
    for name, what in ((base_link, "base_link"), (tip_link, "tip_link")):
        if name not in links:
            raise InputError(f"{what} '{name}' is not a link of the URDF "
                             f"(links: {', '.join(sorted(links))})")
    parent_joint = {j.find("child").get("link"): j for j in root.findall("joint")}
    chain, link = [], tip_link
    while link != base_link:
        joint = parent_joint.get(link)
        if joint is None:
            raise InputError(f"tip_link '{tip_link}' is not below base_link '{base_link}' in the URDF tree")
        chain.append(joint)
        link = joint.find("parent").get("link")
    return chain[::-1]


def write_temp_urdf(tree):
    fd, path = tempfile.mkstemp(prefix="ik_baselines_", suffix=".urdf")
    with os.fdopen(fd, "wb") as f:
        tree.write(f, encoding="utf-8", xml_declaration=True)
    return path


# ----------------------------------------------------------------------------- pink

def run_pink(spec, qp_solver):
    try:
        import pinocchio as pin
        import pink
        import qpsolvers
        from pink.tasks import FrameTask, PostureTask
    except ImportError as e:
        raise InputError(f"{e}; create the venv with scripts/setup-ik-baselines.sh")
    if qp_solver not in qpsolvers.available_solvers:
        raise InputError(f"QP solver '{qp_solver}' is not installed "
                         f"(available: {', '.join(qpsolvers.available_solvers)})")

    base, tip, names = spec["base_link"], spec["tip_link"], spec["joint_names"]
    model = load_pinocchio_model(pin, spec["urdf"])
    for name, what in ((base, "base_link"), (tip, "tip_link")):
        if not model.existFrame(name):
            raise InputError(f"{what} '{name}' is not a frame of the pinocchio model")

    # Lock every joint that is not an arm joint (gripper fingers, mimic or not) at its neutral
    # value (0 for revolute/prismatic), so that the model's q is exactly the arm joints.
    for name in names:
        if not model.existJointName(name):
            raise InputError(f"joint '{name}' of joint_names is not a movable joint of the URDF")
        if model.joints[model.getJointId(name)].nq != 1:
            raise InputError(f"joint '{name}' is not a 1-dof revolute/prismatic joint")
    locked = [i for i in range(1, model.njoints) if model.names[i] not in names]
    if locked:
        log("pink: locking", ", ".join(model.names[i] for i in locked))
    model = pin.buildReducedModel(model, locked, pin.neutral(model))
    data = model.createData()
    idx = [model.idx_qs[model.getJointId(n)] for n in names]
    if model.nq != len(names) or model.nv != len(names):
        raise InputError(f"reduced model has nq={model.nq}, nv={model.nv}, expected {len(names)}")

    def to_model_q(q_named):
        q = np.zeros(model.nq)
        q[idx] = q_named
        return q

    q0 = to_model_q(spec["q0"])
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    if np.any(q0 < lo - 1e-9) or np.any(q0 > hi + 1e-9):
        raise InputError(f"q0 is outside the URDF joint limits (lower {lo[idx].tolist()}, upper {hi[idx].tolist()})")

    # Targets are in base_link's frame; pink's FrameTask wants them in the world (root) frame.
    base_id = model.getFrameId(base)
    if model.frames[base_id].parentJoint != 0:
        raise InputError(f"base_link '{base}' moves with the arm joints")
    pin.framesForwardKinematics(model, data, q0)
    world_from_base = data.oMf[base_id].copy()
    targets = [world_from_base * pin.SE3(R, p) for p, R in spec["targets"]]

    frame_task = FrameTask(tip, position_cost=1.0, orientation_cost=float(spec["orientation_weight"]))
    tasks = [frame_task]
    if float(spec["posture_weight"]) > 0:
        posture_task = PostureTask(cost=float(spec["posture_weight"]))
        posture_task.set_target(q0)
        tasks.append(posture_task)
    dt, max_iter = float(spec["dt"]), int(spec["max_iterations"])
    ptol, atol = float(spec["position_tolerance"]), float(spec["angle_tolerance"])

    def solve(target):
        """pink's loop: check the error, else one QP step, up to max_iter steps.
        Returns (q, iterations = QP steps taken, reached tolerance)."""
        configuration = pink.Configuration(model, data, q0)
        frame_task.set_target(target)
        steps = 0
        while True:
            current = configuration.get_transform_frame_to_world(tip)
            err = target.actInv(current)
            if np.linalg.norm(err.translation) <= ptol and np.linalg.norm(pin.log3(err.rotation)) <= atol:
                return configuration.q, steps, True
            if steps >= max_iter:
                return configuration.q, steps, False
            try:
                velocity = pink.solve_ik(configuration, tasks, dt, solver=qp_solver)
            except (pink.PinkError, ValueError) as e:
                log(f"pink: solve_ik failed after {steps} steps: {type(e).__name__}: {e}")
                return configuration.q, steps, False
            configuration.integrate_inplace(velocity, dt)
            steps += 1

    solve(targets[0])  # warm-up, untimed
    qs, ms, iters, ok = [], [], [], 0
    for target in targets:
        t = time.perf_counter()
        q, steps, _ = solve(target)
        ms.append((time.perf_counter() - t) * 1e3)
        qs.append(q[idx].tolist())
        iters.append(steps)

    # Sanity check with pinocchio's FK, independent of the loop's own stopping test.
    for q, target in zip(qs, targets):
        pin.framesForwardKinematics(model, data, to_model_q(q))
        T = data.oMf[model.getFrameId(tip)]
        ok += all_within(pose_errors(T.translation, T.rotation, target.translation, target.rotation), ptol, atol)
    return {"solver": "pink", "version": metadata.version("pin-pink"), "qp_solver": qp_solver,
            "q": qs, "ms": ms, "iterations": iters}, ok


def load_pinocchio_model(pin, urdf):
    """pinocchio's model of the URDF. Pinocchio ignores <mimic> by default (the mimic finger
    becomes an independent joint, locked afterwards anyway); should a build reject the tag,
    retry on a temporary copy without any <mimic> element."""
    try:
        return pin.buildModelFromUrdf(urdf)
    except Exception as first:  # noqa: BLE001 - pinocchio raises plain RuntimeError/ValueError
        tree = parse_urdf(urdf)
        mimics = [(j, m) for j in tree.getroot().findall("joint") for m in j.findall("mimic")]
        if not mimics:
            raise InputError(f"pinocchio cannot load {urdf}: {first}")
        for joint, mimic in mimics:
            joint.remove(mimic)
        path = write_temp_urdf(tree)
        try:
            log(f"pink: pinocchio rejected {urdf} ({first}); retrying without <mimic> tags")
            return pin.buildModelFromUrdf(path)
        except Exception as e:  # noqa: BLE001
            raise InputError(f"pinocchio cannot load {urdf}: {e}")
        finally:
            os.unlink(path)


# ----------------------------------------------------------------------------- ikpy

def run_ikpy(spec):
    try:
        import ikpy
        from ikpy.chain import Chain
    except ImportError as e:
        raise InputError(f"{e}; create the venv with scripts/setup-ik-baselines.sh")

    base, tip, names = spec["base_link"], spec["tip_link"], spec["joint_names"]
    tree = parse_urdf(spec["urdf"])
    root = tree.getroot()
    chain_joints = urdf_chain(root, base, tip)
    chain_names = [j.get("name") for j in chain_joints]
    for name in names:
        if name not in chain_names:
            raise InputError(f"joint '{name}' of joint_names is not on the URDF path {base} -> {tip} "
                             f"({', '.join(chain_names)})")
        jtype = chain_joints[chain_names.index(name)].get("type")
        if jtype not in ("revolute", "prismatic", "continuous"):
            raise InputError(f"joint '{name}' is of type '{jtype}', not revolute/prismatic/continuous")

    # ikpy follows the first child joint of each link, which at tool0 is the gripper branch,
    # not tcp_joint. Give it a temporary URDF holding only the base -> tip path (which also
    # drops the fingers and their <mimic>), and the explicit link/joint path as base_elements.
    path_tree = ET.ElementTree(ET.Element("robot", {"name": root.get("name", "robot")}))
    links = {l.get("name"): l for l in root.findall("link")}
    path_links = [base] + [j.find("child").get("link") for j in chain_joints]
    for name in path_links:
        path_tree.getroot().append(copy.deepcopy(links[name]))
    base_elements = [base]
    for joint in chain_joints:
        path_tree.getroot().append(copy.deepcopy(joint))
        base_elements += [joint.get("name"), joint.find("child").get("link")]
    urdf_path = write_temp_urdf(path_tree)
    try:
        # ikpy's links: its origin link, then one per URDF joint of the path. symbolic=True
        # (ikpy's default: sympy-lambdified link matrices) is ~2.5x faster here than False.
        mask = [False] + [n in names for n in chain_names]
        chain = Chain.from_urdf_file(urdf_path, base_elements=base_elements,
                                     active_links_mask=mask, symbolic=True, name="arm")
    finally:
        os.unlink(urdf_path)
    link_names = [l.name for l in chain.links]
    if link_names[1:] != chain_names:
        raise InputError(f"ikpy parsed the chain {link_names[1:]}, expected {chain_names}")
    idx = [link_names.index(n) for n in names]

    full0 = np.zeros(len(chain.links))
    full0[idx] = spec["q0"]
    bounds = np.array([chain.links[i].bounds for i in idx], dtype=float)
    if np.any(spec["q0"] < bounds[:, 0] - 1e-9) or np.any(spec["q0"] > bounds[:, 1] + 1e-9):
        raise InputError(f"q0 is outside the URDF joint limits {bounds.tolist()}")

    # ikpy returns only the joint vector. To report iterations, hand ikpy's module (only that
    # module: scipy itself is untouched) a least_squares that records the result's njev, the
    # number of Jacobian evaluations = trust-region iterations of scipy's "trf".
    last = {}
    import ikpy.inverse_kinematics as ikpy_ik
    import scipy.optimize
    if getattr(ikpy_ik, "scipy", None) is scipy:
        def least_squares(*args, **kwargs):
            res = scipy.optimize.least_squares(*args, **kwargs)
            last["njev"] = int(res.njev) if res.njev is not None else -1
            return res
        ikpy_ik.scipy = types.SimpleNamespace(optimize=types.SimpleNamespace(
            least_squares=least_squares, minimize=scipy.optimize.minimize))

    def solve(p, R):
        # ikpy's defaults: scipy least_squares (trf) on the position error and the 9 rotation
        # matrix entries (orientation_mode "all"), bounded by the URDF limits.
        last.clear()
        full = chain.inverse_kinematics(target_position=p, target_orientation=R,
                                        orientation_mode="all", initial_position=full0)
        return full, last.get("njev", -1)

    solve(*spec["targets"][0])  # warm-up, untimed
    qs, ms, iters, ok = [], [], [], 0
    ptol, atol = float(spec["position_tolerance"]), float(spec["angle_tolerance"])
    for p, R in spec["targets"]:
        t = time.perf_counter()
        full, njev = solve(p, R)
        ms.append((time.perf_counter() - t) * 1e3)
        qs.append([float(full[i]) for i in idx])
        iters.append(njev)
        T = chain.forward_kinematics(full)  # sanity check with ikpy's own FK
        ok += all_within(pose_errors(T[:3, 3], T[:3, :3], p, R), ptol, atol)
    return {"solver": "ikpy", "version": ikpy.__version__, "qp_solver": None,
            "q": qs, "ms": ms, "iterations": iters}, ok


def all_within(errors, ptol, atol):
    return errors[0] <= ptol and errors[1] <= atol


# ----------------------------------------------------------------------------- main

def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--input", required=True, help="input JSON file (see the module doc)")
    parser.add_argument("--solver", required=True, choices=["pink", "ikpy"])
    parser.add_argument("--qp-solver", default=DEFAULT_QP_SOLVER,
                        help=f"pink's qpsolvers backend (default {DEFAULT_QP_SOLVER})")
    args = parser.parse_args(argv)
    try:
        spec = load_input(args.input)
        if args.solver == "pink":
            result, ok = run_pink(spec, args.qp_solver)
        else:
            result, ok = run_ikpy(spec)
    except InputError as e:
        log(f"error: {e}")
        return 2
    n = len(result["q"])
    ms = np.array(result["ms"])
    log(f"{result['solver']} {result['version']}"
        + (f" ({result['qp_solver']})" if result["qp_solver"] else "")
        + f": {ok}/{n} within {spec['position_tolerance']} m / {math.degrees(spec['angle_tolerance']):.3g} deg"
        + f" by its own FK; median {np.median(ms):.2f} ms, p95 {np.percentile(ms, 95):.2f} ms")
    print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
