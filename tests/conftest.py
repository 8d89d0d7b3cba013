"""Shared helpers: the CPU device, and world poses of shapes and sites read from a Newton state."""

import numpy as np
import pytest
import warp as wp

wp.config.log_level = wp.LOG_WARNING


def pose_matrix(transform) -> np.ndarray:
    """4×4 matrix of a Warp transform given as (px, py, pz, qx, qy, qz, qw)."""
    from scipy.spatial.transform import Rotation  # here, not at the top: the GPU machine runs tests/ without scipy

    t = np.asarray(transform, dtype=float)
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat(t[3:7]).as_matrix()
    out[:3, 3] = t[:3]
    return out


def shape_world_pose(model, state, label: str, world: int = 0) -> np.ndarray:
    """World pose of the shape (or site) named ``label`` in ``world``."""
    labels = list(model.shape_label)
    shape_world = model.shape_world.numpy()
    index = next(i for i, name in enumerate(labels) if name == label and shape_world[i] in (world, -1))
    body = int(model.shape_body.numpy()[index])
    local = pose_matrix(model.shape_transform.numpy()[index])
    if body < 0:
        return local
    return pose_matrix(state.body_q.numpy()[body]) @ local


@pytest.fixture(scope="session")
def device() -> str:
    return "cpu"
