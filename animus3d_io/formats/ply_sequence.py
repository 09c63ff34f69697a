"""PLY sequences: a folder of per-frame 3DGS PLY files plus a ``sequence.json`` manifest.

Layout written::

    walk/
      sequence.json        the manifest (schemas/sequence_manifest.schema.json)
      canonical.ply        the canonical (rest) splats
      frame_0000.ply …     the splats at each frame: same splats, same order

Every frame file is a complete 3DGS PLY, so any splat viewer opens it. Reading turns the frames
into a :class:`~animus3d_io.motion.BakedMotion`: offsets from the canonical means, plus per-frame
quaternions, scales or opacities only for the attributes that actually change. The manifest is
checked against its JSON Schema on read and on write.
"""

from __future__ import annotations

import json
import re
import warnings
from dataclasses import replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ..asset import Metadata, SplatAsset
from ..atomic import Stage
from ..errors import FormatError, Problem
from ..frame import CoordinateFrame, as_frame
from ..json_text import loads as json_loads
from ..motion import BakedMotion
from ..progress import progress
from ..provenance import source_record
from ..resources import read_schema
from ..splats import Splats
from . import ply
from .foreign import sog_meta_error
from .ply_options import PlySequenceReadOptions, PlySequenceWriteOptions
from .value_checks import check_metadata

MANIFEST = "sequence.json"
CANONICAL = "canonical.ply"
FORMAT_ID = "animus3d-ply-sequence"
SCHEMA_NAME = "sequence_manifest.schema.json"
SOG_META = "meta.json"
"""The metadata file of a PlayCanvas SOG folder, recognised (and refused) when a folder has no manifest."""
_FRAME_FILE = re.compile(r"^frame_.*\.ply$")


@lru_cache(maxsize=1)
def _schema() -> dict[str, Any]:
    return read_schema(SCHEMA_NAME)


def check_manifest(data: Any, manifest: Path) -> None:
    """Validate a manifest against the JSON Schema and the rules a schema cannot state.

    Raises:
        FormatError: naming the manifest file and the JSON pointer of the first error.
    """
    from jsonschema import Draft202012Validator

    errors = sorted(Draft202012Validator(_schema()).iter_errors(data), key=lambda e: list(map(str, e.absolute_path)))
    if errors:
        err = errors[0]
        pointer = "".join(f"/{p}" for p in err.absolute_path) or "/"
        more = f" ({len(errors)} schema errors in all)" if len(errors) > 1 else ""
        message = err.message
        if len(message) > 200:  # jsonschema quotes the value: shorten the quote, keep the reason
            quoted = repr(err.instance)
            message = message.replace(quoted, quoted[:40] + "…" + quoted[-8:]) if quoted in message else message
            message = message if len(message) <= 300 else message[:297] + "..."
        raise FormatError(f"at JSON pointer {pointer!r}: {message}{more}", path=manifest)
    frames = data["frames"]
    for k in range(1, len(frames)):
        if not frames[k]["time"] > frames[k - 1]["time"]:
            raise FormatError(
                f"at JSON pointer '/frames/{k}/time': frame times must be strictly increasing "
                f"(frame {k - 1} is at {frames[k - 1]['time']})",
                path=manifest,
                value=frames[k]["time"],
            )
    users: dict[str, str] = {} if data.get("canonical") is None else {data["canonical"]: "the canonical"}
    for k, entry in enumerate(frames):
        if entry["file"] in users:
            raise FormatError(
                f"at JSON pointer '/frames/{k}/file': the file is already used by {users[entry['file']]}",
                path=manifest,
                value=entry["file"],
            )
        users[entry["file"]] = f"frame {k}"


def _template(folder: Path) -> str:
    plys = sorted(p.name for p in folder.glob("*.ply"))[:4] or ["frame_0000.ply", "frame_0001.ply"]
    example = {
        "format": FORMAT_ID,
        "version": 1,
        "name": folder.name,
        "fps": 24.0,
        "frame": "RDF",
        "color_space": "srgb_rec709_display",
        "frames": [{"file": name, "time": round(k / 24.0, 6)} for k, name in enumerate(plys)],
    }
    return json.dumps(example, indent=2)


def _locate(path: Path) -> tuple[Path, Path]:
    """``(folder, manifest)`` for a folder or a manifest path."""
    if path.is_dir():
        manifest = path / MANIFEST
        sog = path / SOG_META
        if not manifest.exists() and sog.is_file():
            try:
                error = sog_meta_error(json_loads(sog.read_bytes(), path=sog), sog)
            except (OSError, ValueError):  # not JSON (FormatError is a ValueError): not SOG either
                error = None
            if error is not None:
                raise error
        if not manifest.exists():
            plys = len(list(path.glob("*.ply")))
            raise FormatError(
                f"no {MANIFEST} in this folder ({plys} .ply files found). A PLY sequence needs a manifest that "
                f"lists its frames and their times; write {manifest} like this (its JSON Schema ships with "
                f"the package: animus3d_io/schemas/{SCHEMA_NAME}):\n{_template(path)}",
                path=path,
            )
        return path, manifest
    return path.parent, path


