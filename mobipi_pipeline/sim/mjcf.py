"""Scene spec -> MJCF text of the kitchen arena (floor, walls, lights, cameras, fixtures).

The output is deterministic: identical specs give byte-identical MJCF. Geoms are named
``{fixture}__{part}`` so renders can map segmentation back to fixtures. Collision bits: static fixture geoms
use contype 4, moving parts (doors, drawers, knobs, buttons, handles) contype 8, and all of them conaffinity 1,
so they collide with the robot (contype 1) but never with each other; every visible geom is in group 1 (the
group robosuite cameras render).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

from mobipi_pipeline.sim.geometry import fmt, yaw_quat
from mobipi_pipeline.sim.scene_spec import FixtureSpec, SceneSpec
from mobipi_pipeline.sim.style import MATERIAL_SLOTS

STATIC = {"contype": "4", "conaffinity": "1", "group": "1"}
MOVING = {"contype": "8", "conaffinity": "1", "group": "1"}
VISUAL = {"contype": "0", "conaffinity": "0", "group": "1"}
SCAN_CAMERA = "scan_cam"
BUTTON_PROUD = 0.075    # the microwave's start button stands this far proud of its panel (a plunger)
FRONT_T = 0.02          # thickness of doors and fixed fronts
COUNTER_TOP_T = 0.04
TOE = 0.10              # fronts start this high
FRONT_TOP = 0.84        # base fronts end here (countertop above)


KNOB_SLOT_ORDER = (0, 3, 1, 4, 2, 5)  # knob i sits at x slot KNOB_SLOT_ORDER.index(i): rear/front pairs, left to right


def stove_knob_local(f: FixtureSpec, knob: int) -> tuple[float, float]:
    """(x, y) of stove knob ``knob`` in the stove's module frame."""
    w = f.width
    slot = KNOB_SLOT_ORDER.index(knob)
    return -(w / 2 - 0.09) + slot * (w - 0.18) / 5, 0.19


def microwave_door_width(f: FixtureSpec) -> float:
    return f.width - float(f.params.get("panel", 0.14))


def microwave_button_local(f: FixtureSpec) -> tuple[float, float]:
    """(x, z) of the microwave's start button centre in its module frame (z above the microwave's bottom)."""
    return f.width / 2 - 0.055, 0.32 * f.height


