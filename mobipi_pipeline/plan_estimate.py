"""What ``mobipi run --plan`` prints: the steps a run would materialise, each step's estimated wall time, the
run's on this machine and on a GPU machine of a given number of cores, and the critical path.

The estimate is a cost model. Each step's work is counted in the units its profile sets (scan views, demos,
policy training steps, splat steps, K(p) evaluations of the searches, episode steps at the profile's horizon);
a unit's cost comes from reference runs of the main job whose steps' times are recorded
(``docs/results/<run>/steps.txt``): the 2-core CPU's smoke run, the H200 machine's (16 cores) small run and the
H100 machine's oracle run. Then the main job's own order and lanes are simulated: ``jobs`` CPU steps at a time,
each with ``cores / jobs`` cores for its episode pool, and on a GPU machine its GPU lane beside them. A CPU
step's per-unit cost is in core-seconds; a GPU step's in its own seconds as it ran beside the others in its
reference run.

What no reference run measured is said where it is used (``Machine.assumed``): the estimate is a plan, not a
benchmark; the figures a run really took are in its ledger (``<lake>/<profile>/.main_job``) and its output.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field

from mobipi_pipeline.sim.tasks import HORIZON

BASE_PX, SPLAT_POINTS, DINO_PX = 64, 20_000, 112  # the reference runs' scan side, splat init points, DINO input


@dataclass(frozen=True)
class Machine:
    """The per-unit costs of one kind of machine, from reference runs (``source``). A CPU step's are in
    core-seconds: its time on the reference machine times the cores its episode pool had there."""

    name: str
    cores: int
    gpu: bool
    source: str
    startup_s: float           # a step process's first Dagster run: imports, MuJoCo's first compile
    run_s: float               # each Dagster run's own cost (a kitchen takes no more)
    scan_view_core_s: float    # one scan view at 64 px
    demo_core_s: float         # one successful demo, its failed attempts included
    bank_demo_s: float         # one demo's first views in the feature bank (re-rendered, DINO at 112 px)
    policy_step_s: dict        # one training step of a BeT by size preset (other algorithms: POLICY_STEP_RATIO)
    splat_step_s: float        # one splat step (CPU: 64 px scans, 20k Gaussians; GPU: 512 px, four at once)
    search_eval_s: dict        # one K(p) evaluation inside a search (its BO rounds' share included), by renderer
                               # (at 112 px on the CPU)
    eval_step_core_s: float    # one step of the reference horizon of an evaluation episode
    sweep_step_core_s: float   # one step of the reference horizon of a feasibility-sweep episode
    assumed: dict = field(default_factory=dict)  # unit -> what stands in for a measurement

    def at(self, cores: int) -> "Machine":
        """The same kind of machine with ``cores`` cores (the per-core costs kept)."""
        import dataclasses

        return dataclasses.replace(self, cores=int(cores))


# a training step of another algorithm against the BeT's of the same size, and a mobile (BC w/ Nav) demo against a
# static one: the 2-core CPU's (benchmarks/plan_units.py, 1 torch thread, shared; paper sizes: small's ratio)
POLICY_STEP_RATIO = {("diffusion", "tiny"): 1.28, ("diffusion", "small"): 0.18}
NAV_DEMO_RATIO = 1.32


def policy_ratio(algo: str, size: str) -> float:
    key = (algo, "small" if size == "paper" else size)
    return POLICY_STEP_RATIO.get(key, 1.0)  # (bc_with_nav trains a BeT)


CPU_2CORE = Machine(
    name="2-core CPU", cores=2, gpu=False,
    source="docs/results/2026-12-25_cpu_smoke_compiled_kernels/steps.txt (smoke: 2 CPU steps at a time, each with "
           "about one core)",
    startup_s=7.0, run_s=2.0,                     # a worker's first kitchen 9 s, the next 2 s
    scan_view_core_s=(6.0 - 2.0) / 160,          # scans: 6 s for 32 positions x 5 cameras
    demo_core_s=(179.0 - 2.0) / 16,              # close_door's 16 demos: 179 s
    bank_demo_s=(24.0 - 2.0) / 16,               # its bank: 24 s
    policy_step_s={"tiny": (172.0 - 2.0) / 2_500},  # tiny BeT, 2,500 steps: 172 s
    splat_step_s=(32.5 - 2.0) / 400,             # 400 steps: 32 and 33 s
    search_eval_s={"splat": (68.5 - 2.0) / 576,  # 4 searches of 144 evaluations: 68 and 69 s
                   "simulator": 0.08},
    eval_step_core_s=(222.5 - 2.0) / 16 / 400,    # 16 episodes of at most 400 steps: 222 and 223 s
    sweep_step_core_s=(37.0 - 2.0) / 10 / 400,    # 10 episodes: 37 s
    assumed={"search_eval_s[simulator]": "the splat's per-evaluation cost on the CPU less its render (not run)",
             "paper policy step": "SIZE_STEP_RATIO's 3 small steps"},
)

SMALL_RUN = "docs/results/2026-12-24_h200_small_partial/steps.txt"
GPU_16CORE = Machine(
    name="GPU machine", cores=16, gpu=True,
    source=f"{SMALL_RUN} (small, H200, 16 cores, 4 CPU + 4 GPU steps at a time: a CPU step has 4 cores; 38 of its "
           "54 steps) and docs/results/2026-12-22_h100_oracle_door_stove_microwave/steps.txt (oracle, H100)",
    startup_s=34.0, run_s=1.0,
    scan_view_core_s=(33.0 - 1.0) * 4.0 / 400 / 16,  # 400 views at 256 px: 27-42 s (64 px: 16 x fewer pixels)
    demo_core_s=(153.0 - 1.0) * 4.0 / 100,       # 100 demos: 117 and 190 s
    bank_demo_s=(108.0 - 1.0) / 100,             # banks of 100 demos: 106 and 110 s
    policy_step_s={"tiny": (194.0 - 1.0) / 6_000,  # tiny BeT, 6,000 steps: 192-197 s (oracle, H100)
                   "small": (572.0 - 1.0) / 5_000},  # small BeT, 5,000 steps: 569 and 575 s, two at once
    splat_step_s=(138.0 - 1.0) / 7_000 * 4,      # 7,000 steps at 256 px: 135-142 s, four at once (per 512 px step)
    search_eval_s={"simulator": (240.0 - 1.0) / 16 / 1_250,  # 16 searches of 1,250: 215-278 s (oracle, H100)
                   "splat": (659.0 - 1.0) / 40 / 1_250},  # 40 searches of 1,250 at 224 px: 557-773 s
    # evaluation: no step had ended; its progress lines: 80 episodes in about 360 s, of which about 120 s the policy
    # encoder's 8 searches
    eval_step_core_s=(360.0 - 120.0 - 1.0) * 4.0 / 80 / 500,
    sweep_step_core_s=(126.0 - 1.0) * 4.0 / 120 / 500,  # 120 episodes: 113 and 139 s
    assumed={"eval_step_core_s": "the small run's evaluation progress lines (no evaluation step ended)",
             "paper policy step": "SIZE_STEP_RATIO's 3 small steps"},
)

# policy steps of the sizes no reference run trained: the next smaller size's times the ratio of the two on the
# 2-core CPU (benchmarks/plan_units.py: small BeT 24.8 s a step on one thread, tiny 0.086 s)
SIZE_STEP_RATIO = {"small": ("tiny", 288.0), "paper": ("small", 3.0)}  # (paper / small: assumed, not measured)


def policy_step_seconds(machine: Machine, size: str) -> float:
    """One BeT training step of size preset ``size`` on ``machine``: measured, else derived (SIZE_STEP_RATIO)."""
    if size in machine.policy_step_s:
        return machine.policy_step_s[size]
    smaller, ratio = SIZE_STEP_RATIO[size]
    return policy_step_seconds(machine, smaller) * ratio


def this_machine() -> Machine:
    """The calibration that fits this machine: the GPU machine's with a GPU, else the CPU's; its cores."""
    import os

    try:
        import torch

        gpu = torch.cuda.is_available()
    except ImportError:
        gpu = False
    return (GPU_16CORE if gpu else CPU_2CORE).at(os.cpu_count() or 1)


def lanes(machine: Machine, jobs: int | None = None, gpu_slots: int | None = None) -> tuple[int, int]:
    """The main job's lanes on ``machine``: (CPU steps, GPU steps) at once, its defaults where not given."""
    from mobipi_pipeline.main_job import GPU_SLOTS_PER_GPU, jobs_for_cores

    cpu = jobs if jobs else jobs_for_cores(machine.cores)
    gpu = (GPU_SLOTS_PER_GPU if machine.gpu else 0) if gpu_slots is None else gpu_slots
    return int(cpu), int(gpu)