def _load_json(manifest: Path) -> Any:
    """The parsed manifest; a PlayCanvas SOG ``meta.json`` is refused here, before the schema check.

    Parsed by :func:`animus3d_io.json_text.loads`: ``NaN``, ``Infinity`` and numbers beyond float64 (fps,
    meters_per_unit, time_range, frame times), integers beyond 64 bits and deep nesting are refused with
    their JSON pointer.
    """
    data = json_loads(manifest.read_bytes(), path=manifest)
    sog = sog_meta_error(data, manifest)
    if sog is not None:
        raise sog
    return data


def _inside(folder: Path, name: str, manifest: Path, pointer: str, what: str) -> Path:
    """``folder / name`` when it is a file whose real path (symbolic links followed) lies in ``folder``.

    Raises:
        FormatError: no such file, a name the file system refuses (too long …), or a link that leads
            out of the folder, as glTF buffer URIs that escape are refused.
    """
    target = folder / name
    try:
        real, home, present = target.resolve(), folder.resolve(), target.is_file()
    except OSError as exc:  # ENAMETOOLONG, ELOOP …: the name cannot be a file of this folder
        raise FormatError(
            f"at JSON pointer {pointer!r}: {what}: not a usable file name ({exc.strerror})", path=manifest, value=name
        ) from None
    if not present:
        raise FormatError(
            f"at JSON pointer {pointer!r}: {what} is missing: no such file in {folder}", path=manifest, value=name
        )
    if not real.is_relative_to(home):
        raise FormatError(
            f"at JSON pointer {pointer!r}: {what} is a link to a file outside the sequence folder; "
            "every file of a sequence must lie in its folder",
            path=manifest,
            value=name,
        )
    return target


def _check_files(folder: Path, manifest: Path, data: dict[str, Any]) -> None:
    for k, entry in enumerate(data["frames"]):
        _inside(folder, entry["file"], manifest, f"/frames/{k}/file", f"frame {k}")
    canonical = data.get("canonical")
    if canonical is not None:
        _inside(folder, canonical, manifest, "/canonical", "the canonical")
    listed = {e["file"] for e in data["frames"]} | {canonical}
    extra = sorted(p.name for p in folder.iterdir() if _FRAME_FILE.match(p.name) and p.name not in listed)
    if extra:
        raise FormatError(
            f"{len(extra)} frame file(s) in the folder are not listed in 'frames' ({', '.join(extra[:5])}"
            f"{' …' if len(extra) > 5 else ''}): add them to the manifest or remove them",
            path=manifest,
            value=extra[0],
        )


def _first_diff(a: np.ndarray, b: np.ndarray) -> int:
    diff = (a != b).reshape(a.shape[0], -1).any(axis=1)
    return int(np.flatnonzero(diff)[0])


def _static_check(k: int, path: Path, frame: Splats, canon: Splats, varying: str) -> None:
    """A frame may move its splats but not change their SH or extras (BakedMotion cannot hold that)."""
    what: tuple[str, int | None, str] | None = None
    if frame.sh.shape != canon.sh.shape:
        what = ("f_rest_*", None, f"SH degree {frame.sh_degree} differs from the canonical's {canon.sh_degree}")
    elif not np.array_equal(frame.sh, canon.sh):
        row = _first_diff(frame.sh, canon.sh)
        kk, c = np.argwhere(frame.sh[row] != canon.sh[row])[0]
        rest = canon.sh.shape[1] - 1
        name = f"f_dc_{c}" if kk == 0 else f"f_rest_{c * rest + kk - 1}"
        what = (name, row, f"colour (SH) differs from the canonical's {float(canon.sh[row, kk, c])!r}")
    elif set(frame.extras) != set(canon.extras):
        what = (
            "extras",
            None,
            f"extra properties {sorted(frame.extras)} differ from the canonical's {sorted(canon.extras)}",
        )
    else:
        for name in canon.extras:
            a, b = frame.extras[name], canon.extras[name]
            if a.shape != b.shape or not np.array_equal(a, b, equal_nan=True):
                what = (
                    name,
                    _first_diff(a, b) if a.shape == b.shape else None,
                    "extra property differs from the canonical's",
                )
                break
    if what is None:
        return
    attribute, index, message = what
    message = f"frame {k}: {message}; per-frame motion can change positions, rotations, scales and opacities only"
    if varying == "error":
        raise FormatError(
            message + " (read with varying='canonical' to keep the canonical's values)",
            path=path,
            element=ply.ELEMENT,
            index=index,
            attribute=attribute,
        )
    warnings.warn(f"{path}: {message}; the canonical's values are kept", stacklevel=4)


