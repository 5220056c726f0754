"""The Dagster and MLflow UIs as a user sees them: headless Debian chromium, driven by Playwright, against
`dagster dev` and `mlflow ui` started here on loopback over a small lake whose benchmark report was materialised
by `mobipi materialize` (a real Dagster run writing a real MLflow store). The evaluation records under the report
are made here (16 episodes per method, two scenes), and so is close_door's feature bank (from renders at the
training pose: no demos); test-0's kitchen, scan, splat and searches are materialised for real. The Dagster home the
UI serves is a copy of the one the report was made in (a moved home), and the kitchen was built in the copy.

Set ``MOBIPI_SCREENSHOTS=<folder>`` to keep the pages' screenshots (the README's come from here)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
# what a closed network needs: no background connections, no first-run or sync traffic
CHROMIUM_ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
METHODS = {"mobipi": 0.6, "policy_default": 0.8, "nav_to_object": 0.3, "random_valid": 0.1}

pytestmark = pytest.mark.slow  # no skip without chromium: scripts/setup.sh installs it, and CI must run these


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_http(url: str, proc: subprocess.Popen, log: Path, timeout: float = 180.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if proc.poll() is not None:
            raise RuntimeError(f"{url}: server exited with {proc.returncode}:\n{log.read_text()[-2000:]}")
        try:
            with urllib.request.urlopen(url, timeout=5) as r:
                if r.status == 200:
                    return
        except OSError:
            pass
        time.sleep(1.0)
    raise RuntimeError(f"{url}: no answer in {timeout:.0f} s:\n{log.read_text()[-2000:]}")


def _stop(proc: subprocess.Popen) -> None:
    """The server and every process it started (its own session): SIGTERM, then SIGKILL after 2 s (`dagster
    dev` takes ~30 s to end its web server after its daemon has stopped; nothing of it is checked here)."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(2)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
    try:  # children that outlived the leader
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def _make_lake(root: Path) -> None:
    """close_door's evaluation records in test-0 and test-1 (smoke's benchmark), their occupancy grids."""
    from mobipi_pipeline.io.data_lake import DataLake
    from mobipi_pipeline.scans.occupancy import OccupancyGrid

    lake = DataLake(root / "smoke")
    rng = np.random.default_rng(0)
    for scene in ("test-0", "test-1"):
        rows = [{"task": "close_door", "scene": scene, "method": m, "eval_seed": s, "eval_episode": e,
                 "success": bool(rng.random() < p), "base_x": 1.0 + 0.1 * e, "base_y": 1.0 + 0.2 * s,
                 "base_yaw": 0.3, "start_x": 3.0, "start_y": 2.5, "start_yaw": 0.0}
                for m, p in METHODS.items() for s in (1, 2) for e in range(4)]
        with lake.writing("evaluation_runs", f"{scene}|close_door") as tmp:
            pd.DataFrame(rows).to_parquet(tmp / "records.parquet")
            (tmp / "summary.json").write_text(json.dumps({"visual_feasibility": 0.1}))
        grid = np.zeros((80, 100), bool)
        grid[:, :8] = True  # a wall, so the map shows something
        occ = OccupancyGrid(grid, np.zeros(2), 0.05, np.array([0, 0, 5.0, 4.0]), grid.copy())
        with lake.writing("occupancy_maps", scene) as tmp:
            occ.to_npz(tmp / "occupancy.npz")


def _make_bank(root: Path) -> None:
    """close_door's feature bank as its demos' first frames would give it: the base cameras at the training pose
    of train-0 and train-1 (real renders, real DINO at smoke's 112 px), with the door's pixel coverage."""
    from mobipi_pipeline.features.bank import build_bank
    from mobipi_pipeline.features.cameras import CAMERA_KEYS
    from mobipi_pipeline.features.dense import DenseDino
    from mobipi_pipeline.features.dino_weights import load_dinov2
    from mobipi_pipeline.features.target_masks import PLACEMENT_GRID, coverage_grid
    from mobipi_pipeline.io.data_lake import DataLake
    from mobipi_pipeline.scene_registry import load_scene
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
    from mobipi_pipeline.sim.tasks import get_task, training_base_pose

    task, cams = "close_door", [k.removesuffix("_image") for k in CAMERA_KEYS]
    frames, masks = {k: [] for k in CAMERA_KEYS}, []
    for scene in ("train-0", "train-1"):
        spec = load_scene(scene)
        env = KitchenTaskEnv(spec, task, camera_names=[])
        env.reset_episode(0)
        env.set_base_pose(training_base_pose(spec, task))
        views = env.render_views(cams, 128, depth=False, segmentation=True)
        for k, c in zip(CAMERA_KEYS, cams):
            frames[k].append(views[c].rgb)
        masks.append(np.stack([views[c].labels == env.target_label() for c in cams]))
        env.close()
    bank = build_bank({k: np.stack(v) for k, v in frames.items()}, DenseDino(load_dinov2(), input_size=112), task,
                      get_task(task).object_phrase, dim=128, demo_names=["demo_0", "demo_1"],
                      target_masks=coverage_grid(np.stack(masks), PLACEMENT_GRID))
    with DataLake(root / "smoke").writing("dino_feature_banks", task) as tmp:
        bank.save(tmp / "bank.pt")


