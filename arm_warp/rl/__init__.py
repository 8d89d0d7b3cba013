"""The learning side (rsl_rl-style runner, DPG-DDPG). torch meets Warp only in ``rl/vec_env.py``."""
