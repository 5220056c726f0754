"""Procedural kitchen layouts: a layout seed and a style seed -> a :class:`SceneSpec`.

Counter runs follow one to three walls (``one_wall``, ``L``, ``galley``, ``U``). Each run is a row of base
modules (plain counters, door cabinets, drawer cabinets, a sink, a stove); a microwave sits on one plain
counter (its hinged door is the target of ``close_door``, its start button that of ``turn_on_microwave``);
wall cabinets hang above part of the north run, one of them with a single hinged door. Sizes, order and positions come from the layout seed, colours and textures from the style
seed. A layout is re-drawn (deterministically, with the attempt number mixed into the seed) until every
task's training base pose is collision-free, so every scene supports every task.
"""

from __future__ import annotations

import math
import re

import numpy as np

from mobipi_pipeline.errors import InputError, unknown_choice
from mobipi_pipeline.sim.footprint import footprint_free, initial_fixture_state
from mobipi_pipeline.sim.scene_spec import MICROWAVE_SETBACK, FixtureSpec, JointSpec, SceneSpec
from mobipi_pipeline.sim.style import TEST_STYLE_BASE, TRAIN_STYLE_BASE, make_style
from mobipi_pipeline.sim.tasks import TASKS, training_base_pose

SHAPES = ("one_wall", "L", "galley", "U")
COUNTER_HEIGHT = 0.90
COUNTER_DEPTH = 0.60
WALL_HEIGHT = 2.60
WALL_CABINET_BOTTOM = 1.45
WALL_CABINET_DEPTH = 0.35
WALL_CABINET_HEIGHT = 0.70
CORNER = COUNTER_DEPTH

# Canonical scenes: layout seeds and style seeds of the five training and five test kitchens.
TRAIN_LAYOUT_BASE = 10
TEST_LAYOUT_BASE = 20
CANONICAL_SCENES: dict[str, tuple[int, int]] = {
    **{f"train-{i}": (TRAIN_LAYOUT_BASE + i, TRAIN_STYLE_BASE + i) for i in range(5)},
    **{f"test-{i}": (TEST_LAYOUT_BASE + i, TEST_STYLE_BASE + i) for i in range(5)},
}
TRAIN_SCENES = tuple(k for k in CANONICAL_SCENES if k.startswith("train-"))
TEST_SCENES = tuple(k for k in CANONICAL_SCENES if k.startswith("test-"))
_PROC_KEY = re.compile(r"^proc-l(\d+)-s(\d+)$")


def procedural_key(layout_seed: int, style_seed: int) -> str:
    """Scene key of an arbitrary (layout seed, style seed) pair, e.g. ``proc-l7-s1234``."""
    return f"proc-l{int(layout_seed)}-s{int(style_seed)}"


def seeds_for_key(key: str, extra: dict[str, tuple[int, int]] | None = None) -> tuple[int, int]:
    """(layout seed, style seed) of a scene key: canonical, ``proc-l<L>-s<S>``, or one of ``extra``."""
    if key in CANONICAL_SCENES:
        return CANONICAL_SCENES[key]
    if extra and key in extra:
        return extra[key]
    m = _PROC_KEY.match(key)
    if m:
        return int(m.group(1)), int(m.group(2))
    valid = list(CANONICAL_SCENES) + sorted(extra or {}) + ["proc-l<layout seed>-s<style seed>"]
    raise unknown_choice("scene", key, valid)


# ---------------------------------------------------------------------------------------------------------
# Walls and runs
# ---------------------------------------------------------------------------------------------------------
WALL_YAW = {"north": 0.0, "south": math.pi, "west": math.pi / 2, "east": -math.pi / 2}


def wall_origin(wall: str, t: float, W: float, D: float, inset: float = COUNTER_DEPTH) -> tuple[float, float]:
    """World xy of the module-frame origin at run coordinate ``t`` along ``wall``.

    ``t`` grows to the right of a person facing the wall; ``inset`` is how far the front edge sits off the wall.
    """
    if wall == "north":
        return t, D - inset
    if wall == "south":
        return W - t, inset
    if wall == "west":
        return inset, t
    if wall == "east":
        return W - inset, D - t
    raise ValueError(wall)


