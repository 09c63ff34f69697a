"""Our files in real web Gaussian-splat renderers, in headless Chromium (WebGL2 on SwiftShader).

``tools/web/render_splats.mjs`` serves the files and ``tools/node/node_modules`` on 127.0.0.1 (the
pages use import maps, nothing comes from a CDN; any other request is aborted and reported) and
drives Debian's ``/usr/bin/chromium`` with ``playwright-core`` (no browser is downloaded). The
renderers (versions pinned in tools/node/package.json):

- three.js r187's own splat renderer: ``GaussianSplat`` on ``WebGPURenderer`` (``forceWebGL``),
  loaded by ``GLTFGaussianSplatLoaderExtension`` (glTF) or ``GaussianSplatPLYLoader``;
- Babylon.js 9.x ``GaussianSplattingMesh``, from ``@babylonjs/loaders``' glTF
  ``KHR_gaussian_splatting`` extension or its SPLAT loader (.ply);
- Spark 2.x (``SplatMesh`` + ``SparkRenderer``), which reads PLY and no glTF.

The asset is the bundled figure (``figure_splats``, RDF: +y down) with its head painted red and its
legs blue, and a baked motion that lifts the head. Every renderer gets the same camera: at +Z of a
+Y-up world (glTF's; Babylon's glTF root node converts), looking at the origin. Each job takes a
background-only screenshot, then one per time; the checks read the pixels:

- visible: pixels that differ from the background-only shot;
- orientation: red (head) above blue (legs) is upright; the head right of the figure's centre is
  what a glTF viewer at +Z sees;
- motion: between t = 0 and mid-animation (or frame 0 and frame 2 of a PLY sequence) the head
  moves away from the legs, which stay put, and the changed pixels lie in the head's end of the
  figure (where the motion is); in glTF the head rises on screen.

PNGs of every shot and ``summary.json`` are written under pytest's tmp folder (or
``$ANIMUS3D_WEB_SHOTS``); the path is printed. ``docs/compatibility.md`` reports these results.
Morph-target glTF plays in no splat renderer: that is recorded (a warning if it ever plays), not a
failure.

Orientation against splat-transform: the same PLY as our static GLB (glTF's placement: the front
faces +Z, head right from the +Z camera), as our GLB with ``orientation="splat-transform"``, and as
splat-transform's own GLB (written by its CLI here; head left: seen from behind). The three
renderers' shots of these, side by side, are ``orientation.png`` in the shots folder; with
``ANIMUS3D_UPDATE_DOCS_IMAGES=1`` it is also written to ``docs/images/glb_orientation.png``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest

import animus3d_io
from animus3d_io import BakedMotion, CoordinateFrame, Metadata, SplatAsset
from animus3d_io.samples import figure_splats

ROOT = Path(__file__).resolve().parents[1]
NODE_MODULES = ROOT / "tools" / "node" / "node_modules"
DRIVER = ROOT / "tools" / "web" / "render_splats.mjs"
SPLAT_TRANSFORM = NODE_MODULES / "@playcanvas" / "splat-transform" / "bin" / "cli.mjs"
CHROMIUM = os.environ.get("CHROMIUM", "/usr/bin/chromium")
PACKAGES = [
    "playwright-core",
    "three",
    "@sparkjsdev/spark",
    "@babylonjs/core",
    "@babylonjs/loaders",
    "@playcanvas/splat-transform",
]
DOCS_IMAGE = ROOT / "docs" / "images" / "glb_orientation.png"

SIZE = 256
T, FPS = 5, 4.0
LIFT = 0.4
"""The head rises by LIFT (scene units; the figure is ≈1.2 tall) over the T frames."""
T_MID = (T // 2 + 0.1) / FPS
"""A little after frame 2's key: a flipbook shows frame 2 (head up by LIFT/2, ≈22 px here)."""
C0 = 0.28209479177387814
RED, BLUE = (1.0, 0.1, 0.1), (0.1, 0.25, 1.0)

SPLAT_CLASSES = ("GaussianSplat", "GaussianSplattingMesh", "SplatMesh")
FG_DIFF = 30
"""A pixel is foreground when a channel differs from the background-only shot by more than this."""
MIN_VISIBLE = 1000
"""The figure covers ≈4,000 of 65,536 pixels; fewer than this means it is not (properly) shown."""
MOVED_DIFF = 40
"""A pixel changed between two times when a channel differs by more than this."""

