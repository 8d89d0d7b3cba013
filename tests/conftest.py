"""Shared helpers: the CPU device, world poses of shapes and sites read from a Newton state, and a script's module."""

import importlib.util
import os
import sys

import numpy as np
import pytest
import warp as wp

wp.config.log_level = wp.LOG_WARNING

if os.environ.get("PYTEST_XDIST_WORKER"):
    # Under pytest-xdist the workers share the cores: one torch thread each, for the subprocesses they start too
    # (set here, before any test imports torch). torch's default of a thread a core makes the workers' threads wait
    # on each other (the DDPG bandit then took 4x as long as alone).
    os.environ["OMP_NUM_THREADS"] = "1"


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def load_script(relative_path: str):
    """The module of the script at ``relative_path`` (from the repository root), to call its ``main(argv)`` in this
    process; its folder goes on ``sys.path``, as when it runs as a script, for the modules beside it."""
    path = os.path.join(ROOT, relative_path)
    folder = os.path.dirname(path)
    if folder not in sys.path:
        sys.path.insert(0, folder)
    name = os.path.splitext(relative_path)[0].replace(os.sep, "_").replace("/", "_")
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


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
