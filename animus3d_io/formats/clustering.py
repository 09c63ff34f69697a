"""Codebooks for quantising writers, in numpy: a 1-D codebook (256 levels) and k-means palettes.

A SOG file stores scales, DC colours and the SH palette as 8-bit indices into 256-entry
codebooks, and the higher SH bands as 16-bit labels into a palette of up to 65,536 vectors. How
the codebooks are found is the writer's choice (the format stores only the result); these are ours:

- :func:`codebook_1d`: the sorted values cut into k runs of equal width in a blend of rank and value,
  each entry the mean of its run: one sort, no iterations, and a bound on the error of every value,
  ``(max − min)/128`` for 256 entries. A set with no more than k distinct values is stored exactly.
- :func:`kmeans`: Lloyd's algorithm on ``[N, D]`` points, seeded with k distinct points drawn by a
  seeded generator (so the same input gives the same file), a bounded number of iterations, and
  empty clusters re-seeded with the points farthest from their centroid. For large N·k it runs in
  two levels (√k coarse clusters, then each split in proportion to its size), which keeps the
  cost near N·√k·D per iteration instead of N·k·D; the labels then index the concatenated
  sub-palettes. The fine level iterates every coarse group at once (batched matrix products over
  groups of similar size), so it costs a few numpy calls per iteration, not a Python loop over groups.
  Distances come from one matrix product of ``[x, 1]`` rows against ``[−2c, |c|²]`` rows.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from ..progress import progress

ROW_BUDGET = 1 << 22
"""Distances computed at once in an assignment pass (rows × clusters), to bound memory."""

FLAT_LIMIT = 1 << 28
"""Above this N·k, :func:`kmeans` clusters in two levels."""


# -------------------------------------------------------------------------------------------- 1-D
BLEND = 0.5
"""Weight of the rank in the position :func:`codebook_1d` cuts into equal intervals (the rest is the value)."""


def codebook_1d(values: np.ndarray, k: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """A k-entry codebook for ``values`` and each value's nearest entry.

    Each sorted value gets the position ``BLEND·rank/M + (1 − BLEND)·(v − min)/(max − min)``, a blend of
    its quantile and its place in the range; the positions are cut into k equal intervals and each
    entry is the mean of its interval's values (the interpolated value at its centre when empty).
    Dense regions get entries by rank, sparse tails by value, and since the value part alone moves a
    position by ``(1 − BLEND)/(max − min)`` per unit, every value lies within
    ``(max − min)/(k·(1 − BLEND))`` of an entry: ``(max − min)/128`` for k = 256. A set with no more than
    k distinct values is stored exactly.

    Args:
        values: any shape, finite numbers.
        k: codebook size (≤ 65,536; SOG uses 256).

    Returns:
        ``(codebook [k] float32 ascending, labels)``: labels have ``values``' shape (uint8 for
        k ≤ 256, else uint16) and index the float32 entry nearest each value. Unused entries repeat
        the last one.

    Raises:
        ValueError: a value is NaN or infinite (callers check their data first).
    """
    v = np.asarray(values, np.float64)
    flat = v.reshape(-1)
    if flat.size and not np.isfinite(flat).all():
        raise ValueError("codebook_1d: values must be finite")
    label_type = np.uint8 if k <= 256 else np.uint16
    if flat.size == 0:
        return np.zeros(k, np.float32), np.zeros(v.shape, label_type)
    ordered = np.sort(flat)
    distinct = np.unique(ordered)
    if distinct.size <= k:
        centres = distinct
    else:
        m, lo, span = ordered.size, ordered[0], ordered[-1] - ordered[0]
        position = BLEND * (np.arange(m) + 0.5) / m + (1.0 - BLEND) * (ordered - lo) / span
        cell = np.minimum((position * k).astype(np.int64), k - 1)
        counts = np.bincount(cell, minlength=k)
        sums = np.bincount(cell, weights=ordered, minlength=k)
        empty_fill = np.interp((np.arange(k) + 0.5) / k, position, ordered)
        centres = np.unique(np.where(counts > 0, sums / np.maximum(counts, 1), empty_fill))
    book = np.empty(k, np.float32)
    book[: centres.size] = centres
    book[centres.size :] = book[centres.size - 1]
    return book, nearest_1d(book, v).astype(label_type)


def nearest_1d(book: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values``' shape of int64 indices of the nearest entry of the ascending ``book`` [k]."""
    b = np.asarray(book, np.float64)
    mids = (b[:-1] + b[1:]) / 2
    return np.searchsorted(mids, np.asarray(values, np.float64), side="left").astype(np.int64)


