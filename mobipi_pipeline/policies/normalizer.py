"""Min-max normalisation of actions and low-dim observations to [-1, 1], stored with the checkpoint."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


@dataclass
class Normalizer:
    low: np.ndarray
    high: np.ndarray

    @classmethod
    def fit(cls, x: np.ndarray, min_range: float = 1e-4) -> "Normalizer":
        x = np.asarray(x, np.float64).reshape(-1, x.shape[-1])
        low, high = x.min(0), x.max(0)
        pad = np.maximum(min_range - (high - low), 0) / 2  # constant dims keep a tiny range
        return cls((low - pad).astype(np.float32), (high + pad).astype(np.float32))

    def _lh(self, like: torch.Tensor):
        return (torch.as_tensor(self.low, device=like.device, dtype=like.dtype),
                torch.as_tensor(self.high, device=like.device, dtype=like.dtype))

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        lo, hi = self._lh(x)
        return (x - lo) / (hi - lo) * 2 - 1

    def unnormalize(self, y: torch.Tensor) -> torch.Tensor:
        lo, hi = self._lh(y)
        return (y + 1) / 2 * (hi - lo) + lo

    def to_dict(self) -> dict:
        return {"low": self.low.tolist(), "high": self.high.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "Normalizer":
        return cls(np.asarray(d["low"], np.float32), np.asarray(d["high"], np.float32))