@dataclass(frozen=True)
class StepCost:
    seconds: float
    lane: str     # "cpu" or "gpu"
    units: str    # what the estimate counted


def step_cost(step, profile, machine: Machine, jobs: int) -> StepCost:
    """One plan step's estimated wall time on ``machine`` with ``jobs`` CPU steps at a time."""
    from mobipi_pipeline.benchmark.methods import BC_NAV_HORIZON, MOBILE_METHODS, POLICY_FREE_SEARCHES, profile_methods
    from mobipi_pipeline.features.view_offsets import view_offsets

    m, p = machine, profile
    share = max(1.0, m.cores / max(1, jobs))  # cores one CPU step's episode pool has here
    cpu = lambda core_s: m.run_s + core_s / share  # noqa: E731
    gpu_step = "gpu" if m.gpu else "cpu"  # (the lane of a GPU step: the CPU's on a machine without one)
    a = step.asset
    methods = profile_methods(p)
    horizon = p.eval_horizon(HORIZON) / HORIZON
    if a == "kitchen_scenes":
        return StepCost(m.run_s, "cpu", "1 kitchen")
    if a == "scene_scans":
        views = p.scan_positions * (5 if p.scan_base_camera else 4)
        px = (p.scan_image_size / BASE_PX) ** 2  # (the small run's 256 px views: 16 x the oracle run's 64 px ones)
        return StepCost(cpu(views * px * m.scan_view_core_s), "cpu", f"{views} views at {p.scan_image_size} px")
    if a == "occupancy_maps":
        return StepCost(m.run_s, "cpu", "1 grid")
    if a in ("mimicgen_demos", "mimicgen_nav_demos"):
        n = p.demos_per_task if a == "mimicgen_demos" else p.nav_demos_per_task
        ratio = 1.0 if a == "mimicgen_demos" else NAV_DEMO_RATIO
        px = (p.camera_size / 128) ** 2 * 0.5 + 0.5
        return StepCost(cpu(n * ratio * px * m.demo_core_s), "cpu", f"{n} demos")
    if a == f"{p.policy_algo}_policy" and p.policy_file(step.partition):  # another library's, copied in
        return StepCost(m.run_s, "cpu", "1 imported policy")
    if a == "scene_splats" and p.splat_file(step.partition):  # a .ply read, its labels voted from the scan
        return StepCost(m.run_s, "cpu", "1 imported splat")
    if a.endswith("_policy"):
        algo = a.removesuffix("_policy")
        per_step = policy_step_seconds(m, p.policy_size) * policy_ratio(algo, p.policy_size)
        return StepCost(m.run_s + p.policy_train_steps * per_step, gpu_step,
                        f"{p.policy_train_steps:,} {p.policy_size} {algo} steps")
    if a == "dino_feature_banks":
        views = len(view_offsets(*p.bank_view_offsets))
        px = (p.dino_input_size / DINO_PX) ** 2 if not m.gpu else 1.0
        return StepCost(m.run_s + p.demos_per_task * views * px * m.bank_demo_s, gpu_step,
                        f"{p.demos_per_task} demos")
    if a == "scene_splats":
        if m.gpu:
            scale = (p.scan_image_size / 512) ** 2
        else:
            points = p.splat_init_points or 4 * SPLAT_POINTS
            scale = (p.scan_image_size / BASE_PX) ** 2 * points / SPLAT_POINTS
        return StepCost(m.run_s + p.splat_steps * scale * m.splat_step_s, gpu_step,
                        f"{p.splat_steps:,} splat steps")
    evals = p.search_init + (p.search_iterations + p.search_refine) * p.search_batch
    per_eval = m.search_eval_s[p.score_renderer] * ((p.score_render_size / DINO_PX) ** 2 if not m.gpu else 1.0)
    per_search = evals * per_eval
    starts = p.eval_seeds * p.eval_episodes
    if a == "pose_optimisation_runs":
        n = starts * len([x for x in methods if x in POLICY_FREE_SEARCHES])
        return StepCost(m.run_s + n * per_search, gpu_step,
                        f"{n} searches of {evals:,} evaluations")
    if a == "evaluation_runs":
        static = [x for x in methods if x not in MOBILE_METHODS]
        mobile = [x for x in methods if x in MOBILE_METHODS]
        steps = starts * (len(static) + len(mobile) * BC_NAV_HORIZON / HORIZON) * HORIZON * horizon
        encoder = starts * per_search if "mobipi_policy_encoder" in methods else 0.0
        return StepCost(cpu(steps * m.eval_step_core_s) + encoder, "cpu", f"{starts * len(methods)} episodes")
    if a == "manipulation_performance":
        n = (len(p.feasibility_sigmas) * p.feasibility_episodes * len(p.train_scenes)
             + p.feasibility_test_count * len(p.test_scenes))
        return StepCost(cpu(n * HORIZON * horizon * m.sweep_step_core_s), "cpu", f"{n} episodes")
    if a == "benchmark_report":
        return StepCost(m.run_s + 5.0, "cpu", "1 report")
    raise ValueError(f"plan_estimate: no cost model for asset {a!r}")


