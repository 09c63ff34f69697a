"""Small random assets shared by the USD tests."""

from __future__ import annotations

import numpy as np

from animus3d_io import BakedMotion, Metadata, SplatAsset, Splats


def random_splats(rng: np.random.Generator, n: int, degree: int) -> Splats:
    """N random valid splats at SH degree ``degree``."""
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return Splats(
        means=rng.normal(size=(n, 3)) * 2.0,
        quats=q,
        scales=rng.uniform(0.01, 0.3, size=(n, 3)),
        opacities=rng.uniform(0.0, 1.0, size=n),
        sh=rng.normal(size=(n, (degree + 1) ** 2, 3)) * 0.5,
    )


def random_asset(
    seed: int = 0,
    n: int = 9,
    degree: int = 1,
    frames: int = 3,
    frame: str = "RUB",
    animate: tuple[str, ...] = ("quats", "scales", "opacities"),
    fps: float | None = 24.0,
    times: np.ndarray | None = None,
) -> SplatAsset:
    """A random asset; ``frames=0`` gives a static one."""
    rng = np.random.default_rng(seed)
    splats = random_splats(rng, n, degree)
    motion = None
    if frames:
        t = np.arange(frames) / (fps or 24.0) if times is None else np.asarray(times, np.float64)
        frame_splats = [random_splats(rng, n, 0) for _ in range(frames)]
        motion = BakedMotion(
            times=t,
            offsets=rng.normal(size=(frames, n, 3)) * 0.1,
            quats=np.stack([f.quats for f in frame_splats]) if "quats" in animate else None,
            scales=np.stack([f.scales for f in frame_splats]) if "scales" in animate else None,
            opacities=np.stack([f.opacities for f in frame_splats]) if "opacities" in animate else None,
        )
    md = Metadata(name=f"asset{seed}", fps=fps if frames else None, frame=frame,
                  provenance={"tool": "test", "seed": seed, "nested": {"a": [1, 2.5, None]}})
    return SplatAsset(splats=splats, motion=motion, metadata=md)


def offsets_tolerance(asset: SplatAsset) -> float:
    """Float32 rounding of means + offsets: a few ulps of the largest position."""
    baked = asset.baked_motion()
    big = float(np.abs(asset.splats.means).max() + np.abs(baked.offsets).max())
    return 4 * float(np.finfo(np.float32).eps) * max(big, 1.0)
