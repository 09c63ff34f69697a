"""fourdgs ``.4dgs`` files, read and written through the ``fourdgs`` package (0.6.x, Apache-2.0).

``.4dgs`` is fourdgs's container for 4D splats. Each gaussian carries its own temporal description
(a *temporal model* named in the Header). fourdgs 0.6.0 implements two models, and this module maps
each onto a :class:`~animus3d_io.asset.SplatAsset` (full table: ``docs/formats/fourdgs.md``):

- **keyframe-delta** (an animated asset). One *sample* per baked frame: the N splats, with ids
  0..N-1, stated at the frame's time. Chunk i covers ``[t_i, t_i+1)``; the writer keeps every
  ``keyframe_every``-th sample as a keyframe and the others as differences of quantisation bins.
  Reading composes every chunk (``fourdgs.keyframe_delta_file.decode_streamed``), reconstructs it at
  its own start time and turns the chunks into a :class:`~animus3d_io.motion.BakedMotion`.
  fourdgs 0.6.0 writes colour as RGB in 0..1 only (no SH bands) and no Header attributes there, so
  SH above degree 0 and the frame, units, colour space and name are lost (with a warning); the
  data is written in ``RDF``, which the reader assumes (SH degree 0 turns exactly).
- **gaussian-birth**, static (a static asset): never-fading gaussians with no velocity, as fourdgs's
  own ``from-usd`` / ``from-gltf`` write. SH bands 1..3 are kept as fourdgs's bytes, and the Header's
  attributes record the frame, units, colour space, name and provenance. Splat order is kept through
  fourdgs's ``source_index`` stream. A gaussian-birth file whose gaussians move or fade is refused:
  its gaussians have no identity across time (the writer reorders them), so they are not N splats
  with per-frame motion.

Every value is quantised onto the grids fourdgs declares (the Quantization record; profile ``fine``
by default). What the file cannot hold is reported once per save, as a warning that lists it, or as
a :class:`~animus3d_io.errors.FormatError` with ``on_loss="error"``. Reader errors name the file,
the chunk (its index, byte offset and time), the row and the value; fourdgs's own refusals keep
their message and refusal code.
"""

from __future__ import annotations

import io
import json
import math
import struct
import warnings
import zlib
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from .._version import __version__
from ..asset import Metadata, SplatAsset
from ..atomic import Stage
from ..errors import FormatError, Problem
from ..frame import CoordinateFrame, as_frame
from ..json_text import loads as json_loads
from ..motion import BakedMotion
from ..splats import Splats
from ..transforms import convert_frame
from .fourdgs_options import FourdgsReadOptions, FourdgsWriteOptions
from .value_checks import check_metadata, check_values, unit_quats

MAGIC = b"\x894DGS1\r\n"
"""The first (and last) 8 bytes of a version-1 ``.4dgs`` file."""
SH_C0 = 0.28209479177387814
"""colour = 0.5 + SH_C0 · DC (the 3DGS convention, which fourdgs uses too)."""
SH_RANGE = (-4.0, 4.0)
"""The interval fourdgs's SH bytes map onto (spec section 6.5): coefficient = -4 + byte · 8/255."""
SIGMA_KEYFRAME = 1e9
"""``sigma_t`` (seconds) of every gaussian we write as keyframe-delta: the writer needs a finite one;
at this width a gaussian's opacity does not fade within 1e4 s of its frame (the factor is 1 - 5e-11)."""
WRITTEN_FRAME = "RDF"
"""The frame of keyframe-delta data (it records none): 3DGS's, which fourdgs's PLY importer keeps too."""
KEY_FRAME, KEY_NAME, KEY_PROVENANCE = "animus3d:frame", "animus3d:name", "animus3d:provenance"
"""Our Header attributes (gaussian-birth files); fourdgs's own keys are used beside them."""
COORDINATE_SYSTEMS = {"y-up-right-handed": "RUB", "z-up-right-handed": "RFU"}
"""fourdgs's ``coordinate_system`` values (its USD and glTF bridges) and our frames for them."""
COLOR_SPACES = {"srgb_rec709_display": "srgb-rec709-display", "lin_rec709_display": "linear-rec709-display"}
"""Our colour spaces and fourdgs's spelling of them."""
LIBRARY = f"animus3d_io {__version__}"
"""The Header's ``library`` string on files we write."""

_DECODE_ERRORS = (
    ValueError,
    IndexError,
    KeyError,
    OverflowError,
    TypeError,
    ZeroDivisionError,
    EOFError,
    zlib.error,
    struct.error,
    RecursionError,
    MemoryError,
)
"""What a hostile file can raise deep inside fourdgs's decoders besides its own errors."""