def _materialize(env: dict, assets: list[str], partition: str | None = None) -> str:
    cmd = [str(BIN / "mobipi"), "materialize", *assets] + (["--partition", partition] if partition else [])
    out = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
    return out.stdout


@pytest.fixture(scope="module")
def ui(tmp_path_factory):
    """Servers on loopback over a lake with a materialised benchmark report; yields their addresses."""
    base = tmp_path_factory.mktemp("ui")
    lake, first_home, home = base / "lake", base / "first_home", base / "dagster_home"
    first_home.mkdir()
    _make_lake(lake)
    d_port, m_port = _free_port(), _free_port()
    mlflow_ui = f"http://127.0.0.1:{m_port}"
    # the report is made as a user's first run makes it, with no MLflow address set (its links then name
    # MLflow's default port); the UI below is started with the address MLflow really listens on
    env = {**{k: v for k, v in os.environ.items() if k != "MOBIPI_MLFLOW_UI"}, "MOBIPI_DATA_LAKE": str(lake),
           "DAGSTER_HOME": str(first_home), "MOBIPI_PROFILE": "smoke",
           "MOBIPI_DAGSTER_UI": f"http://127.0.0.1:{d_port}", "PYTHONWARNINGS": "ignore", "MUJOCO_GL": "egl"}
    out = subprocess.run([str(BIN / "mobipi"), "materialize", "benchmark_report", "--profile", "smoke"], env=env,
                         cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
    # the home moved (copied, then the first one left alone): what follows writes into the copy only
    shutil.copytree(first_home, home)
    first_runs = (first_home / "history" / "runs.db").read_bytes()
    env["DAGSTER_HOME"] = str(home)
    # test-0's kitchen, scan, occupancy grid and splat, then close_door's searches there (smoke's four, on a bank
    # made here): the pose search's page as a user's run leaves it
    made = _materialize(env, ["kitchen_scenes", "scene_scans", "occupancy_maps", "scene_splats"], "test-0")
    assert [ln.split(":")[0] for ln in made.splitlines() if ": materialised (run " in ln] == [
        "kitchen_scenes test-0", "scene_scans test-0", "occupancy_maps test-0", "scene_splats test-0"], made
    _make_bank(lake)
    _materialize(env, ["pose_optimisation_runs"], "test-0|close_door")
    env["MOBIPI_MLFLOW_UI"] = mlflow_ui  # `dagster dev` started with it: the stored links follow (ui_links.py)
    # MLflow's job runner (its GenAI jobs' Huey consumers) off, as `mobipi stack up` starts its server: the pages
    # checked here do not use it, and it is several processes of CPU beside the other test files
    env["MLFLOW_SERVER_ENABLE_JOB_EXECUTION"] = "false"
    procs, logs = [], {}
    try:
        for name, cmd in (("dagster", [str(BIN / "dagster"), "dev", "-h", "127.0.0.1", "-p", str(d_port)]),
                          ("mlflow", [str(BIN / "mlflow"), "ui", "--backend-store-uri",
                                      f"sqlite:///{lake / 'mlflow' / 'mlflow.db'}", "-h", "127.0.0.1",
                                      "-p", str(m_port)])):
            logs[name] = base / f"{name}.log"
            procs.append(subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=logs[name].open("w"),
                                          stderr=subprocess.STDOUT, start_new_session=True))
        _wait_http(f"http://127.0.0.1:{d_port}/server_info", procs[0], logs["dagster"])
        _wait_http(mlflow_ui, procs[1], logs["mlflow"])
        yield {"dagster": f"http://127.0.0.1:{d_port}", "mlflow": mlflow_ui, "lake": lake, "env": env,
               "materialize_output": out.stdout, "first_home": first_home, "first_runs": first_runs}
    finally:
        for p in procs:
            _stop(p)


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture
def page(browser):
    """A fresh browser profile per test (nothing remembered from another page)."""
    ctx = browser.new_context(viewport={"width": 1400, "height": 1000})
    pg = ctx.new_page()
    pg.set_default_timeout(60_000)
    # Dagster's first-visit dialog opens on a profile's first Dagster page, at a time of its own (its backdrop then
    # takes the next click): dismissed before any action whenever it is up. A wait for it on every page was 5 s a
    # page where it never came
    skip = pg.get_by_role("button", name="Skip")
    pg.add_locator_handler(skip, lambda: skip.click())
    yield pg
    ctx.close()