def _runs(shape: str, W: float, D: float, rng: np.random.Generator) -> list[tuple[str, float, float]]:
    """Counter runs as (wall, t_start, t_end) in run coordinates, corners resolved."""
    if shape == "one_wall":
        length = W * rng.uniform(0.85, 1.0)
        start = rng.uniform(0.0, W - length)
        return [("north", start, start + length)]
    if shape == "galley":
        return [("north", 0.0, W * rng.uniform(0.85, 1.0)), ("south", 0.0, W * rng.uniform(0.7, 1.0))]
    side_len = lambda: rng.uniform(1.3, D - COUNTER_DEPTH - 1.1)  # noqa: E731
    if shape == "L":
        side = str(rng.choice(["west", "east"]))
        runs = [("north", 0.0, W)]
        L = side_len()
        if side == "west":  # west run: t = world y, corner at the north end (t = D - depth)
            runs.append(("west", D - CORNER - L, D - CORNER))
        else:  # east run: t = D - world y, corner at t = depth
            runs.append(("east", CORNER, CORNER + L))
        return runs
    if shape == "U":
        Lw, Le = side_len(), side_len()
        return [("west", D - CORNER - Lw, D - CORNER), ("north", 0.0, W), ("east", CORNER, CORNER + Le)]
    raise unknown_choice("kitchen shape", shape, SHAPES)


# ---------------------------------------------------------------------------------------------------------
# Modules
# ---------------------------------------------------------------------------------------------------------
def _module(kind: str, rng: np.random.Generator) -> dict:
    """Width and kind-specific parameters of one base module (placement comes later)."""
    u = rng.uniform
    if kind == "sink":
        return {"kind": kind, "width": u(0.75, 0.90), "params": {"faucet_side": float(u(-0.06, 0.06))}}
    if kind == "stove":
        return {"kind": kind, "width": u(0.72, 0.80), "params": {}}
    if kind == "drawer_cabinet":
        return {"kind": kind, "width": u(0.45, 0.60), "params": {"drawer_height": u(0.13, 0.17)}}
    if kind == "door_cabinet":
        return {"kind": kind, "width": u(0.40, 0.60), "params": {"hinge": str(rng.choice(["left", "right"]))}}
    if kind == "counter":
        return {"kind": kind, "width": u(0.45, 0.90), "params": {"fronts": int(rng.integers(1, 3))}}
    if kind == "microwave_counter":
        return {"kind": "counter", "width": u(0.68, 0.85), "params": {"fronts": 2, "microwave": True}}
    raise ValueError(kind)


def _joint(fixture: str, role: str, kind: str, rng_: tuple[float, float], closed: float, opened: float) -> JointSpec:
    return JointSpec(name=f"{fixture}__{role}", kind=kind, range=(float(rng_[0]), float(rng_[1])),
                     closed=float(closed), opened=float(opened))


def _joints_for(name: str, kind: str, params: dict) -> list[JointSpec]:
    if kind == "door_cabinet" or (kind == "wall_cabinet" and params.get("single_door")):
        return [_joint(name, "door", "hinge", (0.0, math.pi / 2), 0.0, math.pi / 2)]
    if kind == "drawer_cabinet":
        return [_joint(name, "drawer", "slide", (0.0, 0.30), 0.0, 0.30)]
    if kind == "sink":
        return [_joint(name, "handle", "hinge", (-math.pi / 2, math.pi / 2), 0.0, math.pi / 2)]
    if kind == "stove":
        return [_joint(name, f"knob{i}", "hinge", (-2 * math.pi, 2 * math.pi), 0.0, math.pi) for i in range(6)]
    if kind == "microwave":
        return [
            _joint(name, "door", "hinge", (0.0, math.pi / 2), 0.0, math.pi / 2),
            _joint(name, "button", "slide", (0.0, 0.012), 0.0, 0.012),
            _joint(name, "on_flag", "slide", (0.0, 0.012), 0.0, 0.012),
        ]
    return []


def _round(v: float) -> float:
    return round(float(v), 5)