# -------------------------------------------------------------------------------------------- N-D
def kmeans(
    points: np.ndarray, k: int, iterations: int = 10, seed: int = 0, desc: str = "k-means"
) -> tuple[np.ndarray, np.ndarray]:
    """Cluster ``points`` ``[N, D]`` into at most k clusters.

    Args:
        points: finite values.
        k: the largest palette wanted (≥ 1).
        iterations: Lloyd iterations (each level of a two-level run gets this many).
        seed: the seed of the generator that picks the first centroids.
        desc: the progress bar's label (shown when the work takes more than a second).

    Returns:
        ``(centroids [k', D] float32, labels [N] int64)``, k' ≤ k: with N ≤ k every point is its own
        centroid (exact).
    """
    p = np.ascontiguousarray(points, np.float32)
    n = p.shape[0]
    if k < 1:
        raise ValueError(f"kmeans: k = {k} must be ≥ 1")
    if n <= k:
        return p.copy(), np.arange(n, dtype=np.int64)
    if n * k <= FLAT_LIMIT or k <= 64:
        steps = progress(range(iterations), desc=desc, total=iterations)
        return _lloyd(p, k, steps, np.random.default_rng(seed))
    return _two_level(p, k, iterations, seed, desc)


def _augmented(points: np.ndarray) -> np.ndarray:
    """``[x, 1]`` rows ``[N, D + 1]`` float32: one matrix product then gives ``|c|² − 2x·c`` (:func:`_assign`)."""
    out = np.empty((points.shape[0], points.shape[1] + 1), np.float32)
    out[:, :-1] = points
    out[:, -1] = 1.0
    return out


def _centroid_rows(centroids: np.ndarray) -> np.ndarray:
    """``[−2c, |c|²]`` rows ``[k, D + 1]`` float32 of the centroids: ``[x, 1] · [−2c, |c|²] = |x − c|² − |x|²``."""
    out = np.empty((centroids.shape[0], centroids.shape[1] + 1), np.float32)
    np.multiply(centroids, -2.0, out=out[:, :-1])
    out[:, -1] = np.einsum("ij,ij->i", centroids, centroids)
    return out