def _shot(page, name: str) -> None:
    folder = os.environ.get("MOBIPI_SCREENSHOTS")
    if folder:
        skip = page.get_by_role("button", name="Skip")  # Dagster's first-visit dialog, where it is up
        if skip.is_visible():
            from playwright.sync_api import TimeoutError as PlaywrightTimeout

            try:  # (the page's handler runs before this click and may take the dialog itself: no button then)
                skip.click(timeout=5_000)
            except PlaywrightTimeout:
                pass
        Path(folder).mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(Path(folder) / f"{name}.png"))


def test_the_lineage_lists_every_asset(ui, page):
    from mobipi_pipeline.definitions import defs

    groups: dict[str, set[str]] = {}
    for a in defs.resolve_asset_graph().asset_nodes:
        groups.setdefault(a.group_name, set()).add(a.key.to_user_string())
    assert len(groups) >= 5 and sum(len(v) for v in groups.values()) >= 12
    shown: set[str] = set()
    for group, names in sorted(groups.items()):
        page.goto(f"{ui['dagster']}/locations/mobipi_pipeline/asset-groups/{group}", wait_until="load")
        page.get_by_text(sorted(names)[0], exact=True).first.wait_for()
        text = page.inner_text("body")
        shown |= {n for n in names if n in text}
        if group == "benchmark":
            _shot(page, "dagster_lineage_benchmark")
    assert shown == set().union(*groups.values())


def test_the_report_plot_renders_as_an_image_and_links_its_mlflow_run(ui, page):
    page.goto(f"{ui['dagster']}/assets/benchmark_report", wait_until="load")
    # written for MLflow's default port, the link opens the MLflow that `dagster dev` was told of
    assert not ui["mlflow"].endswith(":5000")
    link = page.locator(f"a[href^='{ui['mlflow']}/#/experiments/']").first
    link.wait_for()
    href = link.get_attribute("href")
    # the bar chart's markdown opens in a dialog: the asset's last metadata entry (the report's own text, longer
    # than the UI shows inline, has a "[Show Markdown]" of its own before it)
    page.get_by_text("[Show Markdown]").last.click()
    img = page.locator("img[src^='data:image/png;base64,']").first
    img.wait_for()
    page.wait_for_function("img => img.complete && img.naturalWidth > 0", arg=img.element_handle())
    assert img.evaluate("i => i.naturalWidth") > 300
    _shot(page, "dagster_benchmark_report_plot")
    # the link opens that run's page in the MLflow UI: its name and id
    run_id = href.split("/runs/")[1].split("?")[0]
    page.goto(href, wait_until="load")
    page.get_by_text("benchmark smoke").first.wait_for()
    page.get_by_text(run_id).first.wait_for()
    _shot(page, "mlflow_benchmark_run")


def test_the_benchmark_experiment_lists_its_runs_on_first_open(ui, page):
    from mobipi_pipeline.resources import MlflowTracking

    # the address `mobipi run` prints for the benchmark experiment, in a browser that has never seen MLflow
    url = MlflowTracking(data_lake_root=str(ui["lake"]), ui_url=ui["mlflow"]).experiment_url("benchmark-smoke")
    page.goto(url, wait_until="load")
    page.get_by_text("benchmark smoke", exact=True).first.wait_for()  # the parent run; its children fold under it
    page.get_by_text("4 matching runs").first.wait_for()
    assert page.get_by_text("Send your first trace").count() == 0
    _shot(page, "mlflow_benchmark_runs")


