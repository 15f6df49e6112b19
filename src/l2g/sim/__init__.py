"""Grasp simulator: GPNet's evaluation protocol in PyBullet (DESIGN 2.3).

>>> status = simulate_grasps(mesh, centers, quats, parts=parts)  # (N,) int8 Status values
>>> success = status == Status.SUCCESS

``centers`` are contact midpoints; the simulator places the gripper at GPNet's
protocol pose, ``protocol_pose(centers, quats)`` = centre + 15 mm along gripper z.
"""
import os as _os


def _import_pybullet_quietly() -> None:
    """Import pybullet with its 'build time' banner (printed on stderr) silenced."""
    saved, devnull = _os.dup(2), _os.open(_os.devnull, _os.O_WRONLY)
    try:
        _os.dup2(devnull, 2)
        import pybullet  # noqa: F401
    finally:
        _os.dup2(saved, 2)
        _os.close(saved)
        _os.close(devnull)


_import_pybullet_quietly()

from l2g.sim.pool import simulate_grasps, simulate_shapes  # noqa: E402
from l2g.sim.protocol import MODES, PROTOCOL_OFFSET, Status, check_offset, protocol_pose  # noqa: E402
from l2g.sim.world import ObjectSpec, World, object_spec  # noqa: E402

__all__ = ["MODES", "PROTOCOL_OFFSET", "ObjectSpec", "Status", "World", "check_offset",
           "object_spec", "protocol_pose", "simulate_grasps", "simulate_shapes"]
