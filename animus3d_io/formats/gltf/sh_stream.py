"""The SH block and the COLOR_0 fallback of one primitive, produced in one cache-resident pass.

The SH coefficients are the largest array of an asset (192 bytes a splat at degree 3). While the
GLB is written they stream chunk by chunk: each chunk is rotated into the writer's frame when a
rotation is pending (a signed permutation for every frame change between letter codes: one
in-cache multiply; a dense per-band matrix otherwise) and, while the chunk is still in cache, its
DC band gives that chunk's COLOR_0 values. So the frame change and the colour fallback cost no
extra pass over the SH array in memory. The bytes equal
:func:`~animus3d_io.transforms.rotate_sh` of the whole array and
:func:`~animus3d_io.formats.gltf.builder.color_fallback` of its DC band.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from ...transforms.sh_rotation import SIGNED_CHUNK, sh_rotator
from .builder import color_fallback


class ShColorStream:
    """Chunks of ``[N, K, 3]`` SH (rotated on the fly) and of the ``[N, 4]`` uint8 COLOR_0 fallback.

    Args:
        sh: ``[N, K, 3]`` float32 coefficients in the source frame.
        opacities: ``[N]`` linear α (COLOR_0's alpha).
        color_space: the KHR colour space (selects the sRGB decode of COLOR_0).
        rotation: ``[3, 3]`` orthogonal matrix to apply to the SH, or None.
        with_color: whether COLOR_0 is written at all.
    """

    def __init__(
        self, sh: np.ndarray, opacities: np.ndarray, color_space: str, rotation: np.ndarray | None, with_color: bool
    ) -> None:
        self.sh = sh
        self.opacities = opacities
        self.color_space = color_space
        self.count = int(sh.shape[0])
        self._rotate = None if rotation is None else sh_rotator(rotation, sh.shape[1])
        self._chunk = SIGNED_CHUNK if self._rotate is None else self._rotate.chunk_rows
        self._colors = np.empty((self.count, 4), np.uint8) if with_color else None
        self._colored = 0  # splats whose COLOR_0 the SH pass has filled in, from the start

    @property
    def sh_nbytes(self) -> int:
        """Bytes of the SH block."""
        return self.count * self.sh.shape[1] * 12

    def sh_chunks(self) -> Iterator[np.ndarray]:
        """The SH block, chunk by chunk (views of ``sh`` when nothing rotates); fills COLOR_0 on the way."""
        n, step = self.count, self._chunk
        buf = None if self._rotate is None else np.empty((min(step, n),) + self.sh.shape[1:], np.float32)
        self._colored = 0
        for i in range(0, n, step):
            part = self.sh[i : i + step]
            m = part.shape[0]
            out = part if buf is None or self._rotate is None else self._rotate(part, out=buf[:m])
            yield out
            if self._colors is not None and self._colored == i:
                # resumed once the chunk is written, so it is in cache. The DC band is never rotated
                # (its sign is +1; a NaN's payload cannot reach COLOR_0), so ``out`` gives its values
                color_fallback(out[:, 0, :], self.opacities[i : i + m], self.color_space, out=self._colors[i : i + m])
                self._colored = i + m

    def color_chunks(self) -> Iterator[np.ndarray]:
        """COLOR_0: the values the SH pass computed, or computed here when it has not run (yet)."""
        if self._colors is not None and self._colored == self.count:
            yield self._colors
            return
        dc, opac = self.sh[:, 0, :], self.opacities
        for i in range(0, self.count, SIGNED_CHUNK):
            yield color_fallback(dc[i : i + SIGNED_CHUNK], opac[i : i + SIGNED_CHUNK], self.color_space)
