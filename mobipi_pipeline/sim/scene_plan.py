"""A kitchen's floor plan from its spec: the room, each fixture as its footprint (labelled by kind), each task's
target and training base pose, metres on both axes. What the ``kitchen_scenes`` asset shows in Dagster beside
the simulator's top-down render (a picture of the room, not a plan of it). Wall-mounted fixtures (cabinets,
the microwave) are dashed and drawn over what stands below them."""

from __future__ import annotations

import numpy as np

from mobipi_pipeline.plotting import figure_png, pyplot
from mobipi_pipeline.sim.scene_spec import SceneSpec

KIND_COLOURS = {"counter": "#c8b89a", "sink": "#7fb3d5", "stove": "#e59866", "microwave": "#c39bd3",
                "door_cabinet": "#d5d8dc", "drawer_cabinet": "#d6c6a8", "wall_cabinet": "#e5e8e8"}


def footprint(f) -> np.ndarray:
    """The fixture's footprint corners (4 x 2, world metres): ``(x, y)`` is the centre of its front face, its
    width runs along its local x and its depth behind the face, along local +y, to the wall (as ``sim/mjcf.py``
    builds the module)."""
    c, s = np.cos(f.yaw), np.sin(f.yaw)
    local = np.array([[-f.width / 2, 0.0], [f.width / 2, 0.0], [f.width / 2, f.depth], [-f.width / 2, f.depth]])
    return local @ np.array([[c, s], [-s, c]]) + np.array([f.x, f.y])


def plan_png(spec: SceneSpec, tasks: list[str] | None = None) -> bytes:
    from matplotlib.patches import Polygon

    from mobipi_pipeline.sim.tasks import training_base_pose

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 5.2), dpi=100)
    ax.add_patch(Polygon([(0, 0), (spec.width, 0), (spec.width, spec.depth), (0, spec.depth)], closed=True,
                         facecolor="#f4f1ea", edgecolor="black", lw=2.0))
    for f in sorted(spec.fixtures, key=lambda f: f.z):  # wall-mounted ones (cabinets, microwaves) drawn on top
        corners = footprint(f)
        high = f.z > 0.5
        ax.add_patch(Polygon(corners, closed=True, facecolor=KIND_COLOURS.get(f.kind, "#d5d8dc"),
                             edgecolor="#444444", lw=0.8, ls="--" if high else "-", alpha=0.45 if high else 0.95))
        if not high or f.kind == "microwave":
            cx, cy = corners.mean(axis=0)
            ax.text(cx, cy, f.kind.replace("_cabinet", "\ncabinet"), ha="center", va="center", fontsize=5.5)
    colours = plt.get_cmap("tab10")
    targets = {t: n for t, n in spec.targets.items() if tasks is None or t in tasks}
    for i, (task, name) in enumerate(sorted(targets.items())):
        f = spec.fixture(name)
        try:
            x, y, yaw = training_base_pose(spec, task)
        except (KeyError, ValueError):
            continue
        col = colours(i % 10)
        ax.plot([f.x], [f.y], marker="*", ms=11, color=col, mec="black", mew=0.5, ls="none")
        ax.quiver([x], [y], [0.3 * np.cos(yaw)], [0.3 * np.sin(yaw)], color=col, angles="xy", scale_units="xy",
                  scale=1, width=0.008, label=task)
    ax.set_xlim(-0.2, spec.width + 0.2)
    ax.set_ylim(-0.2, spec.depth + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{spec.key}: {spec.shape} kitchen, {spec.width:.2f} x {spec.depth:.2f} m, "
                 f"{len(spec.fixtures)} fixtures", fontsize=9)
    if targets:
        ax.legend(fontsize=6, loc="lower right", title="task: target ★, training base pose →", title_fontsize=6)
    fig.tight_layout()
    return figure_png(fig)
