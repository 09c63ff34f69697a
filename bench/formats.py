"""Benchmark: write and read N splats in every format of the table, with file sizes, against
splat-transform and gsply in the same run.

For each format (``--formats``, default all): the asset (N splats, SH degree 3, in RDF, the 3DGS
PLY frame) is written and read back, and where splat-transform (npm, ``tools/node``) or gsply
(PyPI, numba) handles the format, the same operation is run by them, in the same run, timed the same
way. Every group runs its cases interleaved (A, B, C, then B, C, A, …; ``bench/_timing.py``) after
``--warmup`` untimed rounds; each call is timed by ``time.perf_counter`` around it; outputs are
deleted (untimed) before every write. Printed per group: median, min and max seconds, the ratio of
medians against the group's baseline and the range of per-round ratios (the noise); then one table
of all formats, and the load average before and after.

Like with like:

- **In this process** (``animus3d_io.save`` / ``animus3d_io.load``, the public API with its
  defaults) against gsply in this process. ``save`` is durable (temporary file, ``fsync``, rename,
  ``fsync`` of the folder) and gsply's writers are not, so gsply is timed both plain and followed by
  the same ``fsync``, rename and folder ``fsync`` ("gsply, durable"): the durable one is the like for
  like. gsply reads PLY as zero-copy views of the raw (log σ, logit α, unnormalised quaternion)
  columns with no checks; ``load`` returns activated, checked arrays, so gsply is also timed
  followed by its own fused activation (``apply_pre_activations``), which gives the same arrays.
  gsply is JIT-compiled by numba: one small call of each gsply function runs before anything is
  timed (its time, the compile or the load from numba's cache, is printed), and the warm-up rounds
  come on top. gsply's numba kernels run on every core (``parallel=True``); ours run on one.
  ``load`` also hashes the file (BLAKE3, for ``metadata.provenance``): ``load`` with the hash
  skipped (``animus3d_io.provenance.file_source_digest`` stubbed for that case only) is shown beside it.
  The floors are the durable raw write of the file's bytes (``durable_write``) and ``np.fromfile``.
  gsply writes a compressed PLY in the splats' own order; ``save`` sorts them along the Morton curve
  first (as splat-transform does), so ``save(..., order="keep")`` is shown too: that is the like for like.
- **As whole processes** against gsply, for the formats it reads: ``python -c "animus3d_io.load(path)"``
  against a fresh interpreter that imports gsply, reads and activates (numba's kernels then load from
  gsply's cache). That is what a one-off read from a command or a DCC script costs.
- **As whole processes** against splat-transform's CLI, a node process: write is PLY → format
  (``python -m animus3d_io --quiet convert in.ply out.X`` against ``node cli.mjs -q -w [-g cpu]
  in.ply out.X``), read is format → nothing (``python -c "animus3d_io.load(path)"`` against ``node
  cli.mjs -q path -N null``: splat-transform's readers are lazy, so ``null`` alone reads only the
  header; ``-N``, its NaN/Inf filter, reads every value, as ``load`` checks every value).
  ``python -c "import animus3d_io"`` and ``node -e 0`` are the start-up costs of each side (shown,
  not subtracted). The children import this checkout's ``animus3d_io`` (``PYTHONPATH``).
  splat-transform's SOG writer on the CPU (``-g cpu``, no GPU here) runs its k-means for more than
  15 minutes at 200k splats, so the SOG write processes run on the first ``--st-sog-splats`` splats
  (default 5,000: splat-transform takes about 50 s for them here), both sides.

gsply 0.4.6 reads and writes PLY, PlayCanvas compressed PLY and SPZ here; it reads SOG only with
``imagecodecs`` (not installed, so not compared). splat-transform 3.10 reads and writes PLY,
compressed PLY, SPZ and SOG, reads ``.splat`` and writes GLB.

    python bench/formats.py                                  # 1M splats, 3 repeats, every format
    python bench/formats.py --splats 200000 --repeats 5 --formats ply,spz --out formats.json

Flags: ``--splats`` N (default 1,000,000), ``--repeats`` timed rounds per group (default 3),
``--warmup`` untimed rounds (default 1), ``--formats`` (comma-separated names, default all),
``--data`` ``structured`` (default: capture-like, splats on surfaces with small SH, whose sizes are
representative) or ``random`` (as ``bench/ply.py``), ``--st-sog-splats``, ``--no-processes`` (skip
the whole-process groups), ``--spz-levels 6,9,12`` (SPZ writes at these zstd levels, interleaved,
times and sizes against the last), ``--out`` a JSON file of every time and size.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import json
import os
import platform
import shutil
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np
from _timing import Process, Times, durable_write, footer, header, interleaved, load_average, median, python, ratios
from _timing import report as print_group

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # this checkout's animus3d_io, wherever `pip install -e` points
CHILD_ENV = {"PYTHONPATH": str(ROOT)}  # and the same in the child processes

import animus3d_io  # noqa: E402
from animus3d_io import Metadata, SplatAsset, Splats  # noqa: E402
from animus3d_io import provenance as provenance_module  # noqa: E402
from animus3d_io.progress import set_enabled  # noqa: E402

CLI = ROOT / "tools" / "node" / "node_modules" / "@playcanvas" / "splat-transform" / "bin" / "cli.mjs"


@dataclass(frozen=True)
class FormatCase:
    """One format of the table and who else handles it.

    Attributes:
        name: the format's name in ``animus3d_io.registry``.
        suffix: the output's suffix ("" for a folder).
        st_read / st_write: splat-transform reads / writes it.
        gsply: gsply's kind (``"ply"``, ``"compressed"``, ``"spz"``) or None.
        st_gpu_flag: the format's writer needs ``-g cpu`` in splat-transform (SOG).
    """

    name: str
    suffix: str
    st_read: bool = False
    st_write: bool = False
    gsply: str | None = None
    st_gpu_flag: bool = False


CASES = (
    FormatCase("ply", ".ply", st_read=True, st_write=True, gsply="ply"),
    FormatCase("ply-compressed", ".compressed.ply", st_read=True, st_write=True, gsply="compressed"),
    FormatCase("spz", ".spz", st_read=True, st_write=True, gsply="spz"),
    FormatCase("sog", ".sog", st_read=True, st_write=True, st_gpu_flag=True),
    FormatCase("splat", ".splat", st_read=True),
    FormatCase("gltf", ".glb", st_write=True),
    FormatCase("usd", ".usdc"),
    FormatCase("ply-sequence", ""),
    FormatCase("fourdgs", ".4dgs"),
)


# ------------------------------------------------------------------------------------------------ data
def random_splats(n: int, seed: int = 0) -> Splats:
    """N random splats at SH degree 3, drawn as ``bench/ply.py`` draws them (σ within SPZ's range)."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return Splats(
        means=rng.normal(size=(n, 3)).astype(np.float32),
        quats=q.astype(np.float32),
        scales=np.exp(rng.uniform(-6, 0, size=(n, 3))).astype(np.float32),
        opacities=rng.uniform(0.001, 0.999, n).astype(np.float32),
        sh=(rng.normal(size=(n, 16, 3)) * 0.3).astype(np.float32),
    )