@dataclass
class Estimate:
    machine: Machine
    jobs: int
    gpu_slots: int
    seconds: float
    costs: dict                # (asset, partition) -> StepCost
    critical_path: list        # [(step, seconds)] along the longest chain of upstream steps


def estimate(steps, profile, machine: Machine, jobs: int | None = None, gpu_slots: int | None = None) -> Estimate:
    """The plan's wall time on ``machine`` with the main job's lanes (its defaults where not given)."""
    jobs, gpu = lanes(machine, jobs, gpu_slots)
    costs = {(s.asset, s.partition): step_cost(s, profile, machine, jobs) for s in steps}
    seconds = schedule(steps, {k: c.seconds for k, c in costs.items()}, {k: c.lane for k, c in costs.items()},
                       jobs, gpu, machine.startup_s)
    return Estimate(machine, jobs, gpu, seconds, costs, _critical_path(steps, costs))


def schedule(steps, seconds: dict, lane_of: dict, jobs: int, gpu: int, startup_s: float = 0.0) -> float:
    """The main job's scheduling simulated: steps in plan order, each started once its upstream steps (those in
    the plan) are done and its lane has a free slot (GPU steps take the CPU lane where ``gpu`` is 0); the first
    step of each of a lane's processes also pays ``startup_s``. Returns the time the last step ends."""
    key = lambda s: (s.asset, s.partition)  # noqa: E731
    index = {key(s) for s in steps}
    lane = {key(s): (lane_of[key(s)] if gpu else "cpu") for s in steps}
    room = {"cpu": jobs, "gpu": gpu}
    fresh = dict(room)  # processes that have not run a step yet
    pending, running, done, clock = list(steps), [], set(), 0.0
    while pending or running:
        busy = {"cpu": 0, "gpu": 0}
        for _, _, k in running:
            busy[lane[k]] += 1
        for s in list(pending):
            k = key(s)
            if busy[lane[k]] < room[lane[k]] and all(u in done or u not in index for u in s.upstream):
                extra = startup_s if fresh[lane[k]] > 0 else 0.0
                fresh[lane[k]] -= 1
                heapq.heappush(running, (clock + seconds[k] + extra, len(done) + len(running), k))
                busy[lane[k]] += 1
                pending.remove(s)
        if not running:
            raise ValueError(f"plan_estimate: {len(pending)} steps wait on steps that never finish")
        clock, _, k = heapq.heappop(running)
        done.add(k)
    return clock


