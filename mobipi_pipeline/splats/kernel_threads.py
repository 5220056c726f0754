"""How the CPU rasteriser's compiled kernels (``project_cpu``, ``composite_cpu``) are called from torch: on torch's
thread count, on arrays that share the tensors' memory."""

from __future__ import annotations

import numba
import numpy as np
import torch


def run_on_torch_threads(kernel, *args):
    """``kernel(*args)`` on torch's thread count. numba's OpenMP layer sets the process's OpenMP thread count to all
    cores when it starts, and torch reads its own from there: it is put back after each call (else every torch op
    after the first render ran on all cores, beside whatever else the machine runs)."""
    n = torch.get_num_threads()
    numba.set_num_threads(max(1, min(n, numba.config.NUMBA_NUM_THREADS)))
    try:
        return kernel(*args)
    finally:
        if torch.get_num_threads() != n:
            torch.set_num_threads(n)


def as_array(t: torch.Tensor) -> np.ndarray:
    """The tensor's values as a C-contiguous array (its own memory where it already is one), without autograd."""
    return t.detach().contiguous().numpy()
