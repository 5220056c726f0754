"""The benchmark report: success table (mean +- std over seeds, per task x method, ablations included), phi and
S_v per task, the paper's numbers beside ours, a bar chart, maps of reached poses per method (opaque =
success), and a comparison with the previous report that flags changes beyond noise."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from mobipi_pipeline.benchmark.methods import ABLATIONS, BC_NAV_HORIZON
from mobipi_pipeline.plotting import figure_png, pyplot
from mobipi_pipeline.sim.tasks import HORIZON

# Published numbers (reference facts): success Ours / policy at its default pose, phi, ablation means.
PAPER_SUCCESS = {"close_door": (0.62, 0.78), "turn_on_faucet": (0.50, 0.79), "turn_on_microwave": (0.37, 0.42),
                 "close_drawer": (0.29, 0.92), "turn_on_stove": (0.33, 0.48)}
PAPER_PHI = {"close_door": 0.114, "turn_on_faucet": 0.066, "turn_on_microwave": 0.071, "close_drawer": 0.206,
             "turn_on_stove": 0.031}
PAPER_ABLATION_MEAN = {"mobipi": 0.422, "mobipi_no_kid": 0.006, "mobipi_no_kcol": 0.408, "mobipi_no_kobj": 0.344}
DRIFT_Z = 2.5   # |z| of a two-proportion test above which a change between reports is flagged


def success_table(records: pd.DataFrame) -> pd.DataFrame:
    """Rows (task, method): mean and std over evaluation seeds of the per-seed success rate, episodes."""
    per_seed = records.groupby(["task", "method", "eval_seed"])["success"].mean().reset_index()
    t = per_seed.groupby(["task", "method"])["success"].agg(["mean", "std", "count"]).reset_index()
    n = records.groupby(["task", "method"])["success"].agg(["size", "sum"]).reset_index()
    t = t.merge(n, on=["task", "method"]).rename(columns={"count": "seeds", "size": "episodes", "sum": "successes"})
    t["std"] = t["std"].fillna(0.0)
    return t


def drift_flags(current: pd.DataFrame, previous: pd.DataFrame | None) -> list[dict]:
    if previous is None or previous.empty:
        return []
    flags = []
    prev = previous.set_index(["task", "method"])
    for row in current.itertuples():
        key = (row.task, row.method)
        if key not in prev.index:
            continue
        p = prev.loc[key]
        n1, n2 = row.episodes, float(p["episodes"])
        k1, k2 = row.successes, float(p["successes"])
        pool = (k1 + k2) / (n1 + n2)
        se = math.sqrt(max(pool * (1 - pool) * (1 / n1 + 1 / n2), 1e-12))
        z = (k1 / n1 - k2 / n2) / se
        if abs(z) > DRIFT_Z:
            flags.append({"task": row.task, "method": row.method, "previous": k2 / n2, "current": k1 / n1, "z": z})
    return flags


def markdown(table: pd.DataFrame, phi: dict, s_v: dict, flags: list[dict], profile: str,
             horizons: tuple[int | str, int | str] | None = None) -> str:
    """The report's text. ``horizons``: the episodes' step limits (policy, BC w/ Nav), stated when given (a
    number, or a range such as "300-500" where partitions ran with different limits)."""
    methods = [m for m in table["method"].unique() if m not in ABLATIONS] + [m for m in ABLATIONS if m in set(table["method"])]
    limit = "" if horizons is None else (f" Episodes stop after {horizons[0]} steps (BC w/ Nav {horizons[1]}); "
                                         f"the paper's horizons are {HORIZON} ({BC_NAV_HORIZON}).")
    lines = [f"# Mobi-pi benchmark report ({profile} profile)", "",
             "Success rate, mean ± std over evaluation seeds (episodes in brackets). Paper: Ours / policy at "
             f"its default pose.{limit}", "", "| task | " + " | ".join(methods) + " | paper (Ours / default) |",
             "|---|" + "---|" * (len(methods) + 1)]
    for task in sorted(table["task"].unique()):
        cells = []
        for m in methods:
            r = table[(table.task == task) & (table.method == m)]
            cells.append("—" if r.empty else f"{r['mean'].iloc[0]:.2f} ± {r['std'].iloc[0]:.2f} ({int(r['episodes'].iloc[0])})")
        ps = PAPER_SUCCESS.get(task)
        paper = f"{ps[0]:.2f} / {ps[1]:.2f}" if ps else "—"
        lines.append(f"| {task} | " + " | ".join(cells) + f" | {paper} |")
    lines += ["", "| task | φ (ours) | φ (paper) | S_v (ours) |", "|---|---|---|---|"]
    for task in sorted(table["task"].unique()):
        f = phi.get(task)
        lines.append(f"| {task} | {'—' if f is None else f'{f:.3f}'} | {PAPER_PHI.get(task, float('nan')):.3f} | "
                     f"{'—' if s_v.get(task) is None else f'{s_v[task]:.3f}'} |")
    abl = table.groupby("method")["mean"].mean()
    lines += ["", "Ablations, mean success over tasks (paper beside):", "", "| method | ours | paper |", "|---|---|---|"]
    for m in ["mobipi", *ABLATIONS]:
        if m in abl.index:
            paper = PAPER_ABLATION_MEAN.get(m)
            lines.append(f"| {m} | {abl[m]:.3f} | {'—' if paper is None else f'{paper:.3f}'} |")
    lines += ["", "Changes since the previous report beyond noise (two-proportion |z| > "
              f"{DRIFT_Z}): " + ("none" if not flags else ", ".join(
                  f"{f['task']}/{f['method']} {f['previous']:.2f} → {f['current']:.2f} (z = {f['z']:.1f})" for f in flags))]
    return "\n".join(lines) + "\n"


def bar_chart(table: pd.DataFrame) -> bytes:
    plt = pyplot()

    tasks = sorted(table["task"].unique())
    methods = list(table["method"].unique())
    fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(tasks) * len(methods) / 4), 3.6), dpi=110)
    w = 0.8 / len(methods)
    for i, m in enumerate(methods):
        vals = [table[(table.task == t) & (table.method == m)]["mean"].sum() for t in tasks]
        errs = [table[(table.task == t) & (table.method == m)]["std"].sum() for t in tasks]
        ax.bar(np.arange(len(tasks)) + i * w, vals, w, yerr=errs, capsize=2, label=m)
    ax.set_xticks(np.arange(len(tasks)) + 0.4 - w / 2)
    ax.set_xticklabels(tasks)
    ax.set_ylabel("success rate")
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=6, ncol=3)
    fig.tight_layout()
    return figure_png(fig)


def reached_pose_map(records: pd.DataFrame, occupancy, title: str) -> bytes:
    """Reached poses of every method on one scene's map: opaque = success, faint = failure; x = start poses."""
    plt = pyplot()

    from mobipi_pipeline.search.plots import draw_occupancy

    fig, ax = plt.subplots(figsize=(8.2, 5), dpi=110)
    draw_occupancy(ax, occupancy)
    colours = plt.get_cmap("tab10")
    for i, (m, g) in enumerate(records.groupby("method", sort=False)):
        rx = g.get("reached_x", g["base_x"]).fillna(g["base_x"]).to_numpy()
        ry = g.get("reached_y", g["base_y"]).fillna(g["base_y"]).to_numpy()
        ryaw = g.get("reached_yaw", g["base_yaw"]).fillna(g["base_yaw"]).to_numpy()
        ok = g["success"].to_numpy(bool)
        for alpha, mask in ((1.0, ok), (0.3, ~ok)):
            if mask.any():
                ax.quiver(rx[mask], ry[mask], 0.15 * np.cos(ryaw[mask]), 0.15 * np.sin(ryaw[mask]), color=colours(i % 10),
                          alpha=alpha, angles="xy", scale_units="xy", scale=1, width=0.006,
                          label=f"{m} ({int(ok.sum())}/{len(ok)})" if alpha == 1.0 or not ok.any() else None)
    if "start_x" in records:
        ax.plot(records["start_x"], records["start_y"], "kx", ms=5, label="start poses")
    fx0, fy0, fx1, fy1 = occupancy.floor
    ax.set_xlim(fx0 - 0.2, fx1 + 0.2)
    ax.set_ylim(fy0 - 0.2, fy1 + 0.2)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    return figure_png(fig)
