"""Motion regularisers of the paper's §4.2: TV-3D (temporal) and ARAP (spatial).

Both act on the deformed positions ``[T, N, 3]`` only; the canonical splats are constants.
"""

from __future__ import annotations

import torch


def tv_3d(positions: torch.Tensor) -> torch.Tensor:
    """Gaussian-trajectory total variation, exactly the paper's Eq. 10.

    ``L_TV-3D = 1/(N (T − 1)) Σ_{τ=1}^{T−1} Σ_i ‖x_{i,τ} − x_{i,τ−1}‖₁`` (the paper's inner sum
    runs "i = 0 … N", which would be N + 1 splats: we sum over the N splats there are).

    Args:
        positions: ``[T, N, 3]`` splat centres per frame, T ≥ 2.

    Returns:
        Scalar tensor.
    """
    if positions.ndim != 3 or positions.shape[-1] != 3 or positions.shape[0] < 2:
        raise ValueError(f"tv_3d: positions shape {tuple(positions.shape)}: expected [T ≥ 2, N, 3]")
    t, n = positions.shape[0], positions.shape[1]
    return (positions[1:] - positions[:-1]).abs().sum() / (n * (t - 1))


def knn_indices(points: torch.Tensor, k: int, chunk: int = 4096) -> torch.Tensor:
    """Indices of the k nearest other points of every point (Euclidean, ties by index).

    Args:
        points: ``[N, 3]``.
        k: neighbours per point, 1 ≤ k < N.
        chunk: rows of the distance matrix computed at once (bounds memory to chunk × N).

    Returns:
        ``[N, k]`` long tensor; row i never contains i.
    """
    n = points.shape[0]
    if not 1 <= int(k) < n:
        raise ValueError(f"knn_indices: k {k!r}: must be between 1 and N − 1 = {n - 1}")
    out = []
    with torch.no_grad():
        for start in range(0, n, chunk):
            block = points[start : start + chunk]
            d = torch.cdist(block, points)
            rows = torch.arange(block.shape[0], device=points.device)
            d[rows, rows + start] = float("inf")
            out.append(torch.topk(d, int(k), dim=1, largest=False).indices)
    return torch.cat(out)


def kabsch_rotations(source: torch.Tensor, target: torch.Tensor, weights: torch.Tensor | None = None) -> torch.Tensor:
    """Batched optimal rotations R minimising ``Σ_k w_k ‖target_k − R source_k‖²`` (Kabsch, via SVD).

    Args:
        source: ``[B, K, 3]`` edge vectors in the reference configuration.
        target: ``[B, K, 3]`` the same edges deformed.
        weights: ``[B, K]`` or None (all ones).

    Returns:
        ``[B, 3, 3]`` proper rotations (det +1).
    """
    w = torch.ones(source.shape[:2], dtype=source.dtype, device=source.device) if weights is None else weights
    cov = torch.einsum("bk,bki,bkj->bij", w, source, target)  # H = Σ w q pᵀ
    u, _, vh = torch.linalg.svd(cov)
    v = vh.transpose(-1, -2)
    det = torch.det(v @ u.transpose(-1, -2))
    d = torch.ones_like(cov[:, 0])
    d[:, 2] = torch.sign(det) + (det == 0).to(det)  # sign 0 (degenerate) counts as +1
    return v @ torch.diag_embed(d) @ u.transpose(-1, -2)


class ARAPRegularizer:
    """As-rigid-as-possible energy over canonical k-nearest neighbourhoods (the paper's Eq. 11).

    ``L = Σ_j Σ_τ Σ_{k∈N_j} w_jk ‖(p_j^τ − p_k^τ) − R_j^τ (p_j^c − p_k^c)‖²``, with
    ``w_jk = 1/|N_j|`` and the sum over j replaced by the mean over a random subset of
    ``subset`` splats and the sum over τ by the mean over frames, so the value is an unbiased
    estimate of the paper's sum divided by N·T and its weight does not depend on N, T or the
    subset. ``R_j^τ`` is the Kabsch rotation of j's neighbourhood, computed without gradient and
    held fixed within the step (the "local" step of ARAP's local/global alternation).

    Args:
        canonical: ``[N, 3]`` canonical centres (neighbours are computed once, here).
        neighbours: k nearest neighbours per splat.
        subset: splats evaluated per call (0 or ≥ N: all of them).
    """

    def __init__(self, canonical: torch.Tensor, neighbours: int = 8, subset: int = 2048) -> None:
        self.canonical = canonical.detach()
        k = min(int(neighbours), canonical.shape[0] - 1)
        self.neighbours = knn_indices(self.canonical, k)
        self.subset = int(subset)

    def _anchors(self, generator: torch.Generator | None) -> torch.Tensor:
        n = self.canonical.shape[0]
        if self.subset <= 0 or self.subset >= n:
            return torch.arange(n, device=self.canonical.device)
        perm = torch.randperm(n, generator=generator, device=generator.device if generator is not None else "cpu")
        return perm[: self.subset].to(self.canonical.device)

    def __call__(self, positions: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """The ARAP energy of ``positions`` ``[T, N, 3]`` (scalar, differentiable in positions)."""
        if positions.ndim != 3 or positions.shape[1:] != self.canonical.shape:
            raise ValueError(
                f"ARAP: positions shape {tuple(positions.shape)}: expected [T, {self.canonical.shape[0]}, 3]"
            )
        j = self._anchors(generator)
        nb = self.neighbours[j]  # [M, K]
        rest = self.canonical[j][:, None, :] - self.canonical[nb]  # [M, K, 3]  p_j^c − p_k^c
        moved = positions[:, j][:, :, None, :] - positions[:, nb]  # [T, M, K, 3]  p_j^τ − p_k^τ
        t, m, k = moved.shape[0], moved.shape[1], moved.shape[2]
        with torch.no_grad():
            src = rest[None].expand(t, m, k, 3).reshape(t * m, k, 3)
            rot = kabsch_rotations(src, moved.detach().reshape(t * m, k, 3)).reshape(t, m, 3, 3)
        predicted = torch.einsum("tmij,mkj->tmki", rot, rest)
        return ((moved - predicted) ** 2).sum(-1).mean(-1).mean()
