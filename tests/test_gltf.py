"""glTF / GLB round trips (both animation modes, all containers, quantization) and an independent reader."""

from __future__ import annotations

import json
import struct
import warnings
from pathlib import Path

import numpy as np
import pygltflib
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import animus3d_io
from animus3d_io import BakedMotion, FormatError, Metadata, SplatAsset
from animus3d_io.formats import gltf
from animus3d_io.formats.gltf.container import read_document
from animus3d_io.transforms import convert_frame
from tests.strategies import random_asset

CONTAINERS = [("glb", {}), ("gltf", {}), ("gltf", {"buffer": "embedded"})]


def make_asset(
    seed: int, n: int = 9, degree: int = 3, frames: int = 3, changing: tuple = ("q", "s", "o"), frame: str = "RDF"
) -> SplatAsset:
    # σ in [0.01, 1] (the quantized scale encodings need σ ≤ 1), an int64 extra to carry through
    a = random_asset(
        seed,
        n=n,
        sh_degree=degree,
        frames=frames,
        frame=frame,
        extras=("tag",),
        scale_range=(0.01, 1.0),
        sh_scale=1.0,
        offset_scale=0.1,
    )
    if a.motion is None:
        return a
    m = a.motion
    return a.replace(
        motion=BakedMotion(
            times=m.times,
            offsets=m.offsets,
            quats=m.quats if "q" in changing else None,
            scales=m.scales if "s" in changing else None,
            opacities=m.opacities if "o" in changing else None,
        )
    )


def assert_round_trip(back: SplatAsset, asset: SplatAsset, quat_tol: float = 1e-6, unit_tol: float = 1e-6) -> None:
    s, r = back.splats, asset.splats
    np.testing.assert_allclose(s.means, r.means, atol=1e-6)
    np.testing.assert_allclose(s.sh, r.sh, atol=2e-6)
    np.testing.assert_allclose(s.scales, r.scales, atol=unit_tol)
    np.testing.assert_allclose(s.opacities, r.opacities, atol=unit_tol)
    np.testing.assert_allclose(np.abs(np.sum(s.quats.astype(np.float64) * r.quats, -1)), 1.0, atol=quat_tol)
    assert back.metadata.name == asset.metadata.name and back.metadata.fps == asset.metadata.fps
    assert set(s.extras) == set(r.extras)
    for k in r.extras:
        assert s.extras[k].dtype == r.extras[k].dtype
        np.testing.assert_array_equal(s.extras[k], r.extras[k])
    if asset.motion is None:
        assert back.motion is None
        return
    bm, am = back.motion, asset.motion
    np.testing.assert_array_equal(bm.times, am.times)  # exact float64 times from the vendor extension
    np.testing.assert_allclose(bm.offsets, am.offsets, atol=1e-6)
    for name in ("scales", "opacities"):
        assert (getattr(bm, name) is None) == (getattr(am, name) is None), name
        if getattr(am, name) is not None:
            np.testing.assert_allclose(getattr(bm, name), getattr(am, name), atol=2e-6)
    assert (bm.quats is None) == (am.quats is None)
    if am.quats is not None:
        np.testing.assert_allclose(np.abs(np.sum(bm.quats.astype(np.float64) * am.quats, -1)), 1.0, atol=1e-6)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    seed=st.integers(0, 2**31),
    degree=st.integers(0, 3),
    frames=st.integers(0, 4),
    changing=st.sets(st.sampled_from("qso")),
    mode=st.sampled_from(["morph", "flipbook"]),
    container=st.sampled_from(CONTAINERS),
    frame=st.sampled_from(["RDF", "RUB", "RFU", "LUF", "RUF"]),
)
def test_round_trip(
    tmp_path: Path, seed: int, degree: int, frames: int, changing: set, mode: str, container: tuple, frame: str
) -> None:
    asset = make_asset(seed, degree=degree, frames=frames, changing=tuple(changing), frame=frame)
    suffix, opts = container
    out = tmp_path / f"a{seed}_{mode}.{suffix}"
    animus3d_io.save(asset, out, animation=mode, **opts)
    back = animus3d_io.load(out)
    assert back.metadata.frame.code == "RUB"  # the reader says it returns glTF's frame
    assert_round_trip(back, convert_frame(asset, "RUB"))
    source = animus3d_io.load(out, to_frame="source")
    assert source.metadata.frame.code == frame
    assert_round_trip(source, asset)


