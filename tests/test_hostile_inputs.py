"""Hostile inputs (issue 12): every case is refused with its own located message, never a crash, a runaway
loop, a huge allocation, a raw exception, an invalid asset, a file outside the asset's folder, or a traceback.

Each row of a table is one file and the message it must give. Cases that crashed, stalled or allocated
without bound before the fix run in a child process with a memory limit and a timeout (:func:`guarded`), so
that "before" they fail the test instead of taking the test run (or the machine) down with them.

``data/hostile/`` holds two usdz packages that no check of ours can build: the 10-splat ``small.usdz`` our
writer made (seed 0, SH degree 0), with one byte of its inner ``small.usdc`` edited —

- ``crate_dictionary_count.usdz``: the count of a dictionary in the crate's data (inner offset 164) 1 → 73;
  OpenUSD 26.11 dies of SIGSEGV in ``Usd.Stage.Open``;
- ``crate_corrupt_value.usdz``: a value representation (inner offset 403) 0 → 8; the stage opens, then
  reading the splat prim raises ``pxr.Tf.ErrorException`` ("exception thrown unpacking a value").
"""

from __future__ import annotations

import doctest
import json
import re
import struct
import subprocess
import sys
import textwrap
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

import animus3d_io
from animus3d_io.cli.main import main
from animus3d_io.errors import FormatError
from tests.strategies import random_asset

REPO = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data" / "hostile"
CORE = ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity", "scale_0", "scale_1", "scale_2",
        "rot_0", "rot_1", "rot_2", "rot_3"]  # fmt: skip
SCALE = "KHR_gaussian_splatting:SCALE"
OPACITY = "KHR_gaussian_splatting:OPACITY"


