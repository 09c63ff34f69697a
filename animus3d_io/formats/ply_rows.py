"""The rows of a 3DGS PLY vertex element: decode them into splats, encode splats into them.

:func:`decode` reads a binary body in cache-sized chunks straight from the file (ASCII bodies,
and binary bodies after list elements, are parsed by plyfile) and turns each chunk into
activated splat arrays, checking every value; :class:`Encoder` does the reverse for the writer.
Values are activated in float64 by :mod:`animus3d_io.activations`.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ..activations import log_scale, logit, normalize_quats
from ..errors import FormatError, Problem
from ..splats import Splats
from .ply_header import ELEMENT, NORMALS, PlyHeader, SplatLayout

CHUNK_BYTES = 1 << 20
"""Rows are decoded and encoded in chunks of about this many bytes (1 MiB)."""


class Decoder:
    """Turns chunks of raw vertex rows into activated splat arrays, checking every value.

    Each chunk is decoded while it sits in cache: columns are gathered with flat ``np.take``
    straight into the preallocated outputs (or small per-chunk buffers), and the activations run
    on the chunk in float64 with ``out=`` buffers, in exactly the operation order of
    :mod:`animus3d_io.activations` (so results are bit-identical to calling it; any row that
    needs a report goes through those functions themselves).
    """

    def __init__(self, layout: SplatLayout, row_dtype: np.dtype, n: int, path: Path, collect: bool) -> None:
        self.layout, self.path, self.collect = layout, path, collect
        fields, names = row_dtype.fields, row_dtype.names
        if fields is None or names is None:  # vertex.dtype() is always structured
            raise FormatError("the vertex rows have no named properties", path=path, element=ELEMENT)
        bases = {fields[name][0].str[1:] for name in names}
        self.uniform = len(bases) == 1
        if self.uniform:
            self.base = np.dtype(fields[names[0]][0])
            order = list(names)
        else:
            order = list(layout.core)
        self.width = len(order)
        col = {name: i for i, name in enumerate(order)}
        self.core_cols = np.array([col[c] for c in layout.core])
        self.mean_cols = np.array([col[c] for c in ("x", "y", "z")])
        self.sh_cols = np.array([col[c] for c in layout.sh_columns])
        self.op_col = col["opacity"]
        self.op_core = layout.core.index("opacity")
        self.inf_opacity: dict[str, list[Any]] = {}  # "+inf" / "-inf" → [rows, first row]
        self.scale_cols = np.array([col[f"scale_{i}"] for i in range(3)])
        self.rot_cols = np.array([col[f"rot_{i}"] for i in range(4)])
        self.extra_cols = {name: col[name] for name in layout.extras} if self.uniform else {}
        self.rows = max(256, CHUNK_BYTES // max(row_dtype.itemsize, 1))
        k = (layout.sh_degree + 1) ** 2
        self.means = np.empty((n, 3), np.float32)
        self.sh = np.empty((n, k, 3), np.float32)
        self.opacities = np.empty(n, np.float32)
        self.scales = np.empty((n, 3), np.float32)
        self.quats = np.empty((n, 4), np.float32)
        self.extras = {name: np.empty(n, fields[name][0].newbyteorder("=")) for name in layout.extras}
        self.findings: dict[tuple[str, str], list[Any]] = {}
        self._flat: dict[str, np.ndarray] = {}
        rows = min(self.rows, n)
        self._x, self._e, self._den, self._ge = np.empty((4, rows), np.float64)  # float64 scratch
        self._q, self._sq = np.empty((2, rows, 4), np.float64)
        self._raw: dict[np.dtype, np.ndarray] = {}

    def _index(self, key: str, cols: np.ndarray, n: int) -> np.ndarray:
        """Flat indices of ``block[r, cols[j]]`` for rows ``0..n-1``, row-major (cached per key)."""
        if key not in self._flat:
            self._flat[key] = (np.arange(self.rows)[:, None] * self.width + cols[None, :]).ravel()
        return self._flat[key][: n * len(cols)]

    def _gather(self, block: np.ndarray, key: str, cols: np.ndarray, out: np.ndarray) -> None:
        """``out[r, j] = block[r, cols[j]]`` as one flat take (fast for any column order)."""
        idx = self._index(key, cols, block.shape[0])
        if block.dtype == out.dtype and out.flags.c_contiguous:
            np.take(block.reshape(-1), idx, out=out.reshape(-1), mode="clip")
        else:
            out[...] = np.take(block.reshape(-1), idx, mode="clip").reshape(out.shape)

    def _columns(self, block: np.ndarray, key: str, cols: np.ndarray) -> np.ndarray:
        """``block[:, cols]`` as a contiguous ``[n, len(cols)]`` array in a reused buffer."""
        n = block.shape[0]
        buf = self._raw.get(block.dtype)
        if buf is None:
            buf = self._raw[block.dtype] = np.empty(min(self.rows, len(self.means)) * 4, block.dtype)
        out = buf[: n * len(cols)].reshape(n, len(cols))
        np.take(block.reshape(-1), self._index(key, cols, n), out=out.reshape(-1), mode="clip")
        return out

    def feed(self, start: int, chunk: np.ndarray) -> None:
        """Decode rows ``start .. start+len(chunk)`` given as a structured array."""
        n = len(chunk)
        stop = start + n
        if self.uniform:
            block = chunk.view(self.base).reshape(n, self.width)
            if not block.dtype.isnative:
                block = block.astype(block.dtype.newbyteorder("="))
        else:
            block = np.empty((n, self.width), np.float64)
            for j, name in enumerate(self.layout.core):
                block[:, j] = chunk[name]
        # max and min propagate NaN and show ±Inf: cheaper than a sum, same verdict
        if n and not (np.isfinite(block.max()) and np.isfinite(block.min())):
            self._nonfinite(block, start)
        self._gather(block, "means", self.mean_cols, self.means[start:stop])
        self._gather(block, "sh", self.sh_cols, self.sh[start:stop])
        self._sigmoid(block[:, self.op_col], self.opacities[start:stop])
        scales = self.scales[start:stop]
        with np.errstate(over="ignore"):  # an overflow is reported just below, with its row
            np.exp(self._columns(block, "scales", self.scale_cols), out=scales, dtype=np.float64)
        if not np.isfinite(scales.sum()):
            self._overflow(block, scales, start)
        self._normalize(block, start)
        for name, out in self.extras.items():
            out[start:stop] = block[:, self.extra_cols[name]] if self.uniform else chunk[name]

    def _sigmoid(self, raw: np.ndarray, out: np.ndarray) -> None:
        """``out = sigmoid(raw)``, :func:`~animus3d_io.activations.sigmoid`'s float64 steps in place."""
        n = len(raw)
        x, e, den, ge = self._x[:n], self._e[:n], self._den[:n], self._ge[:n]
        np.copyto(x, raw)
        np.abs(x, out=e)
        np.negative(e, out=e)
        np.exp(e, out=e)  # e = exp(-|x|) in (0, 1]
        np.add(1.0, e, out=den)
        np.greater_equal(x, 0.0, out=ge)  # 1.0 where x >= 0, else 0.0
        np.maximum(e, ge, out=e)  # = where(x >= 0, 1, e) exactly, since 0 <= e <= 1
        np.divide(e, den, out=out)  # in float64, rounded once to float32 like astype

    def _normalize(self, block: np.ndarray, start: int) -> None:
        """Unit quaternions, :func:`~animus3d_io.activations.normalize_quats`'s float64 steps in place."""
        n = block.shape[0]
        q, sq, norm = self._q[:n], self._sq[:n], self._e[:n]
        np.copyto(q, self._columns(block, "rots", self.rot_cols))
        np.multiply(q, q, out=sq)
        np.add(sq[:, 0], sq[:, 1], out=norm)
        np.add(norm, sq[:, 2], out=norm)
        np.add(norm, sq[:, 3], out=norm)  # linalg.norm's order
        np.sqrt(norm, out=norm)
        out = self.quats[start : start + n]
        if n and norm.min() > 0 and np.isfinite(norm.max()):
            for j in range(4):
                np.divide(q[:, j], norm, out=out[:, j])
            return
        raw_q = block[:, self.rot_cols]
        quats, bad = normalize_quats(raw_q)
        if bad.any():
            self._zero_quats(raw_q, bad, start)
        out[...] = quats

    def _report(self, kind: str, name: str, row: int, value: Any, message: str, count: int) -> None:
        if not self.collect:
            raise FormatError(message, path=self.path, element=ELEMENT, index=row, attribute=name, value=value)
        entry = self.findings.setdefault((kind, name), [row, value, message, 0])
        entry[3] += count

    def _nonfinite(self, block: np.ndarray, start: int) -> None:
        bad = ~np.isfinite(block[:, self.core_cols])
        raw_op = block[:, self.op_col]
        inf = np.isinf(raw_op)
        if inf.any():  # ±inf logits are the limits α = 1 and α = 0 (splat-transform writes +inf): noted, kept
            bad[:, self.op_core] &= ~inf
            for sign, side in (("+inf", raw_op > 0), ("-inf", raw_op < 0)):
                rows = np.flatnonzero(inf & side)
                if len(rows):
                    entry = self.inf_opacity.setdefault(sign, [0, start + int(rows[0])])
                    entry[0] += len(rows)
        for j in np.flatnonzero(bad.any(axis=0)):
            rows = np.flatnonzero(bad[:, j])
            value = float(block[rows[0], self.core_cols[j]])
            self._report(
                "nonfinite",
                self.layout.core[j],
                start + int(rows[0]),
                value,
                "not finite: NaN and Inf raw values are reported, never dropped",
                len(rows),
            )

    def _overflow(self, block: np.ndarray, scales: np.ndarray, start: int) -> None:
        raw = block[:, self.scale_cols]
        bad = ~np.isfinite(scales) & np.isfinite(raw)
        for j in np.flatnonzero(bad.any(axis=0)):
            rows = np.flatnonzero(bad[:, j])
            self._report(
                "overflow",
                f"scale_{j}",
                start + int(rows[0]),
                float(raw[rows[0], j]),
                "σ = exp(raw) overflows float32 (a raw log-scale must be below 88.7)",
                len(rows),
            )

    def _zero_quats(self, raw_q: np.ndarray, bad: np.ndarray, start: int) -> None:
        zero = np.flatnonzero(bad & (raw_q == 0).all(axis=1))
        if len(zero):
            self._report(
                "zero",
                "rot_0..rot_3",
                start + int(zero[0]),
                [0.0, 0.0, 0.0, 0.0],
                "zero quaternion: no rotation can be recovered from it",
                len(zero),
            )

    def splats(self) -> Splats:
        """The decoded splats (call after every row was fed)."""
        return Splats(self.means, self.quats, self.scales, self.opacities, self.sh, self.extras)

    def notes(self) -> list[FormatError]:
        """What the read accepted but should be told: infinite ``opacity`` logits, as one note for the file.

        ``opacity = +inf`` is read as α = 1 and ``-inf`` as α = 0, the limits of the sigmoid (and what
        the float64 sigmoid gives): splat-transform writes ``logit(1) = +inf`` when an opacity rounds
        to 1. NaN stays an error. The note names the file, the property, the rows of each sign and the
        first of them.
        """
        if not self.inf_opacity:
            return []
        first = min(row for _, row in self.inf_opacity.values())
        parts = []
        for sign, alpha in (("+inf", 1), ("-inf", 0)):
            rows, row = self.inf_opacity.get(sign, (0, None))
            where = f" (first row {row})" if rows else ""
            parts.append(f"{sign} in {rows} row{'' if rows == 1 else 's'}{where}, read as opacity {alpha}")
        value = float("inf") if self.inf_opacity.get("+inf", (0, -1))[1] == first else float("-inf")
        message = (
            f"infinite opacity logits: {'; '.join(parts)} (splat-transform writes logit(1) = +inf when "
            "an opacity rounds to 1; our writer writes finite logits)"
        )
        return [FormatError(message, path=self.path, element=ELEMENT, index=first, attribute="opacity", value=value)]

    def problems(self) -> list[Problem]:
        """The collected findings as :class:`Problem` (``collect=True`` only), then :meth:`notes` as warnings."""
        out = [
            Problem(f"{ELEMENT}.{name}", row, value, message, count=count)
            for (_, name), (row, value, message, count) in self.findings.items()
        ]
        rows = sum(rows for rows, _ in self.inf_opacity.values())
        out += [
            Problem(f"{ELEMENT}.{n.attribute}", n.index, n.value, n.reason, count=rows, severity="warning")
            for n in self.notes()
        ]
        return out


