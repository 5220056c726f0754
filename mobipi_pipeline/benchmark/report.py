"""The benchmark report: success table (successes / episodes with a Wilson 95 % interval per task x method,
ablations included, mobipi's ratio to policy_default), phi and
S_v per task, the paper's numbers beside ours, a bar chart, maps of reached poses per method (opaque =
success), and a comparison with the previous report that flags changes beyond noise."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from mobipi_pipeline.benchmark.methods import ABLATIONS, BC_NAV_HORIZON, METHOD_DEFINITIONS, method_names
from mobipi_pipeline.plotting import figure_png, pyplot
from mobipi_pipeline.sim.tasks import HORIZON

# Published numbers (reference facts): success Ours / policy at its default pose, phi, ablation means.
PAPER_SUCCESS = {"close_door": (0.62, 0.78), "turn_on_faucet": (0.50, 0.79), "turn_on_microwave": (0.37, 0.42),
                 "close_drawer": (0.29, 0.92), "turn_on_stove": (0.33, 0.48)}
PAPER_PHI = {"close_door": 0.114, "turn_on_faucet": 0.066, "turn_on_microwave": 0.071, "close_drawer": 0.206,
             "turn_on_stove": 0.031}
PAPER_ABLATION_MEAN = {"mobipi": 0.422, "mobipi_no_kid": 0.006, "mobipi_no_kcol": 0.408, "mobipi_no_kobj": 0.344}
DRIFT_Z = 2.5   # |z| of a two-proportion test above which a change between reports is flagged


CI_Z = 1.96  # the success cells' Wilson score interval: 95 %


def success_table(records: pd.DataFrame) -> pd.DataFrame:
    """Rows (task, method): episodes, successes, the pooled success rate ``mean`` and its Wilson 95 % interval
    (``ci_low``, ``ci_high``), and how many evaluation seeds the episodes came from."""
    from mobipi_pipeline.evaluation.feasibility import binomial_interval

    t = records.groupby(["task", "method"]).agg(episodes=("success", "size"), successes=("success", "sum"),
                                                seeds=("eval_seed", "nunique")).reset_index()
    t["successes"] = t["successes"].astype(int)
    t["mean"] = t["successes"] / t["episodes"]
    lo, hi = binomial_interval(t["successes"].to_numpy(), t["episodes"].to_numpy(), z=CI_Z)
    t["ci_low"], t["ci_high"] = lo, hi
    return t


def pooled_over_tasks(rows: list[dict]) -> list[dict]:
    """One row per method from success-table rows: episodes and successes summed over the tasks, the rate and
    its Wilson 95 % interval (the benchmark's parent run in MLflow, beside the per-task runs)."""
    from mobipi_pipeline.evaluation.feasibility import binomial_interval

    by: dict[str, list[int]] = {}
    for r in rows:
        n = by.setdefault(r["method"], [0, 0])
        n[0] += int(r["successes"])
        n[1] += int(r["episodes"])
    out = []
    for m, (k, n) in by.items():
        lo, hi = binomial_interval(np.array([k]), np.array([n]), z=CI_Z)
        out.append({"method": m, "mean": k / n, "ci_low": float(lo[0]), "ci_high": float(hi[0]), "episodes": n,
                    "successes": k})
    return out


def ratio_to_default(table: pd.DataFrame, task: str, method: str = "mobipi") -> float | None:
    """``method``'s success rate over policy_default's on ``task`` (None where either is missing or the
    default's rate is 0)."""
    m = table[(table.task == task) & (table.method == method)]
    d = table[(table.task == task) & (table.method == "policy_default")]
    if m.empty or d.empty or d["mean"].iloc[0] == 0:
        return None
    return float(m["mean"].iloc[0] / d["mean"].iloc[0])


def success_cell(row) -> str:
    """"7/12 = 0.58 [0.32, 0.81]": successes of episodes, the rate, its Wilson 95 % interval."""
    return (f"{int(row['successes'])}/{int(row['episodes'])} = {row['mean']:.2f} "
            f"[{row['ci_low']:.2f}, {row['ci_high']:.2f}]")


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


def phi_cell(phi: float | None, sigmas=()) -> str:
    """phi as far as its sweep can tell it: the fit's value where it falls inside the swept sigmas, else a bound
    (smoke's two points of 2 episodes fit a flat S, phi in the millions; a policy that fails at the first sigma
    fits phi ~ 0)."""
    if phi is None:
        return "—"
    swept = [float(s) for s in sigmas if s > 0]
    if swept and phi > max(swept):
        return f"> {max(swept):g} (S halves beyond the sweep)"
    if swept and phi < min(swept):
        return f"< {min(swept):g} (S halves before its first σ)"
    return f"{phi:.3f}"


def markdown(table: pd.DataFrame, phi: dict, s_v: dict, flags: list[dict], profile: str,
             horizons: tuple[int | str, int | str] | None = None, renderer: str = "splat",
             policies: dict[str, str] | None = None) -> str:
    """The report's text. ``horizons``: the episodes' step limits (policy, BC w/ Nav), stated when given (a
    number, or a range such as "300-500" where partitions ran with different limits). ``renderer``: what the
    score's views were rendered from (``Profile.renderer_label``), stated under the title. ``policies``: the
    policy each task's placements ran (``bet``, ``robomimic BC-RNN, model.pth``), a column beside the task."""
    policies = policies or {}
    present = set(table["method"])
    order = [m for m in method_names() if m in present]  # mobipi first, then the baselines, then the ablations
    methods = order + sorted(present - set(order))
    limit = "" if horizons is None else (f" Episodes stop after {horizons[0]} steps (BC w/ Nav {horizons[1]}); "
                                         f"the paper's horizons are {HORIZON} ({BC_NAV_HORIZON}).")
    lines = [f"# Mobi-pi benchmark report ({profile} profile)", "",
             f"Score renders: **{renderer}**" + ("" if renderer == "splat" else
                                                 ": the score sees the real room, not a reconstruction, so this table "
                                                 "measures the search and the policy without the splat's error") + ".",
             "",
             "Success: successes/episodes = rate [Wilson 95 % interval], pooled over test scenes and evaluation "
             "seeds; mobipi's cell also gives its ratio to policy_default's rate. Paper: Ours / policy at its "
             f"default pose.{limit}", "", "| task | policy | " + " | ".join(methods) + " | paper (Ours / default) |",
             "|---|---|" + "---|" * (len(methods) + 1)]
    for task in sorted(table["task"].unique()):
        cells = []
        for m in methods:
            r = table[(table.task == task) & (table.method == m)]
            cell = "—" if r.empty else success_cell(r.iloc[0])
            ratio = ratio_to_default(table, task) if m == "mobipi" else None
            cells.append(cell + ("" if ratio is None else f", {ratio:.2f} × policy_default"))
        ps = PAPER_SUCCESS.get(task)
        paper = f"{ps[0]:.2f} / {ps[1]:.2f} ({ps[0] / ps[1]:.2f} ×)" if ps else "—"
        lines.append(f"| {task} | {policies.get(task, '—')} | " + " | ".join(cells) + f" | {paper} |")
    lines += ["", "| task | φ (ours) | φ (paper) | S_v (ours) |", "|---|---|---|---|"]
    for task in sorted(table["task"].unique()):
        f = phi.get(task)
        lines.append(f"| {task} | {f if isinstance(f, str) else phi_cell(f)} | {PAPER_PHI.get(task, float('nan')):.3f} | "
                     f"{'—' if s_v.get(task) is None else f'{s_v[task]:.3f}'} |")
    abl = table.groupby("method").agg(mean=("mean", "mean"), episodes=("episodes", "sum"))
    if any(m in abl.index for m in ABLATIONS):
        lines += ["", "Ablations, mean success over tasks (paper beside):", "", "| method | ours | episodes | paper |",
                  "|---|---|---|---|"]
        for m in ["mobipi", *ABLATIONS]:
            if m in abl.index:
                paper = PAPER_ABLATION_MEAN.get(m)
                lines.append(f"| {m} | {abl.loc[m, 'mean']:.3f} | {int(abl.loc[m, 'episodes'])} | "
                             f"{'—' if paper is None else f'{paper:.3f}'} |")
    lines += ["", *how_to_read(methods, table)]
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
        rows = [table[(table.task == t) & (table.method == m)] for t in tasks]
        vals = np.array([r["mean"].sum() for r in rows])
        lo = np.array([r["ci_low"].sum() if len(r) else 0.0 for r in rows])
        hi = np.array([r["ci_high"].sum() if len(r) else 0.0 for r in rows])
        ax.bar(np.arange(len(tasks)) + i * w, vals, w, yerr=np.vstack([vals - lo, hi - vals]), capsize=2, label=m)
    ax.set_xticks(np.arange(len(tasks)) + 0.4 - w / 2)
    ax.set_xticklabels(tasks)
    ax.set_ylabel("success rate (Wilson 95 % interval)")
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=6, ncol=3)
    fig.tight_layout()
    return figure_png(fig)


