"""Malformed glTF files: each class is refused by the reader (located message) and caught by validate_file."""

from __future__ import annotations

import base64
import json
import struct
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import animus3d_io
from animus3d_io import FormatError
from animus3d_io.formats import gltf
from tests.strategies import random_asset

ROT = "KHR_gaussian_splatting:ROTATION"
SCALE = "KHR_gaussian_splatting:SCALE"
OPAC = "KHR_gaussian_splatting:OPACITY"
SH11 = "KHR_gaussian_splatting:SH_DEGREE_1_COEF_1"


@pytest.fixture(scope="module")
def good(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, bytes]:
    """(JSON, BIN) of a small valid GLB with SH degree 1 and 2 morph frames."""
    path = tmp_path_factory.mktemp("good") / "good.glb"
    asset = random_asset(0, n=6, sh_degree=1, frames=2, extras=("tag",), scale_range=(0.01, 1.0))
    animus3d_io.save(asset, path, animation="morph")
    data = path.read_bytes()
    jlen = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20 : 20 + jlen])
    blen = struct.unpack_from("<I", data, 20 + jlen)[0]
    return doc, data[28 + jlen : 28 + jlen + blen]


def pack(doc: dict, blob: bytes) -> bytes:
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    blob = blob + b"\0" * (-len(blob) % 4)
    total = 12 + 8 + len(js) + 8 + len(blob)
    return (
        struct.pack("<4sII", b"glTF", 2, total)
        + struct.pack("<II", len(js), 0x4E4F534A)
        + js
        + struct.pack("<II", len(blob), 0x004E4942)
        + blob
    )


def attr(doc: dict, name: str) -> dict:
    return doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"][name]]


def prim(doc: dict) -> dict:
    return doc["meshes"][0]["primitives"][0]


def set_values(doc: dict, blob: bytes, name: str, row: int, values: list[float]) -> bytes:
    acc = attr(doc, name)
    view = doc["bufferViews"][acc["bufferView"]]
    comps = len(values)
    stride = view.get("byteStride", 4 * comps)
    off = view.get("byteOffset", 0) + acc.get("byteOffset", 0) + row * stride
    out = bytearray(blob)
    out[off : off + 4 * comps] = np.asarray(values, "<f4").tobytes()
    return bytes(out)


Mutation = Callable[[dict, bytes], tuple[dict, bytes]]


def _doc(f: Callable[[dict], None]) -> Mutation:
    def run(doc: dict, blob: bytes) -> tuple[dict, bytes]:
        f(doc)
        return doc, blob

    return run


def _vals(name: str, row: int, values: list[float]) -> Mutation:
    return lambda doc, blob: (doc, set_values(doc, blob, name, row, values))


def _drop_sh11(d: dict) -> None:
    del prim(d)["attributes"][SH11]


def _count(d: dict) -> None:
    attr(d, OPAC)["count"] = 5


