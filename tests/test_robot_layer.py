"""The robot layer (score/robot_layer.py): the arm as the base cameras see it, composited onto splat renders."""

import numpy as np
import pytest
import torch

from mobipi_pipeline.score.renderers import CAMS, SplatRenderer
from mobipi_pipeline.score.robot_layer import RobotLayer, robot_layer


def _splat(n: int = 2000):
    """Gaussians in front of a base at the origin facing +x; label 1 ("robot" in the names) nowhere, 2 = the
    target on the right half."""
    g = torch.Generator().manual_seed(3)
    means = torch.cat([1.0 + 2.0 * torch.rand(n, 1, generator=g), 2.0 * torch.rand(n, 1, generator=g) - 1.0,
                       2.0 * torch.rand(n, 1, generator=g)], 1)
    labels = torch.full((n, 3), -4.0)
    labels[torch.arange(n), 2 * (means[:, 1] < 0).long()] = 4.0
    return {"means": means, "quats": torch.randn(n, 4, generator=g),
            "scales": torch.log(0.04 + 0.05 * torch.rand(n, 3, generator=g)), "opacities": torch.zeros(n) + 2.0,
            "colors": torch.randn(n, 3, generator=g), "labels": labels}, ["background", "robot", "cabinet"]


def test_the_layer_is_the_arm_in_both_base_cameras():
    layer = robot_layer("close_door", 64)
    assert layer is robot_layer("close_door", 64)  # rendered once per process
    assert layer.rgb.shape == (len(CAMS), 64, 64, 3) and layer.mask.shape == (len(CAMS), 64, 64)
    share = layer.mask.mean(axis=(1, 2))
    assert np.all((share > 0.03) & (share < 0.5)), share  # the arm fills a part of each view, not all of it
    assert layer.mask[:, -1].any() and not layer.mask[:, 0].all()  # it reaches in from the bottom edge
    lit = layer.rgb[layer.mask].astype(float).mean()
    assert lit > 60  # the arm is drawn (white links), not the hidden background


def test_composited_renders_show_the_arm_and_hide_the_target_behind_it():
    params, names = _splat()
    size = 48
    mask = np.zeros((len(CAMS), size, size), bool)
    mask[:, size // 2:, :] = True  # the lower half of each view
    layer = RobotLayer(rgb=np.full((len(CAMS), size, size, 3), 7, np.uint8), mask=mask)
    plain = SplatRenderer(params, names, size=size, backend="torch")
    robot = SplatRenderer(params, names, size=size, backend="torch", robot_layer=layer)
    poses = np.array([[0.0, 0.0, 0.0], [0.1, -0.1, 0.1]])
    rgb0, lab0 = plain.render(poses)
    rgb1, lab1 = robot.render(poses)
    m = np.broadcast_to(mask, rgb0.shape[:4])
    assert np.all(rgb1[m] == 7) and np.array_equal(rgb1[~m], rgb0[~m])
    assert np.all(lab1[m] == names.index("robot")) and np.array_equal(lab1[~m], lab0[~m])
    _, frac0, cover0 = plain.render_target(poses, 2, grid=4)
    rgbt, frac1, cover1 = robot.render_target(poses, 2, grid=4)
    rgbt = rgbt.cpu().numpy()
    assert np.all(rgbt[m] == 7)  # the target-only render (fewer channels) carries the arm too
    assert np.abs(rgbt[~m].astype(int) - rgb0[~m]).max() <= 1
    assert np.all(frac1 < frac0) and frac0.min() > 0.05
    assert float(cover1[:, :, 2:].max()) == 0.0 and torch.equal(cover1[:, :, :2], cover0[:, :, :2])
    with pytest.raises(ValueError, match="robot layer is 2 cameras x 48 px; the renderer draws 2 x 64 px"):
        SplatRenderer(params, names, size=64, backend="torch", robot_layer=layer)


def test_a_profile_turns_the_layer_on_for_the_benchmark_methods(tmp_path):
    from mobipi_pipeline.benchmark.methods import MethodContext, _renderer
    from mobipi_pipeline.profiles import get_profile
    from mobipi_pipeline.splats.model import save_splat

    assert get_profile("smoke").score_robot_layer  # small and paper: off until the GPU table is measured with it
    assert not get_profile("small").score_robot_layer and not get_profile("paper").score_robot_layer
    params, names = _splat()
    save_splat(params, tmp_path, names, {"note": "test"})
    kw = dict(task="close_door", spec=None, start_pose=np.zeros(3), seed=0, occupancy=None, splat_dir=tmp_path,
              render_size=48)
    assert _renderer(MethodContext(**kw))._robot is None
    with_arm = _renderer(MethodContext(**kw, robot_layer=True))
    assert with_arm._robot is not None and bool(with_arm._robot[1].any())
