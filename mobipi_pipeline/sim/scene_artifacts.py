"""Write a kitchen's artifacts (spec JSON, MJCF, a top-down image, one robot view per task) and check it."""

from __future__ import annotations

import hashlib
import io
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from mobipi_pipeline.sim.mjcf import scene_to_mjcf
from mobipi_pipeline.sim.scene_spec import SceneSpec
from mobipi_pipeline.sim.tasks import TASKS

CHECK_CAMERA = "agentview_right"


def png_bytes(rgb: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="PNG")
    return buf.getvalue()


@dataclass
class TaskCheck:
    task: str
    training_pose: list[float]
    collision_free: bool
    contacts: list[str]
    target_pixels: dict[str, int]  # per base camera

    @property
    def ok(self) -> bool:
        return self.collision_free and self.target_pixels.get(CHECK_CAMERA, 0) > 0


def render_task_view(spec: SceneSpec, task: str, camera: str, size: int = 128, env=None):
    """(RenderedView, env) of ``camera`` with the robot at the task's training pose after an episode-0 reset."""
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv

    env = env or KitchenTaskEnv(spec, task, camera_names=[])
    env.reset_episode(0)
    return env.render_views([camera], size=size)[camera], env


def check_task(spec: SceneSpec, task: str, env=None) -> TaskCheck:
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv

    env = env or KitchenTaskEnv(spec, task, camera_names=[])
    env.reset_episode(0)
    pose = env.base_pose()
    contacts = [f"{a}<->{b}" for a, b, d in env.robot_contacts() if d < -1e-4]
    views = env.render_views(["agentview_left", "agentview_right"], size=128, depth=False)
    label = env.target_label()
    px = {c: int((v.labels == label).sum()) for c, v in views.items()}
    return TaskCheck(task=task, training_pose=[round(float(v), 4) for v in pose], collision_free=not contacts,
                     contacts=contacts, target_pixels=px)


def write_scene(spec: SceneSpec, out_dir: str | Path, view_size: int = 128, topdown_size: int = 256) -> dict:
    """Write spec.json, scene.xml, topdown.png, views/<task>.png and manifest.json into ``out_dir``."""
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv

    out = Path(out_dir)
    (out / "views").mkdir(parents=True, exist_ok=True)
    xml = scene_to_mjcf(spec)
    (out / "spec.json").write_text(spec.to_json() + "\n")
    (out / "scene.xml").write_text(xml)
    manifest = {"scene": spec.key, "layout_seed": spec.layout_seed, "style_seed": spec.style_seed, "shape": spec.shape,
                "floor": [spec.width, spec.depth], "fixtures": len(spec.fixtures),
                "mjcf_sha256": hashlib.sha256(xml.encode()).hexdigest(), "checks": {}}
    env = KitchenTaskEnv(spec, next(iter(TASKS)), camera_names=[])  # one env for every task: the model is the same
    try:
        for i, task in enumerate(TASKS):
            env.set_task(task)
            check = check_task(spec, task, env)
            view = env.render_views([CHECK_CAMERA], size=view_size, depth=False, segmentation=False)[CHECK_CAMERA]
            (out / "views" / f"{task}.png").write_bytes(png_bytes(view.rgb))
            if i == 0:
                top = env.render_views(["topdown"], size=topdown_size, depth=False, segmentation=False)["topdown"]
                (out / "topdown.png").write_bytes(png_bytes(top.rgb))
            manifest["checks"][task] = {"ok": check.ok, "collision_free": check.collision_free,
                                        "contacts": check.contacts, "target_pixels": check.target_pixels,
                                        "training_pose": check.training_pose}
    finally:
        env.close()
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    return manifest