ORIENTATION_OUTPUTS = ["glb", "glb-st-option", "glb-splat-transform"]
"""Static GLBs of the same PLY: ours (default orientation), ours with orientation="splat-transform",
and splat-transform's own."""
RENDERERS = {
    "three": ["ply", "seq", "flipbook", "morph", *ORIENTATION_OUTPUTS],
    "babylon": ["ply", "seq", "flipbook", "morph", *ORIENTATION_OUTPUTS],
    "spark": ["ply", "seq", "flipbook", "morph"],
}
"""Which outputs each renderer is given (Spark has no glTF reader: its glb jobs record that)."""

EXPECTED_PLY_VIEW = {
    "three": ("upside down", "head right"),
    "spark": ("upside down", "head right"),
    "babylon": ("upright", "head left"),
}
"""What each renderer shows of an RDF (+y down) PLY from the +Z camera. A PLY records no frame:
three and Spark draw the stored coordinates in their +Y-up world (upside down, the usual look of a
3DGS PLY); Babylon's PLY loader flips Y into its left-handed world, which maps the PLY's +z
(forward) to Babylon's forward, so from +Z the upright figure is seen from behind."""

EXPECTED_GLB_VIEW = {
    "glb": ("upright", "head right"),
    "glb-st-option": ("upright", "head left"),
    "glb-splat-transform": ("upright", "head left"),
}
"""What three and Babylon show of the same RDF PLY as a GLB, from the +Z camera. Ours turns it 180°
about X (its front faces +Z: seen as the capture camera saw it, head right); splat-transform's turns
it 180° about Z (front −Z: seen from behind, head left), and so does ours with
orientation="splat-transform"."""

pytestmark = [
    pytest.mark.node,
    pytest.mark.skipif(shutil.which("node") is None, reason="node is not installed"),
    pytest.mark.skipif(
        not all((NODE_MODULES / p).is_dir() for p in PACKAGES),
        reason=f"tools/node/node_modules lacks one of {PACKAGES} (run: npm ci --prefix tools/node)",
    ),
    pytest.mark.skipif(
        not os.access(CHROMIUM, os.X_OK),
        reason=f"no Chromium at {CHROMIUM} (Debian: apt-get install -y chromium; or set $CHROMIUM)",
    ),
]


def figure_asset() -> SplatAsset:
    """The bundled figure, head red and legs blue, with the head (and the top of the neck) rising."""
    s = figure_splats(seed=0, sh_degree=1)
    means = np.asarray(s.means, np.float64)
    head, legs = means[:, 1] < -0.45, means[:, 1] > 0.2  # RDF: −y is up
    sh = np.array(s.sh, np.float64)
    sh[head, 0] = (np.array(RED) - 0.5) / C0
    sh[legs, 0] = (np.array(BLUE) - 0.5) / C0
    offsets = np.zeros((T, len(means), 3))
    offsets[:, head, 1] = -LIFT * np.arange(T)[:, None] / (T - 1)
    return SplatAsset(
        s.replace(sh=sh),
        BakedMotion(times=np.arange(T) / FPS, offsets=offsets),
        Metadata(name="figure", fps=FPS, frame=CoordinateFrame("RDF")),
    )


FILES = {  # output → (file under the data folder, loader kind, times)
    "ply": ("figure.ply", "ply", [0.0]),
    "seq0": ("seq/frame_0000.ply", "ply", [0.0]),
    "seq2": ("seq/frame_0002.ply", "ply", [0.0]),
    "flipbook": ("figure_flipbook.glb", "glb", [0.0, T_MID]),
    "morph": ("figure_morph.glb", "glb", [0.0, T_MID]),
    "glb": ("figure.glb", "glb", [0.0]),
    "glb-st-option": ("figure_orientation_splat_transform.glb", "glb", [0.0]),
    "glb-splat-transform": ("figure_by_splat_transform.glb", "glb", [0.0]),
}


def _run_driver(spec: Path, out: Path, timeout: int) -> dict:
    """Run ``tools/web/render_splats.mjs`` on a jobs file; its ``report.json``, parsed."""
    res = subprocess.run(
        ["node", str(DRIVER), str(spec), str(out)],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
        env={**os.environ, "CHROMIUM": CHROMIUM},
    )
    assert res.returncode == 0, f"render_splats.mjs failed:\n{res.stdout}\n{res.stderr}"
    return json.loads((out / "report.json").read_text())