# ---------------------------------------------------------------------------------------------- helpers
def guarded(code: str, timeout: float = 120, memory_gb: float = 4) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh Python with an address-space limit: a crash, a stall or a runaway fails, contained."""
    limit = int(memory_gb * 2**30)
    prelude = f"import resource\nresource.setrlimit(resource.RLIMIT_AS, ({limit}, {limit}))\n"
    try:
        return subprocess.run(
            [sys.executable, "-c", prelude + textwrap.dedent(code)],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired:
        pytest.fail(f"still running after {timeout} s (runaway work)")


def load_in_child(path: Path, loader: str = "animus3d_io.load", **options: object) -> str:
    """``loader(path)`` in a guarded child; the FormatError message it raised (the test fails on anything else)."""
    args = "".join(f", {k}={v!r}" for k, v in options.items())
    module, _, name = loader.rpartition(".")
    result = guarded(f"""
        import sys, {module}
        from animus3d_io.errors import FormatError
        try:
            {loader}({str(path)!r}{args})
        except FormatError as exc:
            print(exc)
            sys.exit(0)
        print("no error raised")
        sys.exit(3)
    """)
    assert result.returncode == 0, f"exit status {result.returncode}\n{result.stdout}\n{result.stderr[-3000:]}"
    return result.stdout.strip()


def under_memory_cap(func: Callable[[], object], cap: int = 64 * 2**20) -> FormatError:
    """The FormatError ``func`` raises, with the peak traced allocation below ``cap`` (what tracemalloc sees)."""
    tracemalloc.start()
    try:
        with pytest.raises(FormatError) as caught:
            func()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < cap, f"{peak / 2**20:.0f} MiB allocated before refusing"
    return caught.value


def glb_parts(path: Path) -> tuple[dict, bytearray]:
    data = path.read_bytes()
    jlen = struct.unpack_from("<I", data, 12)[0]
    blen = struct.unpack_from("<I", data, 20 + jlen)[0]
    return json.loads(data[20 : 20 + jlen]), bytearray(data[28 + jlen : 28 + jlen + blen])


def pack_glb(doc: dict | bytes, blob: bytes) -> bytes:
    js = doc if isinstance(doc, bytes) else json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    blob = bytes(blob) + b"\0" * (-len(blob) % 4)
    total = 28 + len(js) + len(blob)
    return (
        struct.pack("<4sII", b"glTF", 2, total)
        + struct.pack("<II", len(js), 0x4E4F534A)
        + js
        + struct.pack("<II", len(blob), 0x004E4942)
        + blob
    )


def set_accessor_row(doc: dict, blob: bytearray, accessor: int, row: int, values: list[float]) -> None:
    acc = doc["accessors"][accessor]
    view = doc["bufferViews"][acc["bufferView"]]
    stride = view.get("byteStride", 4 * len(values))
    off = view.get("byteOffset", 0) + acc.get("byteOffset", 0) + row * stride
    blob[off : off + 4 * len(values)] = np.asarray(values, "<f4").tobytes()


def edited_glb(tmp: Path, edit: Callable[[dict, bytearray], None], frames: int = 0, **options: object) -> Path:
    path = tmp / "h.glb"
    animus3d_io.save(random_asset(1, n=6, sh_degree=1, frames=frames), path, **options)
    doc, blob = glb_parts(path)
    edit(doc, blob)
    path.write_bytes(pack_glb(doc, blob))
    return path


def edited_usd(tmp: Path, edit: Callable, frames: int = 0, name: str = "h.usda", asset=None) -> Path:
    """A USD file of ours with ``edit(stage, splat_prim)`` applied through pxr."""
    from pxr import Usd

    path = tmp / name
    animus3d_io.save(asset if asset is not None else random_asset(2, n=6, sh_degree=1, frames=frames), path)
    stage = Usd.Stage.Open(str(path))
    prim = next(p for p in stage.Traverse() if p.GetTypeName() == "ParticleField3DGaussianSplat")
    edit(stage, prim)
    stage.GetRootLayer().Save()
    return path


def set_attr(name: str, row: int, value: object, code: float | None = None) -> Callable:
    def edit(stage, prim) -> None:
        from pxr import Usd

        attr = prim.GetAttribute(name)
        time = Usd.TimeCode.Default() if code is None else Usd.TimeCode(code)
        values = list(attr.Get(time))
        values[row] = value
        attr.Set(type(attr.Get(time))(values), time)

    return edit


def sequence(tmp: Path, edit: Callable[[dict], None] | None = None, text: Callable[[str], str] | None = None) -> Path:
    folder = tmp / "seq"
    animus3d_io.save(random_asset(3, n=5, sh_degree=0, frames=2), folder)
    manifest = folder / "sequence.json"
    data = json.loads(manifest.read_text())
    if edit is not None:
        edit(data)
    raw = json.dumps(data, indent=1)
    manifest.write_text(text(raw) if text else raw)
    return folder


def ascii_ply(tmp: Path, rows: list[str], extra_header: str = "", comment: str = "") -> Path:
    head = ["ply", "format ascii 1.0"] + ([comment] if comment else []) + [f"element vertex {len(rows)}"]
    head += [f"property float {n}" for n in CORE] + ([extra_header] if extra_header else []) + ["end_header"]
    path = tmp / "a.ply"
    path.write_bytes(("\n".join(head) + "\n").encode("ascii") + b"".join(r.encode("latin-1") + b"\n" for r in rows))
    return path


ROW = " ".join(["0.1"] * 10 + ["1", "0", "0", "0"])


def field_asset(seed: int = 0):
    from animus3d_io.field import FieldDrivenMotion, MotionField, MotionFieldConfig
    from animus3d_io.field.config import GridConfig, MLPConfig

    config = MotionFieldConfig(
        bounds_min=(-2, -2, -2),
        bounds_max=(2, 2, 2),
        frames=3,
        grid=GridConfig(resolution=(3, 3, 3, 2), multires=(1,), features=2),
        mlp=MLPConfig(trunk_width=4, head_width=4),
    )
    asset = random_asset(seed, n=6, sh_degree=0)
    return asset.replace(
        motion=FieldDrivenMotion(MotionField.initial(config, seed=0)),
        metadata=asset.metadata.replace(frame="RUB", fps=4.0),
    )


def runaway(config: dict) -> dict:
    config["mlp"]["trunk_depth"] = 2147483647
    return config


RUNAWAY = r"mlp/trunk_depth: value 2147483647: 2147483647 is greater than the maximum of 64"


# ------------------------------------------------------------------------------- 1. crashes of USD's parser
def deep_usda(tmp: Path, depth: int = 100_000, name: str = "deep.usda") -> Path:
    path = tmp / name
    text = "#usda 1.0\n(\n    customLayerData = " + "{ dictionary a = " * depth + "{}" + " }" * depth + "\n)\n"
    path.write_text(text)
    return path


@pytest.mark.slow
def test_a_usda_with_100000_nested_dictionaries_is_refused_before_usd_parses_it(tmp_path: Path) -> None:
    message = load_in_child(deep_usda(tmp_path))
    assert re.search(
        r"deep\.usda: line 3: brackets \(\{, \( or \[\) nest deeper than 1000 levels; OpenUSD's usda "
        r"parser recurses once per level and crashes",
        message,
    ), message


def test_the_nesting_check_skips_strings_comments_and_asset_paths(tmp_path: Path) -> None:
    """Closing brackets hidden in a string cannot mask deep nesting, and brackets in strings do not count."""
    from animus3d_io.formats.usd_guard import usda_nesting

    hidden = b'#usda 1.0\n( doc = "' + b"}" * 5000 + b'" )\n' + b"[" * 2000 + b"]" * 2000
    assert usda_nesting(hidden)[1] > 0
    harmless = b'#usda 1.0\n( doc = """' + b"{" * 5000 + b'""" ) # ' + b"(" * 5000 + b"\n@a[[[[@ '[[[['"
    assert usda_nesting(harmless) == (1, -1)


def test_a_usdz_holding_a_deep_usda_names_the_layer(tmp_path: Path) -> None:
    import zipfile

    inner = deep_usda(tmp_path, 5000, "inner.usda")
    package = tmp_path / "deep.usdz"
    with zipfile.ZipFile(package, "w", zipfile.ZIP_STORED) as zf:
        zf.write(inner, "inner.usda")
    with pytest.raises(FormatError, match=r"deep\.usdz\[inner\.usda\]: line 3: brackets .* nest deeper than 1000"):
        animus3d_io.load(package)


@pytest.mark.slow
def test_a_usdz_whose_inner_usdc_crashes_usd_gives_a_located_error_with_isolate(tmp_path: Path) -> None:
    path = DATA / "crate_dictionary_count.usdz"
    with pytest.raises(
        FormatError,
        match=r"USD parser crashed \(signal 11, SIGSEGV\) reading .*"
        r"crate_dictionary_count\.usdz; the file is corrupt or hostile",
    ) as caught:
        animus3d_io.load(path, isolate=True)
    assert caught.value.signal == 11 and caught.value.path == str(path)


def test_a_crash_in_the_isolated_child_is_reported_for_any_signal() -> None:
    import ctypes

    from animus3d_io.isolation import ParserCrashed, run_isolated

    with pytest.raises(ParserCrashed, match=r"^USD parser crashed \(signal 11, SIGSEGV\) reading x\.usdz"):
        run_isolated(ctypes.string_at, (0,), source="x.usdz")
    assert run_isolated(sorted, ([3, 1, 2],), source="x.usdz") == [1, 2, 3]


def _crate(tmp: Path) -> tuple[Path, bytearray, dict[str, tuple[int, int]]]:
    """A usdc of ours, its bytes, and its sections ``{name: (start, size)}`` read from the table of contents."""
    path = tmp / "c.usdc"
    animus3d_io.save(random_asset(4, n=6, sh_degree=0), path)
    data = bytearray(path.read_bytes())
    toc = struct.unpack_from("<q", data, 16)[0]
    sections = {}
    for i in range(struct.unpack_from("<Q", data, toc)[0]):
        name, start, size = struct.unpack_from("<16sqq", data, toc + 8 + 32 * i)
        sections[name.rstrip(b"\0").decode()] = (start, size)
    return path, data, sections


def _tokens_count(data: bytearray, sections: dict) -> None:
    struct.pack_into("<Q", data, sections["TOKENS"][0], 2**31)


def _strings_count(data: bytearray, sections: dict) -> None:
    struct.pack_into("<Q", data, sections["STRINGS"][0], 2**31)


def _paths_count(data: bytearray, sections: dict) -> None:
    struct.pack_into("<Q", data, sections["PATHS"][0] + 8, 2**31)


def _toc_offset(data: bytearray, sections: dict) -> None:
    struct.pack_into("<q", data, 16, len(data) + 100)


def _section_range(data: bytearray, sections: dict) -> None:
    toc = struct.unpack_from("<q", data, 16)[0]
    struct.pack_into("<q", data, toc + 8 + 24, 2**40)  # the first section's size


def _version(data: bytearray, sections: dict) -> None:
    data[8] = 1


CRATE_CASES = [
    (
        "tokens-count",
        _tokens_count,
        r"c\.usdc: element 'crate section': value 2147483648: section TOKENS: "
        r"2147483648 tokens in \d+ bytes compressed to \d+: more than",
    ),
    ("strings-count", _strings_count, r"section STRINGS: 2147483648 entries: more than its \d+ bytes can hold"),
    ("paths-count", _paths_count, r"section PATHS: 2147483648 entries: more than its \d+ bytes can hold"),
    (
        "toc-offset",
        _toc_offset,
        r"element 'crate header': value \d+: the table of contents is at byte \d+, outside "
        r"the \d+-byte crate",
    ),
    (
        "section-range",
        _section_range,
        r"element 'crate table of contents': .*section 'TOKENS': bytes \d+\.\.\d+ lie "
        r"outside the \d+-byte crate",
    ),
    ("version", _version, r"element 'crate header': value '1\.8\.0': crate version 1\.8\.0: not a version"),
]


@pytest.mark.slow
@pytest.mark.parametrize(("case", "corrupt", "match"), CRATE_CASES, ids=[c[0] for c in CRATE_CASES])
def test_crate_headers_are_checked_before_usd_reads_them(
    tmp_path: Path, case: str, corrupt: Callable, match: str
) -> None:
    """Counts of 2³¹ stalled USD for minutes (allocating before checking); each is refused in microseconds."""
    path, data, sections = _crate(tmp_path)
    corrupt(data, sections)
    path.write_bytes(bytes(data))
    message = (
        load_in_child(path) if case.endswith("count") else str(pytest.raises(FormatError, animus3d_io.load, path).value)
    )
    assert re.search(match, message), message


# ---------------------------------------------------------------------------------------- 2. runaway configs
@pytest.mark.slow
def test_a_runaway_trunk_depth_in_a_safetensors_field_is_refused(tmp_path: Path) -> None:
    import safetensors.numpy

    from animus3d_io.field import save_field
    from animus3d_io.field.storage import METADATA_KEY

    field = field_asset().motion.field
    path = tmp_path / "f.safetensors"
    save_field(field, path)
    path.with_suffix(".json").unlink()
    config = json.dumps(runaway(field.config.to_json()))
    path.write_bytes(safetensors.numpy.save(dict(field.arrays), metadata={METADATA_KEY: config}))
    message = load_in_child(path, "animus3d_io.field.load_field")
    assert re.search(
        r"f\.safetensors: property \"metadata 'animus3d\.motion_field\.config'\": motion field config "
        r"does not match motion_field_config\.schema\.json: " + RUNAWAY,
        message,
    ), message


@pytest.mark.slow
def test_a_runaway_trunk_depth_in_a_glb_field_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "f.glb"
    animus3d_io.save(field_asset(), path)
    doc, blob = glb_parts(path)
    runaway(doc["extensions"]["ANIMUS3D_splat_asset"]["motionField"]["config"])
    path.write_bytes(pack_glb(doc, blob))
    message = load_in_child(path)
    assert re.search(
        r"f\.glb: property 'extensions\.ANIMUS3D_splat_asset\.motionField\.config': .*" + RUNAWAY, message
    ), message


@pytest.mark.slow
def test_a_runaway_trunk_depth_in_a_usd_field_is_refused(tmp_path: Path) -> None:
    def edit(stage, prim) -> None:
        attr = prim.GetAttribute("animus3d:motionField:config")
        attr.Set(json.dumps(runaway(json.loads(attr.Get()))))

    path = edited_usd(tmp_path, edit, asset=field_asset())
    message = load_in_child(path)
    assert re.search(r"h\.usda: property 'animus3d:motionField:config': .*" + RUNAWAY, message), message


def test_every_integer_of_the_field_schema_has_the_python_maximum() -> None:
    from animus3d_io.field.config import LIMITS
    from animus3d_io.field.schema import schema_path

    schema = json.loads(schema_path().read_text())
    props = schema["properties"]
    found = {
        "grid.resolution": props["grid"]["properties"]["resolution"]["items"],
        "grid.multires": props["grid"]["properties"]["multires"]["items"],
        "grid.features": props["grid"]["properties"]["features"],
        "time.frames": props["time"]["properties"]["frames"],
        **{
            f"mlp.{k}": props["mlp"]["properties"][k]
            for k in ("trunk_width", "trunk_depth", "head_width", "head_depth")
        },
    }
    assert {k: (v["minimum"], v["maximum"]) for k, v in found.items()} == LIMITS
    assert props["grid"]["properties"]["multires"]["maxItems"] == 8 and props["heads"]["maxItems"] == 4


def test_arrays_that_do_not_fit_the_config_are_named_before_anything_is_built(tmp_path: Path) -> None:
    from animus3d_io.field.storage import check_parameter_count

    config = field_asset().motion.field.config
    shapes = dict(config.array_shapes())
    check_parameter_count(config, shapes)
    assert config.num_parameters == sum(int(np.prod(s)) for s in shapes.values())
    shapes["mlp.trunk.0.weight"] = (4, 3)
    with pytest.raises(FormatError, match=r"property 'mlp\.trunk\.0\.weight': value \[4, 3\]: shape must be \[4, 2\]"):
        check_parameter_count(config, shapes)


# ------------------------------------------------------------------------- 3. lying counts, checked first
def _zero_accessor(name: str, count: int) -> Callable[[dict, bytearray], None]:
    def edit(doc: dict, blob: bytearray) -> None:
        acc = doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"][name]]
        acc.pop("bufferView")
        acc.pop("byteOffset", None)
        acc["count"] = count

    return edit


@pytest.mark.parametrize(("name", "count"), [(SCALE, 10**8), (OPACITY, 10**9), (OPACITY, 10**12)])
def test_a_gltf_accessor_without_buffer_view_cannot_allocate_its_count(tmp_path: Path, name: str, count: int) -> None:
    """10⁸ VEC3 floats allocated 1.2 GB before the count was compared with POSITION's; 10¹² raised MemoryError."""
    path = edited_glb(tmp_path, _zero_accessor(name, count))
    error = under_memory_cap(lambda: animus3d_io.load(path))
    assert re.search(
        rf"h\.glb: element 'accessors\[\d+\]': property 'count': value {count}: count {count} without a "
        r"bufferView: such an accessor is all zeros, and this file's buffers can give values to at most "
        r"\d+ vertices",
        str(error),
    ), error


