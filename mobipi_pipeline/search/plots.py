"""Plots of a pose search: the top-down map (every evaluated pose an arrow: viridis by score where valid, black
= target not visible, red = collision, grey = outside the view cone; training, start, chosen and reached poses
marked), best-so-far curves (score and distance of the best pose to the training pose), and a strip of the
best and worst rendered views. All return PNG bytes."""

from __future__ import annotations

import numpy as np

from mobipi_pipeline.plotting import figure_png, pyplot
from mobipi_pipeline.score.kscore import CODE_COLLISION, CODE_CONE, CODE_NOT_VISIBLE


def _pose_marker(ax, pose, colour, label, size=0.35):
    if pose is None:
        return
    x, y, yaw = pose[:3]
    ax.annotate("", xy=(x + size * np.cos(yaw), y + size * np.sin(yaw)), xytext=(x, y),
                arrowprops=dict(arrowstyle="-|>", color=colour, lw=2.2))
    ax.plot([x], [y], "o", color=colour, ms=7, mec="white", label=label)


def draw_occupancy(ax, occupancy) -> None:
    """The occupancy grid (either band occupied = dark) and the floor rectangle, in world metres."""
    occ = occupancy.occupied | occupancy.occupied_high
    h, w = occ.shape
    x0, y0 = occupancy.origin
    r = occupancy.resolution
    ax.imshow(np.where(occ, 0.35, 1.0), cmap="gray", vmin=0, vmax=1, origin="lower",
              extent=(x0, x0 + w * r, y0, y0 + h * r), interpolation="nearest")
    fx0, fy0, fx1, fy1 = occupancy.floor
    ax.plot([fx0, fx1, fx1, fx0, fx0], [fy0, fy0, fy1, fy1, fy0], "k-", lw=0.8)


def topdown_map(occupancy, poses, codes, training_pose=None, start_pose=None, chosen_pose=None, reached_pose=None,
                title: str = "") -> bytes:
    """``occupancy``: an ``OccupancyGrid`` (background: occupied cells); ``codes``: the scorer's codes."""
    plt = pyplot()
    poses, codes = np.asarray(poses, float), np.asarray(codes, float)
    fig, ax = plt.subplots(figsize=(6.4, 6.2), dpi=110)
    draw_occupancy(ax, occupancy)
    fx0, fy0, fx1, fy1 = occupancy.floor
    L = 0.12
    u, v = L * np.cos(poses[:, 2]), L * np.sin(poses[:, 2])
    for code, colour, label in ((CODE_CONE, "0.6", "outside cone"), (CODE_COLLISION, "red", "collision"),
                                (CODE_NOT_VISIBLE, "black", "not visible")):
        m = codes == code
        if m.any():
            ax.quiver(poses[m, 0], poses[m, 1], u[m], v[m], color=colour, angles="xy", scale_units="xy", scale=1,
                      width=0.003, alpha=0.55, label=f"{label} ({m.sum()})")
    ok = codes >= 0
    if ok.any():
        q = ax.quiver(poses[ok, 0], poses[ok, 1], u[ok], v[ok], codes[ok], cmap="viridis", angles="xy",
                      scale_units="xy", scale=1, width=0.004, clim=(0, max(codes[ok].max(), 1e-6)))
        fig.colorbar(q, ax=ax, fraction=0.04, label="K(p)")
    _pose_marker(ax, training_pose, "tab:green", "training-relative pose")
    _pose_marker(ax, start_pose, "tab:blue", "start pose")
    _pose_marker(ax, chosen_pose, "tab:orange", "chosen pose")
    _pose_marker(ax, reached_pose, "tab:purple", "reached pose")
    ax.set_xlim(fx0 - 0.2, fx1 + 0.2)
    ax.set_ylim(fy0 - 0.2, fy1 + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"pose search: {len(poses)} evaluations")
    # below the axes: inside, the box hid poses near the counters (a training pose once)
    ax.legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=3, framealpha=0.85)
    fig.tight_layout()
    return figure_png(fig)


def pose_distance(a, b) -> tuple[np.ndarray, np.ndarray]:
    """Position (m) and absolute yaw (rad) distance between pose arrays (..., 3)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    pos = np.linalg.norm(a[..., :2] - b[..., :2], axis=-1)
    yaw = np.abs((a[..., 2] - b[..., 2] + np.pi) % (2 * np.pi) - np.pi)
    return pos, yaw


def best_so_far_plot(scores, poses, training_pose=None, title: str = "") -> bytes:
    plt = pyplot()
    scores = np.asarray(scores, float)
    best_idx = np.array([int(np.argmax(scores[: i + 1])) for i in range(len(scores))])
    ncols = 2 if training_pose is not None else 1
    fig, axes = plt.subplots(1, ncols, figsize=(4.2 * ncols, 3.2), dpi=110, squeeze=False)
    axes[0, 0].plot(np.maximum.accumulate(scores), lw=1.4)
    axes[0, 0].set_xlabel("evaluation")
    axes[0, 0].set_ylabel("best K(p) so far")
    if training_pose is not None:
        pos, yaw = pose_distance(np.asarray(poses)[best_idx], training_pose)
        ax = axes[0, 1]
        ax.plot(pos * 100, lw=1.4, label="position (cm)")
        ax.plot(np.degrees(yaw), lw=1.4, label="yaw (deg)")
        ax.set_xlabel("evaluation")
        ax.set_ylabel("best pose vs training pose")
        ax.legend(fontsize=7)
    fig.suptitle(title or "best so far", fontsize=9)
    fig.tight_layout()
    return figure_png(fig)


def render_strip(renderer, poses, scores, k: int = 3) -> bytes:
    """Both base cameras' views of the k best and k worst valid poses (top row best), with their scores."""
    from PIL import Image, ImageDraw

    from mobipi_pipeline.sim.scene_artifacts import png_bytes

    scores = np.asarray(scores, float)
    valid = np.nonzero(scores > 0)[0]
    if len(valid) == 0:
        valid = np.arange(len(scores))
    order = valid[np.argsort(-scores[valid])]
    picks = [order[:k], order[::-1][:k]]
    rows = []
    for idx in picks:
        rgb, _ = renderer.render(np.asarray(poses)[idx], labels=False)  # (n, cams, H, W, 3)
        tiles = []
        for j, i in enumerate(idx):
            tile = Image.fromarray(np.concatenate(list(rgb[j]), axis=1))
            ImageDraw.Draw(tile).text((4, 4), f"K={scores[i]:.3f}", fill=(255, 255, 0))
            tiles.append(np.asarray(tile))
        while len(tiles) < k:
            tiles.append(np.zeros_like(tiles[0]))
        rows.append(np.concatenate(tiles, axis=1))
    return png_bytes(np.concatenate(rows, axis=0))
