"""GPNet's grasp-evaluation protocol (DESIGN 2.3): statuses and the two ways to run it.

The protocol pose: a grasp given by its contact midpoint (what annotation produces,
what the models predict) is simulated with the gripper moved ``PROTOCOL_OFFSET`` =
15 mm along its own +z axis, away from the object (:func:`protocol_pose`).  That is
GPNet's protocol: its ``test.py`` moves every prediction ``+0.015 * Z`` before
simulating it, GPNet-simulator's ``--z_move`` does the same, and GPNet's released
annotation centres are these poses (``get_contact_cos.py`` recovers the contacts
with ``-0.015 * Z``).  :func:`l2g.sim.simulate_grasps` applies it (``offset=``).

Both modes run the same protocol on the same gripper and object model:

1. place the open gripper at the grasp pose; a penetration of the plane deeper than
   2 mm -> COLLIDE_GROUND, else of the object deeper than 2 mm -> COLLIDE_OBJECT;
2. close the fingers until both touch the object; if they never do -> UNTOUCHED;
3. lift the gripper 5 cm along world z; both fingers still touching the object ->
   SUCCESS, otherwise FALLEN.  A phase that does not settle in time -> TIMEOUT.

The gripper always starts fully open (0.085 m), as in GPNet; a grasp's width does
not enter the simulation.

``"fast"`` (default) builds one world per object and restores its saved rest state
before every grasp.  The fingers close together under velocity control (0.3 m/s,
20 N each) until both touch the object, then squeeze for 6 steps with position
targets 1 mm beyond where they touched (like GPNet's last 1 mm step); the gripper
lifts at 0.75 m/s (reached over 6 steps) and holds still for 6 steps before the
verdict.  These speeds and step counts (before: 0.15 m/s closing, 8 squeeze steps,
0.25 m/s lift, 12 hold steps) make a physics-decided grasp ~2x faster and change
~1 % of its verdicts; the grip limit (2 x 20 N x 0.25 friction) then drops objects
from ~0.8 kg where the reference mode holds them to ~1 kg (GPNet's objects weigh under 1 g).  Every phase has a bounded
number of steps.  With ``precheck`` (default) the placement collisions come from
closest-point queries against the object's convex parts and a grasp whose finger
sweep region stays 2 mm clear of every part is UNTOUCHED, both without stepping;
otherwise the fingers start closing just short of their clearance to the object
and the plane (they would meet nothing before that).  ``precheck=False`` finds
the same verdicts by simulation alone.

``"reference"`` follows GPNet's own, slower procedure: a fresh world for every grasp,
placement contacts from PyBullet's collision detection, closing from 0.084 m to
0.001 m in 1 mm position steps, each run until both fingers move less than 1e-4 m
per step, then a position-controlled lift run until it is within 1e-4 m of +5 cm.
Two details differ from GPNet's code: its "one contact deeper than 3 mm" test is
replaced by one more 1 mm step once both fingers touch (rigid contacts on heavier
objects never sink 3 mm), and the lift's speed limit ramps up to 0.25 m/s over 6
steps (a sudden start makes Bullet drop light objects that a smooth lift holds).
"""
from __future__ import annotations

from enum import IntEnum

import numpy as np
import pybullet as pb

from l2g.geometry import PROTOCOL_OFFSET, protocol_pose  # noqa: F401  (re-exported)
from l2g.sim.gripper import FINGER_TRAVEL, FINGERS, MAX_WIDTH, MIN_WIDTH
from l2g.sim.world import TIME_STEP, ObjectSpec, World


#: Largest plausible offset (m): beyond it the fingers cannot reach the contacts.
MAX_OFFSET = 0.05


def check_offset(offset) -> float:
    """The offset in metres; ValueError when negative, over 5 cm or not a number."""
    try:
        value = float(offset)
    except (TypeError, ValueError):
        raise ValueError(f"offset must be a number of metres, got {offset!r}") from None
    if not (np.isfinite(value) and 0.0 <= value <= MAX_OFFSET):
        raise ValueError(f"offset must be between 0 and {MAX_OFFSET} m (GPNet's protocol: "
                         f"{PROTOCOL_OFFSET}), got {offset!r}")
    return value


