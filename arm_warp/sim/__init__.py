"""Newton worlds and the physics side of the MDP. Imports warp, newton, numpy and pxr; never torch."""
