"""CPU timings (and memory) of the reference renderer and of one MSD step, as ratios within one run.

    python bench/trainer_cpu.py [--threads 1]

Renderer: forward + backward of ``images.square().mean()`` on the bundled figure (1,850 splats,
SH degree 1) from one orbit camera, best of 3, against the smallest scene as the baseline, and
``checkpoint=True`` against the same scene without it (time and peak traced memory).
MSD step: ``Trainer.train_step`` with the demo's configuration at 16² and at 32², best of 5 after
two warm-up steps, as a ratio. Not a test: machines here are shared, so compare ratios.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

from animus3d_io import Metadata, SplatAsset
from animus3d_io.samples import figure_splats
from animus3d_train.cameras import OrbitCameraConfig, sample_orbit
from animus3d_train.demo_preset import demo_config
from animus3d_train.render import SplatTensors, render
from animus3d_train.render.torch_ref import ReferenceRasterConfig
from animus3d_train.trainer import Trainer
from animus3d_train.unit_box import normalize_to_unit_box


def best_of(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def render_case(n: int, size: int, frames: int, checkpoint: bool) -> float:
    """Best-of-3 seconds of one forward + backward on the first ``n`` splats of the figure."""
    splats = figure_splats()
    if n < splats.count:
        splats = splats.subset(slice(0, n))
    unit, transform = normalize_to_unit_box(splats, "RDF")
    cams = sample_orbit(
        OrbitCameraConfig.for_transform(transform, width=size, height=size), torch.Generator().manual_seed(0)
    )
    base = SplatTensors.from_splats(unit)
    scene = dataclasses.replace(
        base,
        means=base.means.expand(frames, -1, -1).clone().requires_grad_(True),
        quats=base.quats.expand(frames, -1, -1).clone(),
        scales=base.scales.expand(frames, -1, -1).clone(),
        opacities=base.opacities.expand(frames, -1).clone(),
    )
    cfg = ReferenceRasterConfig(checkpoint=checkpoint)

    def step() -> None:
        out = render(scene, cams, torch.ones(3), backend="torch", config=cfg)
        out.images.square().mean().backward()
        scene.means.grad = None

    step()
    return best_of(step, 3)


def _status_mb(key: str) -> float:
    """A ``/proc/self/status`` field in MB (``VmHWM`` is the peak RSS of this process's own memory)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return float(line.split()[1]) / 1024
    raise RuntimeError(f"/proc/self/status has no {key}")


def peak_rss_mb(checkpoint: bool, threads: int) -> float:
    """Peak RSS growth (MB) of the 1850-splat, 64², T=16 case in a fresh Python process.

    ``ru_maxrss`` would not do: it keeps the forking parent's peak across exec.
    """
    code = (
        "import sys, torch; sys.path.insert(0, 'bench'); import trainer_cpu as b; "
        f"torch.set_num_threads({threads}); r0 = b._status_mb('VmRSS'); "
        f"b.render_case(1850, 64, 16, checkpoint={checkpoint}); "
        "print(b._status_mb('VmHWM') - r0)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def msd_step_seconds(resolution: int) -> float:
    config = demo_config(iters=10)
    config = config.replace(train=dataclasses.replace(config.train, resolution=resolution, adapter_iters=0))
    asset = SplatAsset(figure_splats(), metadata=Metadata(name="figure", frame="RDF"))
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(config, asset, Path(tmp) / "run", quiet=True)
        trainer.train_step()
        trainer.train_step()
        return best_of(trainer.train_step, 5)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {args.threads} thread(s), load {os.getloadavg()[0]:.2f}")
    cases = [(200, 32, 1), (1850, 64, 1), (1850, 64, 8), (1850, 64, 16)]
    base = None
    print(f"{'renderer forward+backward':<34} {'s':>7} {'ratio':>8}")
    for n, size, frames in cases:
        seconds = render_case(n, size, frames, checkpoint=False)
        base = base or seconds
        print(f"{n:>5} splats, {size}², T={frames:<2} {'':<12} {seconds:7.3f} {seconds / base:7.1f}x")
    plain = render_case(1850, 64, 16, checkpoint=False)
    ckpt = render_case(1850, 64, 16, checkpoint=True)
    rss_plain = peak_rss_mb(False, args.threads)
    rss_ckpt = peak_rss_mb(True, args.threads)
    print(
        f"checkpoint=True at 1850, 64², T=16: time {ckpt / plain:.2f}x, peak RSS growth "
        f"{rss_ckpt:.0f} MB vs {rss_plain:.0f} MB ({rss_ckpt / max(rss_plain, 1e-9):.2f}x)"
    )
    s16, s32 = msd_step_seconds(16), msd_step_seconds(32)
    print(f"MSD step (demo config, 6 frames): 16² {s16:.3f} s, 32² {s32:.3f} s, ratio 32²/16² {s32 / s16:.2f}x")
    print(f"load {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
