"""Issue 6's fidelity figure from a device run's search records: per task, the median distance of the chosen pose
to the training-relative pose over test scenes x seeds (cm, deg), beside the median of the random valid poses'
per-search medians.

    python scripts/fidelity_summary.py RESULTS_DIR [--out FILE.md]

RESULTS_DIR holds ``search_test-*/search.json`` (``scene_experiment.py --stage search``) or the lake's
``pose_optimisation_runs/<scene>/<task>/runs.json``; the first found for a (scene, task) is used."""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from mobipi_pipeline.search.pipeline import REACH_TOLERANCE


def load_runs(root: Path) -> dict[str, list[dict]]:
    by_task: dict[str, dict[tuple, dict]] = defaultdict(dict)
    for f in sorted(root.glob("search_test-*/search.json")):
        for r in json.loads(f.read_text()):
            by_task[r["task"]].setdefault((r["scene"], r["seed"]), r)
    for f in sorted(root.glob("**/pose_optimisation_runs/*/*/runs.json")):
        scene, task = f.parent.parent.name, f.parent.name
        for r in json.loads(f.read_text()):
            by_task[task].setdefault((scene, r["seed"]), {**r, "task": task, "scene": scene})
    return {t: list(v.values()) for t, v in by_task.items()}


def med(rows, key, digits: int = 1):
    vals = [r[key] for r in rows if r.get(key) is not None]
    return (round(float(np.median(vals)), digits) if vals else None), len(vals)


def table(by_task: dict[str, list[dict]]) -> str:
    lines = ["| task | searches (scenes x seeds) | chosen: median cm | chosen: median deg | random valid: median cm "
             "| random valid: median deg | median best K | best K below K(training pose) "
             "| reaches K(training pose) - 0.01 |",
             "|---|---|---|---|---|---|---|---|---|"]
    for task, rows in sorted(by_task.items()):
        scenes = sorted({r["scene"] for r in rows})
        cm, n = med(rows, "distance_cm")
        deg, _ = med(rows, "yaw_error_deg")
        rcm, _ = med(rows, "random_valid_median_cm")
        rdeg, _ = med(rows, "random_valid_median_yaw_deg")
        k, _ = med(rows, "best_score", 3)
        known = [r for r in rows if r.get("training_pose_score") is not None]
        below = sum(r["best_score"] < r["training_pose_score"] for r in known)
        flags = [reaches(r) for r in rows]
        judged = [f for f in flags if f is not None]
        lines.append(f"| {task} | {n} ({len(scenes)} x {n // max(len(scenes), 1)}) | {cm} | {deg} | {rcm} | {rdeg} "
                     f"| {k} | {f'{below} of {len(known)}' if known else '—'} "
                     f"| {f'{sum(judged)} of {len(judged)} ({sum(judged) / len(judged):.0%})' if judged else '—'} |")
    lines += ["", "A search whose best K is below K at the training pose missed a better pose (the search's shortfall);",
              "one at or above it found the score's optimum elsewhere (the score's shortfall).", "",
              "| task | scene | seed | chosen cm | chosen deg | random valid median cm | best K | K(training pose) "
              "| reaches it | evals | s |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for task, rows in sorted(by_task.items()):
        for r in sorted(rows, key=lambda r: (r["scene"], r["seed"])):
            lines.append(f"| {task} | {r['scene']} | {r['seed']} | {r['distance_cm']} | {r['yaw_error_deg']} "
                         f"| {r.get('random_valid_median_cm')} | {round(r['best_score'], 3)} "
                         f"| {_train_k(r)} | {_yes_no(reaches(r))} | {r['evaluations']} "
                         f"| {r['seconds']} |")
    return "\n".join(lines) + "\n"


def reaches(r: dict) -> bool | None:
    """A search record's ``reaches_training_k`` (``SearchRun.reaches_training_k``), recomputed for records
    written before it existed; None where the training-relative pose was not scored or fails a check."""
    if "reaches_training_k" in r:
        return r["reaches_training_k"]
    if r.get("training_pose_score") is None or r.get("training_pose_code"):
        return None
    return r["best_score"] >= r["training_pose_score"] - REACH_TOLERANCE


def _yes_no(v: bool | None) -> str:
    return "—" if v is None else ("yes" if v else "no")


def _train_k(r: dict) -> str:
    """K at the training-relative pose, or the code that rejected it (older records: '—')."""
    if r.get("training_pose_score") is None:
        return "—"
    return f"{r['training_pose_score']:.3f}" if not r.get("training_pose_code") else f"code {r['training_pose_code']}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", type=Path)
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    if not a.results.is_dir():
        sys.exit(f"results: {a.results} is not a folder")
    by_task = load_runs(a.results)
    if not by_task:
        sys.exit(f"results: no search records under {a.results} (search_test-*/search.json or "
                 "pose_optimisation_runs/<scene>/<task>/runs.json)")
    md = table(by_task)
    print(md)
    if a.out:
        from mobipi_pipeline.io.data_lake import atomic_write_bytes

        atomic_write_bytes(a.out, md.encode())


if __name__ == "__main__":
    main()