@pytest.mark.parametrize(
    ("suffix", "opts", "files"),
    [("glb", {}, {"w.glb"}), ("gltf", {}, {"w.gltf", "w.bin"}), ("gltf", {"buffer": "embedded"}, {"w.gltf"})],
)
def test_containers_write_the_expected_files(tmp_path: Path, suffix: str, opts: dict, files: set) -> None:
    written = animus3d_io.save(make_asset(1), tmp_path / f"w.{suffix}", **opts)
    assert {p.name for p in written} == files
    assert {p.name for p in tmp_path.iterdir()} == files  # no temporary left behind


def _pygltf_array(g: pygltflib.GLTF2, blob: bytes, index: int) -> np.ndarray:
    acc = g.accessors[index]
    view = g.bufferViews[acc.bufferView]
    dtype = {5126: "<f4", 5121: "u1", 5122: "<i2", 5120: "i1", 5123: "<u2"}[acc.componentType]
    comps = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}[acc.type]
    item = np.dtype(dtype).itemsize
    stride = view.byteStride or comps * item
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    return np.ndarray((acc.count, comps), dtype=dtype, buffer=blob, offset=start, strides=(stride, item))


def test_pygltflib_reads_our_glb(tmp_path: Path) -> None:
    """An independent reader sees one POINTS primitive with the extension, linear COLOR_0 and our data."""
    asset = make_asset(2, n=11, frames=3)
    out = tmp_path / "p.glb"
    animus3d_io.save(asset, out, animation="morph")
    g = pygltflib.GLTF2().load(str(out))
    blob = g.binary_blob()
    assert g.extensionsUsed == ["KHR_gaussian_splatting", "ANIMUS3D_splat_asset"]
    assert not g.extensionsRequired
    prim = g.meshes[0].primitives[0]
    assert prim.mode == 0
    assert prim.extensions["KHR_gaussian_splatting"] == {"kernel": "ellipse", "colorSpace": "srgb_rec709_display"}
    rub = convert_frame(asset, "RUB")
    attrs = prim.attributes
    np.testing.assert_array_equal(_pygltf_array(g, blob, attrs.POSITION), rub.splats.means)
    extra = dict(attrs.__dict__)  # pygltflib keeps non-core attribute names in the object's dict
    rot = _pygltf_array(g, blob, extra["KHR_gaussian_splatting:ROTATION"])
    np.testing.assert_allclose(rot, rub.splats.quats[:, [1, 2, 3, 0]], atol=0)  # x, y, z, w
    sh5 = _pygltf_array(g, blob, extra["KHR_gaussian_splatting:SH_DEGREE_2_COEF_1"])
    np.testing.assert_array_equal(sh5, rub.splats.sh[:, 5])
    col = _pygltf_array(g, blob, attrs.COLOR_0).astype(np.float64) / 255
    srgb = np.clip(0.5 + 0.28209479177387814 * rub.splats.sh[:, 0].astype(np.float64), 0, 1)
    lin = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)
    np.testing.assert_allclose(col[:, :3], lin, atol=0.5 / 255 + 2e-5)  # 8 bit, 65536-entry decode table
    np.testing.assert_allclose(col[:, 3], rub.splats.opacities, atol=0.5 / 255 + 1e-6)
    # morph: one target per frame with POSITION deltas equal to the offsets, weights one-hot per key
    assert len(prim.targets) == 3
    np.testing.assert_array_equal(_pygltf_array(g, blob, prim.targets[1]["POSITION"]), rub.motion.offsets[1])
    sampler = g.animations[0].samplers[0]
    assert sampler.interpolation == "LINEAR" and g.animations[0].channels[0].target.path == "weights"
    weights = _pygltf_array(g, blob, sampler.output).reshape(3, 3)
    np.testing.assert_array_equal(weights, np.eye(3))
    assert g.meshes[0].weights == [1.0, 0.0, 0.0]