def decode(path: Path, header: PlyHeader, layout: SplatLayout, collect: bool) -> Decoder:
    vertex = layout.element
    if header.encoding != "ascii" and header.elements[0].name == ELEMENT:
        row_dtype = vertex.dtype(header.byte_order)
        decoder = Decoder(layout, row_dtype, vertex.count, path, collect)
        rows = decoder.rows
        buf = np.empty(rows * row_dtype.itemsize, np.uint8)
        view = buf.data
        with open(path, "rb") as fh:
            fh.seek(header.body_offset)
            for start in range(0, vertex.count, rows):
                n = min(rows, vertex.count - start)
                size = n * row_dtype.itemsize
                got = fh.readinto(view[:size])
                if got != size:  # the file shrank after the size check
                    raise FormatError(
                        "truncated while reading", path=path, element=ELEMENT, index=start + got // row_dtype.itemsize
                    )
                decoder.feed(start, buf[:size].view(row_dtype))
        return decoder
    data = plyfile_vertices(path, header)
    decoder = Decoder(layout, data.dtype, len(data), path, collect)
    for start in range(0, len(data), decoder.rows):
        decoder.feed(start, data[start : start + decoder.rows])
    return decoder


def non_ascii_error(path: Path, header: PlyHeader) -> FormatError:
    """The located error for the first non-ASCII byte of an ASCII body: its element, row and offset."""
    body = np.fromfile(path, np.uint8, offset=header.body_offset)
    at = int(np.argmax(body >= 0x80)) if body.size and body.max() >= 0x80 else 0
    row = int(np.count_nonzero(body[:at] == 0x0A))  # rows are lines
    element, index = None, row
    for e in header.elements:
        if index < e.count:
            element = e.name
            break
        index -= e.count
    return FormatError(
        f"byte {int(body[at]):#04x} at offset {header.body_offset + at} is not ASCII; an ASCII PLY "
        "body holds only ASCII numbers",
        path=path,
        element=element,
        index=index,
    )