def _draw_layout(layout_seed: int, attempt: int) -> dict:
    rng = np.random.default_rng([int(layout_seed), int(attempt), 0x1A70])
    shape = SHAPES[int(layout_seed) % len(SHAPES)]
    W = {"one_wall": (4.8, 5.6), "L": (4.2, 5.2), "galley": (4.4, 5.4), "U": (4.4, 5.4)}[shape]
    D = {"one_wall": (3.6, 4.4), "L": (3.8, 4.8), "galley": (3.8, 4.4), "U": (4.0, 4.8)}[shape]
    W, D = rng.uniform(*W), rng.uniform(*D)
    runs = _runs(shape, W, D, rng)
    has_west = any(r[0] == "west" for r in runs)
    has_east = any(r[0] == "east" for r in runs)

    required = ["sink", "stove", "drawer_cabinet", "door_cabinet", "microwave_counter"]
    modules_by_run: list[list[dict]] = [[] for _ in runs]
    usable = []
    for i, (wall, t0, t1) in enumerate(runs):
        a, b = t0, t1
        if wall == "north":  # blind corners where a side run meets the north run
            if has_west:
                modules_by_run[i].append({"kind": "counter", "width": CORNER, "params": {"fronts": 0, "corner": True}})
                a += CORNER
            if has_east:
                b -= CORNER
        usable.append(b - a)
    # The stove, sink and microwave counter go on the north run (long, and under the wall cabinets); the
    # drawer and door cabinets anywhere they fit.
    north = [i for i, r in enumerate(runs) if r[0] == "north"][0]
    placed = {i: [] for i in range(len(runs))}
    order = list(rng.permutation(len(required)))
    for j in order:
        kind = required[j]
        mod = _module(kind, rng)
        if kind in ("sink", "stove", "microwave_counter") or len(runs) == 1:
            target = north
        else:
            cands = [i for i in range(len(runs)) if usable[i] - sum(m["width"] for m in placed[i]) > mod["width"] + 0.9]
            target = int(rng.choice(cands)) if cands else north
        placed[target].append(mod)
    for i in range(len(runs)):
        mods = placed[i]
        free = usable[i] - sum(m["width"] for m in mods)
        fillers = []
        while free > 0.45:
            kind = "door_cabinet" if rng.uniform() < 0.25 else "counter"
            m = _module(kind, rng)
            m["width"] = min(m["width"], free)
            if free - m["width"] < 0.45:  # absorb the remainder into this filler
                m["width"] = free
            fillers.append(m)
            free -= m["width"]
        mods = mods + fillers
        perm = rng.permutation(len(mods))
        mods = [mods[k] for k in perm]
        if free > 1e-6 and mods:  # stretch the last module over a sub-0.45 m remainder
            mods[-1]["width"] += free
        modules_by_run[i].extend(mods)
        if runs[i][0] == "north" and has_east:
            modules_by_run[i].append({"kind": "counter", "width": CORNER, "params": {"fronts": 0, "corner": True}})

    # Wall cabinets above the north run: one single-door target cabinet, others random.
    return {"shape": shape, "W": W, "D": D, "runs": runs, "modules": modules_by_run, "rng": rng}