def read(path: str | Path, *, assume_frame: CoordinateFrame | str | None = None, varying: str = "error") -> SplatAsset:
    """Read a PLY sequence (its folder or its ``sequence.json``).

    Args:
        path: the sequence folder, or its manifest.
        assume_frame: the coordinate frame the data is in, a label overriding the one the manifest
            records (default: the manifest's, else ``RDF``); no value moves.
        varying: what to do when a frame changes SH colours or extra properties, which a
            BakedMotion cannot carry: ``"error"`` (default) or ``"canonical"`` (keep the
            canonical's values, with a warning).

    Raises:
        OptionError: ``assume_frame`` or ``varying`` does not fit (see
            :class:`~animus3d_io.formats.ply_options.PlySequenceReadOptions`).
        FormatError: a bad manifest (file + JSON pointer), a missing or unlisted frame file, a
            frame whose splat count differs from the canonical's, or a malformed PLY.
    """
    opts = PlySequenceReadOptions.parse({"assume_frame": assume_frame, "varying": varying}, path=path)
    frame, varying = opts.assume_frame, opts.varying
    folder, manifest = _locate(Path(path))
    data = _load_json(manifest)
    check_manifest(data, manifest)
    _check_files(folder, manifest, data)
    entries = data["frames"]
    canon_name = data.get("canonical")
    if canon_name is None and not entries:
        raise FormatError("the manifest names no canonical and no frames: there are no splats", path=manifest)
    canon_path = folder / (canon_name or entries[0]["file"])
    canon, _ = ply.read_splats(canon_path)
    n = canon.count
    frames: list[Splats] = []
    for k, entry in enumerate(progress(entries, desc="reading frames", total=len(entries))):
        frame_path = folder / entry["file"]
        splats, _ = ply.read_splats(frame_path)
        if splats.count != n:
            raise FormatError(
                f"frame {k} has {splats.count} splats but the canonical {canon_path.name} has {n}; "
                "every frame must hold the same splats in the same order",
                path=frame_path,
                element=ply.ELEMENT,
                value=splats.count,
            )
        _static_check(k, frame_path, splats, canon, varying)
        frames.append(splats)
    motion = _baked(frames, canon, entries) if frames else None
    return SplatAsset(canon, motion, _metadata(data, folder, frame))


def validate_file(path: str | Path) -> list[Problem]:
    """Format-level problems of a sequence: the manifest, its files, and every PLY's own problems.

    Each PLY problem's attribute is prefixed with its file name (``frame_0003.ply:vertex.x``).
    """
    try:
        folder, manifest = _locate(Path(path))
        data = _load_json(manifest)
        check_manifest(data, manifest)
        _check_files(folder, manifest, data)
    except FormatError as exc:  # named after the JSON file at fault (a manifest, or a SOG meta.json)
        where = Path(exc.path).name if exc.path and Path(exc.path).suffix.lower() == ".json" else MANIFEST
        return [Problem(where, exc.index, exc.value, exc.reason)]
    names = ([data["canonical"]] if data.get("canonical") else []) + [e["file"] for e in data["frames"]]
    out = []
    for name in names:
        out += [replace(p, attribute=f"{name}:{p.attribute}") for p in ply.validate_file(folder / name)]
    try:
        with warnings.catch_warnings():  # what read() warns about is listed above, per file, as warnings
            warnings.simplefilter("ignore")
            read(folder)
    except FormatError as exc:  # counts or colours that differ between frames
        if not any(p.severity == "error" for p in out):
            out.append(Problem(Path(exc.path or "").name or "sequence", exc.index, exc.value, exc.reason))
    return out


def _baked(frames: list[Splats], canon: Splats, entries: list[dict[str, Any]]) -> BakedMotion:
    offsets = np.stack([(f.means.astype(np.float64) - canon.means).astype(np.float32) for f in frames])

    def changing(name: str) -> np.ndarray | None:
        ref = getattr(canon, name)
        if all(np.array_equal(getattr(f, name), ref) for f in frames):
            return None
        return np.stack([getattr(f, name) for f in frames])

    return BakedMotion(
        times=np.array([e["time"] for e in entries], np.float64),
        offsets=offsets,
        quats=changing("quats"),
        scales=changing("scales"),
        opacities=changing("opacities"),
    )


def _metadata(data: dict[str, Any], folder: Path, frame: Any) -> Metadata:
    provenance = dict(data.get("provenance", {}))
    provenance.update(**source_record(folder, folder / MANIFEST), format="ply-sequence")
    tr = data.get("time_range")
    md = Metadata(
        name=data.get("name", folder.name),
        fps=data["fps"],
        time_range=None if tr is None else tuple(tr),
        frame=as_frame(frame if frame is not None else data.get("frame", "RDF")),
        meters_per_unit=data.get("meters_per_unit", 1.0),
        color_space=data.get("color_space", "srgb_rec709_display"),
        provenance=provenance,
    )
    return check_metadata(md, path=folder / MANIFEST, attribute="manifest")