def test_morph_blend_between_frames_is_a_renormalised_lerp(tmp_path: Path) -> None:
    """What a glTF client does between keys (weights 1−u, u) equals nlerp of the two frames."""
    asset = make_asset(3, frames=2, frame="RUB")
    out = tmp_path / "m.glb"
    animus3d_io.save(asset, out, animation="morph")
    g = pygltflib.GLTF2().load(str(out))
    blob = g.binary_blob()
    prim = g.meshes[0].primitives[0]
    rot = "KHR_gaussian_splatting:ROTATION"
    base = _pygltf_array(g, blob, json.loads(json.dumps(prim.attributes.__dict__))[rot]).astype(np.float64)
    d0, d1 = (_pygltf_array(g, blob, t[rot]).astype(np.float64) for t in prim.targets)
    u = 0.3
    blended = base + (1 - u) * d0 + u * d1
    assert np.any(np.abs(np.linalg.norm(blended, axis=1) - 1) > 1e-4)  # not unit: clients must renormalise
    blended /= np.linalg.norm(blended, axis=1, keepdims=True)
    q0, q1 = (asset.motion.quats[k][:, [1, 2, 3, 0]].astype(np.float64) for k in (0, 1))
    q1 = np.where(np.sum(q0 * q1, 1, keepdims=True) < 0, -q1, q1)
    nlerp = (1 - u) * q0 + u * q1
    nlerp /= np.linalg.norm(nlerp, axis=1, keepdims=True)
    np.testing.assert_allclose(np.abs(np.sum(blended * nlerp, 1)), 1.0, atol=1e-6)