class Status(IntEnum):
    SUCCESS = 0
    COLLIDE_GROUND = 1
    COLLIDE_OBJECT = 2
    UNTOUCHED = 3
    FALLEN = 5
    TIMEOUT = 6


MODES = ("fast", "reference")

PENETRATION = 0.002       # placement penetration that counts as a collision (m)
TOUCH_DISTANCE = 0.0      # a contact at most this far apart counts as touching (m)
SWEEP_MARGIN = 0.002      # pre-check: sweep box this far from the hull -> untouched (m)
PRECLOSE_MARGIN = 0.002   # pre-check: fingers start this far short of their clearance (m)
LIFT_HEIGHT = 0.05        # m, along world z
FINGER_FORCE = 20.0       # N, per finger
HOLD_FORCE = 1000.0       # N, the lift joints

# fast mode
CLOSE_SPEED = 0.3         # m/s per finger: fully open to closed in ~34 steps
SQUEEZE_STEPS = 6         # after both fingers touch, before lifting
SQUEEZE_DEPTH = 0.001     # m: finger targets beyond where they touched (one GPNet step)
LIFT_SPEED = 0.75         # m/s
LIFT_RAMP_STEPS = 6       # steps to reach LIFT_SPEED
HOLD_STEPS = 6            # after the lift, before the verdict
FAST_SOLVER_ITERATIONS = 50   # PyBullet's default: 20 would under-solve friction (heavy objects drop)
STALL_SPEED = 1e-3        # m/s: a finger slower than this is not closing any more
STALL_STEPS = 10
LOST_STEPS = 5            # lift: no finger touching for this many steps -> fallen
MAX_CLOSE_STEPS = 240     # closing must end within 1 s

# reference mode
REFERENCE_LIFT_SPEED = 0.25   # m/s, the lift's speed limit
SETTLE_TOL = 1e-4         # m per step
MAX_SETTLE_STEPS = 240
MAX_LIFT_STEPS = 1000


# --------------------------------------------------------------------------- queries
def _min_distance(points) -> float:
    return min((pt[8] for pt in points), default=np.inf)


def placement_collision(world: World, precheck: bool) -> Status | None:
    """COLLIDE_GROUND / COLLIDE_OBJECT for the gripper as placed, else None.

    ``precheck`` uses closest-point queries; otherwise PyBullet's collision detection
    is run (no stepping) and its contact points are read.
    """
    c, body = world.client, world.gripper.body
    if precheck:
        ground = _min_distance(pb.getClosestPoints(body, world.plane, 0.0, physicsClientId=c))
        if ground < -PENETRATION:
            return Status.COLLIDE_GROUND
        obj = _min_distance(pb.getClosestPoints(body, world.object, 0.0, physicsClientId=c))
    else:
        pb.performCollisionDetection(physicsClientId=c)
        ground = _min_distance(pb.getContactPoints(body, world.plane, physicsClientId=c))
        if ground < -PENETRATION:
            return Status.COLLIDE_GROUND
        obj = _min_distance(pb.getContactPoints(body, world.object, physicsClientId=c))
    return Status.COLLIDE_OBJECT if obj < -PENETRATION else None


def sweep_misses_object(world: World) -> bool:
    """True when the region the fingers sweep while closing stays clear of the object."""
    pts = pb.getClosestPoints(world.gripper.sweep, world.object, SWEEP_MARGIN,
                              physicsClientId=world.client)
    return len(pts) == 0


def finger_clearance(world: World) -> float:
    """Distance the open fingers can close together before either could touch
    the object or the plane (m; capped at the full travel)."""
    c, body = world.client, world.gripper.body
    clear = FINGER_TRAVEL
    for link in FINGERS:
        for other in (world.object, world.plane):
            pts = pb.getClosestPoints(body, other, FINGER_TRAVEL, linkIndexA=link,
                                      physicsClientId=c)
            clear = min(clear, _min_distance(pts))
    return max(clear, 0.0)