def test_an_ascii_ply_cannot_declare_1e12_rows_of_a_second_element(tmp_path: Path) -> None:
    path = ascii_ply(
        tmp_path, [ROW, ROW], extra_header="element face 1000000000000\nproperty list uchar int vertex_indices"
    )
    error = under_memory_cap(lambda: animus3d_io.load(path))
    assert re.search(
        r"a\.ply: element 'face': value 1000000000000: the header declares 1000000000000 rows but the "
        r"\d+ bytes left in the file after the rows before it can hold at most \d+ ASCII rows",
        str(error),
    )


# --------------------------------------------------------------------------- 4. raw exceptions, located
def _deep(depth: int = 100_000) -> str:
    return "[" * depth + "]" * depth


DEEP = r"arrays or objects nested deeper than 64 levels"


def _glb_deep(tmp: Path) -> Path:
    path = tmp / "deep.glb"
    path.write_bytes(pack_glb(('{"asset": {"version": "2.0"}, "extras": ' + _deep() + "}").encode(), b""))
    return path


def _gltf_deep_sniffed(tmp: Path) -> Path:
    path = tmp / "deep.gltf"  # no "asset" in the first 64 bytes: the sniffer parses the whole file
    path.write_text('{"extras": ' + _deep() + ', "asset": {"version": "2.0"}}')
    return path