# (id, mutation of (json, bin), reader error regex, validate_file message substring or None)
CASES: list[tuple[str, Mutation, str, str | None]] = [
    (
        "accessor-count-too-big",
        _doc(lambda d: attr(d, "POSITION").update(count=1000)),
        r"accessors\[\d+\]': property 'count': value 1000: count 1000 × stride 12 .* needs 12000 bytes",
        "needs 12000",
    ),
    (
        "view-past-buffer",
        _doc(lambda d: d["bufferViews"][0].update(byteLength=10**6)),
        r"bufferViews\[0\]': property 'byteLength': value 1000000: .* runs past the end of buffer 0",
        "runs past",
    ),
    (
        "view-index",
        _doc(lambda d: attr(d, SCALE).update(bufferView=999)),
        r"element 'bufferViews': value 999: index out of range",
        "index out of range",
    ),
    (
        "stride",
        _doc(lambda d: d["bufferViews"][attr(d, SH11)["bufferView"]].update(byteStride=6)),
        r"property 'byteStride': value 6: byteStride must be a multiple of 4",
        "byteStride",
    ),
    (
        "misaligned-offset",
        _doc(lambda d: attr(d, SCALE).update(byteOffset=2)),
        r"property 'byteOffset': value 2: byteOffset must be a non-negative multiple of 4",
        "multiple of 4",
    ),
    (
        "component-type",
        _doc(lambda d: attr(d, SCALE).update(componentType=5124)),
        r"property 'componentType': value 5124: componentType must be one of",
        "componentType must be",
    ),
    (
        "missing-scale",
        _doc(lambda d: prim(d)["attributes"].pop(SCALE)),
        r"property 'KHR_gaussian_splatting:SCALE': the required attribute is missing",
        "required attribute is missing",
    ),
    (
        "sh-incomplete",
        _doc(_drop_sh11),
        r"property 'KHR_gaussian_splatting:SH_DEGREE_1_COEF_1': SH degree 1 needs every coefficient",
        "complete",
    ),
    ("count-mismatch", _doc(_count), r"property 'KHR_gaussian_splatting:OPACITY': value 5: count differs", "differs"),
    (
        "scale-type",
        _doc(lambda d: attr(d, SCALE).update(type="VEC4", count=4)),
        r"property 'KHR_gaussian_splatting:SCALE': value '4 components': accessor type must be VEC3",
        "must be VEC3",
    ),
    (
        "zero-quat",
        _vals(ROT, 2, [0, 0, 0, 0]),
        r"row 2: property 'KHR_gaussian_splatting:ROTATION': value \[0.0, 0.0, "
        r"0.0, 0.0\]: zero or non-finite quaternion",
        "not a unit quaternion",
    ),
    (
        "negative-sigma",
        _vals(SCALE, 3, [0.1, -0.5, 0.1]),
        r"row 3: .*SCALE': value \[0.1.*: σ must be ≥ 0",
        "σ must be ≥ 0",
    ),
    (
        "opacity-range",
        _vals(OPAC, 1, [1.5]),
        r"row 1: .*OPACITY': value 1.5: opacity must be in \[0, 1\]",
        "opacity must be in [0, 1]",
    ),
    (
        "nan-position",
        _vals("POSITION", 4, [np.nan, 0, 0]),
        r"row 4: property 'POSITION': value \[nan, 0.0, 0.0\]: "
        "not finite",
        "not finite",
    ),
    (
        "required-ext",
        _doc(lambda d: d.update(extensionsRequired=["EXT_magic"])),
        r"'extensionsRequired': value 'EXT_magic': the file requires an extension",
        "requires an extension",
    ),
    ("version", _doc(lambda d: d["asset"].update(version="1.0")), r"asset.version must be 2.x", None),
    (
        "frame-times",
        _doc(lambda d: d["extensions"]["ANIMUS3D_splat_asset"]["animation"].update(frameTimes=[0.0])),
        r"frameTimes has 1 entries but the animation has 2 keyframes",
        None,
    ),
    (
        "vendor-node",
        _doc(lambda d: d["extensions"]["ANIMUS3D_splat_asset"]["animation"].update(node=42)),
        r"property 'animation.node': value 42: animation.node must name",
        "index out of range",
    ),
]


@pytest.mark.parametrize(("case", "mutate", "match", "problem"), CASES, ids=[c[0] for c in CASES])
def test_malformed_is_refused_and_caught(
    tmp_path: Path, good: tuple[dict, bytes], case: str, mutate: Mutation, match: str, problem: str | None
) -> None:
    doc, blob = mutate(json.loads(json.dumps(good[0])), good[1])
    path = tmp_path / f"{case}.glb"
    path.write_bytes(pack(doc, blob))
    with pytest.raises(FormatError, match=match) as info:
        animus3d_io.load(path)
    assert str(path) in str(info.value)
    if problem is not None:
        found = gltf.validate_file(path)
        assert any(problem in p.message for p in found if p.severity == "error"), found


