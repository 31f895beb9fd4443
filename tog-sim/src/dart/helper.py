"""TOG's side of the DART bridge: coarse calls only (a whole scene per call), JSON in and
out, so Rust never pays for per-body Python round trips. Loaded by tog-sim from its
embedded copy; not a public Python API."""

import json
import os
import shutil
import tempfile

import dartpy as dart
import numpy as np

DART_VERSION = "6.20"


def _convex_mesh(part, workdir, index):
    """A MeshShape for a convex piece. dartpy 6.20 cannot build an aiScene from Python,
    so the hull goes through an OBJ file and DART's URDF loader."""
    path = os.path.join(workdir, f"piece_{index}.obj")
    with open(path, "w") as f:
        for v in part["vertices"]:
            f.write(f"v {v[0]!r} {v[1]!r} {v[2]!r}\n")
        for t in part["faces"]:
            f.write(f"f {t[0] + 1} {t[1] + 1} {t[2] + 1}\n")
    urdf = (
        '<robot name="piece"><link name="piece"><collision><geometry>'
        f'<mesh filename="{path}"/></geometry></collision></link></robot>'
    )
    skel = dart.utils.DartLoader().parseSkeletonString(urdf, dart.common.Uri("file://" + workdir + "/"))
    return skel.getBodyNode(0).getShapeNode(0).getShape()


def _shape(kind, dims):
    if kind == "box":
        return dart.dynamics.BoxShape([2.0 * h for h in dims["half_extents"]])
    if kind == "cylinder":
        return dart.dynamics.CylinderShape(dims["radius"], 2.0 * dims["half_height"])
    if kind == "sphere":
        return dart.dynamics.SphereShape(dims["radius"])
    if kind == "capsule":
        return dart.dynamics.CapsuleShape(dims["radius"], 2.0 * dims["half_height"])
    raise ValueError(f"unknown shape kind {kind!r}")


def _attach(body, shape, offset, friction):
    node = body.createShapeNode(shape)
    node.setRelativeTransform(dart.math.Isometry3(offset))
    _decorate(node, friction)


def _decorate(node, friction):
    node.createVisualAspect()
    node.createCollisionAspect()
    dyn = node.createDynamicsAspect()
    dyn.setFrictionCoeff(friction)
    dyn.setRestitutionCoeff(0.0)