def _materialise(key: str, layout_seed: int, style_seed: int, draw: dict) -> SceneSpec:
    rng: np.random.Generator = draw["rng"]
    W, D = draw["W"], draw["D"]
    fixtures: list[FixtureSpec] = []
    counts: dict[str, int] = {}

    def new_name(kind: str) -> str:
        n = counts.get(kind, 0)
        counts[kind] = n + 1
        return f"{kind}_{n}"

    north_modules: list[tuple[FixtureSpec, float]] = []
    for (wall, t0, _t1), mods in zip(draw["runs"], draw["modules"]):
        t = t0
        for m in mods:
            w = m["width"]
            cx, cy = wall_origin(wall, t + w / 2, W, D)
            name = new_name(m["kind"])
            params = dict(m["params"])
            f = FixtureSpec(name=name, kind=m["kind"], wall=wall, x=_round(cx), y=_round(cy), yaw=_round(WALL_YAW[wall]),
                            width=_round(w), depth=COUNTER_DEPTH, height=COUNTER_HEIGHT,
                            params={k: (_round(v) if isinstance(v, float) else v) for k, v in params.items()})
            f.joints = _joints_for(name, f.kind, f.params)
            fixtures.append(f)
            if wall == "north":
                north_modules.append((f, t + w / 2))
            if params.get("microwave"):
                mw_w, mw_d, mw_h = rng.uniform(0.48, 0.56), rng.uniform(0.36, COUNTER_DEPTH - MICROWAVE_SETBACK - 0.03), rng.uniform(0.28, 0.32)
                slack = (w - mw_w) / 2 - 0.03
                off = rng.uniform(-slack, slack) if slack > 0 else 0.0
                mx, my = wall_origin(wall, t + w / 2 + off, W, D, inset=COUNTER_DEPTH - MICROWAVE_SETBACK)
                mname = new_name("microwave")
                mw = FixtureSpec(name=mname, kind="microwave", wall=wall, x=_round(mx), y=_round(my), yaw=_round(WALL_YAW[wall]),
                                 width=_round(mw_w), depth=_round(mw_d), height=_round(mw_h), z=COUNTER_HEIGHT,
                                 params={"on_counter": name, "panel": 0.14})
                mw.joints = _joints_for(mname, "microwave", mw.params)
                fixtures.append(mw)
            t += w

    # Wall cabinets over the north run (not over the stove, the sink or a corner).
    cand = [(f, t) for f, t in north_modules if f.kind not in ("stove", "sink") and not f.params.get("corner")]
    target_idx = int(rng.integers(len(cand)))
    for k, (f, t) in enumerate(cand):
        if k != target_idx and rng.uniform() < 0.35:
            continue
        single = k == target_idx
        if single:
            w = min(f.width, rng.uniform(0.50, 0.62))
        else:
            w = f.width
        cx, cy = wall_origin("north", t, W, D, inset=WALL_CABINET_DEPTH)
        name = new_name("wall_cabinet")
        params = {"single_door": single, "hinge": str(rng.choice(["left", "right"])), "over": f.name}
        wc = FixtureSpec(name=name, kind="wall_cabinet", wall="north", x=_round(cx), y=_round(cy), yaw=0.0,
                         width=_round(w), depth=WALL_CABINET_DEPTH, height=WALL_CABINET_HEIGHT, z=WALL_CABINET_BOTTOM,
                         params=params)
        wc.joints = _joints_for(name, "wall_cabinet", params)
        fixtures.append(wc)

    targets = {
        "close_door": [f.name for f in fixtures if f.kind == "microwave"][0],
        "turn_on_faucet": [f.name for f in fixtures if f.kind == "sink"][0],
        "turn_on_microwave": [f.name for f in fixtures if f.kind == "microwave"][0],
        "close_drawer": [f.name for f in fixtures if f.kind == "drawer_cabinet"][0],
        "turn_on_stove": [f.name for f in fixtures if f.kind == "stove"][0],
    }
    return SceneSpec(key=key, layout_seed=int(layout_seed), style_seed=int(style_seed), shape=draw["shape"],
                     width=_round(W), depth=_round(D), wall_height=WALL_HEIGHT, counter_height=COUNTER_HEIGHT,
                     counter_depth=COUNTER_DEPTH, fixtures=fixtures, style=make_style(style_seed), targets=targets)


def generate_scene(layout_seed: int, style_seed: int, key: str | None = None, max_attempts: int = 64) -> SceneSpec:
    """Build the spec of a kitchen from its seeds. Same seeds -> identical spec. A drawn layout is rejected, and
    the next attempt drawn, while a task's training-relative pose is blocked (every task's demos come from that
    pose, on the same side of its fixture in every layout); after ``max_attempts`` the error names the tasks."""
    if int(layout_seed) < 0 or int(style_seed) < 0:
        raise InputError(f"scene seeds must be non-negative, got layout {layout_seed}, style {style_seed}")
    key = key or procedural_key(layout_seed, style_seed)
    blocked: dict[str, int] = {}
    for attempt in range(max_attempts):
        spec = _materialise(key, layout_seed, style_seed, _draw_layout(layout_seed, attempt))
        bad = [t for t in TASKS if not footprint_free(spec, np.asarray([training_base_pose(spec, t)]),
                                                      fixture_state=initial_fixture_state(spec, t), margin=0.01)[0]]
        if not bad:
            return spec
        for t in bad:
            blocked[t] = blocked.get(t, 0) + 1
    why = ", ".join(f"{t} in {n}" for t, n in sorted(blocked.items()))
    raise InputError(f"layout seed {layout_seed}: no layout in {max_attempts} attempts hosts every task's "
                     f"training-relative pose (blocked: {why})")


def scene_for_key(key: str, extra: dict[str, tuple[int, int]] | None = None) -> SceneSpec:
    layout_seed, style_seed = seeds_for_key(key, extra)
    return generate_scene(layout_seed, style_seed, key=key)
