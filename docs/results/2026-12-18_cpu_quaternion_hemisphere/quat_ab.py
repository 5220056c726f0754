"""A/B of the policy's quaternion input: recorded signs (raw) vs the reset's hemisphere, tiny BeT, close_door."""
import dataclasses, functools, json, os, sys, time
from pathlib import Path
sys.path.insert(0, "/work/main")
import mobipi_pipeline.policies.data as D
from mobipi_pipeline.policies.config import preset, with_steps
from mobipi_pipeline.policies.pipeline import train_and_save
from mobipi_pipeline.evaluation.performance import measure_performance
from mobipi_pipeline.sim.layout import scene_for_key

def main():
    variant, steps = sys.argv[1], int(sys.argv[2])
    sigmas = tuple(float(v) for v in (sys.argv[3] if len(sys.argv) > 3 else "0").split(","))
    eps = int(sys.argv[4]) if len(sys.argv) > 4 else 20
    test_eps = int(sys.argv[5]) if len(sys.argv) > 5 else 4
    root = Path(f"/tmp/quat_ab/{variant}_{steps}" + os.environ.get("TAG", ""))
    demos = "/work/main/data_lake/small/mimicgen_demos/close_door/demos.hdf5"
    orig = D.lowdim_vector
    if variant == "raw":
        D.lowdim_vector = functools.partial(orig, hemisphere=False)
    cfg = with_steps(preset("bet", "tiny"), steps)
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, seed=int(os.environ.get("TSEED", 11))))
    ck = root / "checkpoint"
    if not (ck / "policy.json").exists():
        t = time.perf_counter()
        data = D.load_training_data(demos, cfg.encoder.cameras)
        summ = train_and_save(cfg, data, ck, device="cpu", progress=False)
        print(variant, "trained", round(time.perf_counter() - t, 1), "s", {k: summ[k] for k in summ if "loss" in k}, flush=True)
        if variant == "raw":
            m = json.loads((ck / "policy.json").read_text()); m["format"] = "mobipi-policy/1"
            (ck / "policy.json").write_text(json.dumps(m))
    t = time.perf_counter()
    tr = [scene_for_key(f"train-{i}") for i in range(5)]
    te = [scene_for_key(f"test-{i}") for i in range(5)]
    records, summary, png = measure_performance(ck, "close_door", tr, te, sigmas, eps, test_eps, seed=5, workers=2, device="cpu")
    summary["seconds"] = round(time.perf_counter() - t, 1)
    (root / f"summary_{sys.argv[3] if len(sys.argv) > 3 else 0}.json").write_text(json.dumps(summary, indent=2, default=str))
    print(variant, json.dumps(summary, default=str)[:1500], flush=True)


if __name__ == "__main__":
    main()
