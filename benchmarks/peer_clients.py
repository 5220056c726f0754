"""Do the project's outputs read on the libraries people will load them with, at those libraries' defaults?

Builds one virtual environment per client under ``--work`` (reused while it exists), installs the pinned client
there (robomimic 0.3.0; lerobot 0.4.4), and reads the project's demos with it:

- robomimic: ``TrainUtils.load_data_for_training`` on robomimic's default BC config (only the observation
  keys and the data path set to the file's), then item 0 of the ``SequenceDataset`` it returns: every
  ``obs`` and ``next_obs`` key and the actions, with the shapes the file has.
- lerobot: ``LeRobotDataset`` on the ``mobipi demos export-lerobot`` folder, item 0: its ``task`` equals the
  demo's language string, ``meta.get_task_index`` finds it, and ``meta.stats`` has every feature.

    .venv/bin/python benchmarks/peer_clients.py [--clients robomimic lerobot] [--demos FILE.hdf5] [--work DIR]

Without ``--demos`` it generates two close_door demos of train-0 at 64 px with the project's own command. Each
client's verdict (pass / fail and why) prints as one line, and ``--work``/results.json keeps them. Installing
lerobot 0.4.4 takes its dependencies from PyPI except torch, torchvision and torchcodec: its pins (torch < 2.11)
name builds this machine does not hold, so both environments get torch 2.14.1 and torchvision 0.29.1 from its
disk (their CUDA libraries from PyPI, ~3 GB once) and lerobot without those pins; the dataset code path reads
images from parquet and needs no video decoder.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ROBOMIMIC = "robomimic==0.3.0"
LEROBOT = "lerobot==0.4.4"
# torch and the torchvision built for it, both on this machine's disk (torch's CUDA libraries come from PyPI,
# ~3 GB, once into pip's cache). The CPU build of torch 2.13 has no torchvision that loads with it here.
TORCH = ["torch==2.14.1", "torchvision==0.29.1"]

ROBOMIMIC_CHECK = r"""
import json, sys
import h5py
import robomimic.utils.obs_utils as ObsUtils
import robomimic.utils.train_utils as TrainUtils
from robomimic.config import config_factory

path = sys.argv[1]
with h5py.File(path, "r") as f:
    obs = f["data/demo_0/obs"]
    rgb = sorted(k for k in obs if obs[k].ndim == 4)
    low = sorted(k for k in obs if obs[k].ndim == 2)
    shapes = {k: obs[k].shape[1:] for k in obs}
    act = f["data/demo_0/actions"].shape[1:]
config = config_factory("bc")  # robomimic's defaults, but for the keys and the file
with config.unlocked():
    config.train.data = path
    config.observation.modalities.obs.low_dim = low
    config.observation.modalities.obs.rgb = rgb
ObsUtils.initialize_obs_utils_with_config(config)
train, _ = TrainUtils.load_data_for_training(config, obs_keys=low + rgb)
from robomimic.utils.dataset import SequenceDataset

# and the dataset class on its own defaults (load_next_obs=True: the next_obs group is read)
direct = SequenceDataset(hdf5_path=path, obs_keys=low + rgb, dataset_keys=("actions", "rewards", "dones"))
problems = []
for name, item in (("load_data_for_training", train[0]), ("SequenceDataset", direct[0])):
  for group in ("obs", "next_obs"):
    if group == "next_obs" and name == "load_data_for_training" and not config.train.hdf5_load_next_obs:
        continue
    for k in low + rgb:
        if k not in item.get(group, {}):
            problems.append(f"{name} item 0 has no {group}/{k}")
            continue
        got = tuple(item[group][k].shape[1:])
        want = tuple(shapes[k])  # as stored: robomimic moves images to CHW when it processes a batch
        if got != want:
            problems.append(f"{name} {group}/{k} shape {got}, expected {want}")
  if tuple(item["actions"].shape[1:]) != tuple(act):
    problems.append(f"{name} actions shape {item['actions'].shape}")
print(json.dumps({"client": "robomimic 0.3.0", "items": len(train), "keys": low + rgb,
                  "seq_length": int(config.train.seq_length),
                  "next_obs_loaded": sorted(direct[0].get("next_obs", {})), "problems": problems}))
"""

LEROBOT_CHECK = r"""
import json, sys
from lerobot.datasets.lerobot_dataset import LeRobotDataset

root, demos, language = sys.argv[1], sys.argv[2], sys.argv[3]
ds = LeRobotDataset(repo_id="mobipi/local", root=root)
item = ds[0]
problems = []
if item["task"] != language:
    problems.append(f"item 0's task is {item['task']!r}, expected {language!r}")
if ds.meta.get_task_index(language) is None:
    problems.append(f"meta.get_task_index({language!r}) is None")
missing = [k for k in ds.meta.features if k not in (ds.meta.stats or {})]
if missing:
    problems.append(f"meta.stats lacks {missing}")
for k in ds.meta.camera_keys:
    if tuple(item[k].shape)[0] != 3:
        problems.append(f"{k} has shape {tuple(item[k].shape)}")