def test_flipbook_layout(tmp_path: Path) -> None:
    asset = make_asset(4, frames=3, changing=("q",))
    out = tmp_path / "f.glb"
    animus3d_io.save(asset, out, animation="flipbook")
    g = pygltflib.GLTF2().load(str(out))
    blob = g.binary_blob()
    root = g.nodes[g.scenes[0].nodes[0]]
    assert len(root.children) == 3
    assert [g.nodes[c].scale for c in root.children] == [None, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    for k, ch in enumerate(g.animations[0].channels):
        sampler = g.animations[0].samplers[ch.sampler]
        assert ch.target.path == "scale" and sampler.interpolation == "STEP" and ch.target.node == root.children[k]
        keys = _pygltf_array(g, blob, sampler.output)
        np.testing.assert_array_equal(keys[:, 0], np.eye(3)[k])
    # unchanged attributes (SH, scale, opacity) are shared, not copied per frame
    meshes = [g.meshes[g.nodes[c].mesh].primitives[0].attributes.__dict__ for c in root.children]
    sh0 = "KHR_gaussian_splatting:SH_DEGREE_0_COEF_0"
    assert len({m[sh0] for m in meshes}) == 1
    assert len({m["POSITION"] for m in meshes}) == 3


@pytest.mark.parametrize(
    ("opts", "quat_tol", "unit_tol"),
    [
        ({"rotation": "short"}, 1e-8, 1e-6),
        ({"rotation": "byte"}, 1e-4, 1e-6),
        ({"opacity": "ushort", "scale": "ushort"}, 1e-6, 0.5 / 65535 + 1e-7),
        ({"opacity": "ubyte", "scale": "ubyte"}, 1e-6, 0.5 / 255 + 1e-7),
    ],
)
def test_quantization_tolerances(tmp_path: Path, opts: dict, quat_tol: float, unit_tol: float) -> None:
    asset = make_asset(5, n=40, frames=2)
    asset = asset.replace(splats=asset.splats.replace(scales=asset.splats.scales * 0.9))
    out = tmp_path / "q.glb"
    animus3d_io.save(asset, out, animation="morph", **opts)  # the tolerances of morph frames (float deltas)
    back = animus3d_io.load(out, to_frame="source")
    assert_round_trip(back, asset, quat_tol=quat_tol, unit_tol=unit_tol)
    assert gltf.validate_file(out) == []


def test_quantized_scale_refuses_sigma_above_one(tmp_path: Path) -> None:
    asset = make_asset(6, frames=0)
    asset = asset.replace(splats=asset.splats.replace(scales=np.full((9, 3), 0.5, np.float32)))
    asset.splats.scales[4, 1] = 1.5
    with pytest.raises(FormatError, match=r"element 'scale': row 4: .*outside \[0, 1\]\); use scale=float"):
        animus3d_io.save(asset, tmp_path / "q.glb", scale="ushort")
    assert list(tmp_path.iterdir()) == []


def test_sh_degree_cap_and_options(tmp_path: Path) -> None:
    asset = make_asset(7, degree=3, frames=0)
    animus3d_io.save(asset, tmp_path / "c.glb", sh_degree="1", color_fallback="false")
    back = animus3d_io.load(tmp_path / "c.glb", to_frame="source")
    assert back.splats.sh_degree == 1
    np.testing.assert_allclose(back.splats.sh, asset.splats.sh[:, :4], atol=2e-6)  # bands rotate separately
    doc, _ = read_document(tmp_path / "c.glb")
    assert "COLOR_0" not in doc["meshes"][0]["primitives"][0]["attributes"]
    with pytest.raises(FormatError, match=r"unknown glTF writer option\(s\) \['colour'\]"):
        animus3d_io.save(asset, tmp_path / "x.glb", colour=1)
    with pytest.raises(FormatError, match=r"animation: must be one of \['morph', 'flipbook'\]"):
        animus3d_io.save(asset, tmp_path / "x.glb", animation="video")
    with pytest.raises(FormatError, match="sh_degree: must be 0, 1, 2 or 3"):
        animus3d_io.save(asset, tmp_path / "x.glb", sh_degree=4)


def test_sniff_tells_gltf_json_from_a_manifest(tmp_path: Path) -> None:
    g = tmp_path / "a.gltf"
    animus3d_io.save(make_asset(8, frames=0), g, buffer="embedded")
    manifest = tmp_path / "m.json"
    manifest.write_text(json.dumps({"format": "animus3d-ply-sequence", "version": 1, "frames": []}))
    assert gltf.sniff(g.read_bytes()[:64], g)
    assert not gltf.sniff(manifest.read_bytes()[:64], manifest)
    assert gltf.sniff(b"glTF\x02\x00\x00\x00", tmp_path / "whatever")
    assert not gltf.sniff(b"ply\n", manifest)
    assert animus3d_io.load(g).count == 9  # detection by magic + sniff picks glTF


def _foreign(tmp_path: Path, asset: SplatAsset, node_patch: dict | None = None, doc_patch: dict | None = None) -> Path:
    """Our file with the vendor extension removed (what another tool would write), patched."""
    src = tmp_path / "src.gltf"
    animus3d_io.save(asset, src, buffer="embedded", animation="morph")
    doc = json.loads(src.read_text())
    doc.pop("extensions")
    doc["extensionsUsed"] = ["KHR_gaussian_splatting"]
    doc["nodes"][doc["scenes"][0]["nodes"][0]].update(node_patch or {})
    doc.update(doc_patch or {})
    out = tmp_path / "foreign.gltf"
    out.write_text(json.dumps(doc))
    return out


def test_foreign_file_node_transform_is_applied(tmp_path: Path) -> None:
    asset = make_asset(9, frames=0, frame="RUB")
    # node rotated 90° about y (x, y, z, w) and scaled by 2, translated
    s = np.sqrt(0.5)
    path = _foreign(tmp_path, asset, {"rotation": [0, s, 0, s], "scale": [2, 2, 2], "translation": [1, 2, 3]})
    back = animus3d_io.load(path)
    ry = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], dtype=np.float64)
    np.testing.assert_allclose(back.splats.means, 2 * asset.splats.means @ ry.T + [1, 2, 3], atol=1e-5)
    np.testing.assert_allclose(back.splats.scales, 2 * asset.splats.scales, rtol=1e-6)
    assert back.metadata.frame.code == "RUB"


