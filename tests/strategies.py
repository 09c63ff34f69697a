"""Random splats, motions and assets for tests: numpy builders and hypothesis strategies.

Import from any test file (``tests`` is a package)::

    from tests.strategies import assets, random_asset, splats

Everything here is generic (no format knowledge). Values are float32 and valid for
:func:`animus3d_io.validate`: unit quaternions, σ ≥ 0, α in [0, 1] (endpoints included).

This is the one home of the numpy builders (:func:`random_splats`, :func:`random_baked_motion`,
:func:`random_asset`): a test that needs a particular property (a box for the means, a σ range,
SH degree, an extra, a frame, irregular times, a provenance) passes it as a keyword. There is no
dtype option: :class:`~animus3d_io.Splats` and :class:`~animus3d_io.BakedMotion` store float32
(times float64) whatever they are given.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable
from typing import Any

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from numpy.typing import ArrayLike

from animus3d_io import BakedMotion, CoordinateFrame, Metadata, SplatAsset, Splats

F32 = np.float32


def unit_quats(raw: np.ndarray) -> np.ndarray:
    """``[..., 4]`` rows normalised in float64 (tiny or zero rows become the identity)."""
    q = np.asarray(raw, np.float64).copy()
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    small = norm[..., 0] < 1e-3
    q[small] = (1.0, 0.0, 0.0, 0.0)
    norm[small] = 1.0
    return (q / norm).astype(F32)


# ----------------------------------------------------------------------------- numpy builders
DEFAULT_SCALES = (math.exp(-6.0), math.e)
"""Default σ range of the builders: log σ uniform in [−6, 1]."""

ANIMATED = ("quats", "scales", "opacities")
"""Every optional per-frame attribute of a BakedMotion."""

PROVENANCE = {"tool": "test", "seed": 7, "nested": {"a": [1, 2.5, None]}}
"""A JSON provenance with nesting, an int, a float and a null: pass ``provenance=PROVENANCE``
where a writer must carry metadata through (USD custom data, glTF extension)."""

EXTRA_KINDS = ("red", "filter_3D", "tag")
"""Extras :func:`random_splats` can add: ``red`` ``[N]`` uint8 (random), ``filter_3D`` ``[N]``
float32 in [0, 0.1) (as Mip-Splatting writes), ``tag`` ``[N]`` int64 ``0..N-1`` (no draw)."""


def _extra_kinds(extras: bool | Iterable[str]) -> tuple[str, ...]:
    if extras is True:
        return ("red", "filter_3D")
    if extras is False:
        return ()
    kinds = tuple(extras)
    unknown = [k for k in kinds if k not in EXTRA_KINDS]
    if unknown:
        raise ValueError(f"extras {unknown}: must be among {list(EXTRA_KINDS)}")
    return kinds


def _log_uniform(rng: np.random.Generator, scale_range: tuple[float, float], size: tuple[int, ...]) -> np.ndarray:
    lo, hi = scale_range
    return np.exp(rng.uniform(math.log(lo), math.log(hi), size=size))


def random_splats(
    rng: np.random.Generator | int,
    n: int = 16,
    sh_degree: int = 1,
    extras: bool | Iterable[str] = False,
    *,
    means_box: tuple[ArrayLike, ArrayLike] | None = None,
    scale_range: tuple[float, float] = DEFAULT_SCALES,
    opacity_range: tuple[float, float] = (0.0, 1.0),
    sh_scale: float = 0.5,
) -> Splats:
    """N random valid splats (float32, as :class:`Splats` stores them).

    Args:
        rng: a generator, or an int seed for a fresh one.
        n: N.
        sh_degree: d; ``sh`` is ``[N, (d+1)², 3]``, normal with std ``sh_scale``.
        extras: False (none), True (``red`` and ``filter_3D``) or names from :data:`EXTRA_KINDS`;
            each extra is ``[N]``.
        means_box: ``(lo, hi)`` corners, each 3 numbers: ``means`` ``[N, 3]`` uniform in that box;
            None: standard normal.
        scale_range: ``(lo, hi)``, 0 < lo ≤ hi: ``scales`` ``[N, 3]`` log-uniform in [lo, hi].
        opacity_range: ``opacities`` ``[N]`` uniform in it.
        sh_scale: std of the SH coefficients.

    ``quats`` ``[N, 4]`` are unit (w, x, y, z), uniformly random rotations.
    """
    rng = np.random.default_rng(rng)
    k = (sh_degree + 1) ** 2
    ex: dict[str, np.ndarray] = {}
    for kind in _extra_kinds(extras):
        if kind == "red":
            ex[kind] = rng.integers(0, 256, n).astype(np.uint8)
        elif kind == "filter_3D":
            ex[kind] = rng.uniform(0, 0.1, n).astype(F32)
        else:
            ex[kind] = np.arange(n, dtype=np.int64)
    means = rng.normal(size=(n, 3)) if means_box is None else rng.uniform(means_box[0], means_box[1], (n, 3))
    return Splats(
        means=means.astype(F32),
        quats=unit_quats(rng.normal(size=(n, 4))),
        scales=_log_uniform(rng, scale_range, (n, 3)).astype(F32),
        opacities=rng.uniform(*opacity_range, n).astype(F32),
        sh=(rng.normal(size=(n, k, 3)) * sh_scale).astype(F32),
        extras=ex,
    )


def random_baked_motion(
    rng: np.random.Generator | int,
    canonical: Splats,
    frames: int = 3,
    fps: float | None = 24.0,
    animate: Iterable[str] = ANIMATED,
    *,
    times: ArrayLike | None = None,
    offset_scale: float = 0.05,
    scale_range: tuple[float, float] = DEFAULT_SCALES,
    opacity_range: tuple[float, float] = (0.0, 1.0),
) -> BakedMotion:
    """A T-frame BakedMotion of ``canonical`` (N splats).

    Args:
        rng: a generator, or an int seed for a fresh one.
        frames: T (taken from ``times`` when those are given; 0 or ``len(times)``).
        fps: ``times`` ``[T]`` = ``arange(T) / fps`` seconds, unless ``times`` is given.
        animate: which of ``quats`` ``[T, N, 4]`` (unit), ``scales`` ``[T, N, 3]`` (log-uniform in
            ``scale_range``) and ``opacities`` ``[T, N]`` (uniform in ``opacity_range``) are present.
        times: ``[T]`` seconds, strictly increasing (float64 kept exactly).
        offset_scale: std of the normal ``offsets`` ``[T, N, 3]`` (always present).
    """
    rng = np.random.default_rng(rng)
    if times is not None:
        times = np.asarray(times, np.float64)
        if frames not in (0, len(times)):
            raise ValueError(f"frames={frames} but {len(times)} times")
        frames = len(times)
    elif fps is None:
        raise ValueError("random_baked_motion needs fps or times")
    else:
        times = np.arange(frames) / fps
    animate = tuple(animate)
    n = canonical.count
    return BakedMotion(
        times=times,
        offsets=(rng.normal(size=(frames, n, 3)) * offset_scale).astype(F32),
        quats=unit_quats(rng.normal(size=(frames, n, 4))) if "quats" in animate else None,
        scales=_log_uniform(rng, scale_range, (frames, n, 3)).astype(F32) if "scales" in animate else None,
        opacities=rng.uniform(*opacity_range, (frames, n)).astype(F32) if "opacities" in animate else None,
    )


def random_asset(
    seed: int = 0,
    n: int = 16,
    sh_degree: int = 1,
    frames: int = 0,
    extras: bool | Iterable[str] = False,
    name: str = "random",
    *,
    frame: str = "RDF",
    fps: float | None = 24.0,
    times: ArrayLike | None = None,
    animate: Iterable[str] = ANIMATED,
    means_box: tuple[ArrayLike, ArrayLike] | None = None,
    scale_range: tuple[float, float] = DEFAULT_SCALES,
    opacity_range: tuple[float, float] = (0.0, 1.0),
    sh_scale: float = 0.5,
    offset_scale: float = 0.05,
    provenance: dict[str, Any] | None = None,
) -> SplatAsset:
    """A deterministic random asset of N splats in coordinate frame ``frame``.

    The splats are :func:`random_splats` (``n``, ``sh_degree``, ``extras``, ``means_box``,
    ``scale_range``, ``opacity_range``, ``sh_scale``). ``frames > 0`` (or ``times``) adds a
    :func:`random_baked_motion` of T frames at ``fps`` (or at ``times``, then ``fps`` may be None),
    animating ``animate``, with the same σ and α ranges and ``offset_scale``. Metadata: ``name``,
    ``frame``, ``provenance``, and ``fps`` only when there is a motion.
    """
    rng = np.random.default_rng(seed)
    s = random_splats(
        rng,
        n,
        sh_degree,
        extras,
        means_box=means_box,
        scale_range=scale_range,
        opacity_range=opacity_range,
        sh_scale=sh_scale,
    )
    motion = None
    if frames or times is not None:
        motion = random_baked_motion(
            rng,
            s,
            frames,
            fps,
            animate,
            times=times,
            offset_scale=offset_scale,
            scale_range=scale_range,
            opacity_range=opacity_range,
        )
    md = Metadata(name=name, fps=fps if motion is not None else None, frame=frame, provenance=dict(provenance or {}))
    return SplatAsset(s, motion, md)


def offsets_tolerance(asset: SplatAsset) -> float:
    """Float32 rounding of means + offsets: a few ulps of the largest position (for files that
    store absolute positions per frame)."""
    baked = asset.baked_motion()
    big = float(np.abs(asset.splats.means).max() + np.abs(baked.offsets).max())
    return 4 * float(np.finfo(np.float32).eps) * max(big, 1.0)


# ------------------------------------------------------------------------- hypothesis strategies
def _floats(lo: float, hi: float) -> st.SearchStrategy[float]:
    """float32 values in [lo, hi] (the bounds are first rounded to float32)."""
    return st.floats(float(np.float32(lo)), float(np.float32(hi)), width=32, allow_nan=False, allow_infinity=False)


@st.composite
def splats(
    draw: st.DrawFn,
    min_n: int = 0,
    max_n: int = 12,
    sh_degree: int | None = None,
    extras: bool = True,
) -> Splats:
    """Random valid :class:`Splats`: any N in [min_n, max_n], SH degree 0..3 (or the one given),
    α and σ including the endpoints α=0, α=1, σ=0, and (optionally) 1-D extras of several dtypes."""
    n = draw(st.integers(min_n, max_n))
    d = draw(st.integers(0, 3)) if sh_degree is None else sh_degree
    k = (d + 1) ** 2
    arr = lambda shape, el: draw(hnp.arrays(F32, shape, elements=el))  # noqa: E731
    ex: dict[str, np.ndarray] = {}
    if extras and draw(st.booleans()):
        ex["red"] = draw(hnp.arrays(np.uint8, n))
        ex["filter_3D"] = arr(n, _floats(0, 1))
        if draw(st.booleans()):
            ex["label"] = draw(hnp.arrays(np.int32, n))
            ex["weight"] = draw(hnp.arrays(np.float64, n, elements=st.floats(-1e6, 1e6)))
    return Splats(
        means=arr((n, 3), _floats(-1e4, 1e4)),
        quats=unit_quats(arr((n, 4), _floats(-1, 1))),
        scales=arr((n, 3), st.one_of(st.just(0.0), _floats(1e-6, 1e4))),
        opacities=arr(n, st.one_of(st.sampled_from([0.0, 1.0]), _floats(0, 1))),
        sh=arr((n, k, 3), _floats(-10, 10)),
        extras=ex,
    )


@st.composite
def baked_motions(draw: st.DrawFn, canonical: Splats, max_frames: int = 4) -> BakedMotion:
    """A random BakedMotion of ``canonical`` with 1..max_frames frames, strictly increasing times,
    and a random subset of per-frame quats / scales / opacities."""
    t = draw(st.integers(1, max_frames))
    n = canonical.count
    steps = draw(hnp.arrays(np.float64, t, elements=st.floats(1e-3, 1.0)))
    times = np.cumsum(steps) - steps[0]
    arr = lambda shape, el: draw(hnp.arrays(F32, shape, elements=el))  # noqa: E731
    pick = draw(st.sets(st.sampled_from(["quats", "scales", "opacities"])))
    return BakedMotion(
        times=times,
        offsets=arr((t, n, 3), _floats(-10, 10)),
        quats=unit_quats(arr((t, n, 4), _floats(-1, 1))) if "quats" in pick else None,
        scales=arr((t, n, 3), _floats(0, 100)) if "scales" in pick else None,
        opacities=arr((t, n), _floats(0, 1)) if "opacities" in pick else None,
    )


@st.composite
def assets(
    draw: st.DrawFn,
    animated: bool | None = None,
    max_n: int = 10,
    max_frames: int = 4,
    extras: bool = True,
    sh_degree: int | None = None,
) -> SplatAsset:
    """A random :class:`SplatAsset`, static or with a BakedMotion (``animated`` None: either)."""
    s = draw(splats(min_n=1, max_n=max_n, extras=extras, sh_degree=sh_degree))
    moving = draw(st.booleans()) if animated is None else animated
    motion = draw(baked_motions(s, max_frames)) if moving else None
    frame = draw(st.sampled_from(["RDF", "RUB", "RFU"]))
    color = draw(st.sampled_from(["srgb_rec709_display", "lin_rec709_display"]))
    md = Metadata(name=draw(st.text(max_size=8)), fps=None, frame=frame, color_space=color)
    return SplatAsset(s, motion, md)


def all_frame_codes() -> list[str]:
    """Every valid three-letter coordinate frame (48: each axis once, either sign)."""
    codes = []
    for p in itertools.product("RLUDFB", repeat=3):
        try:
            codes.append(CoordinateFrame("".join(p)).code)
        except ValueError:
            continue
    return codes
