import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from mobipi_pipeline.sim.layout import scene_for_key  # noqa: E402


@pytest.fixture(scope="session")
def scenes():
    """Canonical scene specs, built once per test session."""
    cache = {}

    def get(key):
        if key not in cache:
            cache[key] = scene_for_key(key)
        return cache[key]

    return get


@pytest.fixture()
def tmp_lake(tmp_path, monkeypatch):
    root = tmp_path / "lake"
    monkeypatch.setenv("MOBIPI_DATA_LAKE", str(root))
    return root


@pytest.fixture()
def reference_ply():
    """A writer of splat parameters as the reference 3DGS code writes a .ply: SH degree 3 (small view-dependent
    terms), no normals, no label channel, no header comments; ``shift`` moves every Gaussian (another frame)."""
    import numpy as np

    def write(params, path, shift=(0.0, 0.0, 0.0)):
        from mobipi_pipeline.splats.ply import SH_C0

        p = {k: v.detach().numpy().astype(np.float32) for k, v in params.items()}
        n = len(p["means"])
        rest = np.random.default_rng(1).normal(0, 0.01, (n, 45)).astype(np.float32)
        cols = [p["means"] + np.float32(shift), (1 / (1 + np.exp(-p["colors"])) - 0.5) / SH_C0, rest,
                p["opacities"][:, None], p["scales"], p["quats"]]
        names = (["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2"] + [f"f_rest_{i}" for i in range(45)]
                 + ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"])
        head = f"ply\nformat binary_little_endian 1.0\nelement vertex {n}\n" + "".join(f"property float {m}\n" for m in names)
        path.write_bytes((head + "end_header\n").encode() + np.concatenate(cols, 1).astype("<f4").tobytes())
        return path

    return write
