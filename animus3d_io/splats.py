"""The canonical Gaussian splats of an asset."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .activations import SH_C0, sh_degree_from_count


def _f32(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, dtype=np.float32))


@dataclass(frozen=True, eq=False, repr=False)
class Splats:
    """N Gaussian splats with activated (linear) values, float32 throughout.

    Attributes:
        means: ``[N, 3]`` centres.
        quats: ``[N, 4]`` unit quaternions in **w, x, y, z** order.
        scales: ``[N, 3]`` linear standard deviations σ (not log).
        opacities: ``[N]`` linear α in [0, 1] (not logit).
        sh: ``[N, K, 3]`` spherical-harmonic coefficients, K = (d+1)², d in 0..3; ``sh[:, 0]`` is
            the DC term in the 3DGS convention (colour = 0.5 + 0.2820948·DC + higher bands).
        extras: every other per-splat property a file carried, name → ``[N]`` or ``[N, M]`` array,
            kept unchanged for the round trip.
    """

    means: np.ndarray
    quats: np.ndarray
    scales: np.ndarray
    opacities: np.ndarray
    sh: np.ndarray
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("means", "quats", "scales", "opacities", "sh"):
            object.__setattr__(self, name, _f32(getattr(self, name)))
        object.__setattr__(self, "extras", {str(k): np.asarray(v) for k, v in self.extras.items()})

    @property
    def count(self) -> int:
        """N, the number of splats."""
        return int(self.means.shape[0])

    def __len__(self) -> int:
        return self.count

    @property
    def sh_degree(self) -> int:
        """d, from K = (d+1)²; raises ValueError if K is not a square in 1, 4, 9, 16."""
        k = int(self.sh.shape[1]) if self.sh.ndim == 3 else -1
        d = sh_degree_from_count(k)
        if d is None:
            raise ValueError(f"splats.sh: shape {self.sh.shape}: K must be 1, 4, 9 or 16")
        return d

    def __repr__(self) -> str:
        extras = f", extras={sorted(self.extras)}" if self.extras else ""
        return f"Splats(N={self.count:,}, SH degree {self.sh_degree}{extras})"

    @property
    def colors(self) -> np.ndarray:
        """``[N, 3]`` view-independent colour 0.5 + SH_C0·DC, unclamped, in the asset's colorSpace."""
        return (0.5 + SH_C0 * self.sh[:, 0, :].astype(np.float64)).astype(np.float32)

    @property
    def nbytes(self) -> int:
        """Bytes held by all arrays, extras included."""
        arrays = [self.means, self.quats, self.scales, self.opacities, self.sh, *self.extras.values()]
        return int(sum(a.nbytes for a in arrays))

    def replace(self, **changes: Any) -> Splats:
        """A copy with some fields replaced (``dataclasses.replace``)."""
        return replace(self, **changes)

    def subset(self, index: np.ndarray | slice) -> Splats:
        """The splats selected by an index array, boolean mask or slice (extras follow)."""
        return Splats(
            means=self.means[index],
            quats=self.quats[index],
            scales=self.scales[index],
            opacities=self.opacities[index],
            sh=self.sh[index],
            extras={k: v[index] for k, v in self.extras.items()},
        )

    def with_sh_degree(self, degree: int) -> Splats:
        """A copy truncated to (or zero-padded up to) SH degree ``degree``."""
        if degree not in (0, 1, 2, 3):
            raise ValueError(f"SH degree {degree!r}: must be 0, 1, 2 or 3")
        k = (degree + 1) ** 2
        sh = self.sh[:, :k]
        if sh.shape[1] < k:
            pad = np.zeros((self.count, k - sh.shape[1], 3), np.float32)
            sh = np.concatenate([sh, pad], axis=1)
        return self.replace(sh=sh)

    def allclose(self, other: Splats, rtol: float = 1e-6, atol: float = 1e-6) -> bool:
        """True when every core array (and every extra) matches within tolerance."""
        pairs = [
            (self.means, other.means),
            (self.quats, other.quats),
            (self.scales, other.scales),
            (self.opacities, other.opacities),
            (self.sh, other.sh),
        ]
        if set(self.extras) != set(other.extras):
            return False
        pairs += [(self.extras[k], other.extras[k]) for k in self.extras]
        return all(a.shape == b.shape and np.allclose(a, b, rtol=rtol, atol=atol) for a, b in pairs)

    @staticmethod
    def empty(n: int = 0, sh_degree: int = 0) -> Splats:
        """N splats at the origin with identity rotation, σ=1, α=1 and zero SH (grey)."""
        quats = np.zeros((n, 4), np.float32)
        quats[:, 0] = 1.0
        return Splats(
            means=np.zeros((n, 3), np.float32),
            quats=quats,
            scales=np.ones((n, 3), np.float32),
            opacities=np.ones(n, np.float32),
            sh=np.zeros((n, (sh_degree + 1) ** 2, 3), np.float32),
        )
