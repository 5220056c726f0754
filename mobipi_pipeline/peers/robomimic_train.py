"""robomimic 0.3.0's train script (``robomimic/scripts/train.py``: its config handling and its ``train``) with
rollouts in the kitchens, and an exit status that says whether the run succeeded.

    <robomimic environment>/bin/python -m mobipi_pipeline.peers.robomimic_train --config cfg.json [--dataset D]
                                                                                   [--name N] [--debug]

The same flags as robomimic's script. Three things stand between that script and a kitchen, each handled here
in this process only:

- robomimic 0.3.0's robosuite wrapper imports ``mujoco_py`` (MuJoCo 2.1's bindings, unused by robosuite 1.5)
  for one exception class; this process gets a ``mujoco_py`` module holding that class alone;
- the demos' env metadata names ``MobipiKitchen``, which robosuite knows once ``peers.robomimic_env`` is
  imported (robomimic's script imports nothing of the project's);
- robomimic's ``main`` catches every error, prints it and exits 0; here a failed run prints one line and
  exits 1 (2 for a config file that cannot be read).
"""

from __future__ import annotations

import argparse
import json
import sys
import types


def _mujoco_py_for_robomimic() -> None:
    if "mujoco_py" in sys.modules:
        return
    try:
        import mujoco_py  # noqa: F401  (a real one, if this environment has it)
        return
    except ImportError:
        pass

    class MujocoException(Exception):
        """(robomimic lists it among the errors a rollout may end with; robosuite 1.5 never raises it)"""

    builder = types.ModuleType("mujoco_py.builder")
    builder.MujocoException = MujocoException
    shim = types.ModuleType("mujoco_py")
    shim.builder = builder
    shim.__doc__ = "stand-in for robomimic 0.3.0's import (mobipi_pipeline.peers.robomimic_train)"
    sys.modules["mujoco_py"], sys.modules["mujoco_py.builder"] = shim, builder


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m mobipi_pipeline.peers.robomimic_train",
                                description="robomimic's train script, with rollouts in the kitchens")
    p.add_argument("--config", help="robomimic config JSON (its algo_name picks the algorithm)")
    p.add_argument("--algo", help="algorithm, where no --config is given")
    p.add_argument("--name", help="experiment name (overrides the config's)")
    p.add_argument("--dataset", help="dataset path (overrides the config's)")
    p.add_argument("--debug", action="store_true", help="robomimic's debug run: 2 epochs of 3 steps, short rollouts")
    args = p.parse_args(argv)
    if args.config is None and args.algo is None:
        print("robomimic train: give --config (or --algo)", file=sys.stderr)
        return 2
    ext = None
    if args.config is not None:
        try:
            with open(args.config) as f:
                ext = json.load(f)
        except (OSError, json.JSONDecodeError) as e:
            print(f"--config {args.config}: {e}", file=sys.stderr)
            return 2
    _mujoco_py_for_robomimic()
    import mobipi_pipeline.peers.robomimic_env  # noqa: F401  (registers MobipiKitchen with robosuite)
    import robomimic.utils.torch_utils as TorchUtils
    from robomimic.config import config_factory
    from robomimic.scripts.train import train

    # robomimic's main, but for its error handling
    config = config_factory(ext["algo_name"] if ext is not None else args.algo)
    if ext is not None:
        with config.values_unlocked():
            config.update(ext)
    if args.dataset is not None:
        config.train.data = args.dataset
    if args.name is not None:
        config.experiment.name = args.name
    device = TorchUtils.get_torch_device(try_to_use_cuda=config.train.cuda)
    if args.debug:
        config.unlock()
        config.lock_keys()
        config.experiment.epoch_every_n_steps = 3
        config.experiment.validation_epoch_every_n_steps = 3
        config.train.num_epochs = 2
        config.experiment.rollout.rate = 1
        config.experiment.rollout.n = 2
        config.experiment.rollout.horizon = 10
        config.train.output_dir = "/tmp/tmp_trained_models"
    config.lock()
    try:
        train(config, device=device)
    except Exception as e:  # robomimic's own would print it and exit 0
        msg = " ".join(str(e).split()) or type(e).__name__
        print(f"robomimic train failed: {type(e).__name__}: {msg}", file=sys.stderr)
        return 1
    print("robomimic train: finished run successfully")
    return 0


if __name__ == "__main__":
    sys.exit(main())