def test_the_report_page_opens_without_either_ui(ui, page):
    path = ui["lake"] / "smoke" / "benchmark_report" / "report.html"
    page.goto(path.as_uri(), wait_until="load")
    page.get_by_text("Mobi-pi benchmark report (smoke profile)").wait_for()
    widths = page.eval_on_selector_all("img", "els => els.map(e => e.naturalWidth)")
    assert len(widths) == 3 and min(widths) > 300  # the bar chart and one map per scene
    cells = page.locator("td").all_inner_texts()
    assert any(c.startswith(tuple(f"{k}/16 = " for k in range(17))) for c in cells)
    _shot(page, "report_html")


def test_benchmark_runs_share_metric_param_and_artifact_names(ui):
    """What MLflow's compare view lines up: every per-task and per-scene run has ``success/<method>`` with its
    interval and episode count, the same params, and its map under one artifact name."""
    import mlflow

    client = mlflow.MlflowClient(f"sqlite:///{ui['lake'] / 'mlflow' / 'mlflow.db'}")
    exp = client.get_experiment_by_name("mobipi/benchmark-smoke")
    assert exp.tags.get("mlflow.experimentKind") == "custom_model_development"
    runs = {r.info.run_name: r for r in client.search_runs([exp.experiment_id])}
    assert set(runs) == {"benchmark smoke", "close_door", "close_door test-0", "close_door test-1"}
    for name in ("close_door", "close_door test-0", "close_door test-1"):
        m, p = runs[name].data.metrics, runs[name].data.params
        for method in METHODS:
            assert m[f"success_ci_low/{method}"] <= m[f"success/{method}"] <= m[f"success_ci_high/{method}"]
        assert m["episodes/mobipi"] == (16 if name == "close_door" else 8)
        assert p["profile"] == "smoke" and p["task"] == "close_door" and "search_budget" in p
    for scene in ("test-0", "test-1"):
        r = runs[f"close_door {scene}"]
        assert r.data.tags["mlflow.parentRunId"] == runs["close_door"].info.run_id
        assert [a.path for a in client.list_artifacts(r.info.run_id)] == ["reached_poses.png"]
    assert runs["close_door"].data.tags["mlflow.parentRunId"] == runs["benchmark smoke"].info.run_id
    top = {a.path for a in client.list_artifacts(runs["benchmark smoke"].info.run_id)}
    assert {"report.md", "report.html", "bar_chart.png", "success_table.csv"} <= top


def test_a_moved_home_serves_its_runs_and_leaves_the_original_alone(ui, page):
    page.goto(f"{ui['dagster']}/runs", wait_until="load")
    page.get_by_text("materialize_kitchen_scenes").first.wait_for()
    page.get_by_text("materialize_benchmark_report").first.wait_for()
    assert (ui["first_home"] / "history" / "runs.db").read_bytes() == ui["first_runs"]
    assert str(ui["first_home"]) not in (Path(ui["env"]["DAGSTER_HOME"]) / "dagster.yaml").read_text()


def test_the_kitchen_page_shows_its_floor_plan_with_fixtures(ui, page):
    """The simulator's top-down render showed an empty floor; the plan draws every fixture (labelled by kind),
    the targets and the training poses."""
    page.goto(f"{ui['dagster']}/assets/kitchen_scenes?partition=test-0", wait_until="load")
    page.get_by_text("[Show Markdown]").first.click()
    page.get_by_text("floor plan (fixtures, targets, training poses)").first.wait_for()
    imgs = page.locator("img[src^='data:image/png;base64,']")
    imgs.first.wait_for()
    page.wait_for_function("img => img.complete && img.naturalWidth > 0", arg=imgs.first.element_handle())
    assert imgs.first.evaluate("i => i.naturalWidth") >= 300
    _shot(page, "dagster_kitchen_plan")
    from mobipi_pipeline.scene_registry import load_scene
    from mobipi_pipeline.sim.scene_plan import footprint

    spec = load_scene("test-0")  # every fixture inside the room, those on the floor against a wall, as drawn
    for f in spec.fixtures:
        c = footprint(f)
        assert c[:, 0].min() > -1e-6 and c[:, 0].max() < spec.width + 1e-6, f
        assert c[:, 1].min() > -1e-6 and c[:, 1].max() < spec.depth + 1e-6, f
        if f.z < 0.5:
            gap = min(c[:, 0].min(), c[:, 1].min(), spec.width - c[:, 0].max(), spec.depth - c[:, 1].max())
            assert gap < 1e-3, (f.name, gap)


