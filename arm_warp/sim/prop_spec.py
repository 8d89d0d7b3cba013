"""The dimensions and materials of the task props: what the stages in ``assets/usd`` are authored from and what the
tasks' success tests and the randomisation read (``arm_warp.authoring.props_usd`` writes the stages).

Frames: the robot's base sits at the origin of its world, Z up, X pointing over the bench; the bench top is z = 0.
"""

from __future__ import annotations

import numpy as np

MATERIALS = {
    # name: (density [kg/m³], friction coefficient, display colour)
    "metal": (2700.0, 0.4, (0.62, 0.64, 0.68)),  # aluminium
    "plastic": (1050.0, 0.5, (0.85, 0.35, 0.2)),  # ABS
    "wood": (650.0, 0.6, (0.72, 0.55, 0.35)),  # beech
}
"""Object materials: density [kg/m³], friction against the bench, display colour."""
BENCH_SIZE = (1.2, 1.2, 0.04)
"""Bench top extents [m]."""
BENCH_CENTER_X = 0.35
"""Bench top centre along x [m]: it reaches from 0.25 m behind the robot's base to 0.95 m in front."""
BENCH_FRICTION = 0.6
CUBE_SIDES = tuple(np.round(np.linspace(0.03, 0.08, 9), 5))
"""Cube sides [m]."""
CYLINDERS = (
    (0.02, 0.12),
    (0.025, 0.10),
    (0.03, 0.08),
    (0.035, 0.11),
    (0.04, 0.06),
    (0.045, 0.07),
    (0.05, 0.05),
    (0.05, 0.08),
)
"""Cylinder (radius, height) [m]; those with a diameter above the 85 mm stroke lie on their side."""
PEGS = {"square": 0.030, "round": 0.030}
"""Peg width (side or diameter) [m]; every peg is ``PEG_LENGTH`` long."""
PEG_LENGTH = 0.08
SLOT_CLEARANCE = 0.002
"""Gap between a peg and its slot wall, each side [m]."""
BASE_SIZE = (0.20, 0.12, 0.06)
"""Slotted base extents [m]; the slots are ``SLOT_DEPTH`` deep."""
SLOT_DEPTH = 0.04
SLOT_OFFSETS = {"square": -0.05, "round": 0.05}
"""Slot centres along the base's x axis [m]."""
CONTAINER_INNER = (0.16, 0.16, 0.06)
"""Container inside extents [m]; walls and floor are ``CONTAINER_WALL`` thick."""
CONTAINER_WALL = 0.008
OCCLUDER_SIZE = (0.24, 0.24, 0.004)
"""Occluder panel extents [m]."""