def _refuse_foreign_folder(path: Path) -> None:
    """Saving replaces the whole folder, so only ever replace a previous PLY sequence."""
    if not path.exists():
        return
    if not path.is_dir():
        raise FormatError("exists and is not a folder; a PLY sequence is written as a folder", path=path)
    foreign = sorted(
        p.name for p in path.iterdir() if p.name not in (MANIFEST, CANONICAL) and not _FRAME_FILE.match(p.name)
    )
    if foreign:
        raise FormatError(
            f"the folder holds files that are not part of a PLY sequence ({', '.join(foreign[:5])}"
            f"{' …' if len(foreign) > 5 else ''}); saving would replace the whole folder, so "
            "choose a new or empty folder",
            path=path,
        )


def _fps(metadata: Metadata, times: np.ndarray) -> float | None:
    if metadata.fps:
        return float(metadata.fps)
    if len(times) >= 2:
        step = np.diff(times)
        if np.allclose(step, step[0], rtol=1e-6, atol=1e-9):
            return float(1.0 / step[0])
    return None


def write(asset: SplatAsset, path: Path, stage: Stage, **options: Any) -> None:
    """Write ``canonical.ply``, ``frame_0000.ply`` … and ``sequence.json`` into a staged folder.

    A motion that is not baked (e.g. a motion field) is baked with :meth:`SplatAsset.baked_motion`
    first, with a warning that says so; a static asset gets an empty ``frames`` list.

    Args:
        asset: the asset.
        path: the sequence folder; an existing folder is replaced only if it holds nothing but a
            previous sequence.
        stage: the save's :class:`~animus3d_io.atomic.Stage`.
        **options: see :class:`~animus3d_io.formats.ply_options.PlySequenceWriteOptions` (``ascii``:
            write ASCII PLY files; ``frame``: ``"RDF"``, the default, rotates the canonical and every
            frame into the COLMAP frame that PLY consumers assume, SH included, and ``"asset"`` keeps
            the asset's own); strings such as ``"false"`` are parsed, never taken as truthy.

    Raises:
        OptionError: an unknown option or a value that does not fit (names the valid options).
        FormatError: the folder holds other files, or the manifest cannot be written.
    """
    path = Path(path)
    opts = PlySequenceWriteOptions.parse(options, path=path)
    ascii = opts.ascii
    _refuse_foreign_folder(path)
    baked = asset.baked_motion()
    times = np.zeros(0) if baked is None else baked.times
    fps = _fps(asset.metadata, times)
    if baked is not None and asset.motion is not None and not isinstance(asset.motion, BakedMotion):
        rate = f"{fps:g} fps" if fps else "irregular times"
        warnings.warn(
            f"{path}: the {asset.motion.kind!r} motion was baked to {baked.num_frames} frames "
            f"({rate}) for the PLY sequence; the motion itself "
            "is not stored",
            stacklevel=3,
        )
    asset = ply.in_ply_frame(asset.replace(motion=baked), opts.frame)  # baked first: a baked motion turns exactly
    baked, md = asset.baked_motion(), asset.metadata  # the baked frames, turned (baked_motion() returns them as is)
    manifest: dict[str, Any] = {
        "format": FORMAT_ID,
        "version": 1,
        "name": md.name,
        "fps": fps,
        "frame": md.frame.code,
        "color_space": md.color_space,
        "meters_per_unit": float(md.meters_per_unit),
        "canonical": CANONICAL,
        "frames": [{"file": f"frame_{k:04d}.ply", "time": float(t)} for k, t in enumerate(times)],
    }
    if md.time_range is not None:
        manifest["time_range"] = list(md.time_range)
    if md.provenance:
        manifest["provenance"] = md.provenance
    try:
        text = json.dumps(manifest, indent=2, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise FormatError(
            f"the manifest cannot be written as JSON ({exc}); metadata.provenance must hold JSON values only",
            path=path / MANIFEST,
        ) from None
    check_manifest(json.loads(text), path / MANIFEST)
    tmp = stage.reserve(path, directory=True)
    ply.write_splats(asset.splats, tmp / CANONICAL, md, ascii=ascii)
    if baked is not None:  # a static asset has no frames
        for k, entry in enumerate(progress(manifest["frames"], desc="writing frames", total=len(times))):
            ply.write_splats(baked.frame_splats(k, asset.splats), tmp / entry["file"], md, ascii=ascii)
    (tmp / MANIFEST).write_text(text + "\n", encoding="utf-8")