def _critical_path(steps, costs) -> list:
    """The chain of upstream steps with the most estimated time in it (lanes aside)."""
    best: dict = {}
    for s in steps:  # (the plan lists every step after its upstream steps)
        k = (s.asset, s.partition)
        ups = [best[u] for u in s.upstream if u in best]
        prev = max(ups, key=lambda c: c[0]) if ups else (0.0, [])
        best[k] = (prev[0] + costs[k].seconds, prev[1] + [k])
    total, chain = max(best.values(), key=lambda c: c[0])
    return [(k, costs[k].seconds) for k in chain]


def duration(seconds: float) -> str:
    s = int(round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


def describe(steps, profile, machines: list[Machine], jobs: int | None = None) -> list[str]:
    """The lines ``mobipi run --plan`` prints: by asset, each machine's estimate, the critical path. ``jobs``
    (``--jobs``) sets the first machine's CPU lane (this one's); the others run at the main job's defaults."""
    ests = [estimate(steps, profile, m, jobs if i == 0 else None) for i, m in enumerate(machines)]
    lines = [f"plan: profile {profile.name}, {len(steps)} steps (a run from an empty lake; steps up to date are "
             "skipped and take no time)"]
    head = " | ".join(f"{e.machine.name} ({e.machine.cores} cores)" for e in ests)
    lines.append(f"  {'asset':<26} {'steps':>5}  {'a step':<40} {head}  (its steps' time, summed)")
    by_asset: dict = {}
    for s in steps:
        by_asset.setdefault(s.asset, []).append(s)
    for asset, group in by_asset.items():
        k = (group[0].asset, group[0].partition)
        cells = " | ".join(f"{duration(sum(e.costs[(s.asset, s.partition)].seconds for s in group)):>12}"
                           for e in ests)
        lines.append(f"  {asset:<26} {len(group):>5}  {ests[0].costs[k].units:<40} {cells}")
    for e in ests:
        m = e.machine
        lanes_txt = f"{e.jobs} CPU steps" + (f" + {e.gpu_slots} GPU steps" if e.gpu_slots else "") + " at a time"
        where = "this machine" if e is ests[0] else "a GPU machine"
        lines.append(f"estimate on {where} ({m.name}, {m.cores} cores; {lanes_txt}): {duration(e.seconds)}")
        path = " -> ".join(f"{a}{' ' + p if p else ''} ({duration(t)})" for (a, p), t in e.critical_path)
        lines.append(f"  critical path ({duration(sum(t for _, t in e.critical_path))}): {path}")
    lines.append("  unit costs: " + "; ".join(f"{e.machine.name} from {e.machine.source}" for e in ests[:2]))
    assumed = {k: v for e in ests for k, v in e.machine.assumed.items()}
    lines.append("  not measured, assumed: " + "; ".join(f"{k}: {v}" for k, v in assumed.items()))
    return lines
