"""Colours and procedural textures of a kitchen, drawn from a style seed.

A style is a plain dict (saved inside the scene spec) of material entries::

    {"floor": {"builtin": "checker", "rgb1": [...], "rgb2": [...], "mark": "edge", "random": 0.0, "repeat": 4}, ...}

Textures are MuJoCo builtins (checker / gradient / flat with speckle), small (64 px) so software rendering
stays fast. Training scenes, demo styles and test scenes use disjoint seed ranges, so test textures are never
seen in training.
"""

from __future__ import annotations

import colorsys

import numpy as np

MATERIAL_SLOTS = (
    "floor", "wall", "cabinet", "front", "countertop", "handle", "appliance", "cooktop", "basin",
    "microwave", "knob",
)

# Seed ranges. Canonical training scenes take 1000+i, test scenes 2000+i; demos draw from DEMO_STYLE_RANGE.
TRAIN_STYLE_BASE = 1000
TEST_STYLE_BASE = 2000
DEMO_STYLE_RANGE = (100_000, 200_000)


def _hsv(h: float, s: float, v: float) -> list[float]:
    return [round(c, 4) for c in colorsys.hsv_to_rgb(h % 1.0, min(max(s, 0), 1), min(max(v, 0), 1))]


def _entry(builtin: str, rgb1, rgb2, mark: str = "none", random: float = 0.0, repeat: float = 1.0,
           markrgb=None, specular: float = 0.2, shininess: float = 0.2) -> dict:
    return {
        "builtin": builtin, "rgb1": rgb1, "rgb2": rgb2, "mark": mark, "random": round(float(random), 4),
        "markrgb": markrgb if markrgb is not None else rgb2, "repeat": round(float(repeat), 3),
        "specular": specular, "shininess": shininess,
    }


def make_style(style_seed: int) -> dict:
    """The style dict for a seed (deterministic)."""
    rng = np.random.default_rng([int(style_seed), 0x5717E])
    u = rng.uniform

    wood_h = u(0.05, 0.12)
    floor_kind = rng.choice(["checker", "checker", "gradient", "flat"])
    floor = _entry(
        str(floor_kind),
        _hsv(wood_h + u(-0.05, 0.05), u(0.05, 0.5), u(0.35, 0.85)),
        _hsv(wood_h + u(-0.05, 0.05), u(0.05, 0.5), u(0.25, 0.75)),
        mark=str(rng.choice(["none", "edge", "random"])), random=u(0.0, 0.08), repeat=u(2.0, 8.0),
    )
    wall = _entry(
        str(rng.choice(["flat", "gradient"])),
        _hsv(u(0, 1), u(0.0, 0.3), u(0.7, 0.97)), _hsv(u(0, 1), u(0.0, 0.3), u(0.6, 0.9)),
        mark="random", random=u(0.0, 0.04), repeat=u(1.0, 3.0),
    )
    cab_h, cab_s, cab_v = u(0, 1), u(0.0, 0.55), u(0.25, 0.95)
    cabinet = _entry("flat", _hsv(cab_h, cab_s, cab_v), _hsv(cab_h, cab_s, cab_v * 0.8), mark="random",
                     random=u(0.0, 0.05), repeat=1.0)
    front = _entry(
        str(rng.choice(["flat", "gradient", "checker"])),
        _hsv(cab_h + u(-0.03, 0.03), cab_s, cab_v * u(0.85, 1.05)),
        _hsv(cab_h + u(-0.03, 0.03), cab_s, cab_v * u(0.6, 0.9)),
        mark=str(rng.choice(["none", "edge"])), random=0.0, repeat=u(1.0, 2.0),
    )
    stone_v = u(0.15, 0.95)
    countertop = _entry("flat", _hsv(u(0, 1), u(0.0, 0.25), stone_v), _hsv(u(0, 1), u(0.0, 0.2), stone_v * 0.7),
                        mark="random", random=u(0.05, 0.3), repeat=u(1.0, 4.0), specular=0.5, shininess=0.5)
    metal_v = u(0.1, 0.9)
    handle = _entry("flat", _hsv(u(0.05, 0.15), u(0.0, 0.5), metal_v), _hsv(0, 0, metal_v), specular=0.8,
                    shininess=0.8)
    appl_v = float(rng.choice([0.12, 0.75, 0.92]))
    appliance = _entry("flat", _hsv(0.6, 0.03, appl_v), _hsv(0.6, 0.03, appl_v * 0.9), specular=0.7, shininess=0.6)
    cooktop = _entry("flat", _hsv(0, 0, u(0.03, 0.2)), _hsv(0, 0, u(0.0, 0.1)), specular=0.9, shininess=0.9)
    basin = _entry("flat", _hsv(0.58, 0.05, u(0.5, 0.9)), _hsv(0.58, 0.05, 0.5), specular=0.9, shininess=0.8)
    mw_v = float(rng.choice([0.1, 0.8, 0.95]))
    microwave = _entry("flat", _hsv(0.0, 0.0, mw_v), _hsv(0.0, 0.0, mw_v * 0.8), specular=0.5, shininess=0.5)
    knob = _entry("flat", _hsv(0, 0, u(0.05, 0.9)), _hsv(0, 0, 0.2), specular=0.6, shininess=0.5)
    style = {
        "floor": floor, "wall": wall, "cabinet": cabinet, "front": front, "countertop": countertop,
        "handle": handle, "appliance": appliance, "cooktop": cooktop, "basin": basin, "microwave": microwave,
        "knob": knob,
        "light": {"diffuse": round(float(u(0.55, 0.85)), 3), "ambient": round(float(u(0.25, 0.4)), 3),
                  "dir_x": round(float(u(-0.4, 0.4)), 3), "dir_y": round(float(u(-0.4, 0.4)), 3)},
    }
    return style
