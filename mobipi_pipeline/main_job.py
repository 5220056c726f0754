"""``mobipi run``: materialise the whole graph for a profile through the Dagster instance (runs show in
``dagster dev``), in dependency order, one Dagster run per asset partition, with progress lines.

Re-running reuses what is up to date: after each step a ledger entry (``<lake>/<profile>/.main_job``) records
its inputs (a hash of the asset's code version and the stamps of its upstream partitions) and its own stamp
(inputs + the Dagster run id). A step whose inputs are unchanged and whose data is still in the lake is
skipped; a step that runs again gets a new stamp, so everything downstream of it runs again too.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass

from mobipi_pipeline.profiles import get_profile


@dataclass(frozen=True)
class Step:
    asset: str
    partition: str | None
    upstream: tuple[tuple[str, str | None], ...]


def plan(profile) -> list[Step]:
    scenes = list(dict.fromkeys([*profile.train_scenes, *profile.test_scenes]))
    tasks, tests = list(profile.tasks), list(profile.test_scenes)
    algo = f"{profile.policy_algo}_policy"
    steps = [Step("kitchen_scenes", s, ()) for s in scenes]
    steps += [Step("mimicgen_demos", t, tuple(("kitchen_scenes", s) for s in profile.train_scenes)) for t in tasks]
    for s in scenes:  # training layouts need occupancy (mobile demos), test scenes splats too
        steps += [Step("scene_scans", s, (("kitchen_scenes", s),)), Step("occupancy_maps", s, (("scene_scans", s),))]
        if s in tests:
            steps.append(Step("scene_splats", s, (("scene_scans", s),)))
    for t in tasks:
        steps += [Step("dino_feature_banks", t, (("mimicgen_demos", t),)),
                  Step("bet_policy", t, (("mimicgen_demos", t),)), Step("diffusion_policy", t, (("mimicgen_demos", t),)),
                  Step("manipulation_performance", t, ((algo, t), *(("kitchen_scenes", s) for s in scenes))),
                  Step("mimicgen_nav_demos", t, tuple(x for s in profile.train_scenes
                                                      for x in (("kitchen_scenes", s), ("occupancy_maps", s)))),
                  Step("bc_with_nav_policy", t, (("mimicgen_nav_demos", t),))]
    for t in tasks:
        for s in tests:
            up = (("dino_feature_banks", t), ("scene_splats", s), ("occupancy_maps", s))
            steps.append(Step("pose_optimisation_runs", f"{s}|{t}", up))
            steps.append(Step("evaluation_runs", f"{s}|{t}", (*up, (algo, t), ("bc_with_nav_policy", t),
                                                              ("mimicgen_demos", t), ("kitchen_scenes", s))))
    steps.append(Step("benchmark_report", None, tuple([("evaluation_runs", f"{s}|{t}") for t in tasks for s in tests]
                                                      + [("manipulation_performance", t) for t in tasks])))
    return steps


class Ledger:
    def __init__(self, root):
        self.root = root
        root.mkdir(parents=True, exist_ok=True)

    def _path(self, asset, partition):
        name = asset + ("" if partition is None else "__" + partition.replace("|", "__"))
        return self.root / f"{name}.json"

    def get(self, asset, partition) -> dict | None:
        p = self._path(asset, partition)
        return json.loads(p.read_text()) if p.is_file() else None

    def put(self, asset, partition, entry: dict) -> None:
        p = self._path(asset, partition)
        tmp = p.with_suffix(".tmp")
        tmp.write_text(json.dumps(entry, indent=2) + "\n")
        tmp.replace(p)


def expected_inputs(step: Step, code_version: str, ledger: Ledger) -> str | None:
    ups = []
    for a, p in step.upstream:
        e = ledger.get(a, p)
        if e is None:
            return None
        ups.append(f"{a}/{p}:{e['stamp']}")
    return hashlib.sha256("|".join([code_version, *sorted(ups)]).encode()).hexdigest()[:16]


def run_profile(profile_name: str | None = None, printer=print) -> dict:
    import dagster as dg

    os.environ["MOBIPI_PROFILE"] = get_profile(profile_name).name
    from mobipi_pipeline.definitions import defs  # after MOBIPI_PROFILE: code versions and deps follow the profile

    profile = get_profile(profile_name)
    from mobipi_pipeline.resources import DataLakeResource

    lake = DataLakeResource(profile=profile.name).lake()
    ledger = Ledger(lake.root / ".main_job")
    instance = dg.DagsterInstance.get()
    assets = {a.key.to_user_string(): a for a in defs.assets}
    checks = {next(iter(c.check_keys)).asset_key.to_user_string(): c for c in (defs.asset_checks or [])}
    resources = defs.resources
    steps = plan(profile)
    t0 = time.perf_counter()
    done = skipped = 0
    for i, step in enumerate(steps, 1):
        a = assets[step.asset]
        cv = a.code_versions_by_key[a.key] or ""
        inputs = expected_inputs(step, cv, ledger)
        entry = ledger.get(step.asset, step.partition)
        where = lake.path(step.asset, step.partition)
        label = f"[{i:3d}/{len(steps)}] {step.asset}" + (f" {step.partition}" if step.partition else "")
        if entry is not None and inputs is not None and entry.get("inputs") == inputs and where.exists():
            skipped += 1
            printer(f"{label}: up to date")
            continue
        t = time.perf_counter()
        selection = [a] + ([checks[step.asset]] if step.asset in checks else [])
        key = step.partition
        if key is not None and "|" in key:
            scene, task = key.split("|")
            key = dg.MultiPartitionKey({"scene": scene, "task": task})
        res = dg.materialize(selection, partition_key=key, instance=instance, resources=resources,
                             tags={"mobipi/profile": profile.name, "mobipi/main_job": "1"},
                             run_config={"loggers": {"console": {"config": {"log_level": "WARNING"}}}})
        if not res.success:
            raise RuntimeError(f"{label} failed (run {res.run_id}); see dagster dev")
        stamp = hashlib.sha256(f"{inputs}|{res.run_id}".encode()).hexdigest()[:16]
        ledger.put(step.asset, step.partition, {"inputs": inputs, "stamp": stamp, "code_version": cv, "run_id": res.run_id,
                                                "seconds": round(time.perf_counter() - t, 1)})
        done += 1
        printer(f"{label}: materialised in {time.perf_counter() - t:.0f} s (run {res.run_id[:8]}); "
                f"{time.perf_counter() - t0:.0f} s elapsed")
    report = lake.path("benchmark_report") / "report.md"
    return {"materialised": done, "up_to_date": skipped, "seconds": time.perf_counter() - t0, "report": report,
            "lake": lake.root}