print(json.dumps({"client": "lerobot 0.4.4", "frames": len(ds), "episodes": ds.num_episodes,
                  "camera_keys": list(ds.meta.camera_keys), "problems": problems}))
"""


def venv(work: Path, name: str, installs: list[list[str]], log) -> Path:
    """``work/venv-<name>`` with the pip installs done (once: a marker file records them)."""
    env_dir = work / f"venv-{name}"
    marker = env_dir / "mobipi-installed.json"
    if marker.is_file() and json.loads(marker.read_text()) == installs:
        return env_dir / "bin" / "python"
    subprocess.run([sys.executable, "-m", "venv", "--clear", str(env_dir)], check=True)
    py = env_dir / "bin" / "python"
    for args in installs:
        t = time.perf_counter()
        log(f"{name}: pip install {' '.join(args)}")
        subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-compile", *args], check=True)
        log(f"{name}: done in {time.perf_counter() - t:.0f} s")
    marker.write_text(json.dumps(installs))
    return py


def lerobot_requirements(py: Path) -> list[str]:
    """lerobot's own requirements less torch, torchvision and torchcodec (the machine's torch build serves)."""
    out = subprocess.run([str(py), "-c", "import importlib.metadata as m; print('\\n'.join(m.requires('lerobot')))"],
                         capture_output=True, text=True, check=True).stdout
    reqs = []
    for line in out.splitlines():
        if "extra ==" in line or not line.strip():
            continue
        name = line.split(";")[0].strip()
        if name.split("<")[0].split(">")[0].split("=")[0].split("[")[0].strip() in ("torch", "torchvision",
                                                                                    "torchcodec"):
            continue
        reqs.append(name)
    return reqs


def check(py: Path, code: str, args: list[str]) -> dict:
    proc = subprocess.run([str(py), "-c", code, *args], capture_output=True, text=True, cwd="/")
    if proc.returncode != 0:
        tail = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
        return {"problems": [f"exit {proc.returncode}: {tail}"], "stderr_tail": proc.stderr[-3000:]}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", nargs="+", default=["robomimic", "lerobot"], choices=["robomimic", "lerobot"])
    ap.add_argument("--demos", type=Path, default=None, help="a demo file (default: two generated close_door demos)")
    ap.add_argument("--work", type=Path, default=ROOT / "data_lake" / "peer_clients")
    a = ap.parse_args(argv)
    if a.demos is not None and not a.demos.is_file():
        print(f"--demos {str(a.demos)!r}: no such file", file=sys.stderr)
        return 2
    a.work = a.work.resolve()
    a.work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    def log(msg):
        print(f"[{time.perf_counter() - t0:6.0f} s] {msg}", flush=True)

    mobipi = str(Path(sys.executable).with_name("mobipi"))
    demos = a.demos
    if demos is None:
        demos = a.work / "close_door_train-0.hdf5"
        if not demos.is_file():
            log("generating 2 close_door demos of train-0")
            subprocess.run([mobipi, "demos", "generate", "--task", "close_door", "--scene", "train-0", "--num", "2",
                            "--out", str(demos)], check=True)
    results = {}
    if "robomimic" in a.clients:
        # robomimic 0.3.0 imports six without requiring it
        py = venv(a.work, "robomimic", [TORCH, [ROBOMIMIC, "six", *TORCH]], log)
        results["robomimic"] = check(py, ROBOMIMIC_CHECK, [str(demos.resolve())])
    if "lerobot" in a.clients:
        export = a.work / "lerobot_export"
        subprocess.run([mobipi, "demos", "export-lerobot", str(demos), str(export)], check=True,
                       stdout=subprocess.DEVNULL)
        from mobipi_pipeline.demos.dataset import DemoDataset
        from mobipi_pipeline.sim.tasks import task_language

        with DemoDataset(demos) as ds:
            language = task_language(ds.task, ds.demo(ds.demo_names[0]).episode_info.get("knob"))
        py = venv(a.work, "lerobot", [TORCH, ["--no-deps", LEROBOT]], log)
        marker = a.work / "venv-lerobot" / "mobipi-deps.json"
        if not marker.is_file():
            reqs = lerobot_requirements(py)
            log(f"lerobot: pip install its {len(reqs)} requirements but torch")
            subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-compile", *reqs, *TORCH], check=True)
            marker.write_text(json.dumps(reqs))
        env_home = a.work / "hf_home"
        os.environ.setdefault("HF_HOME", str(env_home))  # no network: a local dataset, a local cache
        os.environ.setdefault("HF_HUB_OFFLINE", "1")
        results["lerobot"] = check(py, LEROBOT_CHECK, [str(export.resolve()), str(demos.resolve()), language])
    ok = True
    for name, r in results.items():
        verdict = "pass" if not r.get("problems") else "FAIL: " + "; ".join(r["problems"])
        ok &= not r.get("problems")
        print(f"{name}: {verdict}  {json.dumps({k: v for k, v in r.items() if k not in ('problems', 'stderr_tail')})}")
    (a.work / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    log("done")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
