"""Random splats, motions and assets for tests: numpy builders and hypothesis strategies.

Import from any test file (``tests`` is a package)::

    from tests.strategies import assets, random_asset, splats

Everything here is generic (no format knowledge). Values are float32 and valid for
:func:`animus3d_io.validate`: unit quaternions, σ ≥ 0, α in [0, 1] (endpoints included).
"""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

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
def random_splats(rng: np.random.Generator, n: int = 16, sh_degree: int = 1, extras: bool = False) -> Splats:
    """N random valid splats of SH degree ``sh_degree``; with ``extras``, a uint8 ``red`` and a
    float32 ``filter_3D`` extra (as Mip-Splatting writes)."""
    k = (sh_degree + 1) ** 2
    ex = {}
    if extras:
        ex = {"red": rng.integers(0, 256, n).astype(np.uint8), "filter_3D": rng.uniform(0, 0.1, n).astype(F32)}
    return Splats(
        means=rng.normal(size=(n, 3)).astype(F32),
        quats=unit_quats(rng.normal(size=(n, 4))),
        scales=np.exp(rng.uniform(-6, 1, size=(n, 3))).astype(F32),
        opacities=rng.uniform(0, 1, n).astype(F32),
        sh=(rng.normal(size=(n, k, 3)) * 0.5).astype(F32),
        extras=ex,
    )


def random_baked_motion(
    rng: np.random.Generator,
    canonical: Splats,
    frames: int = 3,
    fps: float = 24.0,
    animate: tuple[str, ...] = ("quats", "scales", "opacities"),
) -> BakedMotion:
    """A T-frame BakedMotion of ``canonical`` at ``fps``; ``animate`` picks which optional
    per-frame attributes are present (offsets always are)."""
    n = canonical.count
    return BakedMotion(
        times=np.arange(frames) / fps,
        offsets=(rng.normal(size=(frames, n, 3)) * 0.05).astype(F32),
        quats=unit_quats(rng.normal(size=(frames, n, 4))) if "quats" in animate else None,
        scales=np.exp(rng.uniform(-6, 1, size=(frames, n, 3))).astype(F32) if "scales" in animate else None,
        opacities=rng.uniform(0, 1, (frames, n)).astype(F32) if "opacities" in animate else None,
    )


def random_asset(
    seed: int = 0, n: int = 16, sh_degree: int = 1, frames: int = 0, extras: bool = False, name: str = "random"
) -> SplatAsset:
    """A deterministic random asset; ``frames > 0`` adds a BakedMotion at 24 fps."""
    rng = np.random.default_rng(seed)
    s = random_splats(rng, n, sh_degree, extras)
    motion = random_baked_motion(rng, s, frames) if frames else None
    return SplatAsset(s, motion, Metadata(name=name, fps=24.0 if frames else None))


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
def assets(draw: st.DrawFn, animated: bool | None = None, max_n: int = 10, max_frames: int = 4,
           extras: bool = True, sh_degree: int | None = None) -> SplatAsset:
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