def _gltf_200_deep(tmp: Path) -> Path:
    path = tmp / "deep200.gltf"
    path.write_text('{"asset": {"version": "2.0"}, "extras": ' + _deep(200) + "}")
    return path


def _gltf_400_digits(tmp: Path) -> Path:
    def edit(doc: dict, blob: bytearray) -> None:
        del doc["extensions"]  # read as another tool's file: the node transform is applied
        doc["nodes"][0]["translation"] = [10**400, 0, 0]

    return edited_glb(tmp, edit)


def _sequence_deep(tmp: Path) -> Path:
    return sequence(
        tmp, lambda d: d.update(provenance={"x": 1}), text=lambda raw: raw.replace('"x": 1', '"x": ' + _deep())
    )


def _safetensors_deep(tmp: Path) -> Path:
    path = tmp / "deep.safetensors"
    header = ('{"__metadata__": {"a": "b"}, "x": ' + _deep() + "}").encode()
    path.write_bytes(struct.pack("<Q", len(header)) + header)
    return path


def _ply_comment_deep(tmp: Path) -> Path:
    return ascii_ply(tmp, [ROW], comment="comment animus3d name " + _deep(20_000))


def _ply_non_ascii(tmp: Path) -> Path:
    return ascii_ply(tmp, [ROW, ROW.replace("0.1", "0.\xe9", 1)])


