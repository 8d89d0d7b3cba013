"""Place: pick the object up and put it into the container.

**Task Description.** As grasp, with an open container (``container.usda``, 160 × 160 mm inside, 60 mm deep) on the
bench on the side opposite the object: the arm must grasp the object, carry it over the container, lower it inside
and let go.

**Randomizations.** As grasp, and the container's position (x 0.40–0.55 m, |y| 0.18–0.30 m on the other side of the
bench from the object) and yaw (±0.5 rad).

**Success Conditions.** Two stages: ``grasp_success`` (+1.0) once, the first time the object is held 5 cm up; then
``place_success`` (+0.5) once the object's centre is inside the container's walls (1 cm clear of them), below its
rim, slower than 5 cm/s, and the gripper open. The reflex releases once the object is over the inside and within
4 cm of the floor.
"""

from __future__ import annotations

import warp as wp

from ..config import EnvConfig
from ..prop_spec import CONTAINER_INNER, CONTAINER_WALL
from . import base
from .base import finish_evaluation, grip_state, register_task

CONTAINER_HALF_INNER = wp.constant(CONTAINER_INNER[0] / 2)
CONTAINER_FLOOR = wp.constant(CONTAINER_WALL)
CONTAINER_RIM = wp.constant(CONTAINER_WALL + CONTAINER_INNER[2])
STAGE_LIFT = wp.constant(0.05)
"""Lift that pays the grasp stage [m]."""


@wp.kernel
def evaluate_place_kernel(
    m: base.TaskModel, w: base.RewardWeights, data: base.StepData, s: base.TaskState, out: base.TaskOutput
):
    world = wp.tid()
    g = grip_state(m, data, s, world)
    prop = data.body_q[m.prop_body[world]]
    goal = wp.transform_point(prop, wp.vec3(0.0, 0.0, 0.5 * (CONTAINER_FLOOR + CONTAINER_RIM)))
    goal_dist = wp.length(g.target_pos - goal)
    local = wp.transform_point(wp.transform_inverse(prop), g.target_pos)
    r_task = float(0.0)
    if s.milestone[world] == 0 and g.held == 1 and g.lift >= STAGE_LIFT:
        s.milestone[world] = 1
        r_task = w.grasp_success
    clear = CONTAINER_HALF_INNER - 0.01
    inside = wp.abs(local[0]) < clear and wp.abs(local[1]) < clear
    release = wp.where(inside and local[2] < CONTAINER_FLOOR + 0.04, 1, 0)
    resting = inside and local[2] < CONTAINER_RIM and g.speed < 0.05 and s.gripper_closed[world] == 0
    finish_evaluation(m, w, data, s, out, world, g, r_task, wp.where(resting, 1, 0), goal_dist, release)


@register_task("place")
class Place(base.Task):
    prop_stage = "container.usda"
    evaluate_kernel = evaluate_place_kernel

    @staticmethod
    def success_reward(config: EnvConfig) -> float:
        return config.reward.place_success
