"""Warp sensor kernels: wrist RGB-D camera, wrist F/T sensor, end-effector lidar.

Never imports torch or ``arm_warp.sim``: the caller passes the per-world disturbance parameters as ``wp.array``s.
"""
