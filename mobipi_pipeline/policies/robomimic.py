"""robomimic 0.3.0 policies (a ``.pth`` from robomimic's train script: BC, BC-RNN, BC-Transformer, with or without
GMM heads) behind the project's policy interface, so rollouts, the feasibility sweep, the policy-encoder ablation
and the benchmark run them as they run the project's own.

What the policy reads is read from its checkpoint, not re-declared: its observation keys and image size
(``shape_metadata``), its frame stack (``config.train.frame_stack``), its action size, the task (the demos' env
metadata, ``env_kwargs.task``). The policy itself runs in robomimic's own environment
(``peers/robomimic_policy_server.py``, one server process per policy and process, started at the first request):
the interpreter is ``$MOBIPI_ROBOMIMIC_PYTHON``, else ``.peers/robomimic/bin/python`` (``./scripts/setup.sh
--peers``), else this interpreter where robomimic imports here (``pip install -e ".[robomimic]"``).
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from mobipi_pipeline.errors import CheckpointError
from mobipi_pipeline.sim.cameras import BASE_CAMERA_NAMES, EYE_IN_HAND

PROPRIO_KEYS = ("robot0_eef_pos_base", "robot0_eef_quat_base", "robot0_gripper_qpos")
OBJECT_STATE = "object-state"
# what the kitchens hand a policy (``sim/observations.py``)
ENV_KEYS = (*(f"{c}_image" for c in (*BASE_CAMERA_NAMES, EYE_IN_HAND)), *PROPRIO_KEYS, OBJECT_STATE)
ROOT = Path(__file__).resolve().parents[2]


def describe_algo(algo_name: str, cfg: dict) -> str:
    """robomimic's algorithm as its papers name it: BC, BC-RNN, BC-Transformer, each with -GMM where it has one."""
    algo = cfg.get("algo", {})
    name = algo_name.upper()
    if algo_name == "bc":
        if algo.get("rnn", {}).get("enabled"):
            name = "BC-RNN"
        elif algo.get("transformer", {}).get("enabled"):
            name = "BC-Transformer"
        if algo.get("gmm", {}).get("enabled"):
            name += "-GMM"
    return name


def read_robomimic_meta(path: str | Path) -> dict:
    """The checkpoint's description, checked against what the kitchens provide (torch.load, weights only)."""
    import torch

    path = Path(path)
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:
        why = (str(e).strip().splitlines() or [type(e).__name__])[0]
        raise CheckpointError(f"checkpoint {path} is not a readable torch file: {why}") from None
    if not isinstance(ckpt, dict) or not {"model", "config", "algo_name", "shape_metadata"} <= set(ckpt):
        raise CheckpointError(f"checkpoint {path} is not a robomimic checkpoint (it lacks model, config, algo_name "
                              f"or shape_metadata)")
    env = ckpt.get("env_metadata") or {}
    kwargs = env.get("env_kwargs") or {}
    if env.get("env_name") != "MobipiKitchen" or "task" not in kwargs:
        raise CheckpointError(f"checkpoint {path} was trained on env {env.get('env_name')!r}, not on the kitchens' "
                              f"demos (env MobipiKitchen)")
    shape = ckpt["shape_metadata"]
    keys = list(shape["all_obs_keys"])
    missing = [k for k in keys if k not in ENV_KEYS]
    if missing:
        raise CheckpointError(f"checkpoint {path} reads observation {', '.join(map(repr, missing))}, which the "
                              f"kitchens do not provide (they provide {', '.join(ENV_KEYS)})")
    cameras = [k[: -len("_image")] for k in keys if k.endswith("_image")]
    sizes = {tuple(shape["all_shapes"][f"{c}_image"]) for c in cameras}
    if len(sizes) > 1 or any(s[0] != 3 or s[1] != s[2] for s in sizes):
        raise CheckpointError(f"checkpoint {path} reads images of shapes {sorted(sizes)}: the kitchens render "
                              "square RGB images, one size for all cameras")
    if int(shape["ac_dim"]) not in (7, 10):
        raise CheckpointError(f"checkpoint {path} acts with {shape['ac_dim']}-D actions, expected 7 (arm) or 10 "
                              "(arm + base)")
    try:
        cfg = json.loads(ckpt["config"])
    except (TypeError, json.JSONDecodeError) as e:
        raise CheckpointError(f"checkpoint {path}: its config is not JSON ({e})") from None
    return {"format": "robomimic", "peer": "robomimic", "file": str(path.resolve()), "task": kwargs["task"],
            "algo": f"robomimic {describe_algo(ckpt['algo_name'], cfg)}", "algo_name": ckpt["algo_name"],
            "obs_keys": keys, "cameras": cameras, "camera_size": int(next(iter(sizes))[1]) if sizes else 0,
            "frame_stack": int(cfg.get("train", {}).get("frame_stack", 1)), "action_dim": int(shape["ac_dim"]),
            "trained_on": cfg.get("train", {}).get("data"), "epoch": ckpt.get("epoch")}