def structured_splats(n: int, seed: int = 0) -> Splats:
    """N capture-like splats at SH degree 3: what trained scenes look like to a compressor.

    Positions lie on a sphere, a floor and a wall (2 cm noise), in random order (as a trainer's
    densification leaves them); log σ ~ N(−4.5, 1); α ~ Beta(½, ½) (most splats nearly clear or
    nearly opaque); DC ~ N(0, 0.7); the higher SH bands are Laplacian with scales 0.08, 0.04 and
    0.02 for degrees 1, 2 and 3 (mostly near zero, with heavy tails).
    """
    rng = np.random.default_rng(seed)
    kind = rng.integers(0, 3, n)[:, None]
    u, v = rng.uniform(-1.0, 1.0, (2, n))
    theta, phi = np.arccos(u), np.pi * v
    sphere = 1.5 * np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=1)
    floor = np.stack([6 * u, np.full(n, 1.6), 6 * v], axis=1)
    wall = np.stack([6 * u, 3 * v - 1.4, np.full(n, 5.0)], axis=1)
    means = np.where(kind == 0, sphere, np.where(kind == 1, floor, wall)) + rng.normal(0, 0.02, (n, 3))
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    sh = np.empty((n, 16, 3))
    sh[:, 0] = rng.normal(0, 0.7, (n, 3))
    for degree, spread in ((1, 0.08), (2, 0.04), (3, 0.02)):
        sh[:, degree * degree : (degree + 1) ** 2] = rng.laplace(0, spread, (n, 2 * degree + 1, 3))
    return Splats(
        means=means.astype(np.float32),
        quats=q.astype(np.float32),
        scales=np.exp(np.clip(rng.normal(-4.5, 1.0, (n, 3)), -9.9, 5.9)).astype(np.float32),
        opacities=np.clip(rng.beta(0.5, 0.5, n), 0.001, 0.999).astype(np.float32),
        sh=sh.astype(np.float32),
    )