def test_foreign_morph_animation_is_read_as_frames(tmp_path: Path) -> None:
    asset = make_asset(10, frames=3, changing=(), frame="RUB")
    back = animus3d_io.load(_foreign(tmp_path, asset))
    np.testing.assert_allclose(back.motion.times, asset.motion.times, atol=1e-7)  # float32 key times
    np.testing.assert_allclose(back.motion.offsets, asset.motion.offsets, atol=1e-7)


def test_extensions_required_and_optional(tmp_path: Path) -> None:
    asset = make_asset(11, frames=0, frame="RUB")
    path = _foreign(tmp_path, asset, doc_patch={"extensionsUsed": ["KHR_gaussian_splatting", "EXT_unknown"]})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        animus3d_io.load(path)
    assert any("optional extension 'EXT_unknown' is not supported" in str(w.message) for w in caught)
    path = _foreign(
        tmp_path,
        asset,
        doc_patch={"extensionsUsed": ["KHR_gaussian_splatting", "EXT_needed"], "extensionsRequired": ["EXT_needed"]},
    )
    with pytest.raises(FormatError, match=r"element 'extensionsRequired': value 'EXT_needed': the file requires"):
        animus3d_io.load(path)


def test_describe_and_glb_header(tmp_path: Path) -> None:
    out = tmp_path / "d.glb"
    animus3d_io.save(make_asset(12, frames=2), out, animation="flipbook", rotation="short")
    lines = gltf.describe(out)
    assert lines["animation"] == "flipbook, 2 frames" and lines["source frame"].startswith("RDF")
    assert "rotation SHORT normalized" in lines["encodings"]
    data = out.read_bytes()
    magic, version, length = struct.unpack_from("<4sII", data)
    assert (magic, version, length) == (b"glTF", 2, len(data)) and len(data) % 4 == 0


def test_field_motion_round_trip(tmp_path: Path) -> None:
    field_mod = pytest.importorskip("animus3d_io.field", reason="the motion-field module is not installed")
    splats = make_asset(13, n=30, frames=0).splats
    config = field_mod.MotionFieldConfig(**_small_field_kwargs(field_mod, splats))
    field = field_mod.MotionField.initial(config, seed=1)
    rng = np.random.default_rng(0)
    arrays = {k: (v + rng.normal(scale=0.05, size=v.shape)).astype(np.float32) for k, v in field.arrays.items()}
    field = field_mod.MotionField(config, arrays)
    asset = SplatAsset(
        splats,
        field_mod.FieldDrivenMotion(field),
        Metadata(name="f", fps=4.0, frame="RDF", time_range=config.time_range),
    )
    out = tmp_path / "field.glb"
    animus3d_io.save(asset, out)
    back = animus3d_io.load(out, to_frame="source")
    assert back.motion.kind == "field"
    for name, arr in field.arrays.items():
        np.testing.assert_array_equal(back.motion.field.arrays[name], arr)  # bit-exact float32
    assert back.motion.field.config == field.config
    want = asset.baked_motion()
    assert np.abs(want.offsets).max() > 1e-3  # the perturbed field really moves the splats
    got = back.motion.to_baked(back.splats, want.times)
    np.testing.assert_allclose(got.offsets, want.offsets, atol=1e-5)
    rub = animus3d_io.load(out)  # in RUB the field is wrapped with the RDF→RUB similarity
    np.testing.assert_allclose(
        rub.motion.to_baked(rub.splats, want.times).offsets, want.offsets * [1, -1, -1], atol=1e-5
    )