GLB_CASES: list[tuple[str, Callable[[bytes], bytes], str]] = [
    ("too-short", lambda b: b[:16], r"element 'header': value 16: file is 16 bytes"),
    ("version-1", lambda b: b[:4] + struct.pack("<I", 1) + b[8:], r"property 'version': value 1: only GLB version 2"),
    (
        "length-past-end",
        lambda b: b[:8] + struct.pack("<I", len(b) + 100) + b[12:],
        r"property 'length': value \d+: header length runs past the end of the file",
    ),
    (
        "chunk-past-end",
        lambda b: b[:12] + struct.pack("<I", len(b)) + b[16:],
        r"element 'chunk\[0\]': property 'chunkLength': .* runs past the declared file length",
    ),
    ("bin-first", lambda b: b[:16] + struct.pack("<I", 0x004E4942) + b[20:], r"the first chunk must be JSON"),
    ("bad-json", lambda b: b[:20] + b"{nope" + b[25:], r"element 'json': not valid JSON"),
]


@pytest.mark.parametrize(("case", "corrupt", "match"), GLB_CASES, ids=[c[0] for c in GLB_CASES])
def test_corrupt_glb_container(
    tmp_path: Path, good: tuple[dict, bytes], case: str, corrupt: Callable[[bytes], bytes], match: str
) -> None:
    path = tmp_path / f"{case}.glb"
    path.write_bytes(corrupt(pack(*good)))
    with pytest.raises(FormatError, match=match):
        animus3d_io.load(path, format="gltf")
    assert gltf.validate_file(path)[0].severity == "error"


def _gltf_with_uri(tmp_path: Path, good: tuple[dict, bytes], uri: str, length: int | None = None) -> Path:
    doc = json.loads(json.dumps(good[0]))
    doc["buffers"] = [{"byteLength": length or len(good[1]), "uri": uri}]
    path = tmp_path / "sub" / "u.gltf"
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize(
    ("uri", "match"),
    [
        ("../outside.bin", "the URI escapes the file's folder"),
        ("/etc/hostname", "absolute paths are refused"),
        ("file:///etc/hostname", "only relative file URIs"),
        ("https://example.com/a.bin", "only relative file URIs"),
        ("missing.bin", "the buffer file does not exist"),
        ("sub%2F..%2F..%2Fx.bin", "escapes the file's folder"),
        ("data:application/octet-stream;base64,@@@@", "invalid base64"),
        ("data:text/plain;base64,AAAA", "data URIs must start with one of"),
    ],
)
def test_buffer_uris(tmp_path: Path, good: tuple[dict, bytes], uri: str, match: str) -> None:
    (tmp_path / "outside.bin").write_bytes(good[1])
    path = _gltf_with_uri(tmp_path, good, uri)
    with pytest.raises(FormatError, match=rf"element 'buffers\[0\]': property 'uri'.*{match}"):
        animus3d_io.load(path)


def test_buffer_shorter_than_byte_length(tmp_path: Path, good: tuple[dict, bytes]) -> None:
    uri = "data:application/octet-stream;base64," + base64.b64encode(good[1]).decode()
    path = _gltf_with_uri(tmp_path, good, uri, length=len(good[1]) + 8)
    with pytest.raises(FormatError, match=r"property 'byteLength': value \d+: byteLength is larger than the \d+ bytes"):
        animus3d_io.load(path)


def test_external_and_data_uri_buffers_read(tmp_path: Path, good: tuple[dict, bytes]) -> None:
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "my data.bin").write_bytes(good[1])
    a = animus3d_io.load(_gltf_with_uri(tmp_path, good, "my%20data.bin"))
    uri = "data:application/gltf-buffer;base64," + base64.b64encode(good[1]).decode()
    b = animus3d_io.load(_gltf_with_uri(tmp_path, good, uri))
    assert a.splats.allclose(b.splats, rtol=0, atol=0) and a.motion.num_frames == 2


