"""One PyBullet world: plane, object and gripper, built once and reset between grasps.

Physics notes (PyBullet defaults that GPNet relied on too):

* the object's collision shape is a compound of convex hulls, one per part of its
  convex decomposition (as PyBullet builds GPNet's ``processed/*.obj``: one hull per
  ``o`` group), or the convex hull of its mesh when no parts are given; Bullet's 1 mm
  collision margin surrounds it, so the object settles ~1 mm above z = 0;
* contact friction is the product of the two bodies' coefficients: 0.5 x 0.5 = 0.25
  between finger and object (the antipodal sampler's friction coefficient);
* contact pairs are sorted (``deterministicOverlappingPairs``), so that with the rest
  state restored a grasp's outcome does not depend on the grasps run before it.
"""
from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass

import numpy as np
import pybullet as pb
import trimesh

from l2g.sim.gripper import Gripper, create_gripper

GRAVITY = -9.8
TIME_STEP = 1.0 / 240.0          # PyBullet's default, as GPNet
FRICTION = (0.5, 0.1, 0.1)       # lateral, spinning, rolling: object and fingers
DEFAULT_INERTIA = 0.001          # GPNet's URDFs: diagonal inertia 0.001
_SETTLE_STEPS = 120              # let the object come to rest before saving the state
SOLVER_ITERATIONS = 50           # PyBullet's default (contact solver iterations per step)


@dataclass(frozen=True)
class ObjectSpec:
    """What the simulator needs of an object (small and picklable).

    ``parts`` are the vertex arrays of the convex parts the collision shape is built
    from (one hull each), in the object frame; ``com`` the centre of mass.
    """

    parts: tuple
    mass: float
    com: np.ndarray
    inertia: float = DEFAULT_INERTIA

    @property
    def hull(self) -> np.ndarray:
        """Every part's vertices (their convex hull is the object's)."""
        return np.vstack(self.parts)


def _check_parts(parts) -> tuple:
    out = []
    for k, p in enumerate(parts):
        v = np.asarray(p.vertices if isinstance(p, trimesh.Trimesh) else p, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4:
            raise ValueError(f"convex part {k} must be (k >= 4, 3) vertices, got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"convex part {k} has non-finite vertices")
        out.append(v)
    if not out:
        raise ValueError("no convex parts given")
    return tuple(out)


def object_spec(mesh: trimesh.Trimesh | None, mass: float | None = None,
                inertia: float = DEFAULT_INERTIA, parts=None) -> ObjectSpec:
    """ObjectSpec of an object resting in its frame on z = 0.

    ``parts``: its convex decomposition (vertex arrays or meshes), None = one part,
    the mesh's convex hull.  ``mass`` None = GPNet's convention: mass numerically
    equal to twice the volume in m^3.  Volume and centre of mass are the mesh's when
    it is watertight, else summed over the parts' hulls (``mesh`` may then be None).
    """
    if mesh is not None:
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise ValueError("object mesh is empty or not a triangle mesh")
        if not np.all(np.isfinite(mesh.vertices)):
            raise ValueError("object mesh has non-finite vertices")
    if parts is None:
        if mesh is None:
            raise ValueError("object_spec needs a mesh or its convex parts")
        parts = [mesh.convex_hull.vertices]
    parts = _check_parts(parts)
    if mesh is not None and mesh.is_watertight and mesh.volume > 0:
        volume, com = float(mesh.volume), np.asarray(mesh.center_mass, float)
    else:
        hulls = [trimesh.Trimesh(p).convex_hull for p in parts]
        vols = np.array([h.volume for h in hulls])
        volume = float(vols.sum())
        com = (np.sum([v * h.center_mass for v, h in zip(vols, hulls)], axis=0) / volume
               if volume > 0 else np.zeros(3))
    if not volume > 0:
        raise ValueError("object mesh has no volume")
    if mass is None:
        mass = 2.0 * volume
    if not (np.isfinite(mass) and mass > 0):
        raise ValueError(f"object mass must be positive, got {mass}")
    return ObjectSpec(parts, float(mass), com, float(inertia))


class World:
    """A DIRECT PyBullet client holding plane, object (at rest) and gripper.

    ``reset()`` brings everything back to the saved rest state, bit for bit, so that a
    grasp's verdict does not depend on the grasps simulated before it.
    """

    def __init__(self, spec: ObjectSpec, solver_iterations: int = SOLVER_ITERATIONS):
        self.spec = spec
        self.client = c = pb.connect(pb.DIRECT)
        pb.setGravity(0, 0, GRAVITY, physicsClientId=c)
        pb.setTimeStep(TIME_STEP, physicsClientId=c)
        # Sorted contact pairs: a grasp's outcome must not depend on what ran before.
        pb.setPhysicsEngineParameter(deterministicOverlappingPairs=1,
                                     numSolverIterations=int(solver_iterations), physicsClientId=c)
        self.plane = pb.createMultiBody(
            0.0, pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c), physicsClientId=c)
        self.object = create_object(c, spec)
        self.gripper: Gripper = create_gripper(c, FRICTION)
        for _ in range(_SETTLE_STEPS):
            pb.stepSimulation(physicsClientId=c)
        self._state = pb.saveState(physicsClientId=c)

    def reset(self) -> None:
        pb.restoreState(self._state, physicsClientId=self.client)
        # Contact manifolds of the last grasp survive restoreState; a collision pass
        # with the gripper parked drops them, so no warm start carries over.
        pb.performCollisionDetection(physicsClientId=self.client)

    def step(self) -> None:
        pb.stepSimulation(physicsClientId=self.client)

    def close(self) -> None:
        if self.client is not None:
            pb.disconnect(self.client)
            self.client = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


def create_object(client: int, spec: ObjectSpec) -> int:
    if len(spec.parts) == 1:
        shape = pb.createCollisionShape(pb.GEOM_MESH, vertices=spec.parts[0].tolist(),
                                        physicsClientId=client)
    else:
        # PyBullet builds one convex hull per ``o`` group of an OBJ file (as for GPNet's
        # processed meshes); createCollisionShape takes no vertex lists for compounds.
        # PyBullet caches OBJ files by name: the name is the content's hash.
        from l2g.objects.decompose import parts_obj_text
        text = parts_obj_text(spec.parts)
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, hashlib.sha1(text.encode()).hexdigest() + ".obj")
            with open(path, "w") as f:
                f.write(text)
            shape = pb.createCollisionShape(pb.GEOM_MESH, fileName=path, physicsClientId=client)
    body = pb.createMultiBody(spec.mass, shape, basePosition=[0, 0, 0],
                              baseInertialFramePosition=spec.com.tolist(),
                              physicsClientId=client)
    lateral, spinning, rolling = FRICTION
    pb.changeDynamics(body, -1, lateralFriction=lateral, spinningFriction=spinning,
                      rollingFriction=rolling, localInertiaDiagonal=[spec.inertia] * 3,
                      activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING,
                      physicsClientId=client)
    return body