def fingers_touching(world: World) -> tuple[bool, bool]:
    c, body, obj = world.client, world.gripper.body, world.object
    return tuple(
        _min_distance(pb.getContactPoints(body, obj, link, -1, physicsClientId=c)) <= TOUCH_DISTANCE
        for link in FINGERS)


def _lift_direction(quat_xyzw) -> np.ndarray:
    """World +z expressed in the gripper frame (the lift joints' axes)."""
    rot = np.array(pb.getMatrixFromQuaternion(quat_xyzw)).reshape(3, 3)
    return rot[2, :].copy()   # R^T e_z


# --------------------------------------------------------------------------- fast mode
def grasp_fast(world: World, position, quat_xyzw, precheck: bool = True) -> Status:
    """One grasp in a reusable world (see module docstring)."""
    g = world.gripper
    world.reset()
    g.place(position, quat_xyzw)
    hit = placement_collision(world, precheck)
    if hit is not None:
        return hit
    if precheck:
        if sweep_misses_object(world):
            return Status.UNTOUCHED
        # Both fingers close at the same speed and touch nothing until the first
        # contact, so start them (together) just short of their clearance.
        g.set_fingers(max(finger_clearance(world) - PRECLOSE_MARGIN, 0.0))

    g.hold(HOLD_FORCE)
    g.close_velocity(CLOSE_SPEED, FINGER_FORCE)
    stalled = 0
    for _ in range(MAX_CLOSE_STEPS):
        world.step()
        t1, t2 = fingers_touching(world)
        if t1 and t2:
            break
        q1, q2 = g.finger_positions()
        if q1 >= FINGER_TRAVEL and q2 >= FINGER_TRAVEL:
            return Status.UNTOUCHED
        v1, v2 = g.finger_velocities()
        stalled = stalled + 1 if max(abs(v1), abs(v2)) < STALL_SPEED else 0
        if stalled >= STALL_STEPS:
            return Status.UNTOUCHED
    else:
        return Status.TIMEOUT

    # Squeeze: hold the fingers a little inside the surface they reached (as GPNet's
    # last 1 mm position step does); driving them on at full force would push them
    # through a very light object.
    q1, q2 = g.finger_positions()
    g.close_to(q1 + SQUEEZE_DEPTH, q2 + SQUEEZE_DEPTH, FINGER_FORCE)
    for _ in range(SQUEEZE_STEPS):
        world.step()

    # Lift along world z, speeding up over LIFT_RAMP_STEPS, then hold still.
    direction = _lift_direction(quat_xyzw)
    lifted, lost, i = 0.0, 0, 0
    while lifted < LIFT_HEIGHT - 1e-9:
        speed = min(LIFT_SPEED * (i + 1) / LIFT_RAMP_STEPS, LIFT_SPEED,
                    (LIFT_HEIGHT - lifted) / TIME_STEP)
        g.lift_velocity(speed * direction, HOLD_FORCE)
        world.step()
        lifted += speed * TIME_STEP
        i += 1
        lost = lost + 1 if not any(fingers_touching(world)) else 0
        if lost >= LOST_STEPS:
            return Status.FALLEN
    g.hold(HOLD_FORCE)
    for _ in range(HOLD_STEPS):
        world.step()
    t1, t2 = fingers_touching(world)
    return Status.SUCCESS if t1 and t2 else Status.FALLEN


# --------------------------------------------------------------------------- reference
def _run_until_settled(world: World, read, max_steps: int) -> bool:
    """Step until ``read()`` (an array) changes by less than SETTLE_TOL in one step."""
    prev = read()
    for _ in range(max_steps):
        world.step()
        now = read()
        if np.max(np.abs(now - prev)) < SETTLE_TOL:
            return True
        prev = now
    return False