def _world(spec):
    world = dart.simulation.World()
    # ODE settles primitives and convex meshes without measurable penetration (Bullet's
    # and FCL's mesh paths let boxes sink centimetres into hulls); set before any shape.
    detector = {"bullet": dart.collision.BulletCollisionDetector, "ode": dart.collision.OdeCollisionDetector}[
        spec.get("detector", "ode")
    ]
    world.getConstraintSolver().setCollisionDetector(detector())
    world.setGravity([0.0, 0.0, spec["gravity"]])
    world.setTimeStep(spec["dt"])
    table = dart.dynamics.Skeleton("table")
    joint, body = table.createWeldJointAndBodyNodePair()
    half = spec["table"]["half_extents"]
    _decorate(body.createShapeNode(dart.dynamics.BoxShape([2.0 * h for h in half])), spec["table"]["friction"])
    offset = dart.math.Isometry3()
    offset.set_translation([0.0, 0.0, -half[2]])
    joint.setTransformFromParentBodyNode(offset)
    world.addSkeleton(table)
    skels = []
    workdir = tempfile.mkdtemp(prefix="tog_sim_dart_")
    mesh_count = 0
    for i, obj in enumerate(spec["objects"]):
        skel = dart.dynamics.Skeleton(f"object_{i}")
        joint, body = skel.createFreeJointAndBodyNodePair()
        for part in obj["parts"]:
            if part["kind"] == "convex":
                shape = _convex_mesh(part, workdir, mesh_count)
                mesh_count += 1
                _attach(body, shape, np.array(part["offset"]).reshape(4, 4), obj["friction"])
            elif part["kind"] == "capsule" and spec.get("detector") == "ode":
                # ODE's capsules sink; a capsule is exactly a cylinder and two balls
                r, hh = part["dims"]["radius"], part["dims"]["half_height"]
                off = np.array(part["offset"]).reshape(4, 4)
                _attach(body, _shape("cylinder", part["dims"]), off, obj["friction"])
                for s in (-1.0, 1.0):
                    m = np.eye(4); m[2, 3] = s * hh
                    _attach(body, dart.dynamics.SphereShape(r), off @ m, obj["friction"])
            else:
                _attach(body, _shape(part["kind"], part["dims"]), np.array(part["offset"]).reshape(4, 4), obj["friction"])
        # mass properties come from tog-sim (parry), exact for convex pieces; DART's own
        # MeshShape inertia is that of the bounding box
        inertia = np.array(obj["inertia"]).reshape(3, 3)
        body.setInertia(dart.dynamics.Inertia(obj["mass"], obj["com"], inertia))
        # rolling resistance: viscous damping on the free joint's rotational dofs with time
        # constant `rolling_time` for the object rolling on its outermost point, so balls and
        # lying cylinders come to rest instead of rolling off the table
        tau = spec.get("rolling_time")
        if tau:
            damping = (float(np.linalg.eigvalsh(inertia).max()) + obj["mass"] * obj["reach"] ** 2) / tau
            for dof in range(3):
                joint.setDampingCoefficient(dof, damping)
        pose = dart.math.Isometry3(np.array(obj["pose"]).reshape(4, 4))
        skel.setPositions(dart.dynamics.FreeJoint.convertToPositions(pose))
        world.addSkeleton(skel)
        skels.append(skel)
    shutil.rmtree(workdir, ignore_errors=True)  # assimp has read the meshes
    return world, skels


def settle(spec_json):
    """Drops the objects, steps until everything has been calm for `calm_time` seconds
    (or `max_time` passes) and returns the final poses, row-major 4x4 each."""
    spec = json.loads(spec_json)
    world, skels = _world(spec)
    dt = spec["dt"]
    steps_per_check = max(1, int(spec["check_every"]))
    calm_needed = spec["calm_time"]
    calm = 0.0
    time = 0.0
    limit = [h + 0.05 for h in spec["table"]["half_extents"][:2]]
    max_lin = max_ang = float("inf")
    while time < spec["max_time"]:
        for _ in range(steps_per_check):
            world.step()
        time += steps_per_check * dt
        max_lin = max_ang = 0.0
        for s in skels:
            p = np.asarray(s.getPositions())
            if abs(p[3]) > limit[0] or abs(p[4]) > limit[1] or p[5] < -0.05:
                continue  # off the table: falling forever, not part of the pile
            v = np.asarray(s.getVelocities())
            max_ang = max(max_ang, float(np.abs(v[:3]).max()))
            max_lin = max(max_lin, float(np.abs(v[3:]).max()))
        if max_lin < spec["lin_tol"] and max_ang < spec["ang_tol"]:
            calm += steps_per_check * dt
            if calm >= calm_needed:
                break
        else:
            calm = 0.0
    poses = [s.getBodyNode(0).getWorldTransform().matrix().reshape(-1).tolist() for s in skels]
    speeds = [float(np.abs(np.asarray(s.getVelocities())).max()) for s in skels]
    return json.dumps(
        {
            "time": time,
            "at_rest": calm >= calm_needed,
            "max_linear_speed": max_lin,
            "max_angular_speed": max_ang,
            "poses": poses,
            "speeds": speeds,
        }
    )


def _robot(urdf):
    """A robot skeleton from URDF text, its root welded to the world."""
    loader = dart.utils.DartLoader()
    options = dart.utils.DartLoader.Options()
    options.mDefaultRootJointType = dart.utils.DartLoader.RootJointType.FIXED
    loader.setOptions(options)
    skel = loader.parseSkeletonString(urdf, dart.common.Uri("file:///"))
    if skel is None:
        raise ValueError("DART could not parse the URDF")
    return skel


