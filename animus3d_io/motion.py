"""Baked motion: per-frame offsets and optional per-frame attributes of the canonical splats."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import ClassVar, Protocol, runtime_checkable

import numpy as np

from .errors import Problem
from .quaternions import slerp
from .splats import Splats
from .validate import motion_problems


@runtime_checkable
class Motion(Protocol):
    """What can sit in ``SplatAsset.motion``: :class:`BakedMotion` frames, a motion field
    (:class:`animus3d_io.field.FieldDrivenMotion`), or either seen through a frame change
    (:class:`animus3d_io.transforms.TransformedMotion`).

    Every motion offers all of these members, so code asks the motion, never ``hasattr``. Every
    motion can be turned into baked frames, which is what formats without a native representation
    write.
    """

    @property
    def kind(self) -> str:
        """``"baked"`` or ``"field"`` (a frame change keeps the kind of the motion it wraps)."""
        ...

    @property
    def time_range(self) -> tuple[float, float]:
        """``(start, end)`` seconds the motion is defined over."""
        ...

    @property
    def changing(self) -> tuple[str, ...]:
        """Names of the per-splat attributes it animates (``"means"``, ``"quats"``, …)."""
        ...

    @property
    def nbytes(self) -> int:
        """Bytes its arrays hold."""
        ...

    def sample(self, t: float, canonical: Splats) -> Splats:
        """The N splats at ``t`` seconds, as exactly as the motion knows them (a field is evaluated,
        baked frames are interpolated)."""
        ...

    def to_baked(self, canonical: Splats, times: np.ndarray | None = None) -> BakedMotion:
        """Baked frames at ``times [T]`` seconds, or at the motion's own frames when None."""
        ...

    def validate(self, n: int) -> list[Problem]:
        """Located problems for an asset of ``n`` canonical splats (empty: valid)."""
        ...


def _opt(a: np.ndarray | None, dtype: type = np.float32) -> np.ndarray | None:
    return None if a is None else np.ascontiguousarray(np.asarray(a, dtype=dtype))


