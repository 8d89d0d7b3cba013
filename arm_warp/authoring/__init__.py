"""Authoring of the committed USD assets (``scripts/build_assets.py``): the robot from airo-models' URDFs, the props
from ``arm_warp.sim.prop_spec``. Not needed at run time: the stages are committed under ``assets/usd``."""