# ----------------------------------------------------------------------------------- fourdgs calls
def _lib() -> SimpleNamespace:
    """The fourdgs modules this format uses, imported on first use (the registry checked the import)."""
    import fourdgs
    from fourdgs import keyframe_delta_file, opcode, records, serialization, validate
    from fourdgs.keyframe_delta_writer import KeyframeDeltaOptions, Sample
    from fourdgs.quantization import sh_coefficient

    return SimpleNamespace(
        fourdgs=fourdgs,
        kdf=keyframe_delta_file,
        op=opcode,
        rec=records,
        ser=serialization,
        validate=validate,
        KeyframeDeltaOptions=KeyframeDeltaOptions,
        Sample=Sample,
        sh_coefficient=sh_coefficient,
        version=fourdgs.__version__,
    )


def _call(path: Path, doing: str, func: Any, *args: Any, **kwargs: Any) -> Any:
    """``func(*args, **kwargs)`` with fourdgs's refusals (and raw decoding errors) as a located FormatError."""
    lib = _lib()
    try:
        return func(*args, **kwargs)
    except FormatError:
        raise
    except lib.fourdgs.FourdgsError as exc:
        code = f" (refusal {exc.code!r})" if getattr(exc, "code", "") else ""
        raise FormatError(
            f"fourdgs {lib.version} refused it while {doing}: {type(exc).__name__}: {exc}{code}", path=path
        ) from exc
    except _DECODE_ERRORS as exc:
        text = " ".join(str(exc).split())[:200]
        raise FormatError(
            f"fourdgs {lib.version} failed while {doing} ({type(exc).__name__}: {text})", path=path
        ) from exc


class _Front:
    """What one walk over the records says before anything is decoded.

    Attributes:
        header: the first Header record (``fourdgs.records.Header``).
        quantization: the first Quantization record, or None.
        opcodes: every opcode seen.
        frames: the CoordinateFrame records (``fourdgs.records.CoordinateFrame``).
    """

    def __init__(self, data: bytes, path: Path) -> None:
        lib = _lib()
        op, rec = lib.op, lib.rec
        lib.ser.check_magic(data)
        self.header: Any = None  # fourdgs.records.Header (fourdgs is untyped); set, or __init__ raises
        self.quantization: Any = None
        self.opcodes: set[int] = set()
        self.frames: list[Any] = []
        end, last, at = len(MAGIC), None, 0
        for record in lib.ser.iter_records(data, len(MAGIC)):
            end, last, at = record.offset + 9 + len(record.content), record.opcode, record.offset
            self.opcodes.add(record.opcode)
            if record.opcode == op.HEADER and self.header is None:
                self.header = rec.Header.parse(record.content)
            elif record.opcode == op.QUANTIZATION and self.quantization is None:
                self.quantization = rec.Quantization.parse(record.content)
            elif record.opcode == op.COORDINATE_FRAME:
                self.frames.append(rec.CoordinateFrame.parse(record.content))
            if record.opcode == op.FOOTER:
                break
        if last != op.FOOTER:
            what = "no record" if last is None else f"the {op.name(last)} record at byte {at}"
            raise FormatError(
                f"truncated: the file ({len(data)} bytes) ends after {what}, with no Footer record and closing magic",
                path=path,
                element=f"byte {end}",
            )
        if data[end:] != MAGIC:
            raise FormatError(
                f"truncated or damaged: the {len(data) - end} byte(s) after the Footer record (at byte "
                f"{at}) are not the closing magic {MAGIC!r}",
                path=path,
                element=f"byte {end}",
                value=data[end : end + 16],
            )
        if self.header is None:
            raise FormatError("the file has no Header record", path=path)


def sniff(head: bytes, path: Path) -> bool:
    """True for a ``.4dgs`` file of any major version (fourdgs then names an unsupported one)."""
    return head[:5] == MAGIC[:5]


