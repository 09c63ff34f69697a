"""Pure functions that move an asset into another coordinate frame, or through a similarity.

A similarity ``x ↦ s·M·x + t`` (``M`` orthogonal, ``s > 0``) acts on a Gaussian splat as

- means: ``μ' = s M μ + t``; baked offsets: ``δ' = s M δ`` (no translation);
- scales: ``σ' = s σ``;
- orientations: the covariance ``Σ = R S² Rᵀ`` (``R`` the splat's rotation) must become
  ``Σ' = s² M Σ Mᵀ``. For a proper ``M`` (det +1) that is the rotation ``M R``, i.e. the quaternion
  ``q' = q_M ⊗ q``. For a **mirror** (det −1) ``M R`` is not a rotation and no quaternion can
  express it. But a Gaussian is symmetric under ``x ↦ −x``, so ``M Σ Mᵀ = (−M) Σ (−M)ᵀ`` and
  ``R' = (−M) R`` *is* a proper rotation (det(−M) = +1 in 3-D): we store ``q' = q_{−M} ⊗ q``
  with unchanged σ, and the covariance matches ``s² M Σ Mᵀ`` exactly. The only thing a
  quaternion loses is the handedness of the local axes, which a Gaussian does not have;
- SH coefficients: rotated (and, for a mirror, parity-flipped) exactly by
  :func:`~animus3d_io.transforms.sh_rotation.rotate_sh`, so that colour seen along ``M d`` after
  equals colour seen along ``d`` before;
- opacities: unchanged.

Output quaternions are ``q_M ⊗ q`` without sign canonicalisation (q and −q are the same
rotation). For 180° turns about an axis (most frame changes) that product only permutes and
negates components, which is done exactly in float32; otherwise it is computed in float64 and
renormalised.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..asset import SplatAsset
from ..frame import CoordinateFrame, as_frame
from ..motion import BakedMotion, Motion
from ..quaternions import matrix_to_quat, quat_multiply
from ..splats import Splats
from .sh_rotation import ORTHOGONAL_TOLERANCE, check_orthogonal, rotate_sh
from .signed import SignedPermutation, signed_permutation


@dataclass(frozen=True)
class Similarity:
    """``x ↦ scale · rotation · x + translation`` with an orthogonal ``rotation`` (det ±1).

    Attributes:
        rotation: ``[3, 3]`` float64 orthogonal matrix.
        scale: uniform factor s > 0.
        translation: ``[3]`` float64.
    """

    rotation: np.ndarray
    scale: float = 1.0
    translation: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        object.__setattr__(self, "rotation", np.asarray(self.rotation, dtype=np.float64).reshape(3, 3))
        object.__setattr__(self, "scale", float(self.scale))
        object.__setattr__(self, "translation", np.asarray(self.translation, dtype=np.float64).reshape(3))
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"similarity scale {self.scale!r}: must be a positive number")

    @staticmethod
    def from_matrix(matrix: np.ndarray) -> Similarity:
        """Decompose a ``[4, 4]`` (column-vector convention, ``p' = A p``) or ``[3, 3]`` matrix.

        Raises:
            ValueError: the matrix is not a similarity (shear, non-uniform scale, projective row).
        """
        a = np.asarray(matrix, dtype=np.float64)
        if a.shape == (3, 3):
            a = np.block([[a, np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]])
        if a.shape != (4, 4) or not np.all(np.isfinite(a)):
            raise ValueError(f"transform matrix: expected a finite [4, 4] matrix, got shape {a.shape}")
        if np.max(np.abs(a[3] - [0, 0, 0, 1])) > 1e-12:
            raise ValueError(f"transform matrix: last row {a[3].tolist()} must be [0, 0, 0, 1] (column vectors)")
        lin = a[:3, :3]
        det = float(np.linalg.det(lin))
        if not abs(det) > 0:
            raise ValueError("transform matrix: the 3×3 part is singular (det 0)")
        s = abs(det) ** (1.0 / 3.0)
        rot = lin / s
        err = float(np.max(np.abs(rot.T @ rot - np.eye(3))))
        if err > ORTHOGONAL_TOLERANCE * 10:
            raise ValueError(
                f"transform matrix: not a similarity (rotation × uniform scale); max |RᵀR − I| = {err:.3g}. "
                "Gaussian splats with SH cannot be sheared or scaled non-uniformly exactly"
            )
        return Similarity(rotation=rot, scale=s, translation=a[:3, 3].copy())

    def matrix(self) -> np.ndarray:
        """The ``[4, 4]`` float64 matrix."""
        out = np.eye(4)
        out[:3, :3] = self.scale * self.rotation
        out[:3, 3] = self.translation
        return out

    def inverse(self) -> Similarity:
        """The inverse similarity."""
        rt = self.rotation.T
        return Similarity(rotation=rt, scale=1.0 / self.scale, translation=-(rt @ self.translation) / self.scale)

    @property
    def is_identity(self) -> bool:
        """True when the map does nothing (to 1e-12)."""
        return bool(np.allclose(self.matrix(), np.eye(4), rtol=0, atol=1e-12))


def transform_quats(quats: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Orientations after an orthogonal change ``M`` (see the module docstring for mirrors).

    Args:
        quats: ``[..., 4]`` unit quaternions (w, x, y, z).
        rotation: ``[3, 3]`` orthogonal M, det ±1.

    Returns:
        ``[..., 4]`` float32 unit quaternions of ``M R`` (det +1) or ``(−M) R`` (det −1).
    """
    left = _quat_left_matrix(rotation)
    q = np.asarray(quats)
    signed = signed_permutation(left)
    if signed is not None:
        # 180° turns about an axis permute and negate components: exact, stays unit
        return _signed_columns(q, *signed)
    out = np.asarray(q, dtype=np.float64).reshape(-1, 4) @ left.T
    out /= np.linalg.norm(out, axis=-1, keepdims=True)
    return out.reshape(q.shape).astype(np.float32)


def _quat_left_matrix(rotation: np.ndarray) -> np.ndarray:
    """``[4, 4]`` L with ``q_M ⊗ q = L @ q`` (M replaced by −M for a mirror)."""
    m = check_orthogonal(rotation, "rotation")
    proper = m if np.linalg.det(m) > 0 else -m
    qm = matrix_to_quat(proper)
    return quat_multiply(qm, np.eye(4)).T


_XYZW = np.array([1, 2, 3, 0])


def transform_quats_xyzw(quats: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """:func:`transform_quats` with the result reordered to x, y, z, w (glTF's order), bit for bit.

    For axis-aligned changes (every frame change) the reorder is folded into the signed
    permutation, so it is one pass over the quaternions instead of two.

    Args:
        quats: ``[..., 4]`` unit quaternions (w, x, y, z).
        rotation: ``[3, 3]`` orthogonal M, det ±1.

    Returns:
        ``[..., 4]`` float32 (x, y, z, w).
    """
    signed = signed_permutation(_quat_left_matrix(rotation))
    if signed is None:
        return np.take(transform_quats(quats, rotation), _XYZW, axis=-1)
    perm, signs = signed
    return _signed_columns(quats, perm[_XYZW], signs[_XYZW])


def _signed_columns(values: np.ndarray, perm: np.ndarray, signs: np.ndarray) -> np.ndarray:
    """``out[..., i] = signs[i] · values[..., perm[i]]`` in float32 (exact; see :mod:`.signed`)."""
    return SignedPermutation(perm, signs)(values)


def _scaled(values: np.ndarray, scale: float) -> np.ndarray:
    """``values · scale`` (float64 inside, float32 out); a plain copy when ``scale`` is 1."""
    if scale == 1.0:
        return np.array(values, dtype=np.float32)
    return (values.astype(np.float64) * scale).astype(np.float32)


def _apply_points(points: np.ndarray, linear: np.ndarray, translation: np.ndarray | None) -> np.ndarray:
    """``[M, 3]`` points mapped by ``linear`` (+ ``translation``), float64 inside, float32 out."""
    p = np.asarray(points)
    signed = signed_permutation(linear)
    no_shift = translation is None or not np.any(translation)
    if signed is not None and no_shift:
        return _signed_columns(p, *signed)  # exact: a signed permutation of float32 values
    p64 = p.astype(np.float64)
    out = p64[:, 0:1] * linear[:, 0] + p64[:, 1:2] * linear[:, 1] + p64[:, 2:3] * linear[:, 2]
    if not no_shift:
        out += translation
    return out.astype(np.float32)


def transform_splats(splats: Splats, sim: Similarity) -> Splats:
    """The splats mapped by ``sim`` (means, quats, scales, SH); extras are kept unchanged."""
    lin = sim.scale * sim.rotation
    return splats.replace(
        means=_apply_points(splats.means, lin, sim.translation),
        quats=transform_quats(splats.quats, sim.rotation),
        scales=_scaled(splats.scales, sim.scale),
        sh=rotate_sh(splats.sh, sim.rotation),
    )


def transform_baked(motion: BakedMotion, sim: Similarity) -> BakedMotion:
    """Every baked frame mapped by ``sim``: offsets rotated and scaled, quats rotated, σ scaled."""
    lin = sim.scale * sim.rotation
    t, n = motion.offsets.shape[:2]
    offsets = _apply_points(motion.offsets.reshape(t * n, 3), lin, None).reshape(t, n, 3)
    return BakedMotion(
        times=motion.times,
        offsets=offsets,
        quats=None if motion.quats is None else transform_quats(motion.quats, sim.rotation),
        scales=None if motion.scales is None else _scaled(motion.scales, sim.scale),
        opacities=motion.opacities,
    )


@dataclass(frozen=True, eq=False)
class TransformedMotion:
    """A non-baked motion (e.g. a motion field) authored in another frame, seen through ``sim``.

    ``inner`` is defined for canonical splats ``sim⁻¹(canonical)``; baking maps the canonical
    splats back, bakes ``inner`` and maps the frames forward, so the field itself is never
    altered (writers that can store a field store ``inner`` plus :attr:`sim`).

    Attributes:
        inner: the wrapped motion.
        sim: the similarity from the inner motion's frame to this asset's frame.
    """

    inner: Motion
    sim: Similarity

    @property
    def kind(self) -> str:
        """The wrapped motion's kind."""
        return self.inner.kind

    def to_baked(self, canonical: Splats, times: np.ndarray | None = None) -> BakedMotion:
        """Bake the inner motion in its own frame, then map the frames by :attr:`sim`."""
        inner_canonical = transform_splats(canonical, self.sim.inverse())
        return transform_baked(self.inner.to_baked(inner_canonical, times), self.sim)

    def validate(self, n: int) -> list:
        """The inner motion's own checks, if it has any."""
        check = getattr(self.inner, "validate", None)
        return [] if check is None else list(check(n))


def transform_motion(motion: Motion | None, sim: Similarity) -> Motion | None:
    """The motion mapped by ``sim``: baked frames directly, other motions wrapped (never baked)."""
    if motion is None:
        return None
    if isinstance(motion, BakedMotion):
        return transform_baked(motion, sim)
    if isinstance(motion, TransformedMotion):
        composed = Similarity.from_matrix(sim.matrix() @ motion.sim.matrix())
        return motion.inner if composed.is_identity else TransformedMotion(motion.inner, composed)
    return TransformedMotion(motion, sim)


def transform_asset(asset: SplatAsset, matrix: np.ndarray) -> SplatAsset:
    """The asset mapped by a similarity (rotation or mirror × uniform scale + translation).

    Args:
        asset: any asset; its metadata (frame included) is kept, since the map is expressed in
            the asset's own frame (e.g. a USD parent xform).
        matrix: ``[4, 4]`` column-vector matrix (``p' = A p``), or ``[3, 3]``.

    Returns:
        A new asset; the input is not modified.

    Raises:
        ValueError: ``matrix`` is not a similarity.
    """
    sim = Similarity.from_matrix(matrix)
    return asset.replace(
        splats=transform_splats(asset.splats, sim),
        motion=transform_motion(asset.motion, sim),
    )


def convert_frame(asset: SplatAsset, target: CoordinateFrame | str) -> SplatAsset:
    """The asset expressed in frame ``target`` (a pure function).

    Positions, quaternions and SH coefficients (every degree) of the canonical splats and of every
    baked frame are rotated, or mirrored when the two frames differ in handedness; the result's
    ``metadata.frame`` is ``target``. Converting to the asset's own frame returns an equal copy.

    Args:
        asset: the asset, whose ``metadata.frame`` says what its axes mean.
        target: a :class:`~animus3d_io.frame.CoordinateFrame` or a code such as ``"RUB"``.
    """
    target = as_frame(target)
    source = asset.metadata.frame
    md = asset.metadata.replace(frame=target)
    if source.code == target.code:
        return asset.replace(metadata=md)
    m = source.matrix_to(target)
    sim = Similarity(rotation=m)
    return asset.replace(
        splats=transform_splats(asset.splats, sim),
        motion=transform_motion(asset.motion, sim),
        metadata=md,
    )