@pytest.fixture(scope="module")
def web(tmp_path_factory: pytest.TempPathFactory) -> dict:
    data = tmp_path_factory.mktemp("web_data")
    asset = figure_asset()
    animus3d_io.save(asset.replace(motion=None), data / "figure.ply")
    animus3d_io.save(asset, data / "seq")  # a PLY-sequence folder: frame_0000.ply …
    animus3d_io.save(asset, data / "figure_flipbook.glb")  # the default: flipbook
    animus3d_io.save(asset, data / "figure_morph.glb", animation="morph")
    ply = animus3d_io.load(data / "figure.ply")  # the PLY splat-transform converts, as our reader sees it
    animus3d_io.save(ply, data / "figure.glb")
    animus3d_io.save(ply, data / "figure_orientation_splat_transform.glb", orientation="splat-transform")
    subprocess.run(
        [
            "node",
            str(SPLAT_TRANSFORM),
            "-q",
            "-w",
            str(data / "figure.ply"),
            str(data / "figure_by_splat_transform.glb"),
        ],
        check=True,
        capture_output=True,
        timeout=120,
    )
    jobs = []
    for renderer, outputs in RENDERERS.items():
        for out in outputs:
            for key in ["seq0", "seq2"] if out == "seq" else [out]:
                file, kind, times = FILES[key]
                jobs.append(
                    {"id": f"{renderer}-{key}", "renderer": renderer, "file": file, "kind": kind, "times": times}
                )
    spec = tmp_path_factory.mktemp("web_jobs") / "jobs.json"
    spec.write_text(json.dumps({"data_dir": str(data), "size": SIZE, "jobs": jobs}))
    out = (
        Path(os.environ["ANIMUS3D_WEB_SHOTS"])
        if os.environ.get("ANIMUS3D_WEB_SHOTS")
        else tmp_path_factory.mktemp("web_shots")
    )
    report = _run_driver(spec, out, timeout=400)
    print(f"\nweb renderer screenshots: {out}")
    summary: dict = {"renderers": report["renderers"], "browser": report["browser"], "jobs": {}}
    web = {
        "report": report,
        "out": out,
        "jobs": {j["id"]: j for j in report["jobs"]},
        "summary": summary,
        "n": len(asset.splats.means),
    }
    yield web
    (out / "summary.json").write_text(json.dumps(summary, indent=1))


def pixels(web: dict, shot: dict) -> np.ndarray:
    raw = np.fromfile(web["out"] / shot["rgba"], np.uint8)
    return raw.reshape(shot["height"], shot["width"], 4)[..., :3].astype(np.int16)


def measure(img: np.ndarray, bg: np.ndarray) -> dict:
    """Foreground pixels, the red (head) and blue (legs) ones, and their centroids (row, column)."""
    fg = np.abs(img - bg).max(-1) > FG_DIFF
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    red = fg & (r > 120) & (r > g + 70) & (r > b + 70)
    blue = fg & (b > 120) & (b > r + 60) & (b > g + 30)

    def centroid(mask: np.ndarray) -> tuple[float, float] | None:
        ys, xs = np.nonzero(mask)
        return (float(ys.mean()), float(xs.mean())) if len(ys) else None

    m = {
        "fg": int(fg.sum()),
        "red": int(red.sum()),
        "blue": int(blue.sum()),
        "fg_at": centroid(fg),
        "head_at": centroid(red),
        "legs_at": centroid(blue),
        "mask": fg,
    }
    if m["head_at"] and m["legs_at"]:
        m["view"] = (
            "upright" if m["head_at"][0] < m["legs_at"][0] else "upside down",
            "head right" if m["head_at"][1] > m["fg_at"][1] else "head left",
        )
    else:
        m["view"] = None
    return m