# ----------------------------------------------------------------------------------- reading
def read(
    path: str | Path, *, assume_frame: CoordinateFrame | str | None = None, varying: str = "canonical"
) -> SplatAsset:
    """Read a ``.4dgs`` file (keyframe-delta, or a static gaussian-birth scene).

    Args:
        path: the file.
        assume_frame: the frame the data is in (a label: no value moves); None: the one the file
            records, else ``RDF``.
        varying: a keyframe-delta file that changes colours between frames: ``"canonical"`` keeps the
            first frame's (with a warning saying how many frames differed), ``"error"`` refuses it.

    Raises:
        OptionError: an option does not fit (see :class:`~animus3d_io.formats.fourdgs_options.FourdgsReadOptions`).
        FormatError: fourdgs refuses the file (its message and refusal code are kept), the file is
            truncated, or it holds what an asset cannot: gaussians born or dying, moving gaussian-birth
            gaussians, object tracks, invalid values (naming chunk, row and value).
    """
    path = Path(path)
    opts = FourdgsReadOptions.parse({"assume_frame": assume_frame, "varying": varying}, path=path)
    data = path.read_bytes()
    front = _call(path, "reading its records", _Front, data, path)
    header = front.header
    lib = _lib()
    if lib.op.OBJECT_TRACK in front.opcodes:
        raise FormatError(
            "the file has object tracks (ObjectTrack records), which move groups of gaussians "
            "rigidly over time; animus3d_io does not apply them",
            path=path,
            element="ObjectTrack",
        )
    ignored = sorted(lib.op.name(o) for o in front.opcodes & {lib.op.AUDIO, lib.op.AUDIO_SOURCE, lib.op.CAMERA})
    if ignored:
        warnings.warn(
            f"{path}: the file's {', '.join(ignored)} records (audio, camera) are not read: a SplatAsset "
            "holds splats only",
            stacklevel=3,
        )
    if header.temporal_model == "keyframe-delta":
        splats, motion = _read_keyframe_delta(data, path, opts.varying)
    elif header.temporal_model == "gaussian-birth":
        splats, motion = _read_static_birth(data, path), None
    else:
        raise FormatError(
            f"temporal model {header.temporal_model!r} is not one fourdgs {lib.version} implements "
            "(keyframe-delta, gaussian-birth)",
            path=path,
            element="Header",
            attribute="temporal_model",
            value=header.temporal_model,
        )
    return SplatAsset(splats, motion, _metadata(front, path, motion, opts.assume_frame))


def _element(k: int, chunk: Any) -> str:
    return f"chunk {k} (byte {chunk.offset}, t0 {chunk.t0!r} s)"


def _read_keyframe_delta(data: bytes, path: Path, varying: str) -> tuple[Splats, BakedMotion]:
    """The chunks as frames: the same N gaussian ids in each, reconstructed at each chunk's own t0."""
    lib = _lib()
    decoded = _call(path, "decoding its keyframe-delta chunks", lib.kdf.decode_streamed, data)
    if not decoded.chunks:
        raise FormatError("the keyframe-delta file holds no state chunk, so it holds no splats", path=path)
    grids = decoded.grids
    ids0 = np.sort(decoded.chunks[0].state.ids)
    frames: list[dict[str, np.ndarray]] = []
    times: list[float] = []
    for k, chunk in enumerate(decoded.chunks):
        where = _element(k, chunk)
        t0 = float(chunk.t0)
        if not math.isfinite(t0) or (times and not t0 > times[-1]):
            raise FormatError(
                f"chunk times must be finite and strictly increasing (chunk {k - 1} starts at "
                f"{times[-1] if times else None!r})",
                path=path,
                element=where,
                attribute="t0",
                value=t0,
            )
        ids = np.sort(chunk.state.ids)
        if ids.shape != ids0.shape or not np.array_equal(ids, ids0):
            born, died = np.setdiff1d(ids, ids0), np.setdiff1d(ids0, ids)
            first_id = int(born[0]) if born.size else int(died[0])
            raise FormatError(
                f"{born.size} gaussian id(s) born and {died.size} gone relative to chunk 0 (first: id "
                f"{first_id}); a SplatAsset holds the same N splats in every frame",
                path=path,
                element=where,
                attribute="gaussian_id",
                value=first_id,
            )
        state = _call(path, f"reconstructing {where}", lib.kdf.reconstruct_at, chunk.state, grids, t0)
        if state["ids"].shape[0] != ids0.shape[0]:
            missing = np.setdiff1d(ids0, state["ids"])
            raise FormatError(
                f"{missing.size} gaussian(s) lie outside their validity window at the chunk's own "
                f"time (first: id {int(missing[0])})",
                path=path,
                element=where,
                attribute="window_index",
                value=int(missing[0]),
            )
        frames.append(_checked_state(state, path, where))
        times.append(t0)
    first = frames[0]
    _check_colours(frames, decoded.chunks, path, varying)
    canonical = Splats(
        means=first["means"], quats=first["quats"], scales=first["scales"], opacities=first["opacities"], sh=first["sh"]
    )

    def changing(name: str) -> np.ndarray | None:
        if all(np.array_equal(f[name], first[name]) for f in frames):
            return None
        return np.stack([f[name] for f in frames])

    offsets = np.stack([(f["means"].astype(np.float64) - first["means"]).astype(np.float32) for f in frames])
    return canonical, BakedMotion(
        times=np.asarray(times),
        offsets=offsets,
        quats=changing("quats"),
        scales=changing("scales"),
        opacities=changing("opacities"),
    )