def make_asset(n: int, data: str) -> SplatAsset:
    splats = structured_splats(n) if data == "structured" else random_splats(n)
    return SplatAsset(splats, None, Metadata(name="bench", frame="RDF"))


def size_of(path: Path) -> int:
    """Bytes of a file, or of every file under a folder."""
    if path.is_dir():
        return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    return path.stat().st_size


def remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    else:
        path.unlink(missing_ok=True)


# ----------------------------------------------------------------------------------------------- gsply
def gsply_module() -> Any:
    try:
        import gsply
    except ImportError:
        return None
    return gsply


def gsply_data(gsply: Any, splats: Splats, linear: bool) -> Any:
    """A fresh ``GSData`` of the splats: activated (``linear``: σ and α, as ``Splats`` holds them; gsply's
    writers turn them into log σ and logit α themselves, in place, so every call needs a fresh copy) or
    already as PLY stores them (log σ, logit α: what ``write_spz`` takes)."""
    from gsply.gsdata import DataFormat, create_ply_format, create_rasterizer_format

    fmt = create_rasterizer_format(3) if linear else create_ply_format(3)
    fmt["sh0"] = DataFormat.SH0_SH
    if linear:
        scales, opacities = splats.scales.copy(), splats.opacities.copy()
    else:
        a = splats.opacities.astype(np.float64)
        scales = np.log(splats.scales)
        opacities = (np.log(a) - np.log1p(-a)).astype(np.float32)
    return gsply.GSData(
        means=splats.means,
        scales=scales,
        quats=splats.quats,
        opacities=opacities,
        sh0=np.ascontiguousarray(splats.sh[:, 0, :]),
        shN=np.ascontiguousarray(splats.sh[:, 1:, :]),
        _format=fmt,
    )


def gsply_calls(gsply: Any, kind: str, splats: Splats) -> tuple[Callable[[Path], None], Callable[[Path], Any]]:
    """``(write(path), read(path))`` of gsply for one format kind."""
    if kind == "spz":
        ply_values = gsply_data(gsply, splats, linear=False)  # write_spz takes log σ / logit α; it does not convert

        def write(path: Path) -> None:
            gsply.write_spz(path, ply_values, version=4)

        return write, gsply.read_spz

    def write(path: Path) -> None:
        gsply.plywrite(path, gsply_data(gsply, splats, linear=True), compressed=kind == "compressed")

    return write, gsply.plyread