SMALL_SAMPLE = 40  # episodes per cell below which the report calls its sample smoke-sized


def how_to_read(methods: list[str], table: pd.DataFrame) -> list[str]:
    """The report's glossary: every method in it, φ and S_v, the sample behind each cell, what the maps show."""
    n = sorted({int(e) for e in table["episodes"]})
    sample = f"{n[0]}" if len(n) == 1 else f"{n[0]}-{n[-1]}"
    small = n[0] < SMALL_SAMPLE
    out = ["## How to read this report", "",
           f"**Sample.** Each success cell pools {sample} episodes (test scenes × evaluation seeds × episodes per "
           "seed); the interval beside each rate is its Wilson 95 % interval."
           + (f" Fewer than {SMALL_SAMPLE} episodes a cell is a smoke-sized sample: it shows the pipeline works "
              "end to end, and intervals this wide cannot rank the methods." if small else ""), "",
           "**Methods.** Every method places the robot's base, then runs the same manipulation policy:", ""]
    out += [f"- `{m}`: {METHOD_DEFINITIONS.get(m, 'a method registered by a user')}." for m in methods]
    out += ["", "**φ** (spatial feasibility, the paper's Table III): the policy's success at its training pose "
            "under Gaussian noise N(0, σ²) on the base pose (x, y in m, yaw in rad) is fitted as S(σ) = C0 exp(-γσ); "
            "φ = ln 2 / γ is the σ at which success halves. A larger φ is a policy that tolerates a less exact "
            "base pose; a bound (< or >) where the fall-off lies outside the swept σ.",
            "", "**S_v** (visual feasibility): the mean fraction of the base cameras' images covered by the task's "
            "target over poses sampled near the training pose: how prominent the target is in the policy's view.",
            "", "**Maps** (one per task and test scene): the room seen from above, walls and fixtures dark, "
            "metres on both axes. Each arrow is the base pose one episode reached (its heading is the arrow's "
            "direction), coloured by method, opaque for a success and faint for a failure; × marks the episodes' "
            "start poses, the star the task's target, the ring the policy's training pose in this room."]
    return out