def _usd_tf_error(tmp: Path) -> Path:
    return DATA / "crate_corrupt_value.usdz"


def retyped(name: str, type_name: str, value: object) -> Callable:
    """An edit that authors ``name`` in the layer with another type than the schema's (USD's API refuses that)."""

    def edit(stage, prim) -> None:
        from pxr import Sdf

        spec = stage.GetRootLayer().GetPrimAtPath(prim.GetPath())
        spec.RemoveProperty(spec.properties[name])
        Sdf.AttributeSpec(spec, name, Sdf.ValueTypeNames.Find(type_name)).default = value

    return edit


def _usd_wrong_type(tmp: Path) -> Path:
    return edited_usd(tmp, retyped("scales", "float[]", [0.1] * 7))


def _usd_degree_string(tmp: Path) -> Path:
    return edited_usd(tmp, retyped("radiance:sphericalHarmonicsDegree", "string", "three"))


def _usd_metadata_list(tmp: Path) -> Path:
    return edited_usd(tmp, lambda stage, prim: prim.SetCustomDataByKey("animus3d:metadata", "[1]"))


def _usd_extra_dtype(tmp: Path) -> Path:
    def edit(stage, prim) -> None:
        attr = next(a for a in prim.GetAttributes() if a.GetName().startswith("animus3d:extras:"))
        attr.SetCustomDataByKey("animus3d:dtype", "garbage")

    return edited_usd(tmp, edit, asset=random_asset(2, n=6, sh_degree=0, extras=True))


def _sequence_long_name(tmp: Path) -> Path:
    return sequence(tmp, lambda d: d["frames"][0].update(file="a" * 300 + ".ply"))


def _sequence_long_bytes(tmp: Path) -> Path:
    return sequence(tmp, lambda d: d["frames"][0].update(file="é" * 200 + ".ply"))  # 205 characters, 405 bytes


