"""The seeded searches of one (task, scene) partition: for each seed, the seeded start pose, the scorer, the
profile's BO budget, the summary and the saved history + plots; optionally the random-valid baseline per seed.
Shared by the ``pose_optimisation_runs`` asset (which adds MLflow runs through ``on_run``) and
``scripts/scene_experiment.py`` (which adds the baseline)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

from mobipi_pipeline.score.kscore import ScoreConfig
from mobipi_pipeline.search.pipeline import SearchBudget, SearchRun, make_scorer, random_valid_summary, run_budget
from mobipi_pipeline.sim.start_poses import sample_start_pose


def search_partition(spec, task: str, splat_dir, occupancy, bank, seeds, budget: SearchBudget, out_dir: Path,
                     dino=None, render_size: int = 224, random_baseline: int = 0,
                     on_run: Callable[[SearchRun, dict], None] | None = None,
                     config: ScoreConfig | None = None) -> list[dict]:
    """One search per seed; writes ``history_seed<K>.npz``, the plots and ``runs.json`` into ``out_dir`` and
    returns the summaries. ``random_baseline`` > 0 adds the median distance of that many random valid poses
    (``random_valid_median_cm``, ``random_valid_median_yaw_deg``, ``random_valid_n``) to each summary.
    ``config``: the score's settings (default ``ScoreConfig()``)."""
    out_dir = Path(out_dir)
    runs = []
    for seed in seeds:
        start = sample_start_pose(spec, task, seed=seed, episode=0)
        scorer = make_scorer(spec, task, splat_dir, occupancy, bank, start, dino=dino, render_size=render_size,
                             config=config)
        run = run_budget(scorer, spec, task, seed, budget)
        s = run.summary()
        if random_baseline:
            s.update(random_valid_summary(scorer, spec, task, random_baseline, seed))
        run.save(out_dir)
        if on_run is not None:
            on_run(run, s)
        runs.append(s)
    (out_dir / "runs.json").write_text(json.dumps(runs, indent=2) + "\n")
    return runs
