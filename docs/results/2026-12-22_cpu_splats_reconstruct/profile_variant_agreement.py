"""splat_agreement.py on a variant of the smoke profile: one or more profile fields changed, the same seeds.

    python docs/results/2026-12-22_cpu_splats_reconstruct/profile_variant_agreement.py NAME field=value ... SCENES

e.g. ``p32 scan_positions=32 test-0,test-1`` (splats built under /tmp/sa/NAME/<scene>).
"""

import dataclasses
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "benchmarks"))
from mobipi_pipeline import profiles  # noqa: E402

name, fields, scenes = sys.argv[1], sys.argv[2:-1], sys.argv[-1]
over = {k: eval(v) for k, v in (f.split("=", 1) for f in fields)}
profiles.PROFILES[name] = dataclasses.replace(profiles.PROFILES["smoke"], name=name, **over)
import splat_agreement  # noqa: E402

splat_agreement.main(["--bank", "data_lake/smoke/dino_feature_banks/close_door/bank.pt", "--task", "close_door",
                      "--profile", name, "--scenes", *scenes.split(","), "--work", f"/tmp/sa"])