def robot_kinematics(spec_json):
    """Loads a URDF robot (root welded), sets joint positions by name and returns its
    degrees of freedom (name, limits, whether DART made it a mimic actuator) and the world
    transforms of the asked links, row-major 4x4 each."""
    spec = json.loads(spec_json)
    skel = _robot(spec["urdf"])
    dofs = []
    for i in range(skel.getNumDofs()):
        d = skel.getDof(i)
        joint = skel.getJoint(d.getName())
        dofs.append(
            {
                "name": d.getName(),
                "lower": float(d.getPositionLowerLimit()),
                "upper": float(d.getPositionUpperLimit()),
                "velocity": float(d.getVelocityUpperLimit()),
                "mimic": joint.getActuatorType() == dart.dynamics.ActuatorType.MIMIC,
            }
        )
    poses = []
    for q in spec["configurations"]:
        for name, value in q.items():
            skel.getDof(name).setPosition(float(value))
        poses.append(
            {
                name: skel.getBodyNode(name).getWorldTransform().matrix().reshape(-1).tolist()
                for name in spec["links"]
            }
        )
    return json.dumps({"dofs": dofs, "poses": poses, "bodies": skel.getNumBodyNodes()})


def _interp(times, rows, t):
    """Linear interpolation of rows (one per time) at t, clamped to the ends."""
    if t <= times[0]:
        return np.asarray(rows[0])
    if t >= times[-1]:
        return np.asarray(rows[-1])
    k = int(np.searchsorted(times, t, side="right")) - 1
    u = (t - times[k]) / (times[k + 1] - times[k])
    return (1.0 - u) * np.asarray(rows[k]) + u * np.asarray(rows[k + 1])


def _body_owner(shape_frame):
    node = shape_frame.asShapeNode()
    return node.getBodyNodePtr() if node is not None else None


def _torsion(target, fingers, axis_local, twist, limit, dt):
    """Applies, for the next step, the soft-finger torque about the closing axis that
    holds the target's twist relative to the fingers (a spring-damper whose damping
    removes half the relative spin a step and whose spring acts over 20 ms, on the
    target's moment about the axis), up to `limit`; beyond it the target slides at the
    limit. The fingers take the reaction. Returns the twist the spring holds, rad."""
    a = fingers[0].getWorldTransform().rotation() @ axis_local
    spin = float(a @ (target.getAngularVelocity() - fingers[0].getAngularVelocity()))
    rot = target.getWorldTransform().rotation()
    moment = float(a @ (rot @ target.getInertia().getMoment() @ rot.T) @ a)
    kd = 0.5 * moment / dt
    kp = kd / 0.02
    twist += spin * dt
    tau = -(kp * twist + kd * spin)
    if abs(tau) > limit:
        tau = float(np.copysign(limit, tau))
        twist = -(tau + kd * spin) / kp
    target.addExtTorque(tau * a)
    for f in fingers:
        f.addExtTorque(-tau / len(fingers) * a)
    return twist