def shots_of(web: dict, job_id: str) -> tuple[dict, list[dict]]:
    """The job (load must have worked) and the measures of its shots after the background one."""
    job = web["jobs"][job_id]
    assert job["error"] is None, f"{job_id}: {job['error']}\nconsole: {job['console']}"
    assert job["pageErrors"] == [], job["pageErrors"]
    bg, *rest = job["shots"]
    assert bg["label"] == "background" and bg["stable"], bg
    bgpx = pixels(web, bg)
    assert np.abs(bgpx).max() <= 2, f"{job_id}: the background-only shot is not the black clear colour"
    out = []
    for s in rest:
        px = pixels(web, s)
        out.append(measure(px, bgpx) | {"t": s["t"], "png": s["png"], "px": px, "stable": s["stable"]})
    return job, out


def check_visible(job: dict, m: dict, web: dict) -> None:
    assert m["fg"] >= MIN_VISIBLE, (
        f"{job['id']} t={m['t']}: only {m['fg']} pixels differ from the background ({m['png']})"
    )
    assert m["stable"], f"{job['id']} t={m['t']}: the picture did not settle (two shots in a row never agreed)"
    assert m["red"] >= 50 and m["blue"] >= 100, f"{job['id']}: head/legs colours not found ({m['png']})"
    # The renderer's own splat objects (not a point-cloud fallback), one per glTF frame node, holding
    # all the splats (Babylon pads each to a multiple of 16)
    info = job["info"]
    k = sum(info["types"].get(c, 0) for c in SPLAT_CLASSES)
    assert k == (T if job["id"].endswith("flipbook") else 1), info
    assert k * web["n"] <= info["splats"] < k * (web["n"] + 16), info


def motion(a: dict, b: dict) -> dict:
    """What changed from shot a to shot b: moved pixels, head rise and leg shift in pixels."""
    moved = np.abs(a["px"] - b["px"]).max(-1) > MOVED_DIFF
    rows = np.nonzero(a["mask"] | b["mask"])[0]
    top, bottom = rows.min(), rows.max()
    ys = np.nonzero(moved)[0]
    head_on_top = a["head_at"][0] < a["legs_at"][0]  # the head's end of the figure: the top when upright
    near_head = ys <= top + 0.45 * (bottom - top) if head_on_top else ys >= bottom - 0.45 * (bottom - top)
    at_head_end = float(np.mean(near_head)) if len(ys) else 1.0
    gap = lambda m: abs(m["legs_at"][0] - m["head_at"][0])  # noqa: E731 — head–legs distance, any orientation
    return {
        "moved_pixels": int(moved.sum()),
        "moved_at_head_end": at_head_end,
        "head_rise_px": a["head_at"][0] - b["head_at"][0],
        "head_leg_gap_growth_px": gap(b) - gap(a),
        "legs_shift_px": float(np.hypot(*np.subtract(a["legs_at"], b["legs_at"]))),
    }


def record(web: dict, key: str, **facts) -> None:
    web["summary"]["jobs"][key] = facts


def test_environment_and_no_external_requests(web: dict) -> None:
    report = web["report"]
    assert report["externalRequests"] == []
    versions = {k: v["version"] for k, v in report["renderers"].items()}
    assert versions["three"] == "187" and versions["babylon"].startswith("9.") and versions["spark"].startswith("2.")
    assert all("SwiftShader" in (v["gl"] or "") for v in report["renderers"].values())


@pytest.mark.parametrize("renderer", ["three", "babylon", "spark"])
def test_ply_is_visible(web: dict, renderer: str) -> None:
    job, (m,) = shots_of(web, f"{renderer}-ply")
    check_visible(job, m, web)
    record(web, f"{renderer}/ply", visible=True, pixels=m["fg"], view=m["view"], png=m["png"], info=job["info"])
    assert m["view"] == EXPECTED_PLY_VIEW[renderer], (
        f"{renderer} shows the PLY {m['view']} now: update docs/compatibility.md"
    )


@pytest.mark.parametrize("renderer", ["three", "babylon", "spark"])
def test_ply_sequence_frames_open_and_differ(web: dict, renderer: str) -> None:
    """No renderer plays a sequence folder; each frame is a PLY it opens, and frame 2 has the head up."""
    job0, (a,) = shots_of(web, f"{renderer}-seq0")
    job2, (b,) = shots_of(web, f"{renderer}-seq2")
    check_visible(job0, a, web)
    check_visible(job2, b, web)
    mv = motion(a, b)
    record(web, f"{renderer}/ply-sequence", visible=True, view=a["view"], motion=mv, png=[a["png"], b["png"]])
    assert a["view"] == b["view"] == EXPECTED_PLY_VIEW[renderer]
    assert mv["head_leg_gap_growth_px"] >= 10 and mv["legs_shift_px"] <= 1.5, mv
    assert mv["moved_pixels"] >= 100 and mv["moved_at_head_end"] >= 0.9, mv