def _small_field_kwargs(field_mod, splats) -> dict:
    lo, hi = field_mod.bounds_for(splats.means)
    import inspect

    params = inspect.signature(field_mod.MotionFieldConfig).parameters
    kw = {}
    if "bounds_min" in params:
        kw.update(bounds_min=lo, bounds_max=hi)
    if "time_range" in params:
        kw["time_range"] = (0.0, 1.0)
    if "grid" in params:
        kw["grid"] = field_mod.GridConfig(**_tiny_grid(field_mod))
    if "mlp" in params:
        kw["mlp"] = field_mod.MLPConfig(**_tiny_mlp(field_mod))
    return kw


def _tiny_grid(field_mod) -> dict:
    import dataclasses

    names = {f.name for f in dataclasses.fields(field_mod.GridConfig)}
    out = {}
    if "features" in names:
        out["features"] = 2
    if "resolution" in names:
        out["resolution"] = (4, 4, 4, 3)
    return out


def _tiny_mlp(field_mod) -> dict:
    import dataclasses

    names = {f.name for f in dataclasses.fields(field_mod.MLPConfig)}
    return {k: v for k, v in {"trunk_width": 8, "head_width": 8}.items() if k in names}


def test_cli_convert(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from animus3d_io.cli.main import main

    src = tmp_path / "in.glb"
    asset = make_asset(14, frames=2)
    animus3d_io.save(asset, src)
    out = tmp_path / "out.gltf"
    # Adapted (issue 11): `-o` now means --output in every command; writer options are `--option KEY=VALUE`.
    assert (
        main(
            [
                "--quiet",
                "convert",
                str(src),
                str(out),
                "--frame",
                "RFU",
                "--option",
                "animation=flipbook",
                "--option",
                "rotation=short",
            ]
        )
        == 0
    )
    assert "frame RUB → RFU" in capsys.readouterr().out
    back = animus3d_io.load(out, to_frame="source")
    assert back.metadata.frame.code == "RFU" and gltf.describe(out)["animation"] == "flipbook, 2 frames"
    assert_round_trip(convert_frame(back, "RDF"), asset, quat_tol=1e-7)
    assert main(["convert", str(src), str(tmp_path / "bad.glb"), "--option", "animation=video"]) == 1
    assert "glTF option animation: must be one of" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["convert", str(src), str(out), "--frame", "XYZ"])


@pytest.mark.parametrize("mode", ["morph", "flipbook"])
def test_negative_frame_times_are_shifted_and_recovered(tmp_path: Path, mode: str) -> None:
    asset = make_asset(15, frames=3)
    asset = asset.replace(
        motion=BakedMotion(
            times=np.array([-0.5, 0.1, 0.30000000000000004]), offsets=asset.motion.offsets, quats=asset.motion.quats
        )
    )
    out = tmp_path / "neg.glb"
    animus3d_io.save(asset, out, animation=mode)
    doc, _ = read_document(out)
    times = doc["accessors"][doc["animations"][0]["samplers"][0]["input"]]
    assert times["min"] == [0.0]  # glTF keyframe times start at 0 or later
    assert doc["extensions"]["ANIMUS3D_splat_asset"]["animation"]["timeShift"] == -0.5
    back = animus3d_io.load(out, to_frame="source")
    np.testing.assert_array_equal(back.motion.times, asset.motion.times)
    assert gltf.validate_file(out) == []


def test_unserialisable_provenance_is_a_located_error(tmp_path: Path) -> None:
    asset = make_asset(16, frames=0)
    asset = asset.replace(metadata=asset.metadata.replace(provenance={"when": object()}))
    with pytest.raises(FormatError, match="metadata.provenance must hold plain"):
        animus3d_io.save(asset, tmp_path / "p.glb")
    assert list(tmp_path.iterdir()) == []