def _checked_state(state: dict[str, np.ndarray], path: Path, where: str) -> dict[str, np.ndarray]:
    """One reconstructed state as float32 splat arrays that pass the readers' value checks."""
    means = np.asarray(state["centers"], np.float64)
    check_values(means, "finite", path=path, element=where, attribute="positions")
    means32 = means.astype(np.float32)
    check_values(means32, "finite", path=path, element=where, attribute="positions (as float32)")
    xyzw = np.asarray(state["rotations"], np.float64)
    quats = unit_quats(xyzw[:, [3, 0, 1, 2]].astype(np.float32), path=path, element=where, attribute="rotations")
    scales = np.asarray(state["scales"], np.float64).astype(np.float32)
    check_values(scales, "scale", path=path, element=where, attribute="scales")
    opacities = np.asarray(state["opacity"], np.float64).astype(np.float32)
    check_values(opacities, "opacity", path=path, element=where, attribute="opacity")
    rgb = np.asarray(state["rgb"], np.float64)
    check_values(rgb, "finite", path=path, element=where, attribute="rgb")
    sh = ((rgb - 0.5) / SH_C0).astype(np.float32)[:, None, :]
    return {"means": means32, "quats": quats, "scales": scales, "opacities": opacities, "sh": sh, "rgb": rgb}


def _check_colours(frames: list[dict[str, np.ndarray]], chunks: list[Any], path: Path, varying: str) -> None:
    """A BakedMotion has no per-frame colour: keep frame 0's (warning how many frames differ) or refuse."""
    ref = frames[0]["rgb"]
    differ = [k for k, f in enumerate(frames) if not np.array_equal(f["rgb"], ref)]
    if not differ:
        return
    k = differ[0]
    row = int(np.argmax(np.any(frames[k]["rgb"] != ref, axis=1)))
    worst = max(float(np.abs(frames[j]["rgb"] - ref).max()) for j in differ)
    message = (
        f"the colour changes over time in {len(differ)} of {len(frames)} frames (largest change {worst:.4g} "
        f"in RGB 0..1); a baked motion holds positions, rotations, scales and opacities per frame, not colour"
    )
    if varying == "error":
        raise FormatError(
            message + " (read with varying='canonical' to keep the first frame's colour)",
            path=path,
            element=_element(k, chunks[k]),
            index=row,
            attribute="rgb",
            value=[float(v) for v in frames[k]["rgb"][row]],
        )
    warnings.warn(
        f"{path}: {message}; the first frame's colour is kept for every frame (first difference: "
        f"{_element(k, chunks[k])}, row {row})",
        stacklevel=5,
    )


def _read_static_birth(data: bytes, path: Path) -> Splats:
    """A gaussian-birth scene whose gaussians neither move nor fade (what fourdgs's importers write)."""
    lib = _lib()
    scene = _call(path, "decoding its gaussian-birth chunks", lib.fourdgs.read, data, recover_truncated=False)
    g = scene.gaussians
    n = g.count
    if scene.objects.tracks:
        raise FormatError(
            "the file has object tracks; animus3d_io does not apply them", path=path, element="ObjectTrack"
        )
    sigma = np.asarray(g.sigma_t, np.float64)
    windows = np.stack([np.asarray(g.win_lo, np.float64), np.asarray(g.win_hi, np.float64)], axis=1)
    moving = np.flatnonzero(np.any(np.asarray(g.motions) != 0, axis=1))
    fading = np.flatnonzero(np.isfinite(sigma))
    windowed = np.flatnonzero(np.any(windows != windows[:1], axis=1)) if n else np.zeros(0, int)
    for rows, attribute, what in (
        (moving, "motions", "move"),
        (fading, "sigma_t", "fade (finite sigma_t)"),
        (windowed, "window", "have another validity window than gaussian 0"),
    ):
        if rows.size:
            value = {
                "motions": lambda r: np.asarray(g.motions[r]).tolist(),
                "sigma_t": lambda r: float(sigma[r]),
                "window": lambda r: windows[r].tolist(),
            }[attribute](int(rows[0]))
            raise FormatError(
                f"{rows.size} of {n} gaussians {what}: a gaussian-birth scene gives each gaussian its own lifetime "
                "and the writer reorders them, so they are not N splats with per-frame motion; animus3d_io reads "
                "static gaussian-birth scenes and keyframe-delta files",
                path=path,
                element="gaussian-birth",
                index=int(rows[0]),
                attribute=attribute,
                value=value,
            )
    if n and not windows[0, 0] <= 0.0 < windows[0, 1]:
        raise FormatError(
            "the gaussians' validity window does not contain t = 0",
            path=path,
            element="gaussian-birth",
            attribute="window",
            value=windows[0].tolist(),
        )
    order = np.arange(n)
    source = getattr(g, "source_index", None)
    if source is not None and np.array_equal(np.sort(np.asarray(source, np.int64)), np.arange(n)):
        order = np.argsort(np.asarray(source, np.int64))  # our writer's order, through preserve_source_ids
    where = "gaussian-birth"
    state = {
        "centers": np.asarray(g.positions)[order],
        "rotations": np.asarray(g.rotations)[order],
        "scales": np.asarray(g.scales)[order],
        "opacity": np.asarray(g.colors)[order, 3],
        "rgb": np.asarray(g.colors)[order, :3],
    }
    arrays = _checked_state(state, path, where)
    sh = arrays["sh"]
    degree = int(g.sh_degree) if g.sh is not None else 0
    if degree:
        rest = (degree + 1) ** 2 - 1
        codes = np.asarray(g.sh)
        if codes.shape != (n, 3 * rest):
            raise FormatError(
                f"the SH bands hold {codes.shape[1:]} codes per gaussian; degree {degree} needs {3 * rest}",
                path=path,
                element=where,
                attribute="sh",
                value=list(codes.shape),
            )
        coeffs = lib.sh_coefficient(codes[order]).reshape(n, 3, rest).transpose(0, 2, 1)  # channel-major
        sh = np.concatenate([sh, coeffs.astype(np.float32)], axis=1)
    return Splats(
        means=arrays["means"], quats=arrays["quats"], scales=arrays["scales"], opacities=arrays["opacities"], sh=sh
    )


