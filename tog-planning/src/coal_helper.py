"""Batched distance queries for tog-planning's coal backend (embedded in the crate).

`proximities(flat)` takes 22 floats per query: for each of the two shapes its kind
(0 box, 1 cylinder, 2 capsule, 3 sphere), three size parameters (box: half extents;
cylinder and capsule: radius, length, unused; sphere: radius, unused, unused) and its
pose (x, y, z, qw, qx, qy, qz). It returns 10 floats per query: the signed distance,
the witness point on each shape and the normal from the first to the second.
"""

import coal
import numpy as np

_req = coal.DistanceRequest()
_req.enable_signed_distance = True
_req.enable_nearest_points = True
# coal's defaults (1e-6) leave micrometre errors on curved shapes; primitives afford more
_req.gjk_tolerance = 1e-10
_req.epa_tolerance = 1e-10
_req.gjk_max_iterations = 512
_req.epa_max_iterations = 256
_cache = {}


def _shape(kind, a, b, c):
    key = (kind, a, b, c)
    s = _cache.get(key)
    if s is None:
        if kind == 0:
            s = coal.Box(2 * a, 2 * b, 2 * c)
        elif kind == 1:
            s = coal.Cylinder(a, b)
        elif kind == 2:
            s = coal.Capsule(a, b)
        elif kind == 3:
            s = coal.Sphere(a)
        else:
            raise ValueError(f"unknown shape kind {kind}")
        if len(_cache) > 4096:
            _cache.clear()
        _cache[key] = s
    return s


def _tf(p):
    q = coal.Quaternion(p[3], p[4], p[5], p[6])
    return coal.Transform3s(q, np.array(p[:3]))


def proximities(flat):
    data = np.asarray(flat, dtype=float).reshape(-1, 22)
    out = np.empty((len(data), 10))
    for i, row in enumerate(data):
        sa = _shape(int(row[0]), row[1], row[2], row[3])
        sb = _shape(int(row[11]), row[12], row[13], row[14])
        res = coal.DistanceResult()
        d = coal.distance(sa, _tf(row[4:11]), sb, _tf(row[15:22]), _req, res)
        out[i, 0] = d
        out[i, 1:4] = res.getNearestPoint1()
        out[i, 4:7] = res.getNearestPoint2()
        out[i, 7:10] = res.normal
    return out.ravel().tolist()


def version():
    return coal.__version__
