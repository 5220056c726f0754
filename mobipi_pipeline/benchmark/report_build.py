"""Build the benchmark report folder from the stored evaluation records of a profile (every task x test scene
partition present), the manipulation-performance summaries (phi) and the previous report (drift flags):
``report.md``, the same as one self-contained ``report.html``, the success table, the bar chart and one map of
reached poses per partition."""

from __future__ import annotations

import json

import pandas as pd

from mobipi_pipeline.benchmark.diagnosis import diagnosis_markdown
from mobipi_pipeline.benchmark.evaluation import step_limits
from mobipi_pipeline.benchmark.methods import MOBILE_METHODS, method_names
from mobipi_pipeline.benchmark.report import bar_chart, drift_flags, markdown, phi_cell, reached_pose_map, success_table
from mobipi_pipeline.benchmark.report_html import report_page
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


def placed_policies(records: pd.DataFrame) -> dict[str, str]:
    """{task: the policy its placed episodes ran} from the records' ``policy`` column (absent in records written
    before it was recorded: no entry)."""
    if "policy" not in records:
        return {}
    placed = records[~records["method"].isin(MOBILE_METHODS) & records["policy"].notna()]
    return {t: " / ".join(sorted(set(g["policy"]))) for t, g in placed.groupby("task")}


def _span(values) -> str:
    """One value as "300", several as "300-500"."""
    lo, hi = min(values), max(values)
    return str(lo) if lo == hi else f"{lo}-{hi}"


def build_report(lake, profile) -> dict:
    """The report folder of ``profile``, and what it holds: the markdown, the success table (pooled over scenes)
    and, per ``task|scene`` partition, its own success table (``partition_tables``) and map (``maps``)."""
    from mobipi_pipeline.scans.occupancy import OccupancyGrid

    records, parts, s_v, limits = load_records(lake, profile)
    table = success_table(records)
    phi = {}
    for task in profile.tasks:
        p = lake.path("manipulation_performance", task) / "summary.json"
        if p.is_file():
            summary = json.loads(p.read_text())
            phi[task] = phi_cell(summary["fit"]["phi"], [row["sigma"] for row in summary.get("sweep", [])])
    old = lake.path("benchmark_report") / "success_table.csv"
    previous = pd.read_csv(old) if old.is_file() else None
    flags = drift_flags(table, previous)
    horizons = (_span([p for p, _ in limits]), _span([m for _, m in limits]))  # what the partitions ran with
    md = markdown(table, phi, s_v, flags, profile.name, horizons, renderer=profile.renderer_label,
                  policies=placed_policies(records))
    placed = [m for m in method_names() if m in set(records["method"]) and m not in MOBILE_METHODS]
    md += "\n" + diagnosis_markdown(records[records["method"].isin(placed)], placed)
    chart = bar_chart(table)
    per_part, maps = {}, {}
    with lake.writing("benchmark_report") as tmp:
        (tmp / "report.md").write_text(md)
        table.to_csv(tmp / "success_table.csv", index=False)
        records.to_parquet(tmp / "records.parquet", index=False)
        (tmp / "bar_chart.png").write_bytes(chart)
        (tmp / "drift_flags.json").write_text(json.dumps(flags, indent=2) + "\n")
        for task, scene in parts:
            sub = records[(records.task == task) & (records.scene == scene)]
            occ = OccupancyGrid.from_npz(lake.require("occupancy_maps", scene, "occupancy.npz"))
            name = f"reached_{task}_{scene}.png"
            target, pose = _target_and_training_pose(scene, task)
            maps[name] = reached_pose_map(sub, occ, f"{task} in {scene}: reached poses (opaque = success)",
                                          target_xy=target, training_pose=pose)
            (tmp / name).write_bytes(maps[name])
            per_part[f"{task}|{scene}"] = success_table(sub).to_dict("records")
        captions = {f"{t} in {s}": maps[f"reached_{t}_{s}.png"] for t, s in parts}
        (tmp / "report.html").write_text(report_page(md, chart, captions, f"Mobi-pi benchmark ({profile.name})"))
    root = lake.path("benchmark_report")
    return {"markdown": md, "table": table.to_dict("records"), "flags": flags, "partitions": parts,
            "partition_tables": per_part, "maps": {k: root / k for k in maps}, "bar_chart": chart,
            "report_path": root / "report.md", "html_path": root / "report.html"}


def _target_and_training_pose(scene: str, task: str):
    """The task's target fixture (front centre, x y) and the training base pose in ``scene``; (None, None)
    for a scene the registry does not know (a lake made elsewhere)."""
    from mobipi_pipeline.errors import InputError
    from mobipi_pipeline.scene_registry import load_scene
    from mobipi_pipeline.sim.tasks import training_base_pose

    try:
        spec = load_scene(scene)
        f = spec.fixture(spec.targets[task])
        return (f.x, f.y), training_base_pose(spec, task)
    except (InputError, KeyError, ValueError):
        return None, None