def durable(write: Callable[[Path], None], path: Path) -> None:
    """``write`` into a temporary name beside ``path``, then ``fsync``, rename, ``fsync`` the folder (as ``save``)."""
    tmp = path.with_name("tmp-" + path.name)
    write(tmp)
    fd = os.open(tmp, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def gsply_warmup(gsply: Any, kinds: set[str], folder: Path) -> dict[str, float]:
    """One small call of every gsply function to be timed (numba JIT or cache load); seconds per call."""
    small = structured_splats(2048, seed=1)
    out: dict[str, float] = {}
    for kind in sorted(kinds):
        write, read = gsply_calls(gsply, kind, small)
        path = folder / {"ply": "w.ply", "compressed": "w.compressed.ply", "spz": "w.spz"}[kind]
        t0 = time.perf_counter()
        write(path)
        data = read(path)
        gsply.apply_pre_activations(data, inplace=True)
        out[kind] = time.perf_counter() - t0
    return out


# ------------------------------------------------------------------------------------------------ ours
@contextlib.contextmanager
def no_file_hash() -> Iterator[None]:
    """``animus3d_io.provenance.file_source_digest`` stubbed (for the "hash skipped" case only)."""
    real = provenance_module.file_source_digest
    provenance_module.file_source_digest = lambda path: "0" * 64  # type: ignore[assignment]
    try:
        yield
    finally:
        provenance_module.file_source_digest = real  # type: ignore[assignment]


def load_with_numba(path: Path) -> SplatAsset:
    """``load`` with the opt-in numba accelerator (``animus3d_io.accel``), then back to numpy."""
    from animus3d_io import accel

    accel.set_accelerator("numba")
    try:
        return animus3d_io.load(path)
    finally:
        accel.set_accelerator("numpy")


NUMBA_FORMATS = ("ply-compressed", "spz")
"""The formats whose decoders have numba kernels."""


def load_without_hash(path: Path) -> SplatAsset:
    with no_file_hash():
        return animus3d_io.load(path)


LOAD_SNIPPET = (
    "import sys, warnings; warnings.simplefilter('ignore'); import animus3d_io; animus3d_io.load(sys.argv[1])"
)


# ----------------------------------------------------------------------------------------------- groups
def run_group(
    title: str, cases: dict[str, Callable[[], object]], labels: dict[str, str], baseline: str, args: Any, **kw: Any
) -> Times:
    times = interleaved(cases, repeats=args.repeats, warmup=args.warmup, **kw)
    print(title)
    print_group(times, baseline, labels, unit=f"× {labels[baseline].split(' (')[0]}")
    return times


def summary(times: Times, baseline: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, values in times.items():
        row: dict[str, Any] = {
            "median_s": median(values),
            "min_s": min(values),
            "max_s": max(values),
            "times_s": values,
        }
        if name != baseline:
            r, lo, hi = ratios(times, name, baseline)
            row.update({"ratio": r, "ratio_per_round": [lo, hi], "baseline": baseline})
        out[name] = row
    return out


def bench_format(case: FormatCase, asset: SplatAsset, tmp: Path, args: Any, tools: dict[str, Any]) -> dict[str, Any]:
    print(f"\n=== {case.name} ({case.suffix or 'folder'}) ===")
    result: dict[str, Any] = {"format": case.name}
    ours = tmp / f"ours{case.suffix}" if case.suffix else tmp / "ours_frames"
    floor_path = tmp / "floor.bin"
    animus3d_io.save(asset, ours)  # untimed: the file every reader reads, and the floor's size
    result["size_bytes"] = {"ours": size_of(ours)}
    floor_bytes = np.zeros(size_of(ours), np.uint8)
    gsply, kind = tools.get("gsply"), case.gsply
    g_write = g_read = None
    g_out = g_dur = tmp / "unused"
    if gsply is not None and kind is not None:
        g_write, g_read = gsply_calls(gsply, kind, asset.splats)
        g_out, g_dur = tmp / f"gsply{case.suffix}", tmp / f"gsplyd{case.suffix}"

    # write, in this process
    out = tmp / f"written{case.suffix}" if case.suffix else tmp / "written_frames"
    writes: dict[str, Callable[[], object]] = {
        "floor": lambda: durable_write(floor_path, lambda fh: floor_bytes.tofile(fh)),
        "ours": lambda: animus3d_io.save(asset, out),
    }
    labels = {"floor": "raw write of as many bytes + fsync (floor)", "ours": "animus3d_io.save (durable)"}
    keep = tmp / f"written_keep{case.suffix}"
    if case.name == "ply-compressed":  # gsply writes the splats in their own order; ours sorts them by default
        writes["ours_keep"] = lambda: animus3d_io.save(asset, keep, order="keep")
        labels["ours_keep"] = "  save, order=keep (no Morton sort, as gsply)"
    if g_write is not None:
        writes["gsply"] = lambda: g_write(g_out)
        writes["gsply_durable"] = lambda: durable(g_write, g_dur)
        labels.update({"gsply": "gsply (not durable)", "gsply_durable": "gsply + fsync, rename (durable)"})
    files = {"floor": floor_path, "ours": out, "ours_keep": keep, "gsply": g_out, "gsply_durable": g_dur}
    baseline = "gsply_durable" if g_write is not None else "floor"
    w = run_group("write, in this process", writes, labels, baseline, args, prepare=lambda k: remove(files[k]))
    result["write"] = summary(w, baseline)
    if g_write is not None:
        result["size_bytes"]["gsply"] = size_of(g_out)

    # read, in this process
    reads: dict[str, Callable[[], object]] = {
        "floor": lambda: np.fromfile(ours, np.uint8) if ours.is_file() else [np.fromfile(p) for p in ours.iterdir()],
        "ours": lambda: animus3d_io.load(ours),
        "ours_nohash": lambda: load_without_hash(ours),
    }
    labels = {"floor": "raw np.fromfile (floor)", "ours": "animus3d_io.load", "ours_nohash": "  load, hash skipped"}
    if case.name in NUMBA_FORMATS and importlib.util.find_spec("numba") is not None:
        reads["ours_numba"] = lambda: load_with_numba(ours)
        labels["ours_numba"] = "  load, numba accelerator (opt-in)"
    if g_read is not None:
        gsply_reader = g_read
        reads["gsply"] = lambda: gsply_reader(ours)
        reads["gsply_act"] = lambda: gsply.apply_pre_activations(gsply_reader(ours), inplace=True)
        labels.update({"gsply": "gsply read (as stored)", "gsply_act": "gsply read + activation (= load's arrays)"})
    baseline = "gsply_act" if g_read is not None else "floor"
    r = run_group("read, in this process", reads, labels, baseline, args)
    result["read"] = summary(r, baseline)
    if g_read is not None:
        result["agreement"] = agreement(animus3d_io.load(ours).splats, gsply.apply_pre_activations(g_read(ours)))
        print(f"  ours vs gsply on the same file: {result['agreement']}")

    if case.name == "spz" and args.spz_levels:
        result["zstd_levels"] = spz_levels(asset, tmp, args)
    if tools.get("st") and not args.no_processes:
        result.update(st_groups(case, asset, ours, tmp, args, tools))
    if g_read is not None and not args.no_processes:
        result["process_read_gsply"] = gsply_process_read(case, ours, args)
    return result


GSPLY_SNIPPET = (
    "import sys, gsply; r = gsply.read_spz if sys.argv[1].endswith('.spz') else gsply.plyread; "
    "gsply.apply_pre_activations(r(sys.argv[1]), inplace=True)"
)


def gsply_process_read(case: FormatCase, ours: Path, args: Any) -> dict[str, Any]:
    """A one-off read as a command would make it: a fresh interpreter that imports, reads and activates (gsply's
    numba kernels load from its cache: the warm-up compiled them), against ``python -c "animus3d_io.load(p)"``."""
    procs = {
        "ours": Process(python("-c", LOAD_SNIPPET, str(ours)), CHILD_ENV),
        "gsply": Process(python("-c", GSPLY_SNIPPET, str(ours)), CHILD_ENV),
    }
    labels = {"ours": "python -c 'animus3d_io.load(path)'", "gsply": "python -c 'gsply read + activation'"}
    t = run_group(f"{case.name} → nothing (read), whole processes, against gsply", procs, labels, "gsply", args)
    return summary(t, "gsply")


def spz_levels(asset: SplatAsset, tmp: Path, args: Any) -> dict[str, Any]:
    """``save`` to SPZ at each zstd level of ``--spz-levels``, interleaved: time and size against the last one."""
    levels = [int(v) for v in args.spz_levels.split(",")]
    paths = {f"L{v}": tmp / f"level{v}.spz" for v in levels}
    cases = {f"L{v}": (lambda v=v: animus3d_io.save(asset, paths[f"L{v}"], compression_level=v)) for v in levels}
    labels = {f"L{v}": f"save, compression_level={v}" for v in levels}
    base = f"L{levels[-1]}"
    t = run_group("SPZ write by zstd level", cases, labels, base, args, prepare=lambda k: remove(paths[k]))
    sizes = {k: size_of(p) for k, p in paths.items()}
    for k, size in sizes.items():
        print(f"  {labels[k]}: {size / 1e6:.3f} MB, {size / sizes[base]:.4f}× the size at {base}")
    return {"times": summary(t, base), "size_bytes": sizes}


def agreement(ours: Splats, data: Any) -> dict[str, float]:
    """Largest |ours − gsply| per attribute, both decoding the same file (a check that the comparison holds)."""
    sh = np.concatenate([np.asarray(data.sh0)[:, None, :], np.asarray(data.shN)], axis=1)
    pairs = {
        "means": (ours.means, data.means),
        "scales": (ours.scales, data.scales),
        "opacities": (ours.opacities, np.ravel(data.opacities)),
        "sh": (ours.sh, sh[:, : ours.sh.shape[1]]),
        "quats (up to sign)": (np.abs(ours.quats), np.abs(np.asarray(data.quats))),
    }
    return {
        k: float(np.max(np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64)))) for k, (a, b) in pairs.items()
    }