RAW_CASES = [
    (
        "ascii-ply-non-ascii-byte",
        _ply_non_ascii,
        r"a\.ply: element 'vertex': row 1: byte 0xe9 at offset \d+ is not ASCII; an ASCII PLY body holds only ASCII",
    ),
    ("glb-deep-json", _glb_deep, r"deep\.glb: element 'json': " + DEEP),
    ("gltf-deep-json-sniffed", _gltf_deep_sniffed, r"deep\.gltf: element 'json': " + DEEP),
    (
        "gltf-200-deep-json",
        _gltf_200_deep,
        r"deep200\.gltf: element 'json': at JSON pointer '/extras/0/0/0/0/0/0/0/0/"
        r"0/…': nested deeper than 64 levels",
    ),
    (
        "gltf-400-digit-integer",
        _gltf_400_digits,
        r"h\.glb: element 'json': at JSON pointer '/nodes/0/translation/0': value '10000000000000000000…\(401 characters\)"  # noqa: E501
        r"': an integer of 401 digits does not fit in 64 bits",
    ),
    ("sequence-deep-json", _sequence_deep, r"seq/sequence\.json: " + DEEP),
    (
        "safetensors-deep-header",
        _safetensors_deep,
        r"deep\.safetensors: property 'header': safetensors header: " + DEEP,
    ),
    ("ply-comment-deep-json", _ply_comment_deep, r"a\.ply: comment 'animus3d name': " + DEEP),
    (
        "usd-tf-error-after-open",
        _usd_tf_error,
        r"crate_corrupt_value\.usdz: element '/x/Splats': USD failed while reading the stage's values: Corrupt asset "
        r".*exception thrown unpacking a value",
    ),
    (
        "usd-wrongly-typed-scales",
        _usd_wrong_type,
        r"h\.usda: element '/random/Splats': property 'scales': holds a FloatArray, not the float3\[\] the schema "
        r"defines",
    ),
    (
        "usd-sh-degree-a-string",
        _usd_degree_string,
        r"h\.usda: element '/random/Splats': property 'radiance:sphericalHarmonicsDegree': value 'three': must be an int",  # noqa: E501
    ),
    (
        "usd-metadata-json-a-list",
        _usd_metadata_list,
        r"h\.usda: element '/random/Splats': property 'customData:animus3d:metadata': value '\[1\]': our metadata JSON "
        r"is unreadable \('list' object has no attribute 'get'\)",
    ),
    (
        "usd-extra-dtype-garbage",
        _usd_extra_dtype,
        r"h\.usda: element '/random/Splats': a value of the wrong type or size \(TypeError: data type 'garbage' not "
        r"understood\)",
    ),
    (
        "sequence-frame-name-too-long",
        _sequence_long_name,
        r"seq/sequence\.json: at JSON pointer '/frames/0/file': 'a{20,}…a+\.ply' is too long",
    ),
    (
        "sequence-frame-name-too-many-bytes",
        _sequence_long_bytes,
        r"seq/sequence\.json: value 'é+\.\.\.: at JSON pointer '/frames/0/file': frame 0: not a usable file name "
        r"\(File name too long\)",
    ),
]


def _load(path: Path) -> object:
    if path.suffix == ".safetensors":
        from animus3d_io.field import load_field

        return load_field(path)
    return animus3d_io.load(path)


@pytest.mark.parametrize(("case", "build", "match"), RAW_CASES, ids=[c[0] for c in RAW_CASES])
def test_raw_exceptions_become_located_format_errors(tmp_path: Path, case: str, build: Callable, match: str) -> None:
    path = build(tmp_path)
    with pytest.raises(FormatError) as caught:
        _load(path)
    assert re.search(match, str(caught.value)), str(caught.value)


# --------------------------------------------------------------------- 5. no invalid asset handed back
def _glb_inf_scale(tmp: Path) -> Path:
    def edit(doc: dict, blob: bytearray) -> None:
        set_accessor_row(doc, blob, doc["meshes"][0]["primitives"][0]["attributes"][SCALE], 3, [np.inf, 0.1, 0.1])

    return edited_glb(tmp, edit)


def _glb_nan_morph(tmp: Path) -> Path:
    def edit(doc: dict, blob: bytearray) -> None:
        target = doc["meshes"][0]["primitives"][0]["targets"][1]
        set_accessor_row(doc, blob, target["POSITION"], 2, [np.nan, 0.0, 0.0])

    return edited_glb(tmp, edit, frames=3, animation="morph")


def _glb_inf_morph_scale(tmp: Path) -> Path:
    def edit(doc: dict, blob: bytearray) -> None:
        target = doc["meshes"][0]["primitives"][0]["targets"][0]
        set_accessor_row(doc, blob, target[SCALE], 4, [np.inf, 0.0, 0.0])

    asset = random_asset(1, n=6, sh_degree=1, frames=2)
    asset = asset.replace(
        motion=asset.motion.__class__(
            times=asset.motion.times,
            offsets=asset.motion.offsets,
            scales=np.stack([asset.splats.scales * (1 + k) for k in range(2)]),
        )
    )
    path = tmp / "h.glb"
    animus3d_io.save(asset, path, animation="morph")
    doc, blob = glb_parts(path)
    edit(doc, blob)
    path.write_bytes(pack_glb(doc, blob))
    return path


def _usd_value(name: str, row: int, value: object, code: float | None = None, frames: int = 0) -> Callable:
    return lambda tmp: edited_usd(tmp, set_attr(name, row, value, code), frames=frames)


def _usd_tcps(tmp: Path) -> Path:
    return edited_usd(tmp, lambda stage, prim: stage.SetTimeCodesPerSecond(-24.0), frames=2)


def _nan_sample_code(tmp: Path) -> Path:
    from pxr import Gf

    return edited_usd(tmp, set_attr("positions", 1, Gf.Vec3f(float("nan"), 0, 0), code=1.0), frames=2)


def _usd_quat(tmp: Path) -> Path:
    from pxr import Gf

    return edited_usd(tmp, set_attr("orientations", 2, Gf.Quatf(0, 0, 0, 0)))


def _usd_nan_position(tmp: Path) -> Path:
    from pxr import Gf

    return edited_usd(tmp, set_attr("positions", 2, Gf.Vec3f(float("nan"), 0, 0)))


