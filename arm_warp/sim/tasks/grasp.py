"""Grasp: pick the object up from the bench and lift it 0.2 m.

**Task Description.** The UR5e starts at its home pose above the bench with the gripper open; one object of the
25-object library lies on the bench in front of it. The arm must reach it, close the gripper on it and lift it by
``EnvConfig.lift_height`` (0.2 m).

**Randomizations.** Per episode (``randomization``): the object (one of the 25 variants), its material (mass and
friction), its position on the bench (x 0.40–0.60 m, y −0.20–0.20 m) and yaw, the arm's joints (±0.05 rad about
``HOME_Q``), and every disturbance of Table 3.

**Success Conditions.** The object is held — the gripper closed, both fingers stalled on it, its centre of mass
within 5 cm of the TCP — and its frame is ``lift_height`` above where it spawned. Pays ``grasp_success`` (+1.0) once.
"""

from __future__ import annotations

import warp as wp

from ..config import EnvConfig
from . import base
from .base import finish_evaluation, grip_state, register_task


@wp.kernel
def evaluate_grasp_kernel(
    m: base.TaskModel, w: base.RewardWeights, data: base.StepData, s: base.TaskState, out: base.TaskOutput
):
    world = wp.tid()
    g = grip_state(m, data, s, world)
    reached = wp.where(g.held == 1 and g.lift >= m.lift_height, 1, 0)
    finish_evaluation(m, w, data, s, out, world, g, 0.0, reached, -1.0, 0)


@register_task("grasp")
class Grasp(base.Task):
    evaluate_kernel = evaluate_grasp_kernel

    @staticmethod
    def success_reward(config: EnvConfig) -> float:
        return config.reward.grasp_success