def st_groups(case: FormatCase, asset: SplatAsset, ours: Path, tmp: Path, args: Any, tools: dict[str, Any]) -> dict:
    out: dict[str, Any] = {}
    st = ["node", str(CLI), "-q"]
    if case.st_write:
        n = min(args.st_sog_splats, asset.count) if case.name == "sog" else asset.count
        source = tools["ply"] if n == asset.count else tmp / f"first{n}.ply"
        if not source.exists():
            animus3d_io.save(asset.replace(splats=asset.splats.subset(np.arange(n))), source)
        o_out, s_out = tmp / f"cli{case.suffix}", tmp / f"st{case.suffix}"
        gpu = ["-g", "cpu"] if case.st_gpu_flag else []
        procs = {
            "ours": Process(python("-m", "animus3d_io", "--quiet", "convert", str(source), str(o_out)), CHILD_ENV),
            "st": Process([*st, "-w", *gpu, str(source), str(s_out)]),
        }
        labels = {"ours": "python -m animus3d_io convert", "st": f"splat-transform {tools['st']} CLI"}
        files = {"ours": o_out, "st": s_out}
        t = run_group(
            f"PLY → {case.name}, whole processes, {n:,} splats", procs, labels, "st", args,
            prepare=lambda k: remove(files[k]),
        )  # fmt: skip
        out["process_write"] = {"splats": n, **summary(t, "st")}
        out["size_bytes_process"] = {"ours": size_of(o_out), "st": size_of(s_out), "splats": n}
        print(f"  sizes: ours {size_of(o_out) / 1e6:.1f} MB, splat-transform {size_of(s_out) / 1e6:.1f} MB")
    if case.st_read:
        procs = {
            "ours": Process(python("-c", LOAD_SNIPPET, str(ours)), CHILD_ENV),
            "st": Process([*st, str(ours), "-N", "null"]),  # -N: every value read (null alone reads the header)
        }
        labels = {"ours": "python -c 'animus3d_io.load(path)'", "st": f"splat-transform {tools['st']} CLI -N → null"}
        t = run_group(f"{case.name} → nothing (read), whole processes, our file", procs, labels, "st", args)
        out["process_read"] = summary(t, "st")
    return out