def reached_pose_map(records: pd.DataFrame, occupancy, title: str, target_xy=None, training_pose=None) -> bytes:
    """Reached poses of every method on one scene's map: opaque = success, faint = failure; x = start poses;
    the task's target (star) and the policy's training pose in this room (ring and heading) where given."""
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
    if target_xy is not None:
        ax.plot([target_xy[0]], [target_xy[1]], marker="*", ms=13, color="gold", mec="black", ls="none",
                label="target")
    if training_pose is not None:
        tx, ty, tyaw = (float(v) for v in training_pose)
        ax.plot([tx], [ty], marker="o", ms=12, mfc="none", mec="black", mew=1.5, ls="none", label="training pose")
        ax.annotate("", (tx + 0.25 * np.cos(tyaw), ty + 0.25 * np.sin(tyaw)), (tx, ty),
                    arrowprops={"arrowstyle": "->", "color": "black", "lw": 1.2})
    ax.set_xlabel("x (m)", fontsize=8)
    ax.set_ylabel("y (m)", fontsize=8)
    fx0, fy0, fx1, fy1 = occupancy.floor
    ax.set_xlim(fx0 - 0.2, fx1 + 0.2)
    ax.set_ylim(fy0 - 0.2, fy1 + 0.2)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    return figure_png(fig)