def grasp_reference(spec: ObjectSpec, position, quat_xyzw) -> Status:
    """One grasp the way GPNet's simulator runs it: fresh world, 1 mm closing steps."""
    with World(spec) as world:
        g = world.gripper
        g.place(position, quat_xyzw)
        hit = placement_collision(world, precheck=False)
        if hit is not None:
            return hit
        g.hold(HOLD_FORCE)
        fingers = lambda: np.array(g.finger_positions())   # noqa: E731
        touched = False
        for width in np.arange(MAX_WIDTH - 0.001, MIN_WIDTH - 1e-9, -0.001):
            g.close_position(float(width), FINGER_FORCE)
            if not _run_until_settled(world, fingers, MAX_SETTLE_STEPS):
                return Status.TIMEOUT
            if all(fingers_touching(world)):
                touched = True
                break
        if not touched:
            return Status.UNTOUCHED
        # GPNet also asks for one contact deeper than 3 mm: its fingers sink into the
        # very light objects as they keep pressing.  Heavier objects never let them
        # sink that far, so press on with one more 1 mm step instead.
        g.close_position(float(width) - 0.001, FINGER_FORCE)
        if not _run_until_settled(world, fingers, MAX_SETTLE_STEPS):
            return Status.TIMEOUT
        target = LIFT_HEIGHT * _lift_direction(quat_xyzw)
        for i in range(MAX_LIFT_STEPS):
            # the speed limit ramps up as in fast mode: a sudden start makes Bullet drop
            # light objects that a smooth lift holds
            g.lift_position(target, HOLD_FORCE,
                            max_velocity=REFERENCE_LIFT_SPEED * min(1.0, (i + 1) / LIFT_RAMP_STEPS))
            world.step()
            if np.max(np.abs(g.lift_positions() - target)) < SETTLE_TOL:
                break
        else:
            return Status.TIMEOUT
        return Status.SUCCESS if all(fingers_touching(world)) else Status.FALLEN


# --------------------------------------------------------------------------- batches
def validate_grasps(centers, quats, widths=None) -> tuple[np.ndarray, np.ndarray]:
    """Checked (N,3) centres and (N,4) unit quaternions w,x,y,z; ValueError otherwise."""
    centers = np.asarray(centers, dtype=np.float64)
    quats = np.asarray(quats, dtype=np.float64)
    if centers.ndim != 2 or centers.shape[1] != 3:
        raise ValueError(f"centers must have shape (N, 3), got {centers.shape}")
    if quats.shape != (len(centers), 4):
        raise ValueError(f"quaternions must have shape ({len(centers)}, 4), got {quats.shape}")
    if not np.all(np.isfinite(centers)):
        raise ValueError("centers contain NaN or infinite values")
    if not np.all(np.isfinite(quats)):
        raise ValueError("quaternions contain NaN or infinite values")
    norms = np.linalg.norm(quats, axis=1)
    bad = np.flatnonzero(np.abs(norms - 1) > 1e-3)
    if len(bad):
        raise ValueError(f"quaternion {bad[0]} is not unit length (norm {norms[bad[0]]:.4g})")
    if widths is not None:
        widths = np.asarray(widths, dtype=np.float64)
        if widths.shape != (len(centers),):
            raise ValueError(f"widths must have shape ({len(centers)},), got {widths.shape}")
        if not np.all(np.isfinite(widths)):
            raise ValueError("widths contain NaN or infinite values")
    return centers, quats / norms[:, None]


def run_batch(spec: ObjectSpec, centers: np.ndarray, quats_wxyz: np.ndarray,
              mode: str = "fast", precheck: bool = True, world: World | None = None,
              on_done=None) -> np.ndarray:
    """Statuses (int8) of validated grasps on one object, in this process.

    ``world`` may be a World of ``spec`` to reuse (fast mode); ``on_done(n)`` is
    called after every grasp (progress bars).
    """
    if mode not in MODES:
        raise ValueError(f"unknown simulation mode {mode!r} (expected one of {MODES})")
    quats = quats_wxyz[:, [1, 2, 3, 0]]
    out = np.empty(len(centers), dtype=np.int8)
    own = mode == "fast" and world is None
    if own:
        world = World(spec, FAST_SOLVER_ITERATIONS)
    try:
        for i, (pos, q) in enumerate(zip(centers.tolist(), quats.tolist())):
            if mode == "fast":
                out[i] = grasp_fast(world, pos, q, precheck)
            else:
                out[i] = grasp_reference(spec, pos, q)
            if on_done is not None:
                on_done(1)
    finally:
        if own:
            world.close()
    return out
