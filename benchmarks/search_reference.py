"""The pose search against the official code's optimiser on the closed-form score (``search.closed_form``: one
narrow peak of 1.0, a second mode of 0.6), at the same number of evaluations, seeds side by side.

    .venv/bin/python benchmarks/search_reference.py [--budgets small paper] [--seeds 0 1 2 3 4] [--no-reference]
        [--acquisition qucb|greedy_ucb] [--refinement compass|trust_region]

Ours: ``bayes_opt_search`` with a profile's budget (initial design, BO iterations x batch, refinement rounds x
batch). The reference: scikit-optimize's ``Optimizer`` as the Mobi-pi code configures it (ExtraTrees, LCB with
kappa = 1.96, acquisition by sampling), the same initial-design size, then ``ask(batch)`` / ``tell`` until the
evaluations match ours. scikit-optimize is a benchmark-only dependency (``pip install -e ".[bench]"``).
The limit each row is measured against is the score's optimum, 1.0; the target is ours >= the reference's
best score on every seed.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import time

from harness import table_header, table_row

BUDGETS = ("small", "paper")


def ours(budget, seed: int):
    from mobipi_pipeline.search.bayes_opt import bayes_opt_search, pose_bounds
    from mobipi_pipeline.search.closed_form import FLOOR, START_YAW, narrow_peak_score

    return bayes_opt_search(narrow_peak_score, pose_bounds(FLOOR, START_YAW), budget.init, budget.iterations,
                            budget.batch, seed, refine=budget.refine, gp_device="cpu", acquisition=budget.acquisition,
                            refine_method=budget.refinement)


def reference(n_init: int, evaluations: int, batch: int, seed: int) -> float:
    """The official code's optimiser: ``n_init`` random points, then ``ask(batch)`` until ``evaluations``."""
    import numpy as np
    from skopt import Optimizer

    from mobipi_pipeline.search.bayes_opt import pose_bounds
    from mobipi_pipeline.search.closed_form import FLOOR, START_YAW, narrow_peak_score

    dims = [(float(lo), float(hi)) for lo, hi in pose_bounds(FLOOR, START_YAW)]
    opt = Optimizer(dims, base_estimator="ET", acq_func="LCB", acq_func_kwargs={"kappa": 1.96},
                    acq_optimizer="sampling", n_initial_points=n_init, random_state=seed)
    X = opt.ask(n_init)
    best = float(narrow_peak_score(np.asarray(X)).scores.max())
    opt.tell(X, list(-narrow_peak_score(np.asarray(X)).scores))
    done = n_init
    while done < evaluations:
        X = opt.ask(min(batch, evaluations - done))
        s = narrow_peak_score(np.asarray(X)).scores
        opt.tell(X, list(-s))
        best = max(best, float(s.max()))
        done += len(X)
    return best


def main(argv=None) -> int:
    from mobipi_pipeline.search.acquisitions import ACQUISITIONS, REFINEMENTS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budgets", nargs="+", choices=BUDGETS, default=list(BUDGETS),
                    help="whose search budget (the profile's)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--no-reference", action="store_true", help="ours only (scikit-optimize not needed)")
    ap.add_argument("--acquisition", choices=ACQUISITIONS, default=None,
                    help="our BO's batch acquisition (default: each profile's)")
    ap.add_argument("--refinement", choices=REFINEMENTS, default=None,
                    help="our refinement's method (default: each profile's)")
    a = ap.parse_args(argv)
    import torch

    from mobipi_pipeline.profiles import get_profile
    from mobipi_pipeline.search.pipeline import SearchBudget

    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, torch threads "
          f"{torch.get_num_threads()}; closed-form score, optimum 1.0 (the limit)")
    failed = 0
    for name in a.budgets:
        p = get_profile(name)
        b = SearchBudget.of(p)
        if a.acquisition:
            b = dataclasses.replace(b, acquisition=a.acquisition)
        if a.refinement:
            b = dataclasses.replace(b, refinement=a.refinement)
        total = b.init + (b.iterations + b.refine) * b.batch
        print(f"\n{name} budget: {b.init} + {b.iterations} x {b.batch} BO ({b.acquisition}) + {b.refine} x "
              f"{b.batch} {b.refinement} = {total} evaluations")
        print("\n".join(table_header(["seed", "ours", "ours s", "reference", "reference s", "ours >= reference"])))
        for seed in a.seeds:
            t = time.perf_counter()
            r = ours(b, seed)
            t_ours = time.perf_counter() - t
            if a.no_reference:
                print(table_row([seed, f"{r.best_score:.4f}", f"{t_ours:.1f}", "—", "—", "—"]), flush=True)
                continue
            t = time.perf_counter()
            ref = reference(b.init, total, b.batch, seed)
            t_ref = time.perf_counter() - t
            ok = r.best_score >= ref
            failed += not ok
            print(table_row([seed, f"{r.best_score:.4f}", f"{t_ours:.1f}", f"{ref:.4f}", f"{t_ref:.1f}",
                             "yes" if ok else "NO"]), flush=True)
    if not a.no_reference:
        print(f"\ntarget (ours >= the reference on every seed and budget): {'met' if not failed else f'{failed} short'}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