@pytest.mark.parametrize("renderer", ["three", "babylon"])
def test_flipbook_glb_plays_upright(web: dict, renderer: str) -> None:
    job, (m0, m1) = shots_of(web, f"{renderer}-flipbook")
    for m in (m0, m1):
        check_visible(job, m, web)
        assert m["view"] == ("upright", "head right"), f"{renderer} t={m['t']}: {m['view']} ({m['png']})"
    mv = motion(m0, m1)
    record(
        web,
        f"{renderer}/glb-flipbook",
        visible=True,
        view=m0["view"],
        motion=mv,
        plays=True,
        png=[m0["png"], m1["png"]],
        info=job["info"],
    )
    # glTF's frame is +Y up: the head rises on screen, by LIFT/2 (≈22 px at this camera)
    assert mv["head_rise_px"] >= 10 and mv["legs_shift_px"] <= 1.5, mv
    assert mv["moved_pixels"] >= 100 and mv["moved_at_head_end"] >= 0.9, mv


@pytest.mark.parametrize("renderer", ["three", "babylon"])
def test_morph_glb_loads_and_is_recorded(web: dict, renderer: str) -> None:
    """Splat renderers build their splats from the base attributes and drop morph targets: the file
    shows the canonical pose at every time. Recorded (warns if it ever plays), not a failure."""
    job, (m0, m1) = shots_of(web, f"{renderer}-morph")
    for m in (m0, m1):
        check_visible(job, m, web)
        assert m["view"] == ("upright", "head right"), f"{renderer} t={m['t']}: {m['view']} ({m['png']})"
    mv = motion(m0, m1)
    plays = mv["moved_pixels"] >= 100 and mv["head_rise_px"] >= 5
    frozen = mv["moved_pixels"] < 20 and abs(mv["head_rise_px"]) < 1
    record(
        web,
        f"{renderer}/glb-morph",
        visible=True,
        view=m0["view"],
        motion=mv,
        plays=plays,
        frozen=frozen,
        png=[m0["png"], m1["png"]],
        info=job["info"],
    )
    if not frozen:
        warnings.warn(
            f"{renderer} no longer shows a morph-target glb frozen ({mv}): update docs/compatibility.md", stacklevel=1
        )


@pytest.mark.parametrize("output", ["flipbook", "morph"])
def test_spark_reads_no_gltf(web: dict, output: str) -> None:
    """Spark 2.x has no glTF loader: recorded for the compatibility table (warns if it ever loads one)."""
    job = web["jobs"][f"spark-{output}"]
    record(web, f"spark/glb-{output}", loads=job["error"] is None, error=job["error"])
    if job["error"] is None:
        warnings.warn(f"Spark now loads a {output} glb: update docs/compatibility.md", stacklevel=1)
    else:
        assert "Unknown file type" in job["error"], job["error"]


@pytest.mark.parametrize("output", ORIENTATION_OUTPUTS)
@pytest.mark.parametrize("renderer", ["three", "babylon"])
def test_glb_orientation_ours_vs_splat_transform(web: dict, renderer: str, output: str) -> None:
    """The same RDF PLY as GLB: ours faces +Z (head right from the +Z camera); splat-transform's, and
    ours with orientation="splat-transform", face −Z (head left); all upright."""
    job, (m,) = shots_of(web, f"{renderer}-{output}")
    check_visible(job, m, web)
    record(web, f"{renderer}/{output}", visible=True, view=m["view"], png=m["png"], info=job["info"])
    assert m["view"] == EXPECTED_GLB_VIEW[output], f"{renderer} {output}: {m['view']} ({m['png']})"


@pytest.mark.parametrize("renderer", ["three", "babylon"])
def test_orientation_option_draws_what_splat_transform_draws(web: dict, renderer: str) -> None:
    """Our orientation="splat-transform" GLB holds splat-transform's numbers: the same picture."""
    _, (ours,) = shots_of(web, f"{renderer}-glb-st-option")
    _, (theirs,) = shots_of(web, f"{renderer}-glb-splat-transform")
    differ = int((np.abs(ours["px"] - theirs["px"]).max(-1) > MOVED_DIFF).sum())
    record(web, f"{renderer}/glb-st-option-vs-splat-transform", differing_pixels=differ)
    assert differ <= 20, f"{renderer}: {differ} pixels differ ({ours['png']} vs {theirs['png']})"