def _metadata(front: _Front, path: Path, motion: BakedMotion | None, frame: CoordinateFrame | None) -> Metadata:
    header = front.header
    attrs: dict[str, Any] = dict(header.attributes)  # the Header record's string attributes
    where = "Header"

    def bad(key: str, message: str) -> FormatError:
        return FormatError(message, path=path, element=where, attribute=f"attributes[{key!r}]", value=attrs[key])

    if frame is None:
        try:
            frame = as_frame(attrs[KEY_FRAME]) if KEY_FRAME in attrs else None
        except ValueError as exc:
            raise bad(KEY_FRAME, str(exc)) from None
    if frame is None and "coordinate_system" in attrs:
        if attrs["coordinate_system"] not in COORDINATE_SYSTEMS:
            raise bad("coordinate_system", f"unknown coordinate system; known: {sorted(COORDINATE_SYSTEMS)}")
        frame = as_frame(COORDINATE_SYSTEMS[attrs["coordinate_system"]])
    if front.frames and frame is None:
        rec = front.frames[0]
        warnings.warn(
            f"{path}: the file's CoordinateFrame record (up axis {rec.up_axis}, forward axis "
            f"{rec.forward_axis}, handedness {rec.handedness}) is not applied: fourdgs 0.6.0 does not say "
            f"which way 'forward' faces; the data is read as {WRITTEN_FRAME} (pass assume_frame=… to choose)",
            stacklevel=4,
        )
    mpu = 1.0
    if "meters_per_unit" in attrs:
        try:
            mpu = float(attrs["meters_per_unit"])
        except ValueError:
            raise bad("meters_per_unit", "not a number") from None
    color = attrs.get("color_space", COLOR_SPACES["srgb_rec709_display"])
    ours = {v: k for k, v in COLOR_SPACES.items()}
    if color not in ours and color not in COLOR_SPACES:
        raise bad("color_space", f"unknown colour space; known: {sorted(ours)}")
    provenance: dict[str, Any] = {}
    if KEY_PROVENANCE in attrs:
        provenance = json_loads(
            attrs[KEY_PROVENANCE],
            path=path,
            what="our provenance JSON",
            element=where,
            attribute=f"attributes[{KEY_PROVENANCE!r}]",
        )
        if not isinstance(provenance, dict):
            raise bad(KEY_PROVENANCE, "must be a JSON object")
    provenance.update(source=path.name, format="fourdgs", temporal_model=header.temporal_model, library=header.library)
    md = Metadata(
        name=attrs.get(KEY_NAME, path.stem),
        fps=None if motion is None else _fps(motion.times),
        frame=frame or as_frame(WRITTEN_FRAME),
        meters_per_unit=mpu,
        color_space=ours.get(color, color),
        provenance=provenance,
    )
    return check_metadata(md, path=path, element=where, attribute="attributes")


def _fps(times: np.ndarray) -> float | None:
    """The frame rate of evenly spaced times (rounded to 1e-6 when that is as close), else None."""
    if len(times) < 2:
        return None
    step = np.diff(times)
    if not np.allclose(step, step[0], rtol=1e-6, atol=1e-9):
        return None
    fps = float(1.0 / step[0])
    return round(fps, 6) if abs(round(fps, 6) - fps) < 1e-6 * fps else fps


