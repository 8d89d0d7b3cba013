"""arm_warp: many UR5e + Robotiq 2F-85 arms in Newton worlds, Warp sensors, and the DPG-DDPG learner.

Packages: ``arm_warp.sim`` (Newton worlds, no torch), ``arm_warp.sensors`` (Warp sensor kernels, no torch) and
``arm_warp.rl`` (the learner; torch meets Warp only in ``rl/vec_env.py``).
"""

__version__ = "0.1.0"
