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
renormalised. The one exception: the canonical quaternions of an asset whose motion is not baked
(a motion field, wrapped in :class:`TransformedMotion`) may come out as ``−(q_M ⊗ q)``, the sign
the wrapped field needs (see :class:`TransformedMotion`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..asset import SplatAsset
from ..errors import Problem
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
    return _apply_quat_left(quats, _quat_left_matrix(rotation))


def _apply_quat_left(quats: np.ndarray, left: np.ndarray) -> np.ndarray:
    """``[..., 4]`` float32 ``left @ q`` for a ``[4, 4]`` orthogonal ``left`` (a quaternion product)."""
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
    return _map_baked(motion, sim.scale * sim.rotation, _quat_left_matrix(sim.rotation), sim.scale)


def untransform_baked(motion: BakedMotion, sim: Similarity) -> BakedMotion:
    """Every baked frame mapped back through ``sim``: the exact inverse of :func:`transform_baked`.

    Unlike ``transform_baked(motion, sim.inverse())`` it undoes the quaternion product with the
    conjugate of the very quaternion :func:`transform_baked` uses, so quaternions come back with
    their sign (for a 180° turn ``q_M`` and ``q_{M⁻¹}`` are both ``(0, 1, 0, 0)``, whose product is −1).

    Args:
        motion: T frames of N splats in ``sim``'s target frame.
        sim: the similarity the frames were mapped by.

    Returns:
        The ``[T, N, …]`` frames in ``sim``'s source frame.
    """
    inv = sim.inverse()
    return _map_baked(motion, inv.scale * inv.rotation, _quat_left_matrix(sim.rotation).T, inv.scale)


def _map_baked(motion: BakedMotion, linear: np.ndarray, left: np.ndarray, scale: float) -> BakedMotion:
    """Offsets by the ``[3, 3]`` ``linear``, quats by the ``[4, 4]`` ``left`` product, σ times ``scale``."""
    t, n = motion.offsets.shape[:2]
    offsets = _apply_points(motion.offsets.reshape(t * n, 3), linear, None).reshape(t, n, 3)
    return BakedMotion(
        times=motion.times,
        offsets=offsets,
        quats=None if motion.quats is None else _apply_quat_left(motion.quats, left),
        scales=None if motion.scales is None else _scaled(motion.scales, scale),
        opacities=motion.opacities,
    )


@dataclass(frozen=True, eq=False)
class _Pose:
    """The attributes of N splats that a motion moves (float32): ``means [N, 3]``, ``quats [N, 4]``,
    ``scales [N, 3]``, ``opacities [N]``. Holds the arrays themselves, not copies."""

    means: np.ndarray
    quats: np.ndarray
    scales: np.ndarray
    opacities: np.ndarray

    @staticmethod
    def of(splats: Splats) -> _Pose:
        """The pose arrays of ``splats`` (not copied)."""
        return _Pose(splats.means, splats.quats, splats.scales, splats.opacities)

    def matches(self, splats: Splats) -> bool:
        """True when ``splats`` holds exactly these values, bit for bit."""
        for mine, theirs in zip(self.arrays(), _Pose.of(splats).arrays()):
            if mine is theirs:
                continue
            if mine.shape != theirs.shape or not np.array_equal(mine.view(np.uint32), theirs.view(np.uint32)):
                return False
        return True

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(means, quats, scales, opacities)``."""
        return self.means, self.quats, self.scales, self.opacities

    def applied_to(self, splats: Splats) -> Splats:
        """``splats`` with these attributes (SH and extras kept)."""
        return splats.replace(means=self.means, quats=self.quats, scales=self.scales, opacities=self.opacities)


@dataclass(frozen=True, eq=False)
class _Pin:
    """The canonical splats a wrapped motion was made for (``inner``), and the asset canonical
    splats they became through the wrapper's similarity (``outer``)."""

    inner: _Pose
    outer: _Pose


@dataclass(frozen=True, eq=False, repr=False)
class TransformedMotion:
    """A non-baked motion (e.g. a motion field) authored in another frame, seen through ``sim``.

    ``inner`` is defined for canonical splats in its own frame. Baking or sampling maps the asset's
    canonical splats back into that frame (:meth:`inner_canonical`), runs ``inner`` and maps the
    result forward by :attr:`sim`, so the field itself is never altered (writers that can store a
    field store ``inner`` plus :attr:`sim`).

    Invariant: the asset's canonical quaternions are ``q_M ⊗ q`` for the inner canonical
    quaternions ``q``, with ``q_M`` the quaternion :func:`transform_quats` uses for
    ``sim.rotation``, sign included. :func:`convert_frame` and :func:`transform_asset` keep it
    through any chain of changes (the product of each step's quaternion can be −q_M, e.g. two 180°
    turns; they negate the canonical quaternions then), and a file that stores the canonical
    splats plus ``sim``'s matrix keeps it too. That is what lets the inner motion see the sign it
    was made for: a motion field adds Δq to q before normalising, and −q + Δq is a different
    rotation than q + Δq.

    Every member of the :class:`~animus3d_io.motion.Motion` protocol is forwarded to the inner
    motion (time is unchanged by a similarity). To reach a motion field behind the wrapper, use
    :func:`animus3d_io.field.field_view`.

    Attributes:
        inner: the wrapped motion.
        sim: the similarity from the inner motion's frame to this asset's frame.
        pin: set by :func:`convert_frame` and :func:`transform_asset`: the exact canonical splats
            ``inner`` was made for and the asset canonical splats they became. While the asset's
            canonical splats are those, bit for bit, ``inner`` is given the pinned ones, so no
            rounding of a non-180° turn, a scale or a shift reaches it; otherwise they are mapped back.
    """

    inner: Motion
    sim: Similarity
    pin: _Pin | None = field(default=None, repr=False)

    @property
    def kind(self) -> str:
        """The wrapped motion's kind."""
        return self.inner.kind

    def __repr__(self) -> str:
        return f"TransformedMotion({self.inner!r}, seen through a frame change)"

    @property
    def time_range(self) -> tuple[float, float]:
        """The inner motion's ``(start, end)`` seconds (a similarity keeps time)."""
        return self.inner.time_range

    @property
    def changing(self) -> tuple[str, ...]:
        """The inner motion's animated attribute names (a similarity keeps them)."""
        return self.inner.changing

    @property
    def nbytes(self) -> int:
        """Bytes held by the inner motion (the pinned canonical arrays are an asset's, not counted)."""
        return self.inner.nbytes

    def sample(self, t: float, canonical: Splats) -> Splats:
        """The splats at ``t`` seconds: the inner motion's own ``sample`` (a field is evaluated, not
        interpolated) on the canonical splats it sees, mapped by :attr:`sim`."""
        return self._sample(t, canonical)

    def _sample(self, t: float, canonical: Splats) -> Splats:
        inner_canonical = self.inner_canonical(canonical)
        moved = self.inner.sample(t, inner_canonical)
        sim = self.sim

        def mapped(name: str, forward: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
            value = getattr(moved, name)
            return getattr(canonical, name) if value is getattr(inner_canonical, name) else forward(value)

        return canonical.replace(
            means=mapped("means", lambda m: _apply_points(m, sim.scale * sim.rotation, sim.translation)),
            quats=mapped("quats", lambda q: transform_quats(q, sim.rotation)),
            scales=mapped("scales", lambda s: _scaled(s, sim.scale)),
            opacities=mapped("opacities", lambda a: a),
        )

    def inner_canonical(self, canonical: Splats) -> Splats:
        """The asset's canonical splats as the inner motion must see them, in its own frame.

        Args:
            canonical: the asset's N canonical splats (this asset's frame).

        Returns:
            N splats: the pinned ones when ``canonical`` is, bit for bit, what they became;
            otherwise ``canonical`` mapped back by the exact inverse of :attr:`sim` (quaternions by
            the conjugate of ``q_M``, so their sign is the one the inner motion was made for).
            SH and extras are passed unchanged: a motion moves splats and never reads their colour.
        """
        if self.pin is not None and self.pin.outer.matches(canonical):
            return self.pin.inner.applied_to(canonical)
        inv = self.sim.inverse()
        return canonical.replace(
            means=_apply_points(canonical.means, inv.scale * inv.rotation, inv.translation),
            quats=_apply_quat_left(canonical.quats, _quat_left_matrix(self.sim.rotation).T),
            scales=_scaled(canonical.scales, inv.scale),
        )

    def to_baked(self, canonical: Splats, times: np.ndarray | None = None) -> BakedMotion:
        """Bake the inner motion in its own frame, then map the frames by :attr:`sim`.

        Args:
            canonical: the asset's N canonical splats.
            times: ``[T]`` seconds, or None for the inner motion's own frames.

        Returns:
            ``[T, N, …]`` frames in this asset's frame.
        """
        return transform_baked(self.inner.to_baked(self.inner_canonical(canonical), times), self.sim)

    def validate(self, n: int) -> list[Problem]:
        """The inner motion's own checks."""
        return self.inner.validate(n)


def transform_motion(motion: Motion | None, sim: Similarity) -> Motion | None:
    """The motion mapped by ``sim``: baked frames directly, other motions wrapped (never baked).

    A wrapper made here holds no pin; :func:`convert_frame` and :func:`transform_asset`, which map
    the canonical splats too, are what keep the wrapper's invariant (see :class:`TransformedMotion`).
    """
    if motion is None:
        return None
    if isinstance(motion, BakedMotion):
        return transform_baked(motion, sim)
    if isinstance(motion, TransformedMotion):
        composed = Similarity.from_matrix(sim.matrix() @ motion.sim.matrix())
        return motion.inner if composed.is_identity else TransformedMotion(motion.inner, composed)
    return TransformedMotion(motion, sim)


def _transform_parts(splats: Splats, motion: Motion | None, sim: Similarity) -> tuple[Splats, Motion | None]:
    """The canonical splats and the motion of an asset, both mapped by ``sim``.

    When the motion is (or becomes) wrapped, the canonical quaternions are given the sign the new
    wrapper's invariant needs (``q_new ⊗ q_old⁻¹`` can be −q_step), and the new wrapper is pinned
    to the exact splats the inner motion was made for; when the wrapper unwraps, the canonical
    splats become those exact splats again.
    """
    out = transform_splats(splats, sim)
    new_motion = transform_motion(motion, sim)
    if motion is None or isinstance(motion, BakedMotion):
        return out, new_motion
    wrapped = motion if isinstance(motion, TransformedMotion) else None
    inner = motion if wrapped is None else wrapped.inner
    rewrapped = new_motion if isinstance(new_motion, TransformedMotion) and new_motion.inner is inner else None
    old_left = np.eye(4) if wrapped is None else _quat_left_matrix(wrapped.sim.rotation)
    new_left = np.eye(4) if rewrapped is None else _quat_left_matrix(rewrapped.sim.rotation)
    # new_left · old_leftᵀ is ± the step's own quaternion matrix; − means the step's sign is wrong
    if float(np.sum((new_left @ old_left.T) * _quat_left_matrix(sim.rotation))) < 0:
        out = out.replace(quats=-out.quats)
    if wrapped is None:
        pinned: _Pose | None = _Pose.of(splats)
    else:
        pin = wrapped.pin
        pinned = pin.inner if pin is not None and pin.outer.matches(splats) else None
    if pinned is None:
        return out, new_motion
    if rewrapped is not None:
        return out, TransformedMotion(rewrapped.inner, rewrapped.sim, _Pin(pinned, _Pose.of(out)))
    return pinned.applied_to(out), new_motion  # back in the inner motion's frame: its own splats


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
    splats, motion = _transform_parts(asset.splats, asset.motion, sim)
    return asset.replace(splats=splats, motion=motion)


def convert_frame(asset: SplatAsset, target: CoordinateFrame | str) -> SplatAsset:
    """The asset expressed in frame ``target`` (a pure function).

    Positions, quaternions and SH coefficients (every degree) of the canonical splats and of every
    baked frame are rotated, or mirrored when the two frames differ in handedness; the result's
    ``metadata.frame`` is ``target``. Converting to the asset's own frame returns an equal copy.
    A non-baked motion (a motion field) is wrapped in a :class:`TransformedMotion`, never altered.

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
    splats, motion = _transform_parts(asset.splats, asset.motion, Similarity(rotation=m))
    return asset.replace(splats=splats, motion=motion, metadata=md)