# ----------------------------------------------------------------------------------- other hooks
def validate_file(path: str | Path) -> list[Problem]:
    """fourdgs's own validator (``fourdgs.validate.validate``): each finding as a :class:`Problem`.

    Errors and warnings keep their severity; notes are left out.
    """
    path = Path(path)
    report = _call(path, "validating it", _lib().validate.validate, path.read_bytes())
    return [
        Problem("fourdgs validator", None, None, f.message, severity="error" if f.severity == "error" else "warning")
        for f in report.findings
        if f.severity in ("error", "warning")
    ]


def describe(path: str | Path) -> dict[str, str]:
    """Lines for ``animus3d info``: the temporal model, the writer, the profile and the declared bounds."""
    path = Path(path)
    front = _call(path, "reading its records", _Front, path.read_bytes(), path)
    h, q = front.header, front.quantization
    out = {
        "4dgs model": f"{h.temporal_model}, {h.gaussian_count} gaussian ids, {h.duration_sec:g} s, "
        f"SH degree {h.sh_degree}",
        "4dgs writer": f"{h.library or '?'} (Header profile {h.profile or 'none'})",
    }
    if q is not None:
        out["4dgs bounds"] = ", ".join(f"{k} {float(v):.3g}" for k, v in sorted(q.bounds.items()))
    if h.attributes:
        out["4dgs attributes"] = ", ".join(f"{k}={v}" for k, v in sorted(h.attributes.items()))
    return out


# ----------------------------------------------------------------------------------- writing
class _Losses:
    """What the file cannot hold, said once per save: a warning listing it, or an error (``on_loss``)."""

    def __init__(self, path: Path, on_loss: str) -> None:
        self.path, self.on_loss = path, on_loss
        self.items: list[str] = []

    def add(self, text: str) -> None:
        self.items.append(text)

    def report(self) -> None:
        if not self.items:
            return
        listed = "; ".join(self.items)
        if self.on_loss == "error":
            raise FormatError(
                f"the .4dgs file cannot hold all of the asset: {listed} (on_loss='warn' writes it anyway)",
                path=self.path,
            )
        warnings.warn(f"{self.path}: not stored in the .4dgs file: {listed}", stacklevel=5)


def _rgb(sh: np.ndarray, losses: _Losses) -> np.ndarray:
    """``[N, 3]`` colour 0.5 + C0·DC in 0..1 (what fourdgs stores), counting the rows that leave it."""
    rgb = 0.5 + SH_C0 * sh[:, 0, :].astype(np.float64)
    out = (rgb < 0) | (rgb > 1)
    if out.any():
        rows = np.flatnonzero(out.any(axis=1))
        worst = float(np.max(np.maximum(-rgb, rgb - 1)))
        losses.add(
            f"{rows.size} splat(s) have a DC colour outside 0..1 (first: splat {int(rows[0])}, by up to "
            f"{worst:.4g}), clamped to 0..1, the range .4dgs stores colour in"
        )
    return np.clip(rgb, 0.0, 1.0)