def _usd_negative_sigma(tmp: Path) -> Path:
    from pxr import Gf

    return edited_usd(tmp, set_attr("scales", 1, Gf.Vec3f(-0.5, 0.1, 0.1)))


INVALID_CASES = [
    (
        "usd-nan-position",
        _usd_nan_position,
        r"h\.usda: element '/random/Splats': row 2: property 'positions': value \[nan, 0\.0, 0\.0\]: not finite: NaN or "  # noqa: E501
        r"Inf \(1 splat in all\)",
    ),
    (
        "usd-zero-quaternion",
        _usd_quat,
        r"element '/random/Splats': row 2: property 'orientations': value \[0\.0, 0\.0, 0\.0, 0\.0\]: zero or not finite",  # noqa: E501
    ),
    (
        "usd-negative-sigma",
        _usd_negative_sigma,
        r"element '/random/Splats': row 1: property 'scales': value \[-0\.5, 0\.1.*\]: σ must be finite and ≥ 0",
    ),
    (
        "usd-alpha-above-1",
        _usd_value("opacities", 4, 1.5),
        r"element '/random/Splats': row 4: property 'opacities': value 1\.5: α must be in \[0, 1\]",
    ),
    (
        "usd-negative-time-codes-per-second",
        _usd_tcps,
        r"h\.usda: element 'layer metadata': property 'timeCodesPerSecond': value -24\.0: must be a positive, finite",
    ),
    (
        "usd-nan-in-a-time-sample",
        _nan_sample_code,
        r"element '/random/Splats': row 1: property 'positions': value \[nan, 0\.0, 0\.0\]: at time code 1: not finite",
    ),
    (
        "glb-infinite-sigma",
        _glb_inf_scale,
        r"h\.glb: element 'meshes\[0\]': row 3: property 'KHR_gaussian_splatting:SCALE': value \[inf, 0\.1.*\]: "
        r"not finite",
    ),
    (
        "glb-nan-in-a-morph-target",
        _glb_nan_morph,
        r"h\.glb: element 'meshes\[0\]\.primitives': row 2: property 'POSITION': value \[nan, .*\]: at keyframe 1 "
        r"\(morph targets\): not finite",
    ),
    (
        "glb-infinite-sigma-in-a-morph-target",
        _glb_inf_morph_scale,
        r"h\.glb: element 'meshes\[0\]\.primitives': row 4: property 'KHR_gaussian_splatting:SCALE': value \[inf, .*\]: "  # noqa: E501
        r"at keyframe 0 \(morph targets\): σ must be finite and ≥ 0",
    ),
    (
        "sequence-nan-fps",
        lambda tmp: sequence(tmp, text=lambda raw: re.sub(r'"fps": [0-9.]+', '"fps": NaN', raw)),
        r"seq/sequence\.json: at JSON pointer '/fps': value 'NaN': NaN and Infinity are not JSON numbers",
    ),
    (
        "sequence-infinite-meters-per-unit",
        lambda tmp: sequence(
            tmp, text=lambda raw: re.sub(r'"meters_per_unit": [0-9.]+', '"meters_per_unit": Infinity', raw)
        ),
        r"at JSON pointer '/meters_per_unit': value 'Infinity': NaN and Infinity are not JSON numbers",
    ),
    (
        "sequence-1e400-time-range",
        lambda tmp: sequence(
            tmp, lambda d: d.update(time_range=[0.0, 1.0]), text=lambda raw: raw.replace("1.0\n ]", "1e400\n ]")
        ),
        r"at JSON pointer '/time_range/1': value '1e400': the number is too large for a 64-bit float",
    ),
    (
        "sequence-nan-frame-time",
        lambda tmp: sequence(tmp, lambda d: d["frames"][1].update(time=float("nan"))),
        r"at JSON pointer '/frames/1/time': value 'NaN': NaN and Infinity are not JSON numbers",
    ),
    (
        "sequence-reversed-time-range",
        lambda tmp: sequence(tmp, lambda d: d.update(time_range=[2.0, 1.0])),
        r"seq/sequence\.json: property 'manifest\.time_range': value \[2\.0, 1\.0\]: must be two times in seconds, "
        r"start ≤ end",
    ),
]


@pytest.mark.parametrize(("case", "build", "match"), INVALID_CASES, ids=[c[0] for c in INVALID_CASES])
def test_readers_refuse_values_an_asset_cannot_hold(tmp_path: Path, case: str, build: Callable, match: str) -> None:
    path = build(tmp_path)
    with pytest.raises(FormatError) as caught:
        animus3d_io.load(path)
    assert re.search(match, str(caught.value)), str(caught.value)


def test_usd_quaternions_that_are_not_unit_are_normalised_and_unit_ones_kept_bit_for_bit(tmp_path: Path) -> None:
    from pxr import Gf

    plain = animus3d_io.load(edited_usd(tmp_path, lambda stage, prim: None, name="plain.usda")).splats.quats
    path = edited_usd(tmp_path, set_attr("orientations", 3, Gf.Quatf(2, 0, 0, 0)))
    quats = animus3d_io.load(path).splats.quats
    np.testing.assert_array_equal(quats[3], [1, 0, 0, 0])
    np.testing.assert_array_equal(np.delete(quats, 3, axis=0), np.delete(plain, 3, axis=0))
    assert animus3d_io.validate(animus3d_io.load(path)) == []