def plyfile_vertices(path: Path, header: PlyHeader) -> np.ndarray:
    """The vertex rows parsed by plyfile (ASCII, or binary files with list elements first)."""
    from plyfile import PlyData, PlyElementParseError, PlyHeaderParseError

    try:
        data = PlyData.read(str(path))[ELEMENT].data  # a path: plyfile closes its own text wrapper
    except UnicodeDecodeError:  # an ASCII body with a non-ASCII byte: plyfile cannot say where
        raise non_ascii_error(path, header) from None
    except PlyElementParseError as exc:
        raise FormatError(
            exc.message,
            path=path,
            element=exc.element.name if exc.element else None,
            index=exc.row,
            attribute=exc.prop.name if exc.prop else None,
        ) from None
    except PlyHeaderParseError as exc:
        raise FormatError(f"header: {exc.message}", path=path, value=exc.line) from None
    return np.ascontiguousarray(data)


class Encoder:
    """Fills chunks of rows in the written layout from activated splat arrays.

    When every written property is ``float`` (the usual case), each chunk is built in two steps
    that stay in cache: every group (means, normals, SH, opacity, scales, quaternions, extras) is
    copied or activated into its own contiguous segment of a staging buffer, and one flat
    ``np.take`` then interleaves the segments into file rows (the SH reorder included).
    """

    def __init__(self, splats: Splats, fields: list[tuple[str, str]], columns: dict[str, np.ndarray]) -> None:
        self.s, self.fields, self.columns = splats, fields, columns
        self.dtype = np.dtype(fields)
        self.uniform = all(code == "<f4" for _, code in fields)
        self.width = len(fields)
        k = (splats.sh_degree + 1) ** 2
        # position of file column (dc_c, then f_rest channel-major) inside a flattened sh row [k*3]
        self.sh_src = np.array([c for c in range(3)] + [kk * 3 + c for c in range(3) for kk in range(1, k)])
        self.rows = max(256, CHUNK_BYTES // self.dtype.itemsize)
        if self.uniform:
            self._plan_staging()
        else:
            self.flat = (np.arange(self.rows)[:, None] * (3 * k) + self.sh_src[None, :]).ravel()
            self.sh_tmp = np.empty((self.rows, self.sh_src.size), np.float32)

    def _plan_staging(self) -> None:
        """Segments of the staging buffer, and the flat index that interleaves them into rows."""
        rows, k3 = self.rows, self.sh_src.size
        extras = [name for name, _ in self.fields[14 + k3 :]]
        groups = [
            ("means", 3),
            *[(n, 1) for n in NORMALS if n in self.columns],
            ("sh", k3),
            ("opacity", 1),
            ("scales", 3),
            ("quats", 4),
            *[(n, 1) for n in extras],
        ]
        self.segments: list[tuple[str, int, int]] = []  # (group, offset, width); rows × width each
        offset = 0
        for name, width in groups:
            self.segments.append((name, offset, width))
            offset += rows * width
        zeros = offset  # one zero column for the normals our writer fills in
        self.staging = np.zeros(offset + rows, np.float32)
        where = {name: (off, width) for name, off, width in self.segments}
        r = np.arange(rows)[:, None]

        def cols(name: str, inside: list[int] | np.ndarray) -> np.ndarray:
            off, width = where[name]
            return off + r * width + np.asarray(inside)[None, :]

        parts = [cols("means", [0, 1, 2])]
        parts += [cols(n, [0]) if n in where else zeros + r for n in NORMALS]
        parts += [cols("sh", self.sh_src), cols("opacity", [0]), cols("scales", [0, 1, 2]), cols("quats", [0, 1, 2, 3])]
        parts += [cols(n, [0]) for n in extras]
        self.flat = np.concatenate(parts, axis=1).ravel()
        self._x, self._t = np.empty((2, rows), np.float64)

    def _fill(self, name: str, i: int, j: int, out: np.ndarray) -> None:
        """One staging segment ``out`` (``[j-i, width]`` float32) from rows i..j."""
        s = self.s
        if name == "means":
            np.copyto(out, s.means[i:j])
        elif name == "sh":
            np.copyto(out, s.sh[i:j].reshape(j - i, -1))
        elif name == "opacity":
            self._logit(s.opacities[i:j], out[:, 0])
        elif name == "scales":
            sigma = s.scales[i:j]
            if j > i and sigma.min() > 0:  # nothing for log_scale to clamp (NaN fails this test)
                np.log(sigma, out=out, dtype=np.float64)
            else:
                out[...] = log_scale(sigma)
        elif name == "quats":
            np.copyto(out, s.quats[i:j])
        else:
            np.copyto(out[:, 0], self.columns[name][i:j])

    def _logit(self, alpha: np.ndarray, out: np.ndarray) -> None:
        """``out = logit(alpha)``, :func:`~animus3d_io.activations.logit`'s float64 steps in place."""
        n = len(alpha)
        if not (n and alpha.min() > 0 and alpha.max() < 1):  # endpoints to clamp, or NaN
            out[...] = logit(alpha)
            return
        a, t = self._x[:n], self._t[:n]
        np.copyto(a, alpha)
        np.log(a, out=t)
        np.negative(a, out=a)
        np.log1p(a, out=a)
        np.subtract(t, a, out=out)  # log(a) - log1p(-a), rounded once to float32

    def _staged_block(self, i: int, j: int, out: np.ndarray) -> None:
        """Rows i..j, every property float32, into ``out`` (``[j-i, C]``)."""
        n = j - i
        for name, off, width in self.segments:
            self._fill(name, i, j, self.staging[off : off + n * width].reshape(n, width))
        np.take(self.staging, self.flat[: n * self.width], out=out.reshape(-1), mode="clip")

    def core_block(self, i: int, j: int, out: np.ndarray) -> None:
        """Write the core columns of rows i..j into ``out[:, :14+3(K-1)]`` (float32 ``[n, C]``)."""
        s, n = self.s, j - i
        k3 = self.sh_src.size
        out[:, 0:3] = s.means[i:j]
        for c, name in enumerate(NORMALS):
            out[:, 3 + c] = self.columns[name][i:j] if name in self.columns else 0.0
        tmp = self.sh_tmp[:n]
        np.take(s.sh[i:j].reshape(-1), self.flat[: n * k3], out=tmp.reshape(-1), mode="clip")
        out[:, 6 : 6 + k3] = tmp
        out[:, 6 + k3] = logit(s.opacities[i:j])
        out[:, 7 + k3 : 10 + k3] = log_scale(s.scales[i:j])
        out[:, 10 + k3 : 14 + k3] = s.quats[i:j]

    def chunks(self) -> Iterator[np.ndarray]:
        """Yield ``[n]`` structured (or ``[n, C]`` float32) chunks of encoded rows."""
        n_core = 14 + self.sh_src.size
        buf: np.ndarray
        if self.uniform:
            buf = np.empty((self.rows, self.width), "<f4")
        else:
            buf = np.empty(self.rows, self.dtype)
            core = np.empty((self.rows, n_core), "<f4")
        for i in range(0, self.s.count, self.rows):
            j = min(i + self.rows, self.s.count)
            if self.uniform:
                out = buf[: j - i]
                self._staged_block(i, j, out)
            else:
                out, blk = buf[: j - i], core[: j - i]
                self.core_block(i, j, blk)
                for c, (name, _) in enumerate(self.fields):
                    out[name] = blk[:, c] if c < n_core and name not in self.columns else self.columns[name][i:j]
            yield out
