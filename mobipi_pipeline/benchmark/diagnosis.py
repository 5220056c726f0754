"""Where a benchmark's episodes fail, from its records: how far each method's chosen poses lie from the
training-relative pose, whether Mobi-pi's failures were chosen far from it (the score or the search) or near it
(the policy), and each method's successes per test scene. The report prints it under its success table."""

from __future__ import annotations

import numpy as np
import pandas as pd

# "near the training pose": the width of the policies' basin (the feasibility sweeps' phi is 3-20 cm)
NEAR_M, NEAR_DEG = 0.05, 5.0


def chosen_distances(records: pd.DataFrame) -> pd.DataFrame:
    """Per record, the chosen pose's distance (``chosen_cm``, ``chosen_deg``) from its scene's training-relative
    pose of its task, and ``near`` (within NEAR_M / NEAR_DEG)."""
    from mobipi_pipeline.scene_registry import load_scene
    from mobipi_pipeline.search.plots import pose_distance
    from mobipi_pipeline.sim.tasks import training_base_pose

    goals = {(t, s): training_base_pose(load_scene(s), t)
             for t, s in records[["task", "scene"]].drop_duplicates().itertuples(index=False)}
    goal = np.stack([goals[(t, s)] for t, s in zip(records["task"], records["scene"])])
    pos, yaw = pose_distance(records[["base_x", "base_y", "base_yaw"]].to_numpy(float), goal)
    return records.assign(chosen_cm=100 * pos, chosen_deg=np.degrees(yaw),
                          near=(pos <= NEAR_M) & (np.degrees(yaw) <= NEAR_DEG))


def diagnosis_markdown(records: pd.DataFrame, methods: list[str]) -> str:
    """The diagnosis section of the report (markdown)."""
    df = chosen_distances(records)
    lines = ["## Where the episodes fail", "",
             f"Chosen poses' median distance from the training-relative pose; \"near\": within {100 * NEAR_M:.0f} cm "
             f"and {NEAR_DEG:.0f}° of it.", "", "| task | method | episodes | median cm | median ° | near |",
             "|---|---|---|---|---|---|"]
    tasks = sorted(df["task"].unique())
    for task in tasks:
        for m in methods:
            g = df[(df.task == task) & (df.method == m)]
            if len(g):
                lines.append(f"| {task} | {m} | {len(g)} | {g.chosen_cm.median():.1f} | {g.chosen_deg.median():.1f} | "
                             f"{int(g.near.sum())}/{len(g)} |")
    lines.append("")
    for task in tasks:
        mob = df[(df.task == task) & (df.method == "mobipi")]
        if not len(mob):
            continue
        fails = ~mob["success"].to_numpy(bool)
        near = mob["near"].to_numpy(bool)
        default = df[(df.task == task) & (df.method == "policy_default")].groupby("scene")["success"].mean()
        weak = mob["scene"].map(default).to_numpy(float) < 0.5
        lines.append(f"- {task}: mobipi chose near the training pose in {int(near.sum())}/{len(mob)} episodes "
                     f"({int((near & ~fails).sum())} succeeded). Of its {int(fails.sum())} failures, "
                     f"{int((fails & ~near).sum())} were chosen farther (the score or the search), "
                     f"{int((fails & near).sum())} near (the policy), and {int((fails & weak).sum())} fell in scenes "
                     "where policy_default itself succeeds less than half the time.")
    for task in tasks:
        g = df[df.task == task]
        cols = [m for m in methods if m in set(g["method"])]
        lines += ["", f"{task}, successes per test scene:", "", "| scene | " + " | ".join(cols) + " |",
                  "|---" * (len(cols) + 1) + "|"]
        for sc in sorted(g["scene"].unique()):
            cells = [f"{int(g[(g.scene == sc) & (g.method == m)]['success'].sum())}/"
                     f"{len(g[(g.scene == sc) & (g.method == m)])}" for m in cols]
            lines.append(f"| {sc} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