def test_orientation_figure(web: dict) -> None:
    """The docs picture: rows three and Babylon; columns our GLB, ours with
    orientation="splat-transform", splat-transform's (t = 0 shots), each labelled."""
    image = pytest.importorskip("PIL.Image")
    draw_mod = pytest.importorskip("PIL.ImageDraw")
    labels = {
        "glb": "animus3d (default)",
        "glb-st-option": 'animus3d orientation=\n"splat-transform"',
        "glb-splat-transform": "splat-transform 3.10\n(its GLB)",
    }
    head, pad = 34, 4
    sheet = image.new("RGB", (len(labels) * (SIZE + pad) + 64, 2 * (SIZE + pad) + head), (255, 255, 255))
    draw = draw_mod.Draw(sheet)
    for col, text in enumerate(labels.values()):
        draw.multiline_text((64 + col * (SIZE + pad) + 4, 2), text, fill=(0, 0, 0))
    rows = {"three": "three.js\nr187", "babylon": "Babylon.js\n9.37"}
    for row, (renderer, text) in enumerate(rows.items()):
        draw.multiline_text((4, head + row * (SIZE + pad) + SIZE // 2 - 8), text, fill=(0, 0, 0))
        for col, output in enumerate(labels):
            job = web["jobs"][f"{renderer}-{output}"]
            shot = job["shots"][1]
            px = np.fromfile(web["out"] / shot["rgba"], np.uint8).reshape(shot["height"], shot["width"], 4)
            sheet.paste(
                image.fromarray(np.ascontiguousarray(px[..., :3])), (64 + col * (SIZE + pad), head + row * (SIZE + pad))
            )
    out = web["out"] / "orientation.png"
    sheet.save(out, optimize=True)
    assert out.stat().st_size < 200_000
    if os.environ.get("ANIMUS3D_UPDATE_DOCS_IMAGES") == "1":
        shutil.copyfile(out, DOCS_IMAGE)
    print(f"\norientation figure: {out}")


USD_KINDS = ["usdc", "usdz"]


@pytest.fixture(scope="module")
def web_usd(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Babylon's USD loader given our animated .usdc and .usdz, in a driver run of its own (its
    requests to Babylon's CDN are aborted and listed, which the main run asserts never happen)."""
    data = tmp_path_factory.mktemp("web_usd_data")
    asset = figure_asset()
    jobs = []
    for kind in USD_KINDS:
        animus3d_io.save(asset, data / f"figure.{kind}")
        jobs.append(
            {
                "id": f"babylon-{kind}",
                "renderer": "babylon",
                "file": f"figure.{kind}",
                "kind": kind,
                "times": [0.0, T_MID],
            }
        )
    spec = tmp_path_factory.mktemp("web_usd_jobs") / "jobs.json"
    spec.write_text(json.dumps({"data_dir": str(data), "size": SIZE, "jobs": jobs}))
    out = tmp_path_factory.mktemp("web_usd_shots")
    report = _run_driver(spec, out, timeout=300)
    print(f"\nweb renderer screenshots (USD): {out}")
    return {"report": report, "out": out, "jobs": {j["id"]: j for j in report["jobs"]}}


@pytest.mark.parametrize("kind", USD_KINDS)
def test_babylon_usd_loader_needs_its_cdn(web_usd: dict, kind: str) -> None:
    """@babylonjs/loaders 9.x registers a USD loader, but its importer (worker, glue JS, WASM) is
    not in the package: it is fetched from cdn.babylonjs.com, so offline our file does not load."""
    job = web_usd["jobs"][f"babylon-{kind}"]
    worker = "https://cdn.babylonjs.com/babylonUsdImporter/5/babylon-usd-importer.worker.js"
    assert job["error"] is not None, f"Babylon now loads our .{kind} offline: update docs/compatibility.md"
    assert f"Could not load the USD worker from '{worker}'" in job["error"], job["error"]
    assert job["shots"][1:] == [], job["shots"]
    assert worker in web_usd["report"]["externalRequests"], web_usd["report"]["externalRequests"]