class _Builder:
    def __init__(self, spec: SceneSpec):
        self.spec = spec
        self.root = ET.Element("mujoco", {"model": f"kitchen_{spec.key}"})
        ET.SubElement(self.root, "compiler", {"angle": "radian"})
        vis = ET.SubElement(self.root, "visual")
        light = spec.style["light"]
        ET.SubElement(vis, "headlight", {"ambient": fmt([light["ambient"]] * 3), "diffuse": fmt([0.25] * 3),
                                        "specular": "0 0 0"})
        # MSAA off and no shadow map: the two biggest costs of software rendering.
        ET.SubElement(vis, "quality", {"offsamples": "0", "shadowsize": "0"})
        ET.SubElement(vis, "global", {"offwidth": "640", "offheight": "640"})
        ET.SubElement(vis, "map", {"znear": "0.01", "zfar": "50"})
        self.asset = ET.SubElement(self.root, "asset")
        self.world = ET.SubElement(self.root, "worldbody")
        self._materials()

    # --- assets ------------------------------------------------------------------------------------------
    def _materials(self):
        ET.SubElement(self.asset, "texture", {"name": "kit_sky", "type": "skybox", "builtin": "flat",
                                              "rgb1": "0.9 0.9 0.92", "rgb2": "0.9 0.9 0.92", "width": "8", "height": "8"})
        for slot in MATERIAL_SLOTS:
            e = self.spec.style[slot]
            tex = {"name": f"kit_tex_{slot}", "type": "2d", "builtin": e["builtin"], "rgb1": fmt(e["rgb1"], 4),
                   "rgb2": fmt(e["rgb2"], 4), "width": "64", "height": "64"}
            if e["mark"] != "none":
                tex.update({"mark": e["mark"], "markrgb": fmt(e["markrgb"], 4)})
            if e["random"] > 0:
                tex["random"] = fmt([e["random"]], 4)
                tex.setdefault("mark", "random")
                tex.setdefault("markrgb", fmt(e["markrgb"], 4))
            ET.SubElement(self.asset, "texture", tex)
            ET.SubElement(self.asset, "material", {
                "name": f"kit_{slot}", "texture": f"kit_tex_{slot}", "texrepeat": fmt([e["repeat"]] * 2),
                "texuniform": "true", "specular": fmt([e["specular"]]), "shininess": fmt([e["shininess"]]),
                "reflectance": "0"})
        for name, rgba in (("kit_dark", "0.06 0.06 0.07 1"), ("kit_glass", "0.05 0.06 0.08 1"),
                           ("kit_water", "0.35 0.6 0.95 0"), ("kit_burner", "0.12 0.12 0.12 1"),
                           ("kit_display", "0.1 0.95 0.3 1"), ("kit_button", "0.85 0.85 0.85 1")):
            ET.SubElement(self.asset, "material", {"name": name, "rgba": rgba, "specular": "0.3", "reflectance": "0"})

    # --- helpers -----------------------------------------------------------------------------------------
    @staticmethod
    def box(parent, name, lo, hi, material, cls=STATIC, **extra):
        """An axis-aligned box in the parent's frame from corner ``lo`` to corner ``hi``."""
        c = [(a + b) / 2 for a, b in zip(lo, hi)]
        h = [abs(b - a) / 2 for a, b in zip(lo, hi)]
        attrs = {"name": name, "type": "box", "pos": fmt(c), "size": fmt(h), "material": material, **cls}
        attrs.update({k: str(v) for k, v in extra.items()})
        return ET.SubElement(parent, "geom", attrs)

    @staticmethod
    def inertial(body, mass: float, half, pos=(0.0, 0.0, 0.0)):
        """Explicit inertia (robosuite's compiler only derives inertia from group-0 geoms; ours are group 1)."""
        hx, hy, hz = half
        ixx, iyy, izz = (mass / 3 * (hy**2 + hz**2), mass / 3 * (hx**2 + hz**2), mass / 3 * (hx**2 + hy**2))
        ET.SubElement(body, "inertial", {"pos": fmt(pos), "mass": fmt([mass]), "diaginertia": " ".join(f"{v:.6g}" for v in (ixx, iyy, izz))})

    def module_body(self, f: FixtureSpec) -> ET.Element:
        return ET.SubElement(self.world, "body", {"name": f.name, "pos": fmt([f.x, f.y, f.z]),
                                                  "quat": fmt(yaw_quat(f.yaw), 6)})

    def hinged_door(self, body, f: FixtureSpec, width, z0, z1, hinge, handle_z, joint=True, part="door"):
        """A door in front of the module face (y in [-FRONT_T, 0]), hinged on its left or right edge."""
        sign = -1.0 if hinge == "left" else 1.0
        hx = sign * width / 2
        d = ET.SubElement(body, "body", {"name": f"{f.name}__{part}_body", "pos": fmt([hx, -FRONT_T / 2, (z0 + z1) / 2])})
        self.inertial(d, 1.5, (width / 2, FRONT_T / 2, (z1 - z0) / 2), (-sign * width / 2, 0, 0))
        if joint:
            ET.SubElement(d, "joint", {"name": f"{f.name}__{part}", "type": "hinge",
                                      "axis": fmt([0, 0, 1 if hinge == "right" else -1]), "range": fmt([0, math.pi / 2]),
                                      "limited": "true", "damping": "0.6", "frictionloss": "0.05", "armature": "0.02"})
        cls = MOVING if joint else STATIC
        hz = (z1 - z0) / 2
        w = width - 0.004
        self.box(d, f"{f.name}__{part}", (-sign * 0.002, -FRONT_T / 2, -hz), (-sign * (w + 0.002), FRONT_T / 2, hz),
                 "kit_front", cls)
        hxp = -sign * (w - 0.045)
        hz_c = handle_z - (z0 + z1) / 2
        self.box(d, f"{f.name}__{part}_handle", (hxp - 0.008, -FRONT_T / 2 - 0.028, hz_c - 0.07),
                 (hxp + 0.008, -FRONT_T / 2 - 0.012, hz_c + 0.07), "kit_handle", cls)
        for k, dz in enumerate((-0.06, 0.06)):
            self.box(d, f"{f.name}__{part}_standoff{k}", (hxp - 0.005, -FRONT_T / 2 - 0.013, hz_c + dz - 0.005),
                     (hxp + 0.005, -FRONT_T / 2, hz_c + dz + 0.005), "kit_handle", VISUAL)

    def fixed_fronts(self, body, f: FixtureSpec, count: int, z0: float, z1: float, handles_at: str = "top"):
        w = f.width
        if count <= 0:
            self.box(body, f"{f.name}__front", (-w / 2 + 0.002, -FRONT_T, z0), (w / 2 - 0.002, 0, z1), "kit_front")
            return
        pw = w / count
        for i in range(count):
            xa, xb = -w / 2 + i * pw + 0.002, -w / 2 + (i + 1) * pw - 0.002
            self.box(body, f"{f.name}__front{i}", (xa, -FRONT_T, z0), (xb, 0, z1), "kit_front")
            hx = xb - 0.04 if (count == 1 or i == 0) else xa + 0.04
            hz = z1 - 0.08 if handles_at == "top" else (z0 + z1) / 2
            self.box(body, f"{f.name}__front{i}_handle", (hx - 0.008, -FRONT_T - 0.02, hz - 0.06),
                     (hx + 0.008, -FRONT_T, hz + 0.06), "kit_handle")

    def countertop(self, body, f: FixtureSpec, hole=None):
        w, d, top = f.width, f.depth, self.spec.counter_height
        z0 = top - COUNTER_TOP_T
        if hole is None:
            self.box(body, f"{f.name}__countertop", (-w / 2, -0.03, z0), (w / 2, d, top), "kit_countertop")
            return
        (hx0, hy0), (hx1, hy1) = hole
        self.box(body, f"{f.name}__countertop_front", (-w / 2, -0.03, z0), (w / 2, hy0, top), "kit_countertop")
        self.box(body, f"{f.name}__countertop_back", (-w / 2, hy1, z0), (w / 2, d, top), "kit_countertop")
        self.box(body, f"{f.name}__countertop_left", (-w / 2, hy0, z0), (hx0, hy1, top), "kit_countertop")
        self.box(body, f"{f.name}__countertop_right", (hx1, hy0, z0), (w / 2, hy1, top), "kit_countertop")

    # --- fixtures ----------------------------------------------------------------------------------------
    def counter(self, f: FixtureSpec):
        b = self.module_body(f)
        self.box(b, f"{f.name}__carcass", (-f.width / 2, 0, 0), (f.width / 2, f.depth, FRONT_TOP + 0.02), "kit_cabinet")
        self.countertop(b, f)
        self.fixed_fronts(b, f, int(f.params.get("fronts", 1)), TOE, FRONT_TOP)

    def door_cabinet(self, f: FixtureSpec):
        b = self.module_body(f)
        self.box(b, f"{f.name}__carcass", (-f.width / 2, 0, 0), (f.width / 2, f.depth, FRONT_TOP + 0.02), "kit_cabinet")
        self.countertop(b, f)
        self.hinged_door(b, f, f.width, TOE, FRONT_TOP, f.params.get("hinge", "left"), handle_z=FRONT_TOP - 0.1)

    def drawer_cabinet(self, f: FixtureSpec):
        b = self.module_body(f)
        w, d = f.width, f.depth
        dh = float(f.params.get("drawer_height", 0.15))
        z_split = FRONT_TOP - dh
        side = 0.015
        self.box(b, f"{f.name}__carcass", (-w / 2, 0, 0), (w / 2, d, z_split - 0.01), "kit_cabinet")
        self.box(b, f"{f.name}__carcass_left", (-w / 2, 0, z_split - 0.01), (-w / 2 + side, d, FRONT_TOP + 0.02), "kit_cabinet")
        self.box(b, f"{f.name}__carcass_right", (w / 2 - side, 0, z_split - 0.01), (w / 2, d, FRONT_TOP + 0.02), "kit_cabinet")
        self.box(b, f"{f.name}__carcass_back", (-w / 2, d - side, z_split - 0.01), (w / 2, d, FRONT_TOP + 0.02), "kit_cabinet")
        self.countertop(b, f)
        self.fixed_fronts(b, f, 1, TOE, z_split - 0.01, handles_at="top")
        dr = ET.SubElement(b, "body", {"name": f"{f.name}__drawer_body", "pos": fmt([0, 0, z_split])})
        self.inertial(dr, 1.5, (w / 2, 0.23, dh / 2), (0, 0.2, dh / 2))
        ET.SubElement(dr, "joint", {"name": f"{f.name}__drawer", "type": "slide", "axis": "0 -1 0",
                                   "range": fmt([0, 0.30]), "limited": "true", "damping": "4", "frictionloss": "0.3",
                                   "armature": "0.05"})
        iw = w / 2 - side - 0.004
        self.box(dr, f"{f.name}__drawer_front", (-w / 2 + 0.003, -FRONT_T, 0.0), (w / 2 - 0.003, 0, dh), "kit_front", MOVING)
        self.box(dr, f"{f.name}__drawer_handle", (-0.1, -FRONT_T - 0.028, dh / 2 - 0.008), (0.1, -FRONT_T - 0.012, dh / 2 + 0.008),
                 "kit_handle", MOVING)
        for k, x in enumerate((-0.08, 0.08)):
            self.box(dr, f"{f.name}__drawer_standoff{k}", (x - 0.005, -FRONT_T - 0.013, dh / 2 - 0.005),
                     (x + 0.005, -FRONT_T, dh / 2 + 0.005), "kit_handle", VISUAL)
        depth_in = 0.45
        self.box(dr, f"{f.name}__drawer_bottom", (-iw, 0, 0.01), (iw, depth_in, 0.022), "kit_cabinet", MOVING)
        self.box(dr, f"{f.name}__drawer_side_l", (-iw, 0, 0.01), (-iw + 0.012, depth_in, dh - 0.03), "kit_cabinet", MOVING)
        self.box(dr, f"{f.name}__drawer_side_r", (iw - 0.012, 0, 0.01), (iw, depth_in, dh - 0.03), "kit_cabinet", MOVING)
        self.box(dr, f"{f.name}__drawer_back", (-iw, depth_in - 0.012, 0.01), (iw, depth_in, dh - 0.03), "kit_cabinet", MOVING)

    def sink(self, f: FixtureSpec):
        b = self.module_body(f)
        w, d, top = f.width, f.depth, self.spec.counter_height
        bw = w - 0.30
        hole = ((-bw / 2, 0.10), (bw / 2, 0.45))
        basin_bottom = 0.70
        self.box(b, f"{f.name}__carcass", (-w / 2, 0, 0), (w / 2, d, basin_bottom), "kit_cabinet")
        self.countertop(b, f, hole)
        self.fixed_fronts(b, f, 2, TOE, FRONT_TOP)
        (x0, y0), (x1, y1) = hole
        t = 0.01
        self.box(b, f"{f.name}__basin_bottom", (x0, y0, basin_bottom), (x1, y1, basin_bottom + t), "kit_basin")
        self.box(b, f"{f.name}__basin_front", (x0, y0, basin_bottom), (x1, y0 + t, top - COUNTER_TOP_T), "kit_basin")
        self.box(b, f"{f.name}__basin_back", (x0, y1 - t, basin_bottom), (x1, y1, top - COUNTER_TOP_T), "kit_basin")
        self.box(b, f"{f.name}__basin_left", (x0, y0, basin_bottom), (x0 + t, y1, top - COUNTER_TOP_T), "kit_basin")
        self.box(b, f"{f.name}__basin_right", (x1 - t, y0, basin_bottom), (x1, y1, top - COUNTER_TOP_T), "kit_basin")
        fx = float(f.params.get("faucet_side", 0.0))
        fy = 0.52
        ET.SubElement(b, "geom", {"name": f"{f.name}__faucet_base", "type": "cylinder", "pos": fmt([fx, fy, top + 0.015]),
                                  "size": fmt([0.032, 0.015]), "material": "kit_appliance", **STATIC})
        ET.SubElement(b, "geom", {"name": f"{f.name}__faucet_stem", "type": "cylinder", "pos": fmt([fx, fy, top + 0.12]),
                                  "size": fmt([0.018, 0.11]), "material": "kit_appliance", **STATIC})
        ET.SubElement(b, "geom", {"name": f"{f.name}__faucet_spout", "type": "capsule",
                                  "fromto": fmt([fx, fy, top + 0.21, fx, fy - 0.17, top + 0.19]),
                                  "size": fmt([0.013]), "material": "kit_appliance", **STATIC})
        ET.SubElement(b, "geom", {"name": f"{f.name}__water", "type": "cylinder",
                                  "fromto": fmt([fx, fy - 0.17, top + 0.18, fx, fy - 0.17, basin_bottom + t]),
                                  "size": fmt([0.008]), "material": "kit_water", **VISUAL})
        h = ET.SubElement(b, "body", {"name": f"{f.name}__handle_body", "pos": fmt([fx, fy, top + 0.245])})
        self.inertial(h, 0.1, (0.02, 0.06, 0.015), (0, -0.04, 0.01))
        ET.SubElement(h, "joint", {"name": f"{f.name}__handle", "type": "hinge", "axis": "0 0 1",
                                  "range": fmt([-math.pi / 2, math.pi / 2]), "limited": "true", "damping": "0.05",
                                  "frictionloss": "0.08", "armature": "0.005"})
        ET.SubElement(h, "geom", {"name": f"{f.name}__handle_hub", "type": "cylinder", "pos": "0 0 0",
                                  "size": fmt([0.02, 0.012]), "material": "kit_handle", **MOVING})
        ET.SubElement(h, "geom", {"name": f"{f.name}__handle_lever", "type": "capsule", "fromto": fmt([0, 0, 0.01, 0, -0.11, 0.02]),
                                  "size": fmt([0.011]), "material": "kit_handle", **MOVING})

    def stove(self, f: FixtureSpec):
        b = self.module_body(f)
        w, d, top = f.width, f.depth, self.spec.counter_height
        self.box(b, f"{f.name}__carcass", (-w / 2, 0, 0), (w / 2, d, FRONT_TOP + 0.02), "kit_cabinet")
        self.countertop(b, f)
        self.box(b, f"{f.name}__oven_door", (-w / 2 + 0.01, -FRONT_T, TOE), (w / 2 - 0.01, 0, FRONT_TOP), "kit_appliance")
        self.box(b, f"{f.name}__oven_window", (-w / 2 + 0.08, -FRONT_T - 0.002, TOE + 0.15), (w / 2 - 0.08, -FRONT_T, FRONT_TOP - 0.2),
                 "kit_glass", VISUAL)
        self.box(b, f"{f.name}__oven_handle", (-w / 2 + 0.08, -FRONT_T - 0.025, FRONT_TOP - 0.09), (w / 2 - 0.08, -FRONT_T - 0.01, FRONT_TOP - 0.07),
                 "kit_handle")
        self.box(b, f"{f.name}__cooktop", (-w / 2 + 0.02, 0.0, top), (w / 2 - 0.02, d - 0.04, top + 0.012), "kit_cooktop")
        bx = (w / 2 - 0.02) * 0.58
        positions = [(-bx, 0.485), (0.0, 0.485), (bx, 0.485), (-bx, 0.34), (0.0, 0.34), (bx, 0.34)]
        for i, (x, y) in enumerate(positions):
            ET.SubElement(b, "geom", {"name": f"{f.name}__burner{i}", "type": "cylinder", "pos": fmt([x, y, top + 0.0135]),
                                      "size": fmt([0.062 if i % 3 != 1 else 0.05, 0.0015]), "material": "kit_burner", **VISUAL})
        for i in range(6):
            kx, ky = stove_knob_local(f, i)
            k = ET.SubElement(b, "body", {"name": f"{f.name}__knob{i}_body", "pos": fmt([kx, ky, top + 0.012])})
            self.inertial(k, 0.05, (0.022, 0.022, 0.015), (0, 0, 0.015))
            ET.SubElement(k, "joint", {"name": f"{f.name}__knob{i}", "type": "hinge", "axis": "0 0 1", "limited": "false",
                                      "damping": "0.01", "frictionloss": "0.02", "armature": "0.002"})
            ET.SubElement(k, "geom", {"name": f"{f.name}__knob{i}", "type": "cylinder", "pos": fmt([0, 0, 0.01]),
                                      "size": fmt([0.022, 0.01]), "material": "kit_knob", **MOVING})
            ET.SubElement(k, "geom", {"name": f"{f.name}__knob{i}_ridge", "type": "box", "pos": fmt([0, 0, 0.024]),
                                      "size": fmt([0.03, 0.006, 0.012]), "material": "kit_knob", **MOVING})

    def wall_cabinet(self, f: FixtureSpec):
        b = self.module_body(f)
        w, d, h = f.width, f.depth, f.height
        self.box(b, f"{f.name}__carcass", (-w / 2, 0, 0), (w / 2, d, h), "kit_cabinet")
        if f.params.get("single_door"):
            self.hinged_door(b, f, w, 0.01, h - 0.01, f.params.get("hinge", "left"), handle_z=0.12)
        else:
            self.fixed_fronts(b, f, 2 if w > 0.6 else 1, 0.01, h - 0.01, handles_at="mid")

    def microwave(self, f: FixtureSpec):
        b = self.module_body(f)
        w, d, h = f.width, f.depth, f.height
        panel = float(f.params.get("panel", 0.14))
        t = 0.015
        self.box(b, f"{f.name}__bottom", (-w / 2, 0, 0), (w / 2, d, t), "kit_microwave")
        self.box(b, f"{f.name}__top", (-w / 2, 0, h - t), (w / 2, d, h), "kit_microwave")
        self.box(b, f"{f.name}__left", (-w / 2, 0, 0), (-w / 2 + t, d, h), "kit_microwave")
        self.box(b, f"{f.name}__back", (-w / 2, d - t, 0), (w / 2, d, h), "kit_microwave")
        self.box(b, f"{f.name}__panel", (w / 2 - panel, 0, 0), (w / 2, d, h), "kit_microwave")
        self.box(b, f"{f.name}__cavity", (-w / 2 + t, d - t - 0.002, t), (w / 2 - panel, d - t, h - t), "kit_dark", VISUAL)
        # door: hinged on the left edge; glass window; handle on the free edge
        dw = microwave_door_width(f)
        dbody = ET.SubElement(b, "body", {"name": f"{f.name}__door_body", "pos": fmt([-w / 2, -0.01, h / 2])})
        self.inertial(dbody, 1.0, (dw / 2, 0.01, h / 2), (dw / 2, 0, 0))
        ET.SubElement(dbody, "joint", {"name": f"{f.name}__door", "type": "hinge", "axis": "0 0 -1",
                                      "range": fmt([0, math.pi / 2]), "limited": "true", "damping": "0.3",
                                      "frictionloss": "0.03", "armature": "0.01"})
        self.box(dbody, f"{f.name}__door", (0.002, -0.01, -h / 2 + 0.004), (dw - 0.002, 0.01, h / 2 - 0.004), "kit_microwave",
                 MOVING)
        self.box(dbody, f"{f.name}__door_window", (0.04, -0.012, -h / 2 + 0.05), (dw - 0.08, -0.01, h / 2 - 0.05), "kit_glass", VISUAL)
        self.box(dbody, f"{f.name}__door_handle", (dw - 0.045, -0.035, -h / 2 + 0.05), (dw - 0.03, -0.012, h / 2 - 0.05),
                 "kit_handle", MOVING)
        # start button on the control panel (spring-loaded slide into the panel)
        bx, bz = microwave_button_local(f)
        btn = ET.SubElement(b, "body", {"name": f"{f.name}__button_body", "pos": fmt([bx, -0.012, bz])})
        self.inertial(btn, 0.05, (0.03, 0.01, 0.02))
        ET.SubElement(btn, "joint", {"name": f"{f.name}__button", "type": "slide", "axis": "0 1 0", "range": fmt([0, 0.012]),
                                    "limited": "true", "stiffness": "40", "springref": "0", "damping": "1.0",
                                    "armature": "0.01"})
        self.box(btn, f"{f.name}__button", (-0.022, -BUTTON_PROUD + 0.012, -0.018), (0.022, 0.012, 0.018), "kit_button", MOVING)
        # "on" display: slides out of the panel when the button latches the microwave on (env sets it)
        disp = ET.SubElement(b, "body", {"name": f"{f.name}__display_body", "pos": fmt([w / 2 - panel / 2, 0.006, 0.72 * h])})
        self.inertial(disp, 0.01, (0.035, 0.004, 0.018))
        ET.SubElement(disp, "joint", {"name": f"{f.name}__on_flag", "type": "slide", "axis": "0 -1 0", "range": fmt([0, 0.012]),
                                     "limited": "true", "damping": "50", "armature": "0.1"})
        self.box(disp, f"{f.name}__display", (-0.035, -0.004, -0.018), (0.035, 0.004, 0.018), "kit_display", VISUAL)

    # --- room --------------------------------------------------------------------------------------------
    def room(self):
        s = self.spec
        W, D, H = s.width, s.depth, s.wall_height
        ET.SubElement(self.world, "geom", {"name": "floor", "type": "plane", "pos": fmt([W / 2, D / 2, 0]),
                                           "size": fmt([W / 2, D / 2, 0.05]), "material": "kit_floor",
                                           "contype": "1", "conaffinity": "1", "group": "1", "condim": "3"})
        t = 0.10
        for name, lo, hi in (("north", (-t, D, 0), (W + t, D + t, H)), ("south", (-t, -t, 0), (W + t, 0, H)),
                             ("west", (-t, 0, 0), (0, D, H)), ("east", (W, 0, 0), (W + t, D, H))):
            self.box(self.world, f"wall__{name}", lo, hi, "kit_wall")
        light = s.style["light"]
        ET.SubElement(self.world, "light", {"name": "kit_sun", "directional": "true", "castshadow": "false",
                                            "pos": fmt([W / 2, D / 2, 4.0]), "dir": fmt([light["dir_x"], light["dir_y"], -1]),
                                            "diffuse": fmt([light["diffuse"]] * 3), "specular": "0.1 0.1 0.1"})
        ET.SubElement(self.world, "light", {"name": "kit_fill", "directional": "true", "castshadow": "false",
                                            "pos": fmt([W / 2, D / 2, 4.0]), "dir": fmt([-light["dir_x"], 0.3, -1]),
                                            "diffuse": "0.25 0.25 0.25", "specular": "0 0 0"})
        ET.SubElement(self.world, "camera", {"name": "topdown", "mode": "fixed", "pos": fmt([W / 2, D / 2, 8.0]),
                                             "quat": "1 0 0 0", "orthographic": "true", "fovy": fmt([max(W, D) + 0.4])})
        # a free camera for scans: its pose and fovy are set on the compiled model before each render
        ET.SubElement(self.world, "camera", {"name": SCAN_CAMERA, "mode": "fixed", "pos": fmt([W / 2, D / 2, 1.5]),
                                             "quat": "1 0 0 0", "fovy": "60"})

    def build(self) -> str:
        self.room()
        for f in self.spec.fixtures:
            getattr(self, f.kind)(f)
        ET.indent(self.root, space="  ")
        return ET.tostring(self.root, encoding="unicode") + "\n"


def scene_to_mjcf(spec: SceneSpec) -> str:
    """The kitchen arena's MJCF text (deterministic)."""
    return _Builder(spec).build()
