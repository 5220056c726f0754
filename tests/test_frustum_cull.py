"""Frustum culling (sim/frustum_cull.py) leaves renders unchanged to the bit while dropping geoms."""

import functools

import numpy as np

from mobipi_pipeline.sim import frustum_cull
from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv

CAMS = ("agentview_left", "agentview_right")


def test_culled_renders_equal_plain_ones_over_a_rollout(scenes):
    env = KitchenTaskEnv(scenes("train-1"), "close_drawer", camera_names=list(CAMS))
    ctx = env.sim._render_context_offscreen
    assert ctx._frustum_culled
    culled_render, plain_render = ctx.render, functools.partial(type(ctx).render, ctx)
    model, data = env.sim.model._model, env.sim.data._data
    groups = model.geom_group.copy()
    env.reset_episode(seed=4)
    actions = np.random.default_rng(5).uniform(-0.6, 0.6, (8, 7))
    dropped = []
    for a in actions:
        obs, *_ = env.step_arm(a)
        for cam in CAMS:
            visible = frustum_cull.visible_geoms(model, data, model.camera(cam).id, 1.0)
            dropped.append(int((~visible).sum()))
            views = []
            for render in (culled_render, plain_render):
                ctx.render = render
                views.append(env.render_views([cam], size=96)[cam])
            ctx.render = culled_render
            culled, plain = views
            np.testing.assert_array_equal(culled.rgb, plain.rgb)
            np.testing.assert_array_equal(culled.depth, plain.depth)
            np.testing.assert_array_equal(culled.labels, plain.labels)
            np.testing.assert_array_equal(model.geom_group, groups)  # put back after each render
            # the observation the policy reads went through the culled path too
            ctx.render = plain_render
            plain_obs = env.sim.render(width=128, height=128, camera_name=cam)
            ctx.render = culled_render
            np.testing.assert_array_equal(obs[f"{cam}_image"], plain_obs[::-1])
    assert min(dropped) > 0  # every frame left geoms out, so the comparison above tested something
    # a free pose (scans, the simulator renderer of K): the scan camera moved, then rendered both ways
    c2w = np.eye(4)
    c2w[:3, 3] = (*env.base_pose()[:2], 1.2)
    views = []
    for render in (culled_render, plain_render):
        ctx.render = render
        views.append(env.render_from_pose(c2w, size=64))
    ctx.render = culled_render
    for a, b in zip(views[0].__dict__.values(), views[1].__dict__.values()):
        np.testing.assert_array_equal(a, b)
    env.close()


def test_visible_geoms_keeps_what_is_ahead_and_drops_what_is_behind(scenes):
    env = KitchenTaskEnv(scenes("train-0"), "close_door", camera_names=[])
    env.reset_episode(seed=0)
    model, data = env.sim.model._model, env.sim.data._data
    cid = model.camera("agentview_left").id
    rot = data.cam_xmat[cid].reshape(3, 3)
    forward = -rot[:, 2]
    g = next(i for i in range(model.ngeom) if model.geom_rbound[i] > 0)
    r = model.geom_rbound[g]
    data.geom_xpos[g] = data.cam_xpos[cid] + forward * (r + 1.0)  # 1 m straight ahead
    assert frustum_cull.visible_geoms(model, data, cid, 1.0)[g]
    data.geom_xpos[g] = data.cam_xpos[cid] - forward * (r + 1.0)  # 1 m behind
    assert not frustum_cull.visible_geoms(model, data, cid, 1.0)[g]
    data.geom_xpos[g] = data.cam_xpos[cid] - forward * (r * 0.5)  # the camera inside its bounding sphere
    assert frustum_cull.visible_geoms(model, data, cid, 1.0)[g]
    env.close()
