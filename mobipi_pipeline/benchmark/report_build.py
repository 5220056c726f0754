"""Build the benchmark report folder from the stored evaluation records of a profile (every task x test scene
partition present), the manipulation-performance summaries (phi) and the previous report (drift flags)."""

from __future__ import annotations

import json

import pandas as pd

from mobipi_pipeline.benchmark.evaluation import step_limits
from mobipi_pipeline.benchmark.report import bar_chart, drift_flags, markdown, reached_pose_map, success_table
from mobipi_pipeline.errors import InputError


def load_records(lake, profile) -> tuple[pd.DataFrame, list[tuple[str, str]], dict, list[tuple[int, int]]]:
    """Every materialised ``evaluation_runs`` partition of ``profile``: (records, (task, scene) partitions, S_v
    by task, the step limits (policy, BC w/ Nav) each partition ran with). The limits are the ones its summary
    recorded; a summary written before they were recorded gets the profile's current ones."""
    frames, parts, s_v, limits = [], [], {}, []
    for task in profile.tasks:
        for scene in profile.test_scenes:
            d = lake.path("evaluation_runs", f"{scene}|{task}")
            if (d / "records.parquet").is_file():
                frames.append(pd.read_parquet(d / "records.parquet"))
                parts.append((task, scene))
                summ = json.loads((d / "summary.json").read_text())
                s_v.setdefault(task, []).append(summ["visual_feasibility"])
                ran = {**step_limits(profile, task), **(summ.get("max_steps") or {})}
                limits.append((int(ran["policy"]), int(ran["mobile"])))
    if not frames:
        raise InputError(f"no evaluation_runs partition of profile {profile.name} is materialised "
                         f"(looked for tasks {list(profile.tasks)} x scenes {list(profile.test_scenes)})")
    return pd.concat(frames, ignore_index=True), parts, {t: sum(v) / len(v) for t, v in s_v.items()}, limits


def _span(values) -> str:
    """One value as "300", several as "300-500"."""
    lo, hi = min(values), max(values)
    return str(lo) if lo == hi else f"{lo}-{hi}"


def build_report(lake, profile, on_partition=None) -> dict:
    from mobipi_pipeline.scans.occupancy import OccupancyGrid

    records, parts, s_v, limits = load_records(lake, profile)
    table = success_table(records)
    phi = {}
    for task in profile.tasks:
        p = lake.path("manipulation_performance", task) / "summary.json"
        if p.is_file():
            phi[task] = json.loads(p.read_text())["fit"]["phi"]
    old = lake.path("benchmark_report") / "success_table.csv"
    previous = pd.read_csv(old) if old.is_file() else None
    flags = drift_flags(table, previous)
    horizons = (_span([p for p, _ in limits]), _span([m for _, m in limits]))  # what the partitions ran with
    md = markdown(table, phi, s_v, flags, profile.name, horizons)
    chart = bar_chart(table)
    with lake.writing("benchmark_report") as tmp:
        (tmp / "report.md").write_text(md)
        table.to_csv(tmp / "success_table.csv", index=False)
        records.to_parquet(tmp / "records.parquet", index=False)
        (tmp / "bar_chart.png").write_bytes(chart)
        (tmp / "drift_flags.json").write_text(json.dumps(flags, indent=2) + "\n")
        for task, scene in parts:
            sub = records[(records.task == task) & (records.scene == scene)]
            occ = OccupancyGrid.from_npz(lake.require("occupancy_maps", scene, "occupancy.npz"))
            (tmp / f"reached_{task}_{scene}.png").write_bytes(
                reached_pose_map(sub, occ, f"{task} in {scene}: reached poses (opaque = success)"))
            if on_partition is not None:
                on_partition(task, scene, {m: float(g["success"].mean()) for m, g in sub.groupby("method")})
    return {"markdown": md, "table": table.to_dict("records"), "flags": flags, "partitions": parts,
            "bar_chart": chart, "report_path": lake.path("benchmark_report") / "report.md"}
