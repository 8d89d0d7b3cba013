"""Assembly: insert the peg into the slot of its shape in the base.

**Task Description.** One of two pegs (square or round, 30 mm wide, 80 mm long, ``pegs.usda``) stands on the bench
beside a slotted base (``slotted_base.usda``: a square and a round slot, 2 mm clearance each side, 40 mm deep). The
arm must grasp the peg, carry it over the slot of its shape and push it in.

**Randomizations.** As grasp, over the two pegs instead of the object library (pegs are metal, the material still
redrawn), and the base's position and yaw as the place task's container.

**Success Conditions.** The peg's bottom centre is within 4 mm (laterally) of its slot's axis and at least 20 mm
below the slot's rim. Pays ``assembly_success`` (+1.0; the method states no value). The reflex releases once the peg
is 10 mm into its slot.
"""

from __future__ import annotations

import warp as wp

from ..config import EnvConfig
from ..prop_spec import BASE_SIZE, PEGS, SLOT_OFFSETS
from . import base
from .base import finish_evaluation, grip_state, register_task

assert list(PEGS) == ["square", "round"], "the slot of variant 0 is the square one"
SLOT_TOP = wp.constant(BASE_SIZE[2])
SLOT_SQUARE_X = wp.constant(SLOT_OFFSETS["square"])
"""Slot centre of the square peg (variant 0) along the base's x axis [m]."""
SLOT_ROUND_X = wp.constant(SLOT_OFFSETS["round"])
"""Slot centre of the round peg (variant 1) along the base's x axis [m]."""
SLOT_TOLERANCE = wp.constant(0.004)
"""Lateral distance of the peg's axis from the slot's centre that still counts as inserted [m]."""


@wp.kernel
def evaluate_assembly_kernel(
    m: base.TaskModel, w: base.RewardWeights, data: base.StepData, s: base.TaskState, out: base.TaskOutput
):
    world = wp.tid()
    g = grip_state(m, data, s, world)
    prop = data.body_q[m.prop_body[world]]
    slot_x = wp.where(data.variant[world] == 0, SLOT_SQUARE_X, SLOT_ROUND_X)
    goal_dist = wp.length(g.target_pos - wp.transform_point(prop, wp.vec3(slot_x, 0.0, SLOT_TOP)))
    # In the base's frame, the peg's bottom centre (its body frame) against the slot.
    peg = wp.transform_get_translation(data.body_q[m.target_body[world]])
    local = wp.transform_point(wp.transform_inverse(prop), peg)
    lateral = wp.length(wp.vec2(local[0] - slot_x, local[1]))
    release = wp.where(lateral < SLOT_TOLERANCE and local[2] < SLOT_TOP - 0.01, 1, 0)
    reached = wp.where(lateral < SLOT_TOLERANCE and local[2] < SLOT_TOP - 0.02, 1, 0)
    finish_evaluation(m, w, data, s, out, world, g, 0.0, reached, goal_dist, release)


@register_task("assembly")
class Assembly(base.Task):
    target_stage = ("pegs.usda", "/pegs")
    prop_stage = "slotted_base.usda"
    evaluate_kernel = evaluate_assembly_kernel

    @staticmethod
    def success_reward(config: EnvConfig) -> float:
        return config.reward.assembly_success
