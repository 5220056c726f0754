"""robomimic 0.3.0 policies (a ``.pth`` from robomimic's train script: BC, BC-RNN, BC-Transformer, with or without
GMM heads) behind the project's policy interface, so rollouts, the feasibility sweep, the policy-encoder ablation
and the benchmark run them as they run the project's own.

What the policy reads is read from its checkpoint, not re-declared: its observation keys and image size
(``shape_metadata``), its frame stack (``config.train.frame_stack``), its action size, the task (the demos' env
metadata, ``env_kwargs.task``). The policy itself runs in robomimic's own environment
(``peers/robomimic_policy_server.py``, one server process per policy and process, started at the first request,
``policies/peer_policy.py``): the interpreter is ``$MOBIPI_ROBOMIMIC_PYTHON``, else ``.peers/robomimic/bin/python``
(``./scripts/setup.sh --peers``), else this interpreter where robomimic imports here.
"""

from __future__ import annotations

import json
from pathlib import Path

from mobipi_pipeline.errors import CheckpointError
from mobipi_pipeline.policies.peer_policy import ENV_KEYS, OBJECT_STATE, PeerPolicy, peer_python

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


class RobomimicPolicy(PeerPolicy):
    """A robomimic checkpoint: robomimic acts one step at a time and reads every observation (its frames stacked,
    its RNN state kept, by the server)."""

    peer = "robomimic"
    server_module = "mobipi_pipeline.peers.robomimic_policy_server"

    def __init__(self, path: str | Path, meta: dict | None = None, device: str = "cpu"):
        super().__init__(path, meta or read_robomimic_meta(path), device)

    @staticmethod
    def python() -> str:
        return peer_python("robomimic", "MOBIPI_ROBOMIMIC_PYTHON")

    @property
    def needs_object_state(self) -> bool:
        return OBJECT_STATE in self.meta["obs_keys"]

    def wire_observation(self, obs: dict) -> dict:
        return {k: obs[k] for k in self.meta["obs_keys"]}