def robomimic_python() -> str:
    """The interpreter of an environment robomimic imports in."""
    given = os.environ.get("MOBIPI_ROBOMIMIC_PYTHON")
    if given:
        if not os.access(given, os.X_OK):
            raise CheckpointError(f"MOBIPI_ROBOMIMIC_PYTHON={given}: not an executable")
        return given
    peer = ROOT / ".peers" / "robomimic" / "bin" / "python"
    if peer.exists():
        return str(peer)
    if importlib.util.find_spec("robomimic") is not None:
        return sys.executable
    raise CheckpointError("a robomimic policy needs robomimic 0.3.0: ./scripts/setup.sh --peers builds its "
                          "environment (.peers/robomimic), or set MOBIPI_ROBOMIMIC_PYTHON to one")


class RobomimicPolicy:
    """A robomimic checkpoint: what rollouts and the encoder ablation ask of a policy (``meta``, ``task``,
    ``cameras``, ``obs_horizon``, a runner, image tokens), answered by its server process."""

    peer = "robomimic"

    def __init__(self, path: str | Path, meta: dict | None = None, device: str = "cpu"):
        self.path = Path(path)
        self.meta = meta or read_robomimic_meta(self.path)
        self.task = self.meta["task"]
        self.algo = self.meta["algo"]
        self.device = str(device)
        self._proc = None
        self._log = None
        self.info: dict | None = None

    @property
    def cameras(self) -> tuple[str, ...]:
        return tuple(self.meta["cameras"])

    @property
    def obs_horizon(self) -> int:
        return int(self.meta["frame_stack"])

    @property
    def needs_object_state(self) -> bool:
        return OBJECT_STATE in self.meta["obs_keys"]

    def eval(self):
        return self

    def _start(self) -> None:
        import torch

        from mobipi_pipeline.peers.wire import recv

        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
        env["PYTHONPATH"] = str(ROOT)  # this checkout's code on both sides of the pipe
        self._log = tempfile.TemporaryFile()  # robomimic's printing; its tail explains a failure
        self._proc = subprocess.Popen(
            [robomimic_python(), "-m", "mobipi_pipeline.peers.robomimic_policy_server", str(self.path),
             "--device", self.device, "--threads", str(torch.get_num_threads())],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log, env=env, cwd=str(ROOT))
        try:
            first = recv(self._proc.stdout)
        except EOFError:
            raise CheckpointError(f"checkpoint {self.path}: robomimic's policy server ended before it loaded the "
                                  f"policy: {self._stderr_tail()}") from None
        if "error" in first:
            self.close()
            raise CheckpointError(f"checkpoint {self.path} cannot be loaded by robomimic: {first['error']}")
        self.info = first["info"]

    def _stderr_tail(self) -> str:
        if self._log is None:
            return "(no output)"
        self._log.seek(0)
        lines = [ln for ln in self._log.read().decode(errors="replace").splitlines() if ln.strip()]
        return lines[-1].strip() if lines else "(no output)"

    def call(self, op: str, **args) -> dict:
        from mobipi_pipeline.peers.wire import recv, send

        if self._proc is None:
            self._start()
        try:
            send(self._proc.stdin, {"op": op, "args": args})
            reply = recv(self._proc.stdout)
        except (EOFError, BrokenPipeError):
            raise RuntimeError(f"robomimic's policy server for {self.path} ended: {self._stderr_tail()}") from None
        if "error" in reply:
            raise RuntimeError(f"robomimic policy {self.path.name}, {op}: {reply['error']}")
        return reply

    def server_info(self) -> dict:
        """What the server read from the checkpoint (its first reply): encoders, shapes, robomimic's version."""
        if self._proc is None:
            self._start()
        return self.info

    def runner(self) -> "RobomimicRunner":
        return RobomimicRunner(self)

    def tokens(self, key: str, images: np.ndarray) -> np.ndarray:
        return self.call("tokens", key=key, images=np.ascontiguousarray(images, dtype=np.uint8))["tokens"]

    def close(self) -> None:
        proc, self._proc = self._proc, None
        if proc is not None:
            try:
                proc.stdin.close()  # the server exits at the end of its input
                proc.wait(timeout=10)
            except (OSError, subprocess.TimeoutExpired):
                proc.kill()
                proc.wait()
            proc.stdout.close()
        if self._log is not None:
            self._log.close()
            self._log = None

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


class RobomimicRunner:
    """``PolicyRunner``'s interface for a robomimic policy: robomimic acts one step at a time and reads every
    observation (frames stacked, RNN state kept, by the server)."""

    def __init__(self, policy: RobomimicPolicy):
        self.policy = policy

    def reset(self, seed: int, episode_info: dict | None = None) -> None:
        self.policy.call("reset", seed=int(seed))

    def needs_observation(self) -> bool:
        return True

    def act(self, obs: dict[str, np.ndarray] | None) -> np.ndarray:
        if obs is None:
            raise ValueError("a robomimic policy reads every observation: pass it")
        return self.policy.call("act", obs={k: obs[k] for k in self.policy.meta["obs_keys"]})["action"]