def _sh_codes(sh: np.ndarray, losses: _Losses) -> np.ndarray | None:
    """``[N, 3·(K-1)]`` uint8 codes of the SH bands above degree 0, channel-major (spec section 6.5)."""
    if sh.shape[1] == 1:
        return None
    rest = sh[:, 1:, :].astype(np.float64)
    lo, hi = SH_RANGE
    out = (rest < lo) | (rest > hi)
    if out.any():
        rows = np.flatnonzero(out.reshape(len(rest), -1).any(axis=1))
        losses.add(
            f"{int(out.sum())} SH coefficient(s) above degree 0 lie outside [{lo:g}, {hi:g}] (first: splat "
            f"{int(rows[0])}), clamped to it, the range fourdgs's SH bytes cover"
        )
    codes = np.clip(np.rint((rest - lo) / (hi - lo) * 255.0), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(codes.transpose(0, 2, 1).reshape(len(rest), -1))


def _gaussians(splats: Splats, rgb: np.ndarray, t: float, static: bool, codes: np.ndarray | None = None) -> Any:
    """One fourdgs ``GaussianSet``: never fading (static) or all but (keyframe-delta), with no velocity."""
    n = splats.count
    colors = np.concatenate([rgb, splats.opacities.astype(np.float64)[:, None]], axis=1).astype(np.float32)
    return _lib().fourdgs.GaussianSet(
        positions=splats.means,
        scales=splats.scales,
        rotations=np.ascontiguousarray(splats.quats[:, [1, 2, 3, 0]]),
        colors=colors,
        motions=np.zeros((n, 3), np.float32),
        mu_t=np.full(n, t, np.float32),
        sigma_t=np.full(n, np.inf if static else SIGMA_KEYFRAME, np.float32),
        win_lo=np.zeros(n),
        win_hi=np.full(n, np.inf),
        sh=codes,
        sh_degree=splats.sh_degree if codes is not None else 0,
    )


def _check_grid(means: np.ndarray, scales: np.ndarray, profile: str, path: Path) -> None:
    """Refuse what fourdgs's position grid (pitch 2·k·median σ, signed 32-bit bins) cannot hold."""
    lib = _lib().fourdgs
    median = float(np.median(scales)) if scales.size else 1e-3
    if not (math.isfinite(median) and median > 0):
        raise FormatError(
            "the median σ is 0, and fourdgs derives its position grid from it (pitch 2·k·median σ), "
            "so no position could be stored",
            path=path,
            attribute="scales",
            value=median,
        )
    pitch = lib.Steps.of(lib.Bounds.for_profile(profile, median_scale=median)).pos
    span = float(np.max(means.max(axis=0) - means.min(axis=0))) if means.size else 0.0
    if span / pitch >= 2.0**30:
        raise FormatError(
            f"positions span {span:g} units, {span / pitch:.3g} bins of the {profile!r} grid (pitch "
            f"{pitch:.3g} = 2·k·median σ {median:.3g}), beyond the 2³⁰ a .4dgs position may use; pick "
            "a coarser profile",
            path=path,
            attribute="means",
            value=span,
        )


def _metadata_losses(md: Metadata, losses: _Losses, times: np.ndarray | None) -> None:
    """The metadata a keyframe-delta file has no place for (fourdgs writes no Header attributes there)."""
    if md.meters_per_unit != 1.0:
        losses.add(
            f"metadata meters_per_unit {md.meters_per_unit:g} (the values stay in the asset's units; reading assumes 1)"
        )
    if md.color_space != "srgb_rec709_display":
        losses.add(f"metadata color_space {md.color_space!r} (reading assumes 'srgb_rec709_display')")
    if md.name:
        losses.add(f"metadata name {md.name!r}")
    if md.provenance:
        losses.add(f"metadata provenance ({len(md.provenance)} key(s))")
    if times is not None and md.time_range is not None and tuple(md.time_range) != (times[0], times[-1]):
        losses.add(f"metadata time_range {list(md.time_range)} (reading takes the frames' range)")
    inferred = None if times is None else _fps(times)
    if times is not None and md.fps and (inferred is None or not math.isclose(inferred, md.fps, rel_tol=1e-6)):
        losses.add(
            f"metadata fps {md.fps:g} (reading infers the rate from the frame times, which give "
            f"{'none' if inferred is None else f'{inferred:g}'})"
        )


def _attributes(md: Metadata, path: Path) -> dict[str, str]:
    """The Header attributes of a static (gaussian-birth) file: fourdgs's keys and ours."""
    attrs = {
        KEY_FRAME: md.frame.code,
        KEY_NAME: md.name,
        "meters_per_unit": repr(float(md.meters_per_unit)),
        "color_space": COLOR_SPACES[md.color_space],
        "source": LIBRARY,
    }
    system = {v: k for k, v in COORDINATE_SYSTEMS.items()}.get(md.frame.code)
    if system is not None:
        attrs["coordinate_system"] = system
    if md.provenance:
        try:
            attrs[KEY_PROVENANCE] = json.dumps(md.provenance, allow_nan=False, sort_keys=True)
        except (TypeError, ValueError) as exc:
            raise FormatError(
                f"metadata.provenance cannot be written as JSON ({exc}); it must hold JSON values only",
                path=path,
                attribute="metadata.provenance",
            ) from None
    return attrs


def write(asset: SplatAsset, path: Path, stage: Stage, **options: Any) -> None:
    """Write ``asset`` as a ``.4dgs`` file through fourdgs: keyframe-delta when animated, else a static scene.

    A motion that is not baked (a motion field) is baked with :meth:`SplatAsset.baked_motion` first;
    what the file cannot hold (see the module docstring) is listed in one warning, or refused with
    ``on_loss="error"``.

    Args:
        asset: the asset.
        path: the ``.4dgs`` file.
        stage: the save's :class:`~animus3d_io.atomic.Stage`; the file goes to ``stage.reserve(path)``.
        **options: see :class:`~animus3d_io.formats.fourdgs_options.FourdgsWriteOptions`.

    Raises:
        OptionError: an unknown option or a value that does not fit.
        FormatError: ``on_loss="error"`` and something would be lost, a scene fourdgs's position grid
            cannot hold (median σ of 0, or too many bins), or fourdgs refuses the scene.
    """
    path = Path(path)
    opts = FourdgsWriteOptions.parse(options, path=path)
    losses = _Losses(path, opts.on_loss)
    if asset.splats.extras:
        losses.add(f"the per-splat extras {sorted(asset.splats.extras)}")
    if asset.motion is None:
        blob = _static_blob(asset, path, opts, losses)
    else:
        blob = _keyframe_blob(asset, path, opts, losses)
    with open(stage.reserve(path), "wb") as fh:
        fh.write(blob)


def _static_blob(asset: SplatAsset, path: Path, opts: FourdgsWriteOptions, losses: _Losses) -> bytes:
    lib = _lib()
    md, s = asset.metadata, asset.splats
    if md.time_range is not None:
        losses.add(f"metadata time_range {list(md.time_range)} of a static asset")
    if md.fps is not None:
        losses.add(f"metadata fps {md.fps:g} of a static asset")
    rgb, codes = _rgb(s.sh, losses), _sh_codes(s.sh, losses)
    attrs = _attributes(md, path)
    losses.report()
    _check_grid(s.means, s.scales, opts.profile, path)
    options = lib.fourdgs.WriteOptions(
        profile=opts.profile, scene_profile="baked", metadata=attrs, library=LIBRARY, preserve_source_ids=True
    )
    buffer = io.BytesIO()
    _call(
        path,
        "encoding the static scene",
        lib.fourdgs.write,
        buffer,
        _gaussians(s, rgb, 0.0, True, codes),
        0.0,
        options=options,
    )
    return buffer.getvalue()


def _keyframe_blob(asset: SplatAsset, path: Path, opts: FourdgsWriteOptions, losses: _Losses) -> bytes:
    lib = _lib()
    md = asset.metadata
    baked = asset.baked_motion()
    if baked is None:  # write() makes a keyframe blob only for an asset with a motion
        raise FormatError("a keyframe-delta file needs a motion", path=path)
    times = np.asarray(baked.times, np.float64)
    fps = float(md.fps) if md.fps else _fps(times)
    if asset.motion is not None and not isinstance(asset.motion, BakedMotion):
        rate = f"{fps:g} fps" if fps else "irregular times"
        losses.add(f"the {asset.motion.kind!r} motion, stored as {baked.num_frames} baked frames ({rate})")
    canonical = asset.splats
    first = baked.frame_splats(0, canonical)
    if not all(
        np.array_equal(getattr(first, a), getattr(canonical, a)) for a in ("means", "quats", "scales", "opacities")
    ):
        losses.add(
            "the canonical (rest) splats, which differ from frame 0 (a keyframe-delta file holds the frames "
            "only; reading makes frame 0 the canonical)"
        )
    if canonical.sh_degree:
        k = canonical.sh.shape[1]
        losses.add(
            f"SH degree {canonical.sh_degree} → 0: the {3 * (k - 1)} coefficients per splat above degree 0 "
            "(fourdgs 0.6.0 writes keyframe-delta colour as RGB only), so view-dependent colour"
        )
    if times[0] != 0.0:
        losses.add(
            f"the start time {times[0]:g} s (a keyframe-delta timeline starts at 0: frame times are shifted "
            f"by {-times[0]:g} s)"
        )
    _metadata_losses(md, losses, times)
    rgb = _rgb(canonical.sh, losses)
    losses.report()
    dc = canonical.replace(sh=canonical.sh[:, :1], extras={})
    rdf = convert_frame(asset.replace(splats=dc, motion=baked), WRITTEN_FRAME)  # DC turns exactly: colour is kept
    rdf_baked = rdf.baked_motion()  # convert_frame keeps baked frames baked: the turned frames themselves
    if rdf_baked is None:
        raise FormatError("a keyframe-delta file needs a motion", path=path)
    frames = [rdf_baked.frame_splats(k, rdf.splats) for k in range(baked.num_frames)]
    _check_grid(
        np.concatenate([f.means for f in frames]), np.concatenate([f.scales for f in frames]), opts.profile, path
    )
    start = times - times[0]
    step = 1.0 / fps if fps else (float(start[-1] - start[-2]) if len(start) > 1 else 1.0)
    ids = np.arange(canonical.count, dtype=np.int64)
    samples = [
        lib.Sample(t0=float(t), ids=ids, gaussians=_gaussians(f, rgb, float(t), False)) for t, f in zip(start, frames)
    ]
    mode = {"chained": lib.rec.DELTA_MODE_CHAINED, "keyframe": lib.rec.DELTA_MODE_KEYFRAME}[opts.delta_mode]
    kd = lib.KeyframeDeltaOptions(keyframe_every=opts.keyframe_every, delta_mode=mode)
    return _call(
        path,
        "encoding the keyframe-delta sequence",
        lib.kdf.write_sequence,
        samples,
        float(start[-1] + step),
        kd=kd,
        profile=opts.profile,
        library=LIBRARY,
    )