def _assign(points: np.ndarray, centroids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(labels [N] int64, squared distance [N] float32)`` of each point's nearest centroid.

    One matrix product per block of rows (:data:`ROW_BUDGET` distances), on rows ``[x, 1]`` against
    ``[−2c, |c|²]``: it gives ``|x − c|² − |x|²`` directly, with no pass over the distance matrix but the
    ``argmin``; ``|x|²`` is added back for the nearest only.
    """
    n, k = points.shape[0], centroids.shape[0]
    labels = np.empty(n, np.int64)
    dist = np.empty(n, np.float32)
    rows_c = _centroid_rows(centroids).T.copy()  # [D + 1, k]
    rows = max(1, ROW_BUDGET // max(k, 1))
    for start in range(0, n, rows):
        block = points[start : start + rows]
        d = _augmented(block) @ rows_c
        best = np.argmin(d, axis=1)
        labels[start : start + rows] = best
        p_sq = np.einsum("ij,ij->i", block, block)
        dist[start : start + rows] = np.maximum(np.take_along_axis(d, best[:, None], axis=1)[:, 0] + p_sq, 0.0)
    return labels, dist


def _update(
    points: np.ndarray,
    columns: np.ndarray,
    labels: np.ndarray,
    dist: np.ndarray,
    centroids: np.ndarray,
    groups: list[tuple[int, int, int, int]],
) -> None:
    """One Lloyd update of ``centroids`` [K, D] in place: each the mean of its points.

    ``columns`` is ``points.T``, contiguous (``bincount`` reads each coordinate three times as fast so).
    ``groups``: ``(first point, end, first centroid, end)`` of independent clusterings (one for a flat run);
    an empty cluster is re-seeded with the point of its group farthest from its centroid (then the next).
    """
    k, d = centroids.shape
    counts = np.bincount(labels, minlength=k)
    sums = np.empty((k, d), np.float64)
    for j in range(d):
        sums[:, j] = np.bincount(labels, weights=columns[j], minlength=k)
    filled = counts > 0
    centroids[filled] = (sums[filled] / counts[filled, None]).astype(np.float32)
    if filled.all():
        return
    for p0, p1, c0, c1 in groups:
        empty = np.flatnonzero(~filled[c0:c1]) + c0
        if empty.size:  # the points farthest from their centroid start the empty clusters
            far = np.argsort(-dist[p0:p1], kind="stable")[: empty.size] + p0
            centroids[empty[: far.size]] = points[far]


def _drop_unused(centroids: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    used = np.unique(labels)  # drop centroids no point chose
    remap = np.full(centroids.shape[0], -1, np.int64)
    remap[used] = np.arange(used.size)
    return centroids[used], remap[labels]


def _lloyd(points: np.ndarray, k: int, steps: Iterable[int], rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    n = points.shape[0]
    centroids = points[np.sort(rng.choice(n, size=k, replace=False))].copy()
    columns = np.ascontiguousarray(points.T)
    for _ in steps:
        labels, dist = _assign(points, centroids)
        _update(points, columns, labels, dist, centroids, [(0, n, 0, k)])
    labels, _ = _assign(points, centroids)
    return _drop_unused(centroids, labels)


def _split(sizes: np.ndarray, k: int) -> np.ndarray:
    """Sub-palette sizes, proportional to ``sizes`` (largest remainder), each in 1..size, summing to ≤ k."""
    share = sizes / sizes.sum() * k
    out = np.maximum(np.floor(share).astype(np.int64), 1)
    spare = k - int(out.sum())
    if spare > 0:
        order = np.argsort(-(share - np.floor(share)), kind="stable")
        out[order[:spare]] += 1
    return np.minimum(out, sizes)


BATCH_DISTANCES = 1 << 24
"""Distances computed at once by the batched fine level of :func:`_two_level` (groups × rows × centroids)."""


def _two_level(points: np.ndarray, k: int, iterations: int, seed: int, desc: str) -> tuple[np.ndarray, np.ndarray]:
    """Coarse clusters of the points, then each split by k-means of its own, all groups at once.

    The fine level runs Lloyd's iterations on every coarse group together: the groups, sorted by size, are
    stacked in batches padded to their largest member, and one batched matrix product per batch gives every
    point's distances to its own group's centroids (padding centroids sit at a huge distance). Each group is
    seeded as a run of its own would be (its own generator, ``[seed, g]``), keeps its own empty-cluster rule,
    and its unused centroids are dropped; the labels index the concatenated sub-palettes, group by group. A
    group with no more points than its budget keeps every point as its own centroid (exact).
    """
    coarse_k = int(math.isqrt(k - 1)) + 1
    rng = np.random.default_rng(seed)
    _, coarse = _lloyd(points, coarse_k, progress(range(iterations), desc=f"{desc} (coarse)"), rng)
    members = np.argsort(coarse, kind="stable")
    sizes = np.bincount(coarse)
    starts = np.concatenate([[0], np.cumsum(sizes)])
    budget = _split(sizes, k)
    grouped = points[members]  # the points group by group
    offsets = np.concatenate([[0], np.cumsum(budget)])
    centroids = np.zeros((int(offsets[-1]), points.shape[1]), np.float32)
    base = np.empty(grouped.shape[0], np.int64)  # the labels of the groups that need no clustering
    spans = []  # (first point, end, first centroid, end) of every group that is clustered
    for g in range(sizes.size):
        p0, p1, c0, c1 = int(starts[g]), int(starts[g + 1]), int(offsets[g]), int(offsets[g + 1])
        if p1 - p0 <= c1 - c0:  # no more points than its budget: each point its own centroid (exact)
            centroids[c0 : c0 + p1 - p0] = grouped[p0:p1]
            base[p0:p1] = np.arange(c0, c0 + p1 - p0)
            continue
        pick = np.sort(np.random.default_rng([seed, g]).choice(p1 - p0, size=c1 - c0, replace=False))
        centroids[c0:c1] = grouped[p0 + pick]
        spans.append((p0, p1, c0, c1))
    batches = _batches(grouped, spans)
    squares = np.einsum("ij,ij->i", grouped, grouped)
    columns = np.ascontiguousarray(grouped.T)
    for _ in progress(range(iterations), desc=desc, total=iterations):
        labels, dist = _assign_batched(batches, centroids, spans, squares, base)
        _update(grouped, columns, labels, dist, centroids, spans)
    labels, _ = _assign_batched(batches, centroids, spans, squares, base)
    out = np.empty_like(labels)
    out[members] = labels
    return _drop_unused(centroids, out)


def _batches(grouped: np.ndarray, spans: list[tuple[int, int, int, int]]) -> list[tuple[list[int], np.ndarray]]:
    """The clustered groups in batches of similar sizes: ``(indices into spans, rows [B, rows, D + 1])`` each.

    Rows are ``[x, 1]`` (:func:`_augmented`); a padding row is all zeros and is ignored when labels are gathered.
    """
    order = sorted(range(len(spans)), key=lambda g: (spans[g][1] - spans[g][0], g), reverse=True)
    out = []
    at = 0
    while at < len(order):
        rows = spans[order[at]][1] - spans[order[at]][0]  # the largest of this batch
        width = max(spans[g][3] - spans[g][2] for g in order[at:])
        count = max(1, BATCH_DISTANCES // max(1, rows * width))
        chosen = order[at : at + count]
        stacked = np.zeros((len(chosen), rows, grouped.shape[1] + 1), np.float32)
        for b, g in enumerate(chosen):
            p0, p1 = spans[g][:2]
            stacked[b, : p1 - p0] = _augmented(grouped[p0:p1])
        out.append((chosen, stacked))
        at += count
    return out


HUGE = float(np.finfo(np.float32).max) / 4
"""The ``|c|²`` term of a padding centroid: never the nearest, and no overflow when a real row's term is added."""


def _assign_batched(
    batches: list[tuple[list[int], np.ndarray]],
    centroids: np.ndarray,
    spans: list[tuple[int, int, int, int]],
    squares: np.ndarray,
    base: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """``(labels [N], squared distance [N])``: each point's nearest centroid among its own group's.

    Labels are global centroid indices; ``squares`` holds ``|x|²`` of the grouped points, ``base`` the labels
    of the points outside ``spans`` (their distance is 0).
    """
    labels = base.copy()
    dist = np.zeros(squares.shape[0], np.float32)
    rows_c = _centroid_rows(centroids)  # [K, D + 1]
    for chosen, stacked in batches:
        width = max(spans[g][3] - spans[g][2] for g in chosen)
        cents = np.zeros((len(chosen), stacked.shape[2], width), np.float32)  # [B, D + 1, width]
        cents[:, -1, :] = HUGE  # padding centroids
        for b, g in enumerate(chosen):
            c0, c1 = spans[g][2:]
            cents[b, :, : c1 - c0] = rows_c[c0:c1].T
        d = np.matmul(stacked, cents)  # [B, rows, width]: |x − c|² − |x|²
        best = np.argmin(d, axis=2)
        near = np.take_along_axis(d, best[..., None], axis=2)[..., 0]
        for b, g in enumerate(chosen):
            p0, p1, c0, _ = spans[g]
            labels[p0:p1] = best[b, : p1 - p0] + c0
            dist[p0:p1] = np.maximum(near[b, : p1 - p0] + squares[p0:p1], 0.0)
    return labels, dist