# ------------------------------------------------------------------------------ 6. nothing escapes its folder
def test_a_sequence_frame_that_links_outside_the_folder_is_refused(tmp_path: Path) -> None:
    folder = sequence(tmp_path)
    outside = tmp_path / "elsewhere.ply"
    (folder / "frame_0001.ply").rename(outside)
    (folder / "frame_0001.ply").symlink_to(outside)
    with pytest.raises(
        FormatError,
        match=r"seq/sequence\.json: value 'frame_0001\.ply': at JSON pointer "
        r"'/frames/1/file': frame 1 is a link to a file outside the sequence folder",
    ):
        animus3d_io.load(folder)


def test_a_canonical_linked_to_a_file_that_is_not_a_ply_is_refused_without_echoing_it(tmp_path: Path) -> None:
    folder = sequence(tmp_path)
    secret = folder / "notes.txt"
    secret.write_text("root:x:0:0:SECRET PASSWORD\nmore\n")
    (folder / "canonical.ply").unlink()
    (folder / "canonical.ply").symlink_to(secret)
    with pytest.raises(FormatError) as caught:
        animus3d_io.load(folder)
    assert re.search(
        r"canonical\.ply: not a PLY file: its first line is not 'ply' \(the PLY magic\)$", str(caught.value)
    ), caught.value
    assert "SECRET" not in str(caught.value) and "0:0" not in str(caught.value)


def test_a_canonical_linked_outside_the_folder_is_refused(tmp_path: Path) -> None:
    folder = sequence(tmp_path)
    (folder / "canonical.ply").unlink()
    outside = tmp_path / "outside.txt"
    outside.write_text("not in the folder\n")
    (folder / "canonical.ply").symlink_to(outside)
    with pytest.raises(FormatError, match=r"at JSON pointer '/canonical': the canonical is a link to a file outside"):
        animus3d_io.load(folder)


# ------------------------------------------------------------------------------ the CLI never prints a traceback
CRASHER = DATA / "crate_dictionary_count.usdz"
CLI_CASES = [  # (command, file, message, in a child process: the file crashed the whole command before)
    ("info", lambda tmp: CRASHER, r"USD parser crashed \(signal 11, SIGSEGV\)", True),
    ("validate", lambda tmp: CRASHER, r"USD parser crashed \(signal 11, SIGSEGV\)", True),
    ("convert", lambda tmp: CRASHER, r"USD parser crashed \(signal 11, SIGSEGV\)", True),
    ("bake", lambda tmp: CRASHER, r"USD parser crashed \(signal 11, SIGSEGV\)", True),
    ("info", deep_usda, r"line 3: brackets .* nest deeper than 1000 levels", True),
    ("info", lambda tmp: DATA / "crate_corrupt_value.usdz", r"USD failed while reading the stage's values", False),
    ("info", _ply_non_ascii, r"row 1: byte 0xe9 at offset \d+ is not ASCII", False),
    ("validate", _glb_deep, DEEP, False),
    ("info", _sequence_long_bytes, r"not a usable file name", False),
    ("convert", _gltf_400_digits, r"an integer of 401 digits does not fit in 64 bits", False),
]


@pytest.mark.parametrize(
    ("command", "build", "match", "child"), CLI_CASES, ids=[f"{c[0]}-{i}" for i, c in enumerate(CLI_CASES)]
)
def test_the_cli_prints_one_located_line_and_no_traceback(
    tmp_path: Path, capsys: pytest.CaptureFixture, command: str, build: Callable, match: str, child: bool
) -> None:
    path = build(tmp_path)
    argv = ["--quiet", command, str(path)] + ([str(tmp_path / "out.ply")] if command in ("convert", "bake") else [])
    argv += ["--fps", "24"] if command == "bake" else []
    if child:  # the real command, which forks its reader before importing pxr
        result = subprocess.run(
            [sys.executable, "-m", "animus3d_io", *argv], cwd=REPO, capture_output=True, text=True, timeout=120
        )
        status, out, err = result.returncode, result.stdout, result.stderr
    else:
        status = main(argv)
        out, err = capsys.readouterr()
    shown = out + err  # validate lists a file's problems on stdout
    assert status == 1, (out, err)
    assert "Traceback" not in shown
    assert re.search(rf"(animus3d {command}: error: |{re.escape(str(path))}: ).*{match}", shown), shown
    assert not (tmp_path / "out.ply").exists()


# -------------------------------------------------------------------------------------------- doctests
def test_the_json_and_usd_guard_doctests_pass() -> None:
    from animus3d_io import json_text
    from animus3d_io.formats import usd_guard

    for module in (json_text, usd_guard):
        result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
        assert result.failed == 0 and result.attempted > 0, module.__name__
