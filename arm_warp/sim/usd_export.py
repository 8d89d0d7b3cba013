"""Record a rollout of ``ArmEnv`` as a time-sampled USD stage that usdview (or any USD tool) opens.

Beside Newton's ``ViewerUSD`` rather than on it: that viewer names every prim ``shape_N/instance_K``, while a person
looking for world 3's wrist wants ``/World/world_3/ur5e/wrist_3_link``. Every body becomes an Xform named after its
USD source path inside its world, with a time-sampled pose, and references the render meshes of the committed
asset it came from (so the stage is small and shows the real meshes). The object of each world carries one child
per variant, of which only the episode's is visible at each time. The wrist camera is a ``UsdGeom.Camera`` with the
camera's field of view (57° × 43°), so that usdview can look through it. Worlds are laid out on a grid.
"""

from __future__ import annotations

import math
import os

import numpy as np
from pxr import Gf, Usd, UsdGeom
from scipy.spatial.transform import Rotation

from ..authoring.usd_write import quat, set_stage_units
from . import assets
from .env import ArmEnv
from .occluders import CAMERA_FOV

CAMERA_APERTURE = 20.955
"""Horizontal aperture of the exported camera [mm] (USD's default); the focal length follows from the FOV."""


def _source(label: str) -> tuple[str, str] | None:
    """Asset file and prim path whose render meshes a body of this label shows."""
    if label.startswith("/ur5e/"):
        return assets.ROBOT_STAGE, f"{label}/visuals"
    for name in ("container", "slotted_base", "occluder"):
        if label == f"/{name}/{name}":
            return f"{name}.usda", f"{label}/visuals"
    return None


class RolloutRecorder:
    """Writes the bodies of every world of ``env`` to ``path`` at each ``record()``; ``close()`` saves.

    Args:
        env: The environment to record.
        path: Output stage (``.usda`` or ``.usd``).
        spacing: Distance between neighbouring worlds on the grid [m].
    """

    def __init__(self, env: ArmEnv, path: str, *, spacing: float = 2.0):
        self.env = env
        self.path = os.path.abspath(path)
        if os.path.exists(self.path):
            os.remove(self.path)
        self.stage = Usd.Stage.CreateNew(self.path)
        set_stage_units(self.stage)
        self.stage.SetTimeCodesPerSecond(1.0 / env.config.control_dt)
        self.stage.SetStartTimeCode(0)
        world = UsdGeom.Xform.Define(self.stage, "/World").GetPrim()
        self.stage.SetDefaultPrim(world)
        self.frame = 0
        model = env.model
        labels = list(model.body_label)
        body_world = model.body_world.numpy()
        asset_dir = os.path.relpath(assets.ASSET_DIR, os.path.dirname(self.path))
        columns = max(1, math.ceil(math.sqrt(env.world_count)))
        self.ops: list[tuple[int, UsdGeom.XformOp, UsdGeom.XformOp]] = []
        self.variant_prims: list[list[Usd.Prim]] = []
        target_bodies = set(env.scene.target_body.numpy().tolist())
        for w in range(env.world_count):
            root = f"/World/world_{w}"
            xf = UsdGeom.Xform.Define(self.stage, root)
            xf.AddTranslateOp().Set(Gf.Vec3d((w % columns) * spacing, (w // columns) * spacing, 0.0))
            bench = UsdGeom.Xform.Define(self.stage, f"{root}/workbench").GetPrim()
            bench.GetReferences().AddReference(os.path.join(asset_dir, "workbench.usda"), "/workbench")
            seen: dict[str, int] = {}
            for b in np.flatnonzero(body_world == w):
                label = labels[b].strip("/") or f"body_{b}"
                count = seen.get(label, 0)
                seen[label] = count + 1
                name = label if count == 0 else f"{label}_{count}"
                prim_path = f"{root}/{name}"
                body = UsdGeom.Xform.Define(self.stage, prim_path)
                self.ops.append((int(b), body.AddTranslateOp(), body.AddOrientOp()))
                source = _source(labels[b])
                if source is not None:
                    visuals = UsdGeom.Xform.Define(self.stage, f"{prim_path}/visuals").GetPrim()
                    visuals.GetReferences().AddReference(os.path.join(asset_dir, source[0]), source[1])
                if b in target_bodies:
                    self.variant_prims.append(self._variants(prim_path, asset_dir))
                if labels[b] == "/ur5e/robotiq_base":
                    self._camera(f"{prim_path}/wrist_camera")

    def _variants(self, prim_path: str, asset_dir: str) -> list[Usd.Prim]:
        stage_name, root = (
            ("pegs.usda", "/pegs") if self.env.config.task == "assembly" else ("objects.usda", "/objects")
        )
        prims = []
        for name in self.env.scene.variant_names:
            prim = UsdGeom.Xform.Define(self.stage, f"{prim_path}/{name}").GetPrim()
            prim.GetReferences().AddReference(os.path.join(asset_dir, stage_name), f"{root}/{name}/visuals")
            prims.append(prim)
        return prims

    def _camera(self, path: str) -> None:
        env = self.env
        shapes = env.scene.site_shape["wrist_camera"].numpy()
        local = env.model.shape_transform.numpy()[shapes[0]]
        camera = UsdGeom.Camera.Define(self.stage, path)
        camera.AddTranslateOp().Set(Gf.Vec3d(*local[:3].tolist()))
        camera.AddOrientOp().Set(quat(Rotation.from_quat(local[3:7]).as_matrix()))
        focal = CAMERA_APERTURE / (2.0 * math.tan(CAMERA_FOV[0] / 2.0))
        camera.CreateFocalLengthAttr(focal)
        camera.CreateHorizontalApertureAttr(CAMERA_APERTURE)
        camera.CreateVerticalApertureAttr(2.0 * focal * math.tan(CAMERA_FOV[1] / 2.0))
        camera.CreateClippingRangeAttr(Gf.Vec2f(0.01, 10.0))

    def record(self) -> None:
        """Write the current poses (and visible object variants) at the next time code."""
        body_q = self.env.state_0.body_q.numpy()
        t = Usd.TimeCode(self.frame)
        for b, translate, orient in self.ops:
            p = body_q[b]
            translate.Set(Gf.Vec3d(*p[:3].astype(float).tolist()), t)
            orient.Set(Gf.Quatf(float(p[6]), float(p[3]), float(p[4]), float(p[5])), t)
        variants = self.env.disturbances.variant.numpy()
        for w, prims in enumerate(self.variant_prims):
            for v, prim in enumerate(prims):
                vis = UsdGeom.Tokens.inherited if v == variants[w] else UsdGeom.Tokens.invisible
                UsdGeom.Imageable(prim).GetVisibilityAttr().Set(vis, t)
        self.frame += 1

    def close(self) -> str:
        self.stage.SetEndTimeCode(max(self.frame - 1, 0))
        self.stage.GetRootLayer().Save()
        return self.path