def test_the_pose_search_page_shows_its_summary_and_plots(ui, page):
    """Mobi-pi's searches' summary (distance to the training-relative pose, best K, training K reached) and their
    three plots on the asset's page (the summary's own "method" key once hid them all)."""
    searches = json.loads((ui["lake"] / "smoke" / "pose_optimisation_runs" / "test-0" / "close_door"
                           / "searches.json").read_text())
    ours = [s for s in searches if s["method"] == "mobipi"]
    assert len(ours) == 4  # smoke: 2 seeds x 2 start poses
    page.goto(f"{ui['dagster']}/assets/pose_optimisation_runs?partition=test-0%7Cclose_door", wait_until="load")
    page.get_by_text("median_distance_cm", exact=True).first.wait_for()
    text = page.inner_text("body")
    for key in ("median_yaw_error_deg", "best_score", "reaches_training_k", "chosen_poses", "plots"):
        assert key in text, key
    reached = [s["reaches_training_k"] for s in ours if s["reaches_training_k"] is not None]
    assert f"{sum(reached)}/{len(reached)}" in text
    shown = text[text.index("median_distance_cm"):].split("\n")
    value = next(float(v) for v in shown[1:] if v.strip().replace(".", "", 1).isdigit())  # (after its date)
    assert value == pytest.approx(np.median([s["distance_cm"] for s in ours]))
    page.get_by_text("[Show Markdown]").last.click()  # the plots: the asset's one markdown entry
    for caption in ("top-down map (first search)", "best so far", "best (top) and worst renders"):
        page.get_by_text(caption).first.wait_for()
    imgs = page.locator("img[src^='data:image/png;base64,']")
    imgs.nth(2).wait_for()
    for i in range(3):
        page.wait_for_function("img => img.complete && img.naturalWidth > 0", arg=imgs.nth(i).element_handle())
    assert min(imgs.nth(i).evaluate("i => i.naturalWidth") for i in range(3)) >= 300
    _shot(page, "dagster_pose_search")


def test_partitions_are_the_profiles_scenes_and_tasks(ui, page):
    """smoke's UI offers smoke's 4 kitchens and its 2 test-scene searches of close_door, not 10 and 25 (most of
    them missing for good in a smoke lake)."""
    for asset, n, shown, absent in (("kitchen_scenes", 4, ("train-0", "train-1", "test-0", "test-1"), ("test-2",)),
                                    ("pose_optimisation_runs", 2, ("test-0", "test-1", "close_door"),
                                     ("test-2", "train-0", "close_drawer", "turn_on_stove"))):
        page.goto(f"{ui['dagster']}/assets/{asset}?view=partitions", wait_until="load")
        page.get_by_text(f"{n} Partitions Selected").first.wait_for()
        text = page.inner_text("body")
        assert all(k in text for k in shown) and not any(k in text for k in absent), (asset, text[:1500])
    page.get_by_text("Materialized (1)").first.wait_for()  # the searches of test-0, made by the fixture
    page.get_by_text("Missing (1)").first.wait_for()
    _shot(page, "dagster_search_partitions")


def test_the_report_asset_shows_owner_kinds_columns_and_opens_the_report_page(ui, page):
    page.goto(f"{ui['dagster']}/assets/benchmark_report", wait_until="load")
    owners = page.get_by_text("Owners", exact=True).first
    owners.wait_for()
    side = page.inner_text("body")
    section = side[side.index("Owners"):side.index("Owners") + 200]
    assert "mobipi" in section and "Kinds" in section, section  # the team's name (the UI drops "team:")
    kinds = section[section.index("Kinds"):]
    for kind in ("mlflow", "matplotlib", "markdown"):
        assert kind in kinds.lower().replace(" ", ""), kinds  # (shown as "ML Flow")
    link = page.locator("a[href*='/artifacts/report.html']").first
    link.wait_for()
    href = link.get_attribute("href")
    assert href.startswith(ui["mlflow"])
    import dagster as dg

    with dg.DagsterInstance.from_config(ui["env"]["DAGSTER_HOME"]) as instance:
        ev = instance.get_latest_materialization_event(dg.AssetKey("benchmark_report"))
    schema = ev.asset_materialization.metadata["dagster/column_schema"].value
    names = {c.name for c in schema.columns}
    assert {"task", "method", "episodes", "successes", "mean", "ci_low", "ci_high"} <= names
    columns = side[side.index("Columns"):side.index("Metadata")]  # the Columns table of the asset's page
    assert all(n in columns for n in ("task", "method", "episodes", "ci_low", "ci_high")), columns
    # the report page opens from that link, in MLflow's artifact view
    page.goto(href, wait_until="load")
    frame = page.frame_locator("iframe").first
    frame.get_by_text("How to read this report").first.wait_for()
    _shot(page, "mlflow_report_page")


