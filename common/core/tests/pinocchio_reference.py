#!/usr/bin/env python3
"""Reference values from Pinocchio for the comparison test `pinocchio.rs`.

Reads one JSON object on stdin:
  {"urdf": PATH, "base": LINK, "tip": LINK, "joints": [NAME, ...],
   "states": [{"q": [...], "qd": [...], "qdd": [...]}, ...]}
builds the URDF with Pinocchio, locks every joint not in "joints" at zero
(buildReducedModel), and writes one JSON object on stdout:
  {"base_rotation": 3x3 (world_from_base), "results": [{"mass_matrix", "rnea",
   "gravity", "jacobian" (6xn, base frame, tip origin), "tip_pose" (4x4,
   base frame)}, ...]}
Continuous joints take angles in the input; Pinocchio's (cos, sin) form is
built here.

`--robots-dir` prints where the example-robot-data package put its URDFs.
"""
import json
import os
import site
import sys


def robots_dir():
    for base in site.getsitepackages() + [site.getusersitepackages()]:
        d = os.path.join(base, "cmeel.prefix", "share", "example-robot-data", "robots")
        if os.path.isdir(d):
            return d
    raise SystemExit("example-robot-data is not installed (pip install example-robot-data)")


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--robots-dir":
        print(robots_dir())
        return
    import numpy as np
    import pinocchio as pin

    req = json.load(sys.stdin)
    full = pin.buildModelFromUrdf(req["urdf"])
    chain = req["joints"]
    lock = [j for j in range(1, full.njoints) if full.names[j] not in chain]
    model = pin.buildReducedModel(full, lock, pin.neutral(full))
    names = list(model.names)[1:]
    if names != chain:
        raise SystemExit(f"joint order differs: pinocchio {names} vs {chain}")
    data = model.createData()
    base_id = model.getFrameId(req["base"])
    tip_id = model.getFrameId(req["tip"])

    def to_pin_q(theta):
        q = []
        for j in range(1, model.njoints):
            if model.joints[j].nq == 2:
                q += [np.cos(theta[j - 1]), np.sin(theta[j - 1])]
            else:
                q.append(theta[j - 1])
        return np.array(q)

    out = []
    world_from_base = None
    for s in req["states"]:
        q = to_pin_q(s["q"])
        v = np.array(s["qd"])
        a = np.array(s["qdd"])
        pin.framesForwardKinematics(model, data, q)
        w_b = data.oMf[base_id].copy()
        w_t = data.oMf[tip_id].copy()
        world_from_base = w_b.rotation
        r_t = w_b.rotation.T
        jac = pin.computeFrameJacobian(model, data, q, tip_id, pin.LOCAL_WORLD_ALIGNED)
        jac_b = np.vstack([r_t @ jac[:3], r_t @ jac[3:]])
        m = pin.crba(model, data, q)
        m = np.triu(m) + np.triu(m, 1).T
        tau = pin.rnea(model, data, q, v, a)
        g = pin.computeGeneralizedGravity(model, data, q)
        out.append({
            "mass_matrix": m.tolist(),
            "rnea": tau.tolist(),
            "gravity": g.tolist(),
            "jacobian": jac_b.tolist(),
            "tip_pose": (w_b.inverse() * w_t).homogeneous.tolist(),
        })
    json.dump({"base_rotation": np.asarray(world_from_base).tolist(), "results": out}, sys.stdout)


if __name__ == "__main__":
    main()