# Semantic classes the Khronos validator cannot see (it predates the extension): validate_file catches each.
SEMANTIC: list[tuple[str, Mutation, str]] = [
    ("triangles", _doc(lambda d: prim(d).update(mode=4)), "must use mode 0 (POINTS)"),
    ("no-mode", _doc(lambda d: prim(d).pop("mode")), "must use mode 0 (POINTS)"),
    (
        "no-kernel",
        _doc(lambda d: prim(d)["extensions"]["KHR_gaussian_splatting"].pop("kernel")),
        "schema: 'kernel' is a required property",
    ),
    (
        "bad-colorspace",
        _doc(lambda d: prim(d)["extensions"]["KHR_gaussian_splatting"].update(colorSpace="p3")),
        "schema: 'p3' is not one of",
    ),
    ("non-unit-quat", _vals(ROT, 0, [0.0, 0.0, 0.0, 2.0]), "not a unit quaternion"),
    (
        "rotation-ubyte",
        _doc(lambda d: attr(d, ROT).update(componentType=5121, normalized=True)),
        "component type not allowed",
    ),
    ("not-listed", _doc(lambda d: d.update(extensionsUsed=["ANIMUS3D_splat_asset"])), "is used but not listed"),
    (
        "vendor-schema",
        _doc(lambda d: d["extensions"]["ANIMUS3D_splat_asset"]["animation"].update(mode="video")),
        "schema: 'video' is not one of",
    ),
    (
        "vendor-unknown-key",
        _doc(lambda d: d["extensions"]["ANIMUS3D_splat_asset"].update(colour=1)),
        "schema: Additional properties are not allowed",
    ),
    (
        "vendor-times",
        _doc(lambda d: d["extensions"]["ANIMUS3D_splat_asset"]["animation"].update(frameTimes=[1, 0])),
        "times must be strictly increasing",
    ),
    (
        "target-count",
        _doc(lambda d: d["accessors"][prim(d)["targets"][1]["POSITION"]].update(count=3)),
        "count differs from POSITION's 6",
    ),
]


@pytest.mark.parametrize(("case", "mutate", "message"), SEMANTIC, ids=[c[0] for c in SEMANTIC])
def test_validate_file_catches_semantic_errors(
    tmp_path: Path, good: tuple[dict, bytes], case: str, mutate: Mutation, message: str
) -> None:
    doc, blob = mutate(json.loads(json.dumps(good[0])), good[1])
    path = tmp_path / f"{case}.glb"
    path.write_bytes(pack(doc, blob))
    found = gltf.validate_file(path)
    assert any(message in p.message for p in found if p.severity == "error"), found


def test_clean_file_and_warnings(tmp_path: Path, good: tuple[dict, bytes]) -> None:
    path = tmp_path / "ok.glb"
    path.write_bytes(pack(*good))
    assert gltf.validate_file(path) == []
    doc = json.loads(json.dumps(good[0]))
    doc["extensionsUsed"].append("EXT_later")
    path.write_bytes(pack(doc, good[1]))
    found = gltf.validate_file(path)
    assert [p.severity for p in found] == ["warning"] and "EXT_later" in found[0].message


def _paths(node: object, prefix: tuple = ()) -> list[tuple]:
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node[:3]):
            out += _paths(v, prefix + (i,))
    return out


JUNK = [None, -1, 0, 10**9, 2.5, "x", [], {}, [1, 2], True]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_any_junk_value_gives_a_format_error_or_an_asset(good: tuple[dict, bytes], data: st.DataObject) -> None:
    """Replacing any JSON value by junk never raises anything but FormatError (and validate_file never raises)."""
    doc = json.loads(json.dumps(good[0]))
    path = data.draw(st.sampled_from(_paths(doc)))
    junk = data.draw(st.sampled_from(JUNK))
    target = doc
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = junk
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        file = Path(tmp) / "junk.glb"
        file.write_bytes(pack(doc, good[1]))
        try:
            animus3d_io.load(file)
        except FormatError:
            pass
        problems = gltf.validate_file(file)
        assert isinstance(problems, list)