def test_the_scheduled_report_shows_its_freshness(ui, page):
    """The smoke report is rerun nightly: its page states the freshness policy and the daemon's verdict."""
    page.goto(f"{ui['dagster']}/assets/benchmark_report", wait_until="load")
    page.get_by_text("Fails if more than 2 days since last materialization").first.wait_for()
    page.get_by_text("Warns if more than 26 hours since last materialization").first.wait_for()
    page.get_by_text("Passing").first.wait_for()  # materialised minutes ago (the freshness daemon's verdict)


def test_the_report_page_names_every_method_metric_and_sample(ui, page):
    from mobipi_pipeline.benchmark.methods import METHOD_DEFINITIONS

    path = ui["lake"] / "smoke" / "benchmark_report" / "report.html"
    page.goto(path.as_uri(), wait_until="load")
    page.get_by_text("How to read this report").wait_for()
    text = page.inner_text("body")
    for m in METHODS:  # every method in the table, defined
        assert f"{m}: {METHOD_DEFINITIONS[m][:30]}" in text, m
    assert "pools 16 episodes" in text and "smoke-sized sample" in text
    assert "φ (spatial feasibility" in text and "S_v (visual feasibility)" in text
    assert "the star the task's target, the ring the policy's training pose" in text


def test_mlflow_parent_run_has_pooled_metrics_a_description_and_a_link_back(ui, page):
    import mlflow

    client = mlflow.MlflowClient(f"sqlite:///{ui['lake'] / 'mlflow' / 'mlflow.db'}")
    exp = client.get_experiment_by_name("mobipi/benchmark-smoke")
    runs = {r.info.run_name: r for r in client.search_runs([exp.experiment_id])}
    parent = runs["benchmark smoke"]
    m = parent.data.metrics
    for method in METHODS:
        assert m[f"success_ci_low/{method}"] <= m[f"success/{method}"] <= m[f"success_ci_high/{method}"]
        assert m[f"episodes/{method}"] == 16
    note = parent.data.tags["mlflow.note.content"]
    dagster_run = parent.data.tags["dagster.run_id"]
    assert f"{ui['dagster']}/runs/{dagster_run}" in note and "benchmark report" in note.lower()
    page.goto(f"{ui['mlflow']}/#/experiments/{exp.experiment_id}/runs/{parent.info.run_id}", wait_until="load")
    link = page.locator(f"a[href='{ui['dagster']}/runs/{dagster_run}']").first
    link.wait_for()
    page.goto(link.get_attribute("href"), wait_until="load")
    page.get_by_text("materialize_benchmark_report").first.wait_for()


def test_mobipi_runs_are_listed_under_their_jobs_and_on_the_timeline(ui, page):
    import dagster as dg
    from dagster._core.storage.tags import REPOSITORY_LABEL_TAG

    from mobipi_pipeline.main_job import CODE_LOCATION, REPOSITORY_LABEL

    assert REPOSITORY_LABEL == REPOSITORY_LABEL_TAG
    assert f"location_name: {CODE_LOCATION}" in (ROOT / "workspace.yaml").read_text()
    with dg.DagsterInstance.from_config(ui["env"]["DAGSTER_HOME"]) as instance:
        (run,) = instance.get_runs(dg.RunsFilter(job_name="materialize_benchmark_report"))
    assert run.remote_job_origin is not None and run.remote_job_origin.location_name == CODE_LOCATION
    page.goto(f"{ui['dagster']}/locations/{CODE_LOCATION}/jobs/materialize_benchmark_report/runs", wait_until="load")
    page.get_by_text(run.run_id[:8]).first.wait_for()  # the run, under its job
    _shot(page, "dagster_job_runs")
    # the Overview timeline draws a row per job with runs in its window: both of this home's jobs
    page.goto(f"{ui['dagster']}/overview/activity/timeline", wait_until="load")
    for job in ("materialize_benchmark_report", "materialize_kitchen_scenes"):
        page.get_by_text(job, exact=True).first.wait_for()
    _shot(page, "dagster_timeline")
