"""The grasp simulator really runs physics and agrees with itself across modes."""
import numpy as np
import pytest
import trimesh

from l2g.geometry import contacts_to_grasp
from l2g.sim import Status, protocol_pose, simulate_grasps, simulate_shapes
from l2g.sim.gripper import LIFT_JOINTS
from l2g.sim.world import World, object_spec


def _box(extents):
    mesh = trimesh.creation.box(extents)
    mesh.apply_translation([0, 0, extents[2] / 2])     # resting on z = 0
    return mesh


CUBOID = _box((0.04, 0.06, 0.08))
CUBE = _box((0.08, 0.08, 0.08))
HEAVY = 2000.0 * 0.08 ** 3                             # 8 cm cube of 2000 kg/m^3: 1.024 kg


def _grasp(c1, c2, cos=0.0):
    """(centre (1,3), quaternion (1,4)) of the grasp with these contacts and pitch."""
    centre, quat, _ = contacts_to_grasp(np.array([c1], float), np.array([c2], float),
                                        np.array([cos]))
    return centre, quat


# name: (mesh, mass, c1, c2, cos, expected status).  c1, c2 are the contacts; the
# simulator places the gripper 15 mm above their midpoint along its z (GPNet's protocol
# pose; for a top-down grasp, 15 mm higher), so the fingers (4.8 cm tall) span
# [midpoint - 0.9 cm, midpoint + 3.9 cm] in z and the palm starts 3.9 cm above it.
CASES = {
    "top_down_narrow_side": (CUBOID, None, (-0.02, 0, 0.045), (0.02, 0, 0.045), 0.0, Status.SUCCESS),
    "in_the_air_beside": (CUBOID, None, (0.13, 0, 0.045), (0.17, 0, 0.045), 0.0, Status.UNTOUCHED),
    # finger bottoms 9 mm below the table
    "fingers_in_the_plane": (CUBOID, None, (0.13, 0, 0.0), (0.17, 0, 0.0), 0.0,
                             Status.COLLIDE_GROUND),
    # finger bottoms 1 mm below the table: within the 2 mm tolerance, so no collision
    "fingers_1mm_in_the_plane": (CUBOID, None, (0.13, 0, 0.008), (0.17, 0, 0.008), 0.0,
                                 Status.UNTOUCHED),
    # centre 4 cm off the middle: the -x finger sits inside the body
    "finger_inside_body": (CUBOID, None, (0.0, 0, 0.035), (0.08, 0, 0.035), 0.0,
                           Status.COLLIDE_OBJECT),
    # the palm (3.9 cm above the midpoint) sunk 2.1 cm into the top
    "palm_through_top": (CUBOID, None, (-0.02, 0, 0.02), (0.02, 0, 0.02), 0.0,
                         Status.COLLIDE_OBJECT),
    # pinch on the top 5 mm of an 8 cm cube: fingers squeeze 2 x 20 N with a combined
    # friction of 0.5 x 0.5, which holds at most ~10 N; 1.024 kg weighs 10 N -> it slips
    "heavy_edge_pinch": (CUBE, HEAVY, (-0.04, 0, 0.084), (0.04, 0, 0.084), 0.0, Status.FALLEN),
    # ... while the same pinch lifts the cube at GPNet's (tiny) mass
    "light_edge_pinch": (CUBE, None, (-0.04, 0, 0.084), (0.04, 0, 0.084), 0.0, Status.SUCCESS),
    # tilted 72 deg from top-down (cos 0.3): the palm clears the top, fingers hold the
    # sides 1.5 cm below it
    "tilted_side_grasp": (CUBOID, None, (-0.02, 0, 0.065), (0.02, 0, 0.065), 0.3, Status.SUCCESS),
    # the same tilt 3.5 cm lower: the palm cuts into the body
    "tilted_palm_in_body": (CUBOID, None, (-0.02, 0, 0.03), (0.02, 0, 0.03), 0.3,
                            Status.COLLIDE_OBJECT),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_sanity_cases_all_modes(name):
    mesh, mass, c1, c2, cos, expected = CASES[name]
    centre, quat = _grasp(c1, c2, cos)
    fast = simulate_grasps(mesh, centre, quat, mass=mass)
    physics = simulate_grasps(mesh, centre, quat, mass=mass, precheck=False)
    reference = simulate_grasps(mesh, centre, quat, mass=mass, mode="reference")
    assert fast.dtype == np.int8
    assert fast[0] == expected, name
    assert physics[0] == expected, f"{name}: physics without pre-check"
    assert reference[0] == expected, f"{name}: reference protocol"


def test_a_world_answers_for_itself_while_another_world_is_open():
    """Every PyBullet query names its world's client: with another world open first (PyBullet's
    client 0, a 1 cm cube in it), the verdicts in the next world are the sanity cases' own,
    in each mode."""
    names = ["top_down_narrow_side", "fingers_1mm_in_the_plane", "fingers_in_the_plane", "finger_inside_body",
             "palm_through_top"]
    grasps = [_grasp(*CASES[n][2:5]) for n in names]
    centres = np.concatenate([c for c, _ in grasps])
    quats = np.concatenate([q for _, q in grasps])
    with World(object_spec(_box((0.01, 0.01, 0.01)))):
        for kwargs in ({}, {"precheck": False}, {"mode": "reference"}):
            got = simulate_grasps(CUBOID, centres, quats, **kwargs)
            assert got.tolist() == [CASES[n][5] for n in names], kwargs


class _ScriptedWorld:
    """A fast-mode world whose fingers follow ``script(step) -> (q1, q2, v1, v2, touching)``
    (the finger positions and speeds and whether both fingers touch, after that many steps);
    it is also its own gripper.  Counts the steps and the lift's commands."""

    def __init__(self, script):
        self.script, self.steps, self.lifts, self.gripper = script, 0, [], self

    def reset(self):
        self.steps = 0

    def step(self):
        self.steps += 1

    def now(self):
        return self.script(self.steps)

    def finger_positions(self):
        return self.now()[:2]

    def finger_velocities(self):
        return self.now()[2:4]

    def lift_velocity(self, velocity, force):
        self.lifts.append(np.linalg.norm(velocity))

    def place(self, *args):
        pass

    set_fingers = hold = close_velocity = close_to = place


def _scripted(monkeypatch, script):
    """grasp_fast's verdict in a scripted world, and that world (placement clear, the sweep on the object)."""
    from l2g.sim import protocol
    monkeypatch.setattr(protocol, "placement_collision", lambda world, precheck: None)
    monkeypatch.setattr(protocol, "sweep_misses_object", lambda world: False)
    monkeypatch.setattr(protocol, "finger_clearance", lambda world: 0.03)
    monkeypatch.setattr(protocol, "fingers_touching", lambda world: (world.now()[4],) * 2)
    world = _ScriptedWorld(script)
    return protocol.grasp_fast(world, [0, 0, 0.1], [0, 0, 0, 1]), world


def test_closing_gives_up_after_ten_still_steps_at_full_travel_or_after_one_second(monkeypatch):
    """Fast mode's closing (the step counts GPNet's verdicts were matched with): untouched once
    both fingers are slower than STALL_SPEED for STALL_STEPS steps in a row (a moving step starts
    the count again; exactly STALL_SPEED is moving) or both reach their full travel; a timeout when
    neither happens within MAX_CLOSE_STEPS."""
    from l2g.sim.protocol import FINGER_TRAVEL, MAX_CLOSE_STEPS, STALL_SPEED, STALL_STEPS
    still = lambda n: (0.01, 0.01, 0.0, STALL_SPEED / 2, False)                 # noqa: E731
    assert _scripted(monkeypatch, still)[0] == Status.UNTOUCHED
    assert _scripted(monkeypatch, still)[1].steps == STALL_STEPS
    moving = lambda n: (0.01, 0.01, STALL_SPEED, 0.0, False)                    # noqa: E731
    verdict, world = _scripted(monkeypatch, moving)
    assert verdict == Status.TIMEOUT and world.steps == MAX_CLOSE_STEPS
    # still for STALL_STEPS - 1 steps, one moving step, then still
    jolt = lambda n: (0.01, 0.01, 0.01 if n == STALL_STEPS else 0.0, 0.0, False)   # noqa: E731
    verdict, world = _scripted(monkeypatch, jolt)
    assert verdict == Status.UNTOUCHED and world.steps == 2 * STALL_STEPS
    # one finger at its full travel from the start, the other from step 3
    travel = lambda n: (FINGER_TRAVEL, FINGER_TRAVEL if n >= 3 else 0.01, 0.1, 0.1, False)   # noqa: E731
    verdict, world = _scripted(monkeypatch, travel)
    assert verdict == Status.UNTOUCHED and world.steps == 3


def test_lifting_drops_a_grasp_after_five_steps_without_contact_and_lifts_the_full_height(monkeypatch):
    """After both fingers touch (step 1) and SQUEEZE_STEPS of squeezing, the lift: fallen once no
    finger touches for LOST_STEPS steps in a row; held to the end, a success, after a lift of
    LIFT_HEIGHT at most LIFT_SPEED, ramped up, each command moving it."""
    from l2g.sim.protocol import (HOLD_STEPS, LIFT_HEIGHT, LIFT_SPEED, LOST_STEPS, SQUEEZE_STEPS,
                                  TIME_STEP)
    lift_starts = 1 + SQUEEZE_STEPS
    dropped = lambda n: (0.01, 0.01, 0.0, 0.0, n <= lift_starts)                 # noqa: E731
    verdict, world = _scripted(monkeypatch, dropped)
    assert verdict == Status.FALLEN and world.steps == lift_starts + LOST_STEPS
    held = lambda n: (0.01, 0.01, 0.0, 0.0, True)                              # noqa: E731
    verdict, world = _scripted(monkeypatch, held)
    speeds = np.array(world.lifts)
    assert verdict == Status.SUCCESS and world.steps == lift_starts + len(speeds) + HOLD_STEPS
    assert speeds.sum() * TIME_STEP == pytest.approx(LIFT_HEIGHT)
    assert (speeds > 0).all() and speeds.max() == pytest.approx(LIFT_SPEED) and speeds[0] < LIFT_SPEED
    # contact lost for LOST_STEPS - 1 steps mid-lift, then back: still a success
    blink = lambda n: (0.01, 0.01, 0.0, 0.0, not lift_starts + 3 <= n < lift_starts + 3 + LOST_STEPS - 1)  # noqa: E731
    assert _scripted(monkeypatch, blink)[0] == Status.SUCCESS


class _ScriptedReferenceWorld:
    """A reference-mode world (and gripper) that records the commands: the fingers touch once a
    width of at most ``touch_at`` is asked for (None: never); the lift reaches its target after
    ``lift_steps`` steps."""

    def __init__(self, touch_at, lift_steps=8):
        self.touch_at, self.lift_steps, self.gripper = touch_at, lift_steps, self
        self.widths, self.speeds, self.target = [], [], None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def step(self):
        pass

    def touching(self):
        return self.touch_at is not None and bool(self.widths) and self.widths[-1] <= self.touch_at + 1e-12

    def close_position(self, width, force):
        self.widths.append(width)

    def finger_positions(self):
        return (0.0, 0.0)

    def lift_position(self, target, force, max_velocity):
        self.target = target
        self.speeds.append(max_velocity)

    def lift_positions(self):
        return self.target if len(self.speeds) >= self.lift_steps else 0 * self.target

    def place(self, *args):
        pass

    hold = place


def test_the_reference_protocol_closes_in_1_mm_steps_presses_1_mm_more_and_ramps_the_lift(monkeypatch):
    """GPNet's way, commanded: finger widths from 1 mm under fully open down to the minimum in
    1 mm steps until both fingers touch, then one step 1 mm further in; the lift's speed limit
    ramps over LIFT_RAMP_STEPS to REFERENCE_LIFT_SPEED.  Never touched: untouched after the
    minimum width."""
    from l2g.sim import protocol
    from l2g.sim.protocol import LIFT_RAMP_STEPS, MAX_WIDTH, MIN_WIDTH, REFERENCE_LIFT_SPEED
    monkeypatch.setattr(protocol, "placement_collision", lambda world, precheck: None)
    monkeypatch.setattr(protocol, "fingers_touching", lambda world: (world.touching(),) * 2)
    worlds = []

    def world(spec, *args):
        worlds.append(_ScriptedReferenceWorld(*spec))
        return worlds[-1]
    monkeypatch.setattr(protocol, "World", world)
    touch = MAX_WIDTH - 0.005
    assert protocol.grasp_reference((touch,), [0, 0, 0.1], [0, 0, 0, 1]) == Status.SUCCESS
    w = worlds[-1]
    np.testing.assert_allclose(w.widths, [MAX_WIDTH - 0.001 * k for k in range(1, 6)] + [touch - 0.001])
    np.testing.assert_allclose(w.speeds, [REFERENCE_LIFT_SPEED * min(1.0, (i + 1) / LIFT_RAMP_STEPS)
                                          for i in range(8)])
    assert protocol.grasp_reference((None,), [0, 0, 0.1], [0, 0, 0, 1]) == Status.UNTOUCHED
    widths = worlds[-1].widths
    assert widths[0] == pytest.approx(MAX_WIDTH - 0.001) and widths[-1] == pytest.approx(MIN_WIDTH)
    np.testing.assert_allclose(np.diff(widths), -0.001)


# name: (mesh, mass, c1, c2, cos, how far the object rises (m))
HELD = {
    # GPNet's mass (0.38 g): carried the whole 5 cm
    "light_top_down": (CUBOID, None, (-0.02, 0, 0.06), (0.02, 0, 0.06), 0.0, 0.05),
    # 0.6 kg, near the grip limit: it slips ~2.6 cm during the lift, then holds
    "heavy_side": (CUBE, 0.6, (-0.04, 0, 0.05), (0.04, 0, 0.05), 0.0, 0.024),
}


@pytest.mark.parametrize("name", sorted(HELD))
def test_success_really_lifts_the_object_and_is_judged_at_rest(name):
    """The verdict comes after the hold: gripper and object at rest, the object up.

    The lift's last step moves at 0.375 m/s (0.05 m = 6 ramp steps + 12.5 steps at
    0.75 m/s): judged right there, the object would still be moving at that speed, and
    one squeezed out of the grip, or still slipping, would pass for held."""
    import pybullet as pb
    from l2g.sim.protocol import grasp_fast

    mesh, mass, c1, c2, cos, rise = HELD[name]
    centre, quat = _grasp(c1, c2, cos)
    with World(object_spec(mesh, mass=mass)) as world:
        c = world.client
        rest_z = pb.getBasePositionAndOrientation(world.object, physicsClientId=c)[0][2]
        status = grasp_fast(world, protocol_pose(centre, quat)[0], quat[0, [1, 2, 3, 0]])
        z = pb.getBasePositionAndOrientation(world.object, physicsClientId=c)[0][2]
        velocity = np.array(pb.getBaseVelocity(world.object, physicsClientId=c)[0])
        lift_speed = [s[1] for s in pb.getJointStates(world.gripper.body, LIFT_JOINTS, physicsClientId=c)]
    assert status == Status.SUCCESS
    assert z - rest_z == pytest.approx(rise, abs=0.005)
    np.testing.assert_allclose(lift_speed, 0.0, atol=1e-3)
    assert np.linalg.norm(velocity) < 0.01, velocity          # at rest in the still gripper


@pytest.mark.parametrize("mode", ["fast", "reference"])
@pytest.mark.parametrize("lost", [0, 1])
def test_success_needs_both_fingers_touching_after_the_lift(monkeypatch, mode, lost):
    """The rule itself, on the light top-down grasp above: with one finger's contact
    hidden from the protocol once the gripper is 5 cm up (as if the object hung on the
    other finger alone), the verdict is FALLEN, not SUCCESS.  (A physical instance:
    test_gpnet_fixture's grasp 702, which turns off one finger during the hold.)"""
    from l2g.sim import protocol as P

    mesh, mass, c1, c2, cos, _ = HELD["light_top_down"]
    centre, quat = _grasp(c1, c2, cos)
    assert simulate_grasps(mesh, centre, quat, mass=mass, mode=mode)[0] == Status.SUCCESS
    real, calls = P.fingers_touching, []

    def one_finger(world):
        touching = list(real(world))
        if np.linalg.norm(world.gripper.lift_positions()) >= P.LIFT_HEIGHT - 1e-3:
            calls.append(tuple(touching))
            touching[lost] = False
        return tuple(touching)

    monkeypatch.setattr(P, "fingers_touching", one_finger)
    assert simulate_grasps(mesh, centre, quat, mass=mass, mode=mode)[0] == Status.FALLEN
    assert calls and calls[-1] == (True, True)               # really held by both


def _candidates():
    """A mix of grasps around the cuboid: many decided by physics, some by pre-check."""
    rng = np.random.default_rng(0)
    c1 = np.column_stack([np.full(24, -0.02), rng.uniform(-0.03, 0.03, 24),
                          rng.uniform(0.03, 0.08, 24)])
    c2 = c1 + [0.04, 0, 0]
    cos = rng.uniform(-1, 1, 24)
    centers, quats, widths = contacts_to_grasp(c1, c2, cos)
    centers[::6] += [0.1, 0, 0]                          # a few in the air
    return centers, quats, widths


def test_precheck_agrees_with_physics_on_a_mix():
    centers, quats, widths = _candidates()
    fast = simulate_grasps(CUBOID, centers, quats, widths)
    physics = simulate_grasps(CUBOID, centers, quats, widths, precheck=False)
    np.testing.assert_array_equal(fast, physics)
    assert {0, 2, 3} <= set(fast.tolist())


def test_deterministic_and_order_independent():
    centers, quats, widths = _candidates()
    first = simulate_grasps(CUBOID, centers, quats, widths)
    again = simulate_grasps(CUBOID, centers, quats, widths)
    backwards = simulate_grasps(CUBOID, centers[::-1], quats[::-1], widths[::-1])[::-1]
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(first, backwards)


def test_two_workers_match_one():
    centers, quats, widths = _candidates()
    meshes = {"cuboid": CUBOID, "cube": CUBE}
    shapes = np.where(np.arange(len(centers)) % 2 == 0, "cuboid", "cube")
    one = simulate_shapes(meshes, shapes, centers, quats, widths, workers=1, progress=False)
    two = simulate_shapes(meshes, shapes, centers, quats, widths, workers=2, progress=False)
    np.testing.assert_array_equal(one, two)
    alone = simulate_grasps(CUBE, centers[shapes == "cube"], quats[shapes == "cube"])
    np.testing.assert_array_equal(one[shapes == "cube"], alone)


def test_widths_do_not_matter():
    centers, quats, widths = _candidates()
    a = simulate_grasps(CUBOID, centers[:6], quats[:6], widths[:6])
    b = simulate_grasps(CUBOID, centers[:6], quats[:6], np.full(6, 0.01))
    np.testing.assert_array_equal(a, b)


def test_empty_input():
    out = simulate_grasps(CUBOID, np.zeros((0, 3)), np.zeros((0, 4)))
    assert out.shape == (0,) and out.dtype == np.int8


@pytest.mark.parametrize("centers, quats, match", [
    (np.zeros((2, 3)), np.zeros((2, 4)), "unit"),
    (np.zeros((2, 3)), np.tile([1.0, 0, 0, 0], (3, 1)), "shape"),
    (np.zeros((2, 2)), np.tile([1.0, 0, 0, 0], (2, 1)), "shape"),
    (np.full((2, 3), np.nan), np.tile([1.0, 0, 0, 0], (2, 1)), "NaN"),
    (np.zeros((2, 3)), np.tile([1.01, 0, 0, 0], (2, 1)), "unit"),
])
def test_bad_grasps_raise(centers, quats, match):
    with pytest.raises(ValueError, match=match):
        simulate_grasps(CUBOID, centers, quats)


def test_bad_shapes_and_modes_raise():
    centers, quats = _grasp((-0.02, 0, 0.06), (0.02, 0, 0.06))
    with pytest.raises(ValueError, match="unknown shape"):
        simulate_shapes({"a": CUBOID}, ["b"], centers, quats, progress=False)
    with pytest.raises(ValueError, match="mode"):
        simulate_grasps(CUBOID, centers, quats, mode="slow")
    with pytest.raises(ValueError, match="workers"):
        simulate_grasps(CUBOID, centers, quats, workers=0)
    with pytest.raises(ValueError, match="mass"):
        simulate_grasps(CUBOID, centers, quats, mass=-1.0)


def test_gpnet_mass_convention():
    spec = object_spec(CUBOID)
    assert spec.mass == pytest.approx(2 * 0.04 * 0.06 * 0.08)
    assert spec.inertia == 0.001
    np.testing.assert_allclose(spec.com, [0, 0, 0.04], atol=1e-12)


# The grip limit: two fingers squeeze 20 N each, combined friction 0.5 x 0.5, so a
# side grasp holds at most 2 x 20 x 0.25 = 10 N (~1 kg).  The fast mode's quick lift
# drops a little earlier (from ~0.8 kg); both sides of the limit are pinned, so a
# weaker finger (12 N: 6 N, 0.6 kg) fails the first case.
@pytest.mark.parametrize("mass, expected", [(0.6, Status.SUCCESS), (1.2, Status.FALLEN)])
def test_grip_limit_finger_force_times_friction(mass, expected):
    centre, quat = _grasp((-0.04, 0, 0.05), (0.04, 0, 0.05), 0.0)   # side grasp of the 8 cm cube
    assert simulate_grasps(CUBE, centre, quat, mass=mass)[0] == expected
    assert simulate_grasps(CUBE, centre, quat, mass=mass, mode="reference")[0] == expected


def test_protocol_pose_is_midpoint_plus_15mm_along_gripper_z():
    from l2g.geometry import quat_to_matrix
    from l2g.sim import PROTOCOL_OFFSET, protocol_pose
    centre, quat = _grasp((-0.02, 0, 0.05), (0.02, 0, 0.05), 0.5)
    z = quat_to_matrix(quat)[0, :, 2]
    assert PROTOCOL_OFFSET == 0.015
    np.testing.assert_allclose(protocol_pose(centre, quat)[0], centre[0] + 0.015 * z)
    assert z[2] > 0                                  # away from the object, palm up
    # the offset decides verdicts: 15 mm deeper, the palm of this top-down grasp on the
    # cuboid's top 2 cm hits the top; at the protocol pose it lifts the cuboid
    centre, quat = _grasp((-0.02, 0, 0.055), (0.02, 0, 0.055), 0.0)
    assert simulate_grasps(CUBOID, centre, quat)[0] == Status.SUCCESS
    assert simulate_grasps(CUBOID, centre, quat, offset=0.0)[0] == Status.COLLIDE_OBJECT
    shifted = protocol_pose(centre, quat)
    assert simulate_grasps(CUBOID, shifted, quat, offset=0.0)[0] == Status.SUCCESS
    with pytest.raises(ValueError, match="offset must be between 0 and 0.05"):
        simulate_grasps(CUBOID, centre, quat, offset=-0.01)
    with pytest.raises(ValueError, match="offset must be between 0 and 0.05"):
        simulate_grasps(CUBOID, centre, quat, offset=0.06)


def _cup(radius=0.06, height=0.06, wall=0.004):
    """An open bowl-like cup (watertight) and its decomposition: a floor and 24 wall staves."""
    outer = trimesh.creation.cylinder(radius, height, sections=48)
    inner = trimesh.creation.cylinder(radius - wall, height, sections=48)
    inner.apply_translation([0, 0, wall])
    cup = outer.difference(inner)
    cup.apply_translation([0, 0, height / 2 - cup.bounds[0, 2]])
    parts = [np.array([[r * np.cos(a), r * np.sin(a), z] for r in (0.0, radius)
                       for a in np.linspace(0, 2 * np.pi, 25)[:-1] for z in (0.0, wall)])]
    for k in range(24):
        a = np.linspace(2 * np.pi * k / 24, 2 * np.pi * (k + 1) / 24, 3)
        parts.append(np.array([[r * np.cos(t), r * np.sin(t), z] for r in (radius - wall, radius)
                               for t in a for z in (0.0, height)]))
    return cup, parts


def test_decomposed_cup_rim_is_graspable_but_not_its_hull():
    cup, parts = _cup()
    # pinch the wall at +x near the rim: one finger inside the cup, one outside
    centre, quat = _grasp((0.056, 0, 0.05), (0.06, 0, 0.05), 0.0)
    assert simulate_grasps(cup, centre, quat, parts=parts)[0] == Status.SUCCESS
    assert simulate_grasps(cup, centre, quat, parts=parts, mode="reference")[0] == Status.SUCCESS
    # as one convex hull, the inner finger starts inside the object
    assert simulate_grasps(cup, centre, quat)[0] == Status.COLLIDE_OBJECT
    spec = object_spec(cup, parts=parts)
    assert len(spec.parts) == 25 and spec.mass == pytest.approx(2 * cup.volume)
    with World(spec) as world:                       # the compound has a hull per part
        assert len(__import__("pybullet").getCollisionShapeData(world.object, -1,
                   physicsClientId=world.client)) == 25


def test_validated_grasps_are_float_arrays_with_unit_quaternions():
    """validate_grasps (every simulation's input check): centres and quaternions as float64
    arrays, each quaternion within 1e-3 of unit length scaled to unit length, a farther
    one refused; widths, when given, one finite number per grasp."""
    from l2g.sim.protocol import validate_grasps
    centers, quats = validate_grasps([[0, 0, 1], [1, 2, 3]], [[1, 0, 0, 0], [0, 0, 0, 1.0009]], widths=[0.02, 0.03])
    assert centers.dtype == quats.dtype == np.float64
    np.testing.assert_array_equal(centers, [[0, 0, 1], [1, 2, 3]])
    np.testing.assert_allclose(quats, [[1, 0, 0, 0], [0, 0, 0, 1]], atol=1e-15)
    with pytest.raises(ValueError, match="centers must have shape"):
        validate_grasps(np.zeros((2, 2)), np.tile([1.0, 0, 0, 0], (2, 1)))
    with pytest.raises(ValueError, match="quaternion 1 is not unit length"):
        validate_grasps(np.zeros((2, 3)), [[1, 0, 0, 0], [0, 0, 0, 1.0011]])
    with pytest.raises(ValueError, match="widths must have shape"):
        validate_grasps(np.zeros((2, 3)), np.tile([1.0, 0, 0, 0], (2, 1)), widths=[0.02])
    with pytest.raises(ValueError, match="widths contain NaN"):
        validate_grasps(np.zeros((2, 3)), np.tile([1.0, 0, 0, 0], (2, 1)), widths=[0.02, np.inf])
    with pytest.raises(ValueError, match="quaternions contain NaN"):
        validate_grasps(np.zeros((1, 3)), [[np.nan, 0, 0, 1]])


def test_the_offset_is_a_number_of_metres_from_0_to_5_cm():
    from l2g.sim.protocol import MAX_OFFSET, check_offset
    assert check_offset(0) == 0.0 and check_offset(MAX_OFFSET) == MAX_OFFSET == 0.05
    assert check_offset("0.015") == 0.015 and isinstance(check_offset(np.float32(0.01)), float)
    for bad in (None, "15 mm", np.nan, np.inf, -1e-9, 0.0500001):
        with pytest.raises(ValueError, match="offset must be"):
            check_offset(bad)


def test_settling_steps_until_one_step_moves_less_than_the_tolerance_and_gives_up_in_time():
    """The reference mode's wait (_run_until_settled): it steps the world until the value
    read moves less than SETTLE_TOL in one step, True then; False after max_steps steps
    (the grasp is then a TIMEOUT)."""
    from l2g.sim.protocol import SETTLE_TOL, _run_until_settled

    class Stepped:
        steps = 0

        def step(self):
            self.steps += 1

    world = Stepped()
    moves = [0.0, 0.01, 0.015, 0.0175, 0.0175 + 0.5 * SETTLE_TOL]        # read() after 0, 1, 2, 3, 4 steps
    assert _run_until_settled(world, lambda: np.array([0.0, moves[world.steps]]), max_steps=10)
    assert world.steps == 4
    world = Stepped()
    assert not _run_until_settled(world, lambda: np.array([0.01 * world.steps, 0.0]), max_steps=7)
    assert world.steps == 7


def test_the_lift_direction_is_world_up_in_the_gripper_frame():
    from scipy.spatial.transform import Rotation

    from l2g.sim.protocol import _lift_direction
    rot = Rotation.from_euler("xyz", [0.3, -1.1, 2.0])
    np.testing.assert_allclose(_lift_direction(rot.as_quat()), rot.inv().apply([0, 0, 1]), atol=1e-12)
    np.testing.assert_allclose(_lift_direction([0, 0, 0, 1]), [0, 0, 1])


def test_a_batch_hands_each_grasp_its_own_pose_with_the_quaternion_as_x_y_z_w(monkeypatch):
    """run_batch takes quaternions as w, x, y, z and PyBullet wants x, y, z, w: each grasp gets
    its own centre and its quaternion reordered, no component lost or repeated (quaternions with
    four different components; the physics is stubbed)."""
    from l2g.sim import protocol
    seen = []
    monkeypatch.setattr(protocol, "grasp_fast", lambda world, pos, q, precheck: seen.append((pos, q)) or 0)
    monkeypatch.setattr(protocol, "grasp_reference", lambda spec, pos, q: seen.append((pos, q)) or 0)
    monkeypatch.setattr(protocol, "World", lambda spec, iterations: _StubWorld())
    quats = np.array([[0.9, 0.1, 0.2, 0.3], [0.1, -0.5, 0.7, 0.2]])
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    centers = np.array([[0.01, 0.02, 0.03], [-0.04, 0.05, 0.06]])
    for mode in ("fast", "reference"):
        seen.clear()
        protocol.run_batch(None, centers, quats, mode=mode)
        np.testing.assert_array_equal([p for p, _ in seen], centers)
        np.testing.assert_array_equal([q for _, q in seen], quats[:, [1, 2, 3, 0]])


class _StubWorld:
    def close(self):
        pass


def test_a_batch_reports_each_grasp_done_and_reuses_a_world_it_was_given():
    """run_batch: one status per grasp, in order, ``on_done(1)`` after each (progress bars);
    a world passed in (fast mode) is the one the grasps run in, left open for the caller's
    next batch; without one, each mode simulates in a world of its own."""
    import pybullet as pb

    from l2g.sim.protocol import FAST_SOLVER_ITERATIONS, grasp_fast, run_batch
    names = ["top_down_narrow_side", "in_the_air_beside", "finger_inside_body", "tilted_side_grasp"]
    grasps = [_grasp(*CASES[n][2:5]) for n in names]
    centers = np.concatenate([protocol_pose(c, q) for c, q in grasps])
    quats = np.concatenate([q for _, q in grasps])
    expected = [CASES[n][5] for n in names]           # SUCCESS, UNTOUCHED, COLLIDE_OBJECT, SUCCESS
    spec = object_spec(CUBOID)
    done = []
    with World(spec, FAST_SOLVER_ITERATIONS) as world:
        def gripper():
            return pb.getBasePositionAndOrientation(world.gripper.body, physicsClientId=world.client)[0]
        before = gripper()
        out = run_batch(spec, centers, quats, world=world, on_done=done.append)
        assert out.tolist() == expected and out.dtype == np.int8 and done == [1, 1, 1, 1]
        assert np.linalg.norm(np.subtract(gripper(), before)) > 0.01        # the grasps ran in this world
        assert run_batch(spec, centers[::-1], quats[::-1], world=world).tolist() == expected[::-1]
    assert run_batch(spec, centers, quats).tolist() == expected
    assert run_batch(spec, centers[:2], quats[:2], mode="reference").tolist() == expected[:2]
    # each grasp as grasp_fast simulates it alone, its quaternion taken as w, x, y, z
    mix, mix_quats, _ = _candidates()
    mix = protocol_pose(mix, mix_quats)
    with World(spec, FAST_SOLVER_ITERATIONS) as world:
        alone = [grasp_fast(world, c, q[[1, 2, 3, 0]]) for c, q in zip(mix, mix_quats)]
    assert run_batch(spec, mix, mix_quats).tolist() == alone
    with pytest.raises(ValueError, match="unknown simulation mode"):
        run_batch(spec, centers, quats, mode="slow")
