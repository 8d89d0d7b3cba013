"""Replicate the UR5e + 2F-85 into N Newton worlds, close every gripper, and step the physics.

The foundation's main job: it loads the committed USD, builds N worlds on the chosen device, holds the arms with
MuJoCo's gravity compensation while the grippers close at the 2F-85's speed, and reports the physics rate and the
final state. ``scripts/train.py`` replaces it as the main job once the learner exists.

    python scripts/replicate.py [--num-envs N] [--steps K] [--device cpu|cuda:0]
"""

import sys
import time

from arm_warp.cli import ArgumentParser, fail, positive_int, quiet_warp, warp_device

PHYSICS_DT = 0.002
"""Physics step [s]: 500 Hz, the rate DESIGN.md fixes."""


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="replicate.py", description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=positive_int, default=16, help="number of worlds (default 16)")
    parser.add_argument("--steps", type=positive_int, default=500, help="physics steps at 500 Hz (default 500)")
    parser.add_argument("--device", type=warp_device, default=None, help="Warp device (default: Warp's default)")
    quiet_warp()
    args = parser.parse_args(argv)

    import newton
    import numpy as np
    import warp as wp

    from arm_warp.sim import assets

    try:
        model = assets.build_robot_worlds(args.num_envs, device=args.device)
    except assets.AssetError as exc:
        fail(parser.prog, str(exc))
    # Gravity compensation of every body, as the UR controller applies it under torque control.
    model.mujoco.gravcomp.fill_(1.0)
    solver = newton.solvers.SolverMuJoCo(model, cone="elliptic", impratio=10.0)
    state, other, control = model.state(), model.state(), model.control()
    newton.eval_fk(model, model.joint_q, model.joint_qd, state)

    dofs = [int(model.joint_qd_start.numpy()[i]) for i, label in enumerate(model.joint_label) if "finger" in label]
    target = control.joint_target_q.numpy()
    closed = model.joint_limit_upper.numpy()[dofs]
    ramp = np.minimum.outer(assets.GRIPPER_SPEED * PHYSICS_DT * np.arange(1, args.steps + 1), closed)
    targets = [wp.array(np.where(np.isin(np.arange(target.size), dofs), 0.0, target), dtype=float, device=model.device)]
    for row in ramp:
        target[dofs] = row
        targets.append(wp.array(target, dtype=float, device=model.device))

    start = time.perf_counter()
    for i in range(args.steps):
        wp.copy(control.joint_target_q, targets[i + 1])
        solver.step(state, other, control, None, PHYSICS_DT)
        state, other = other, state
    wp.synchronize_device(model.device)
    elapsed = time.perf_counter() - start

    joint_q = state.joint_q.numpy().reshape(args.num_envs, -1)
    finite = bool(np.isfinite(joint_q).all())
    gap_mm = 1000.0 * (0.085 - joint_q[:, -2:].sum(axis=1))
    print(
        f"{args.num_envs} worlds x {args.steps} steps on {model.device}: {elapsed:.2f} s, "
        f"{args.num_envs * args.steps / elapsed:,.0f} world-steps/s; state finite: {finite}; "
        f"gripper gap {gap_mm.mean():.1f} mm (0 = closed); arm drift {np.abs(joint_q[:, :6]).max():.4f} rad"
    )
    return 0 if finite else 1


if __name__ == "__main__":
    sys.exit(main())
