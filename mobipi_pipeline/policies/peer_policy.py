"""Another library's policy, run in that library's own environment by a server process
(``peers/<library>_policy_server.py``, its loop ``peers/serve.py``) and talked to over a pipe
(``peers/wire.py``): ``PeerPolicy`` answers what rollouts and the policy-encoder ablation ask of a policy
(``meta``, ``task``, ``algo``, ``cameras``, ``obs_horizon``, a runner, image tokens). The server starts at the
first request and ends with ``close()``, with the policy object, or with the process that started it."""

from __future__ import annotations

import importlib.util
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


def peer_python(library: str, variable: str) -> str:
    """The interpreter of an environment ``library`` imports in: ``$<variable>``, else the checkout's
    ``.peers/<library>/bin/python`` (``./scripts/setup.sh --peers``), else this one where it imports here."""
    given = os.environ.get(variable)
    if given:
        if not os.access(given, os.X_OK):
            raise CheckpointError(f"{variable}={given}: not an executable")
        return given
    peer = ROOT / ".peers" / library / "bin" / "python"
    if peer.exists():
        return str(peer)
    if importlib.util.find_spec(library) is not None:
        return sys.executable
    raise CheckpointError(f"a {library} policy needs {library}'s environment: ./scripts/setup.sh --peers builds it "
                          f"(.peers/{library}), or set {variable} to one's python")


class PeerPolicy:
    peer = ""            # the library's name
    server_module = ""   # python -m <server_module> CHECKPOINT --device D --threads N

    def __init__(self, path: str | Path, meta: dict, device: str = "cpu"):
        self.path = Path(path)
        self.meta = meta
        self.task = meta["task"]
        self.algo = meta["algo"]
        self.device = str(device)
        self._proc = None
        self._log = None
        self.info: dict | None = None

    @staticmethod
    def python() -> str:
        raise NotImplementedError

    @property
    def cameras(self) -> tuple[str, ...]:
        return tuple(self.meta["cameras"])

    @property
    def obs_horizon(self) -> int:
        return int(self.meta.get("frame_stack", 1))

    needs_object_state = False

    def eval(self):
        return self

    def wire_observation(self, obs: dict) -> dict:
        """What the server gets of one of the kitchens' observations."""
        raise NotImplementedError

    def reset_args(self, seed: int, episode_info: dict) -> dict:
        return {"seed": int(seed)}

    def _start(self) -> None:
        import torch

        from mobipi_pipeline.peers.wire import recv

        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
        env["PYTHONPATH"] = str(ROOT)  # this checkout's code on both sides of the pipe
        self._log = tempfile.TemporaryFile()  # the library's printing; its last line explains a failure
        self._proc = subprocess.Popen(
            [self.python(), "-m", self.server_module, str(self.path), "--device", self.device,
             "--threads", str(torch.get_num_threads())],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log, env=env, cwd=str(ROOT))
        try:
            first = recv(self._proc.stdout)
        except EOFError:
            tail = self._stderr_tail()
            self.close()
            raise CheckpointError(f"checkpoint {self.path}: {self.peer}'s policy server ended before it loaded the "
                                  f"policy: {tail}") from None
        if "error" in first:
            self.close()
            raise CheckpointError(f"checkpoint {self.path} cannot be loaded by {self.peer}: {first['error']}")
        self.info = first["info"]

    def _stderr_tail(self) -> str:
        if self._log is None:
            return "(no output)"
        self._log.seek(0)
        lines = [ln for ln in self._log.read().decode(errors="replace").splitlines() if ln.strip()]
        return lines[-1].strip() if lines else "(no output)"

    def server_info(self) -> dict:
        """What the server read from the checkpoint (its first reply)."""
        if self._proc is None:
            self._start()
        return self.info

    def call(self, op: str, **args) -> dict:
        from mobipi_pipeline.peers.wire import recv, send

        if self._proc is None:
            self._start()
        try:
            send(self._proc.stdin, {"op": op, "args": args})
            reply = recv(self._proc.stdout)
        except (EOFError, BrokenPipeError):
            raise RuntimeError(f"{self.peer}'s policy server for {self.path} ended: {self._stderr_tail()}") from None
        if "error" in reply:
            raise RuntimeError(f"{self.peer} policy {self.path.name}, {op}: {reply['error']}")
        return reply

    def runner(self) -> "PeerRunner":
        return PeerRunner(self)

    def tokens(self, camera: str, images: np.ndarray) -> np.ndarray:
        """(B, 1 + h*w, C) float32 tokens of the policy's image encoder of ``camera`` for (B, H, W, 3) images: its
        backbone's feature map after the library's test-time crop and normalisation, the tokens' mean first."""
        return self.call("tokens", camera=camera, images=np.ascontiguousarray(images, dtype=np.uint8))["tokens"]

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


class PeerRunner:
    """``PolicyRunner``'s interface for a served policy: it reads every observation (its library keeps the
    history, the recurrent state and the queue of planned actions in the server)."""

    def __init__(self, policy: PeerPolicy):
        self.policy = policy

    def reset(self, seed: int, episode_info: dict | None = None) -> None:
        self.policy.call("reset", **self.policy.reset_args(seed, episode_info or {}))

    def needs_observation(self) -> bool:
        return True

    def act(self, obs: dict[str, np.ndarray] | None) -> np.ndarray:
        if obs is None:
            raise ValueError(f"a {self.policy.peer} policy reads every observation: pass it")
        return self.policy.call("act", obs=self.policy.wire_observation(obs))["action"]