def execute(spec_json):
    """Runs a joint trajectory on the robot in a scene: velocity servos with position
    feedback on every arm joint, force-limited servos on the fingers (both commanded to
    the trajectory's opening), then holds the last waypoint for `hold_time`. Reports, per
    phase, the robot's first contact with anything but the target, each finger's first
    push on the target from the close on (how far its contact normal points off the
    closing axis), the objects' heights over time, and what sits between the fingers at
    the end."""
    spec = json.loads(spec_json)
    world, skels = _world(spec)
    r = spec["robot"]
    robot = _robot(r["urdf"])
    robot.getRootJoint().setTransformFromParentBodyNode(
        dart.math.Isometry3(np.array(r["base_pose"]).reshape(4, 4))
    )
    for b in range(robot.getNumBodyNodes()):
        body = robot.getBodyNode(b)
        for k in range(body.getNumShapeNodes()):
            node = body.getShapeNode(k)
            dyn = node.getDynamicsAspect() or node.createDynamicsAspect()
            dyn.setFrictionCoeff(r["friction"])
            dyn.setRestitutionCoeff(0.0)
    names = r["joint_names"]
    dofs = [robot.getDof(n) for n in names]
    fingers = [robot.getDof(n) for n in r["finger_joints"]]
    finger_index = names.index(r["finger_joints"][0])
    for d, q in zip(dofs, r["q0"]):
        d.setPosition(float(q))
    for f in fingers:
        f.setPosition(float(r["q0"][finger_index]))
    # every joint a servo; the mimic finger stays DART's mimic (the 2F-85's linkage keeps
    # the fingers symmetric; two independent force-limited fingers drift together until
    # one hits its stop) with a stiff coupling, and the driven finger squeezes with its
    # force limit
    mimic = fingers[1]
    for d in dofs:
        robot.getJoint(d.getName()).setActuatorType(dart.dynamics.ActuatorType.SERVO)
    for d, limit in zip(dofs, r["effort"]):
        d.setForceLowerLimit(-limit)
        d.setForceUpperLimit(limit)
    fingers[0].setForceLowerLimit(-r["finger_force"])
    fingers[0].setForceUpperLimit(r["finger_force"])
    mimic.setForceLowerLimit(-r["mimic_force"])
    mimic.setForceUpperLimit(r["mimic_force"])
    world.addSkeleton(robot)
    traj = spec["trajectory"]
    times = np.asarray(traj["times"])
    traj_q = np.asarray(traj["positions"], dtype=float)
    traj_v = np.asarray(traj["velocities"], dtype=float)
    phases = traj["phases"]
    kp, kp_finger = r["kp"], r["kp_finger"]
    dt = spec["dt"]
    end = times[-1] + spec["hold_time"]
    target = spec["target"]
    base_body = robot.getBodyNode(0)
    robot_bodies = {robot.getBodyNode(b).getName() for b in range(robot.getNumBodyNodes())}
    target_body = skels[target].getBodyNode(0)
    # the robot's links that can touch anything (not the base on its table): a step's
    # contacts are read only when one of them is in collision (most steps of an episode
    # have none, and reading ~30 resting contacts through dartpy costs more than the step)
    watched = [
        robot.getBodyNode(b)
        for b in range(robot.getNumBodyNodes())
        if robot.getBodyNode(b).getNumShapeNodes() > 0 and robot.getBodyNode(b).getName() != base_body.getName()
    ]
    # soft-finger torsion (the pads' contact patches resist twisting about the closing
    # axis, which DART's point contacts do not): while both fingers touch the target, a
    # torque about that axis holds the target's twist relative to the fingers, a stiff
    # spring-damper up to `torsion_per_newton` × the pads' normal forces on the target
    # (the last step's contact forces), beyond which it slides at that limit
    torsion_per_newton = float(r["torsion_per_newton"])
    finger_bodies = [robot.getBodyNode(name) for name in r["finger_links"]]
    finger_axis = np.asarray(r["finger_axis"], dtype=float)
    twist = 0.0
    first_contact = {}
    first_touch = {}
    heights = []
    record = bool(spec.get("record", False))
    record_every = max(1, int(spec.get("record_every", 20)))
    frames = []
    step = 0
    t = 0.0
    closing = False
    z0 = [float(s.getBodyNode(0).getWorldTransform().translation()[2]) for s in skels]
    while t < end:
        q_des = _interp(times, traj_q, t)
        v_des = _interp(times, traj_v, t) if t <= times[-1] else np.zeros(len(names))
        for i, d in enumerate(dofs):
            if i == finger_index:
                continue
            d.setCommand(float(v_des[i] + kp * (q_des[i] - d.getPosition())))
        if closing:
            # from the close on, the finger closes until the object stops it and then
            # squeezes with its force limit, as the real gripper does
            fingers[0].setCommand(-r["close_speed"])
        else:
            fingers[0].setCommand(float(v_des[finger_index] + kp_finger * (q_des[finger_index] - fingers[0].getPosition())))
        world.step()
        t += dt
        step += 1
        k = min(int(np.searchsorted(times, t, side="right")) - 1, len(phases) - 1)
        phase = phases[max(k, 0)] if t <= times[-1] else "hold"
        closing = closing or phase == "close"
        result = world.getLastCollisionResult()
        touched = any(result.inCollision(b) for b in watched)
        on_target = {}
        for c in result.getContacts() if touched else ():
            b1 = _body_owner(c.collisionObject1.getShapeFrame())
            b2 = _body_owner(c.collisionObject2.getShapeFrame())
            if b1 is None or b2 is None:
                continue
            n1, n2 = b1.getName(), b2.getName()
            s1, s2 = b1.getSkeleton().getName(), b2.getSkeleton().getName()
            if s1 == robot.getName() and s2 == robot.getName():
                continue
            if s2 == robot.getName():
                n1, n2, s1, s2, b1, b2 = n2, n1, s2, s1, b2, b1
            if s1 != robot.getName() or b1.getName() == base_body.getName():
                continue
            if b2.getName() == target_body.getName() and s2 == skels[target].getName():
                if n1 in r["finger_links"]:
                    push = abs(float(np.dot(c.force, c.normal)))
                    on_target[n1] = on_target.get(n1, 0.0) + push
                    if closing and push > 1e-3 and n1 not in first_touch:
                        # the pad's first push on the target from the close on: how far
                        # off the finger's closing axis the contact normal points
                        axis = b1.getWorldTransform().rotation() @ finger_axis
                        cos = abs(float(np.dot(c.normal, axis))) / max(float(np.linalg.norm(c.normal)), 1e-12)
                        first_touch[n1] = {"time": t, "angle_deg": float(np.degrees(np.arccos(min(cos, 1.0)))), "force": push}
                continue
            first_contact.setdefault(phase, {"link": n1, "with": s2, "time": t})
        if torsion_per_newton > 0.0 and len(on_target) == len(finger_bodies):
            limit = torsion_per_newton * sum(on_target.values())
            twist = _torsion(target_body, finger_bodies, finger_axis, twist, limit, dt)
        else:
            twist = 0.0
        if step % record_every == 0:
            if record:
                frames.append(
                    {
                        "time": t,
                        "q": [d.getPosition() for d in dofs],
                        "objects": [s.getBodyNode(0).getWorldTransform().matrix().reshape(-1).tolist() for s in skels],
                    }
                )
            heights.append([float(s.getBodyNode(0).getWorldTransform().translation()[2]) for s in skels])
    # what is between the fingers: each object's contact with both finger bodies now
    touching = {}
    for c in world.getLastCollisionResult().getContacts():
        b1 = _body_owner(c.collisionObject1.getShapeFrame())
        b2 = _body_owner(c.collisionObject2.getShapeFrame())
        if b1 is None or b2 is None:
            continue
        for a, b in ((b1, b2), (b2, b1)):
            if a.getName() in r["finger_links"] and a.getSkeleton().getName() == robot.getName():
                touching.setdefault(b.getSkeleton().getName(), set()).add(a.getName())
    held = [i for i, s in enumerate(skels) if len(touching.get(s.getName(), ())) >= 2]
    z1 = [float(s.getBodyNode(0).getWorldTransform().translation()[2]) for s in skels]
    return json.dumps(
        {
            "time": t,
            "first_contact": first_contact,
            "first_touch": first_touch,
            "z_start": z0,
            "z_end": z1,
            "z_max": np.max(np.asarray(heights), axis=0).tolist() if heights else z1,
            "held": held,
            "finger_positions": [f.getPosition() for f in fingers],
            "frames": frames,
        }
    )