@dataclass(frozen=True, eq=False, repr=False)
class BakedMotion:
    """T frames of motion of N canonical splats.

    Attributes:
        times: ``[T]`` float64 seconds, strictly increasing.
        offsets: ``[T, N, 3]`` float32 position offsets from the canonical means.
        quats: ``[T, N, 4]`` float32 absolute unit quaternions (w, x, y, z) per frame, or None
            when orientations stay canonical.
        scales: ``[T, N, 3]`` float32 absolute linear σ per frame, or None.
        opacities: ``[T, N]`` float32 absolute linear α per frame, or None.
    """

    times: np.ndarray
    offsets: np.ndarray
    quats: np.ndarray | None = None
    scales: np.ndarray | None = None
    opacities: np.ndarray | None = None
    kind: ClassVar[str] = "baked"

    def __post_init__(self) -> None:
        object.__setattr__(self, "times", np.ascontiguousarray(np.asarray(self.times, np.float64)))
        object.__setattr__(self, "offsets", _opt(self.offsets))
        for name in ("quats", "scales", "opacities"):
            object.__setattr__(self, name, _opt(getattr(self, name)))

    @property
    def num_frames(self) -> int:
        """T."""
        return int(self.times.shape[0])

    def __len__(self) -> int:
        return self.num_frames

    def __repr__(self) -> str:
        t0, t1 = self.time_range if self.num_frames else (0.0, 0.0)
        n = self.offsets.shape[1] if self.offsets.ndim == 3 else "?"
        return (
            f"BakedMotion({self.num_frames} frames, {t0:.4g}..{t1:.4g} s, N={n}, animating {', '.join(self.changing)})"
        )

    @property
    def time_range(self) -> tuple[float, float]:
        """``(first, last)`` frame time in seconds."""
        return float(self.times[0]), float(self.times[-1])

    @property
    def changing(self) -> tuple[str, ...]:
        """Names of the per-splat attributes that this motion animates."""
        names = ["means"]
        names += [n for n in ("quats", "scales", "opacities") if getattr(self, n) is not None]
        return tuple(names)

    @property
    def nbytes(self) -> int:
        """Bytes held by the per-frame arrays."""
        arrays = [self.times, self.offsets, self.quats, self.scales, self.opacities]
        return int(sum(a.nbytes for a in arrays if a is not None))

    def to_baked(self, canonical: Splats, times: np.ndarray | None = None) -> BakedMotion:
        """Itself, or itself resampled at ``times``."""
        return self if times is None else self.resample_at(canonical, times)

    def validate(self, n: int) -> list[Problem]:
        """Located problems of these frames for ``n`` canonical splats (shapes, finite values,
        unit quaternions, σ ≥ 0, α in [0, 1], strictly increasing times)."""
        return motion_problems(self, n)

    def frame(self, k: int, canonical: Splats) -> Splats:
        """Deprecated name of :meth:`frame_splats` ("frame" alone means a coordinate frame)."""
        warnings.warn(
            "BakedMotion.frame(k, canonical) is deprecated; use frame_splats(k, canonical)", DeprecationWarning, 2
        )
        return self.frame_splats(k, canonical)

    def frame_splats(self, k: int, canonical: Splats) -> Splats:
        """The splats of animation frame ``k`` (negative k counts from the end)."""
        t = self.num_frames
        if not -t <= k < t:
            raise IndexError(f"frame {k}: the motion has {t} frames (0..{t - 1})")
        return canonical.replace(
            means=canonical.means + self.offsets[k],
            quats=canonical.quats if self.quats is None else self.quats[k],
            scales=canonical.scales if self.scales is None else self.scales[k],
            opacities=canonical.opacities if self.opacities is None else self.opacities[k],
        )

    def _bracket(self, t: float) -> tuple[int, int, float]:
        times = self.times
        if t <= times[0] or self.num_frames == 1:
            return 0, 0, 0.0
        if t >= times[-1]:
            return self.num_frames - 1, self.num_frames - 1, 0.0
        hi = int(np.searchsorted(times, t, side="right"))
        lo = hi - 1
        u = (t - times[lo]) / (times[hi] - times[lo])
        return lo, hi, float(u)

    def sample(self, t: float, canonical: Splats) -> Splats:
        """The splats at time ``t`` seconds.

        Positions, scales and opacities are interpolated linearly between the two bracketing
        frames and quaternions by shortest-path slerp, as USD interpolates time samples. Before
        the first or after the last frame the end frame is held.
        """
        lo, hi, u = self._bracket(float(t))
        if lo == hi or u == 0.0:
            return self.frame_splats(lo, canonical)
        if u == 1.0:
            return self.frame_splats(hi, canonical)
        lerp = lambda a: a[lo].astype(np.float64) * (1 - u) + a[hi].astype(np.float64) * u  # noqa: E731
        return canonical.replace(
            means=canonical.means.astype(np.float64) + lerp(self.offsets),
            quats=canonical.quats if self.quats is None else slerp(self.quats[lo], self.quats[hi], u),
            scales=canonical.scales if self.scales is None else lerp(self.scales),
            opacities=canonical.opacities if self.opacities is None else lerp(self.opacities),
        )

    def resample_at(self, canonical: Splats, times: np.ndarray) -> BakedMotion:
        """A new motion with frames at ``times`` (seconds), sampled with :meth:`sample`."""
        times = np.asarray(times, dtype=np.float64)
        frames = [self.sample(float(t), canonical) for t in times]
        stack = lambda name: np.stack([getattr(f, name) for f in frames])  # noqa: E731
        return BakedMotion(
            times=times,
            offsets=stack("means") - canonical.means[None],
            quats=None if self.quats is None else stack("quats"),
            scales=None if self.scales is None else stack("scales"),
            opacities=None if self.opacities is None else stack("opacities"),
        )

    def resample(self, fps: float, canonical: Splats) -> BakedMotion:
        """Resample to ``fps`` frames per second over the same time range (end included)."""
        if not fps > 0:
            raise ValueError(f"fps {fps!r}: must be positive")
        return self.resample_at(canonical, frame_times(self.time_range, fps))


def frame_times(time_range: tuple[float, float], fps: float) -> np.ndarray:
    """``[T]`` times from ``start`` to ``end`` every 1/fps seconds; ``end`` kept if within 1e-9 s."""
    start, end = time_range
    n = int(np.floor((end - start) * fps + 1e-6)) + 1
    return start + np.arange(n, dtype=np.float64) / fps