def startup(args: Any) -> dict[str, Any]:
    procs = {"python": Process(python("-c", "import animus3d_io"), CHILD_ENV), "node": Process(["node", "-e", "0"])}
    t = run_group(
        "start-up alone", procs, {"python": "python -c 'import animus3d_io'", "node": "node -e 0"}, "node", args
    )
    return summary(t, "node")


# ------------------------------------------------------------------------------------------------ table
def table(results: list[dict[str, Any]]) -> None:  # noqa: C901
    print("\nsummary: median seconds; ratio = ours / theirs (< 1: ours faster), like with like as described above")
    cols = "format           size MB   write s  read s | vs gsply: write  read | vs splat-transform: write  read"
    print(cols)
    for res in results:
        w, r = res["write"]["ours"]["median_s"], res["read"]["ours"]["median_s"]
        gw = res["write"]["ours"].get("ratio") if res["write"]["ours"].get("baseline") == "gsply_durable" else None
        gr = res["read"]["ours"].get("ratio") if res["read"]["ours"].get("baseline") == "gsply_act" else None
        sw = res.get("process_write", {}).get("ours", {}).get("ratio")
        sr = res.get("process_read", {}).get("ours", {}).get("ratio")
        gp = res.get("process_read_gsply", {}).get("ours", {}).get("ratio")
        f = lambda x: "     —" if x is None else f"{x:6.2f}"  # noqa: E731
        print(
            f"{res['format']:16s} {res['size_bytes']['ours'] / 1e6:8.1f} {w:8.3f} {r:7.3f} |          {f(gw)} "
            f"{f(gr)} |                    {f(sw)} {f(sr)}"
            + ("" if gp is None else f" | read vs gsply, whole process: {gp:.2f}")
        )
    notes = (  # (group, case, baseline, what the case is, what the baseline is)
        ("read", "ours_numba", "gsply_act", "load with the numba accelerator (opt-in)", "gsply read + activation"),
        ("write", "ours_keep", "gsply_durable", "save(order='keep'), no Morton sort as gsply writes", "gsply durable"),
    )
    for group, case, baseline, what, against in notes:
        for res in results:
            row = res[group].get(case)
            if row and row.get("baseline") == baseline:
                print(f"{res['format']}: {what}: {row['median_s']:.3f} s, {row['ratio']:.2f}× {against}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--splats", type=int, default=1_000_000, help="number of splats (default 1,000,000)")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved timed rounds per group (default 3)")
    parser.add_argument("--warmup", type=int, default=1, help="untimed rounds before them (default 1)")
    parser.add_argument("--formats", default=",".join(c.name for c in CASES), help="comma-separated format names")
    parser.add_argument("--data", choices=("structured", "random"), default="structured")
    parser.add_argument(
        "--st-sog-splats", type=int, default=5_000, help="splats of the SOG write processes (default 5,000)"
    )
    parser.add_argument("--no-processes", action="store_true", help="skip the whole-process groups")
    parser.add_argument("--spz-levels", default="", help="e.g. 6,9,12: also time SPZ writes at these zstd levels")
    parser.add_argument("--out", type=Path, help="write every time and size to this JSON file")
    args = parser.parse_args()
    names = args.formats.split(",")
    unknown = sorted(set(names) - {c.name for c in CASES})
    if unknown:
        parser.error(f"unknown formats {unknown}; known: {', '.join(c.name for c in CASES)}")
    cases = [c for c in CASES if c.name in names]
    set_enabled(False)
    warnings.simplefilter("ignore")  # what a format cannot hold (SH of .splat, clamped values) is said in warnings

    def package(name: str) -> str:
        try:
            return version(name)
        except PackageNotFoundError:
            return "not installed"

    st_version = None
    if CLI.is_file() and shutil.which("node"):
        st_version = json.loads((CLI.parents[1] / "package.json").read_text())["version"]
    gsply = gsply_module()
    versions = {"animus3d": animus3d_io.__version__, "gsply": package("gsply"), "numba": package("numba")}
    versions.update({"zstandard": package("zstandard"), "pillow": package("pillow")})
    versions["splat-transform"] = st_version or "not installed"
    versions["node"] = os.popen("node --version").read().strip() if st_version else "—"
    header(f"formats, N={args.splats:,} splats, SH degree 3, data {args.data}", **versions)
    load_start = load_average()
    asset = make_asset(args.splats, args.data)
    results: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(dir=os.environ.get("BENCH_TMP")) as folder:
        tmp = Path(folder)
        tools: dict[str, Any] = {"gsply": gsply, "st": st_version}
        if gsply is not None:
            kinds = {c.gsply for c in cases if c.gsply}
            jit = gsply_warmup(gsply, kinds, tmp) if kinds else {}
            print(f"gsply first calls (numba JIT compile or cache load), 2,048 splats: {jit}")
            tools["jit_s"] = jit
        if st_version and not args.no_processes:
            tools["ply"] = tmp / "source.ply"
            animus3d_io.save(asset, tools["ply"])
            start = startup(args)
        for case in cases:
            results.append(bench_format(case, asset, tmp, args, tools))
    table(results)
    footer()
    if args.out:
        doc = {
            "command": " ".join([Path(sys.executable).name, *sys.argv]),
            "machine": {"cpus": os.cpu_count(), "arch": platform.machine(), "python": platform.python_version()},
            "versions": {"numpy": np.__version__, **versions},
            "load_average": {"start": load_start, "end": load_average()},
            "splats": args.splats,
            "data": args.data,
            "repeats": args.repeats,
            "warmup": args.warmup,
            "gsply_jit_s": tools.get("jit_s"),
            "startup": start if st_version and not args.no_processes else None,
            "formats": results,
        }
        args.out.write_text(json.dumps(doc, indent=1))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
