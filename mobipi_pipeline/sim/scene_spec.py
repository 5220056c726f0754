"""The scene spec: everything needed to build one kitchen, as plain data that round-trips through JSON.

Frames. The room's floor is the rectangle [0, width] x [0, depth] (metres), z up. Every fixture has a
*module frame*: origin on the floor under the centre of its front edge, +x along the counter to the right of a
person facing it, +y pointing into the counter (towards the wall), +z up; ``yaw`` is that frame's rotation
about world z. Sizes are full extents in the module frame (width along x, depth along y, height along z).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mobipi_pipeline.errors import InputError

SPEC_VERSION = 1
MICROWAVE_SETBACK = 0.15  # microwave front this far behind the counter's front edge

FIXTURE_KINDS = (
    "counter",         # plain base cabinet with a countertop (fixed fronts)
    "door_cabinet",    # base cabinet with one hinged door and a handle
    "drawer_cabinet",  # base cabinet with a top drawer on a slide joint and a fixed lower front
    "sink",            # base cabinet with a basin and a faucet whose lever turns on a hinge
    "stove",           # base cabinet with a cooktop and six knobs on hinges
    "wall_cabinet",    # upper cabinet on the wall; single hinged door (or fixed double fronts)
    "microwave",       # countertop microwave: hinged door, latching push button
)


@dataclass
class JointSpec:
    """One joint of a fixture. ``closed`` / ``opened`` are the joint values of the 0 % / 100 % states."""

    name: str
    kind: str  # "hinge" | "slide"
    range: tuple[float, float]
    closed: float
    opened: float

    def normalised(self, q: float) -> float:
        """Joint value mapped to [0, 1] (0 = closed/off, 1 = fully open)."""
        return (q - self.closed) / (self.opened - self.closed)

    def value_at(self, fraction: float) -> float:
        return self.closed + fraction * (self.opened - self.closed)


@dataclass
class FixtureSpec:
    name: str
    kind: str
    wall: str  # "north" | "south" | "west" | "east"
    x: float
    y: float
    yaw: float
    width: float
    depth: float
    height: float
    z: float = 0.0  # height of the module's bottom (wall cabinets, microwaves)
    params: dict[str, Any] = field(default_factory=dict)
    joints: list[JointSpec] = field(default_factory=list)

    def joint(self, role: str) -> JointSpec:
        """The joint whose name ends with ``__{role}``."""
        for j in self.joints:
            if j.name.endswith("__" + role):
                return j
        raise KeyError(f"fixture {self.name} has no joint {role!r}; joints: {[j.name for j in self.joints]}")


@dataclass
class SceneSpec:
    key: str
    layout_seed: int
    style_seed: int
    shape: str  # "one_wall" | "L" | "galley" | "U"
    width: float
    depth: float
    wall_height: float
    counter_height: float
    counter_depth: float
    fixtures: list[FixtureSpec]
    style: dict[str, Any]
    targets: dict[str, str]  # task name -> name of its target fixture
    version: int = SPEC_VERSION

    def fixture(self, name: str) -> FixtureSpec:
        for f in self.fixtures:
            if f.name == name:
                return f
        raise KeyError(f"scene {self.key} has no fixture {name!r}")

    def fixtures_of(self, kind: str) -> list[FixtureSpec]:
        return [f for f in self.fixtures if f.kind == kind]

    # --- JSON -------------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "SceneSpec":
        try:
            fixtures = []
            for f in d["fixtures"]:
                f = dict(f)
                f["joints"] = [JointSpec(**{**j, "range": tuple(j["range"])}) for j in f.get("joints", [])]
                fixtures.append(FixtureSpec(**f))
            rest = {k: v for k, v in d.items() if k != "fixtures"}
            return cls(fixtures=fixtures, **rest)
        except (KeyError, TypeError) as e:
            raise InputError(f"scene spec is malformed: {e}") from e

    @classmethod
    def from_json(cls, text: str) -> "SceneSpec":
        return cls.from_dict(json.loads(text))

    @classmethod
    def load(cls, path: str | Path) -> "SceneSpec":
        path = Path(path)
        if not path.is_file():
            raise InputError(f"scene spec {path} does not exist")
        try:
            return cls.from_json(path.read_text())
        except json.JSONDecodeError as e:
            raise InputError(f"scene spec {path} is not valid JSON: {e}") from e
