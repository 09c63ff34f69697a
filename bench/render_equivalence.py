"""gsplat vs the pure-torch reference rasterizer on a CUDA GPU: images, gradients and speed.

Usage (on a machine with CUDA and gsplat installed)::

    python bench/render_equivalence.py --out render_equivalence.json

It builds a random scene (default 2,000 splats, SH degree 3, 4 orbit cameras, 2 frames, 128×128),
renders it with ``backend="torch"`` and ``backend="gsplat"`` and reports

* image and alpha differences (max and mean absolute error), with the float32-vs-float64
  difference of the reference itself as the floor that arithmetic alone explains;
* for a fixed random linear loss on images and alpha, the gradients w.r.t. means, quats, scales,
  opacities and SH: cosine similarity and relative error ``‖g_torch − g_gsplat‖ / ‖g_gsplat‖``;
* forward+backward time of each backend (median of ``--repeats`` after a warm-up that includes
  gsplat's JIT compile) and the ratio torch / gsplat, plus peak GPU memory.

Everything is printed as it is measured and written to ``--out`` after every stage. Nothing is
caught: any failure stops the script with its traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import statistics
import sys
import time
from pathlib import Path

import torch

from animus3d_train.cameras import OrbitCameraConfig, orbit_cameras
from animus3d_train.render import SplatTensors, render

GRAD_NAMES = ("means", "quats", "scales", "opacities", "sh")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, required=True, help="JSON file to write the results to")
    p.add_argument("--splats", type=int, default=2000)
    p.add_argument("--sh-degree", type=int, default=3)
    p.add_argument("--cameras", type=int, default=4)
    p.add_argument("--frames", type=int, default=2)
    p.add_argument("--size", type=int, default=128, help="image width = height in pixels")
    p.add_argument("--repeats", type=int, default=10, help="timed forward+backward runs per backend")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cuda", help="torch device (gsplat needs a CUDA one)")
    return p.parse_args(argv)


def random_scene(n: int, frames: int, degree: int, seed: int, device: torch.device) -> SplatTensors:
    """N splats in a ball of radius 0.45 (inside the unit box), drifting a little per frame."""
    g = torch.Generator().manual_seed(seed)
    direction = torch.randn((n, 3), generator=g)
    direction = direction / direction.norm(dim=-1, keepdim=True)
    means0 = direction * 0.45 * torch.rand((n, 1), generator=g) ** (1 / 3)
    drift = 0.02 * torch.randn((frames, n, 3), generator=g)
    quats = torch.randn((frames, n, 4), generator=g)
    quats = quats / quats.norm(dim=-1, keepdim=True)
    scales = torch.exp(torch.empty((frames, n, 3)).uniform_(math.log(0.004), math.log(0.04), generator=g))
    opacities = torch.empty((frames, n)).uniform_(0.05, 0.99, generator=g)
    k = (degree + 1) ** 2
    sh = torch.randn((n, k, 3), generator=g) * torch.tensor([1.0] + [0.3] * (k - 1))[None, :, None]
    return SplatTensors(means0[None] + drift, quats, scales, opacities, sh).to(device=device)


def with_grad(splats: SplatTensors) -> tuple[SplatTensors, list[torch.Tensor]]:
    leaves = [getattr(splats, name).detach().clone().requires_grad_(True) for name in GRAD_NAMES]
    return SplatTensors(*leaves), leaves


def forward_backward(splats, cams, bg, weights_rgb, weights_alpha, backend):  # noqa: ANN001, ANN201
    s, leaves = with_grad(splats)
    out = render(s, cams, bg, backend=backend)
    loss = (out.images * weights_rgb).sum() + (out.alpha * weights_alpha).sum()
    loss.backward()
    return out, [leaf.grad.detach() for leaf in leaves], float(loss)


def compare_grads(ref: list[torch.Tensor], other: list[torch.Tensor]) -> dict[str, dict[str, float]]:
    result = {}
    for name, a, b in zip(GRAD_NAMES, ref, other):
        a64, b64 = a.double().flatten(), b.double().flatten()
        cos = float(torch.nn.functional.cosine_similarity(a64, b64, dim=0))
        rel = float((a64 - b64).norm() / b64.norm().clamp_min(1e-30))
        result[name] = {
            "cosine": cos,
            "relative_error": rel,
            "norm_torch": float(a64.norm()),
            "norm_gsplat": float(b64.norm()),
            "max_abs_diff": float((a64 - b64).abs().max()),
        }
    return result


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def time_backend(splats, cams, bg, w_rgb, w_alpha, backend, repeats):  # noqa: ANN001, ANN201
    device = splats.device
    forward_backward(splats, cams, bg, w_rgb, w_alpha, backend)  # warm-up (gsplat compiles here)
    _sync(device)
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    times = []
    for _ in range(repeats):
        _sync(device)
        t0 = time.perf_counter()
        forward_backward(splats, cams, bg, w_rgb, w_alpha, backend)
        _sync(device)
        times.append(time.perf_counter() - t0)
    peak = torch.cuda.max_memory_allocated(device) / 2**20 if device.type == "cuda" else None
    return {"median_s": statistics.median(times), "min_s": min(times), "all_s": times, "peak_memory_mb": peak}


def write(out: Path, results: dict) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2))
    print(f"[written {out}]", flush=True)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        print(
            "render_equivalence: no CUDA device is available; this benchmark compares gsplat's CUDA "
            "kernels with the torch reference and must run on a GPU machine.",
            file=sys.stderr,
        )
        return 2
    import gsplat  # imported here so that the no-CUDA message above comes first

    results: dict = {
        "command": " ".join(sys.argv),
        "device": torch.cuda.get_device_name(device) if device.type == "cuda" else str(device),
        "torch": torch.__version__,
        "cuda": torch.version.cuda,
        "gsplat": getattr(gsplat, "__version__", "unknown"),
        "python": platform.python_version(),
        "scene": {
            "splats": args.splats,
            "sh_degree": args.sh_degree,
            "cameras": args.cameras,
            "frames": args.frames,
            "width": args.size,
            "height": args.size,
            "seed": args.seed,
        },
    }
    print(json.dumps(results, indent=2), flush=True)

    splats = random_scene(args.splats, args.frames, args.sh_degree, args.seed, device)
    cfg = OrbitCameraConfig(width=args.size, height=args.size, object_radius=0.5)
    azimuths = torch.linspace(0.0, 360.0, args.cameras + 1)[:-1] + 17.0
    elevations = torch.linspace(-10.0, 30.0, args.cameras)
    cams = orbit_cameras(cfg, azimuths, elevations).to(device=device)
    bg = torch.tensor([0.3, 0.6, 0.9], device=device)
    g = torch.Generator().manual_seed(args.seed + 1)
    shape = (args.cameras, args.frames, args.size, args.size)
    w_rgb = torch.randn((*shape, 3), generator=g).to(device)
    w_alpha = torch.randn(shape, generator=g).to(device)

    # 1. Images and gradients.
    out_t, grads_t, loss_t = forward_backward(splats, cams, bg, w_rgb, w_alpha, "torch")
    out_g, grads_g, loss_g = forward_backward(splats, cams, bg, w_rgb, w_alpha, "gsplat")
    diff = (out_t.images - out_g.images).abs()
    adiff = (out_t.alpha - out_g.alpha).abs()
    results["images"] = {
        "max_abs_error": float(diff.max()),
        "mean_abs_error": float(diff.mean()),
        "fraction_pixels_over_1e-3": float((diff.amax(-1) > 1e-3).float().mean()),
        "alpha_max_abs_error": float(adiff.max()),
        "alpha_mean_abs_error": float(adiff.mean()),
        "mean_alpha_torch": float(out_t.alpha.mean()),
        "mean_alpha_gsplat": float(out_g.alpha.mean()),
        "loss_torch": loss_t,
        "loss_gsplat": loss_g,
    }
    print("images:", json.dumps(results["images"], indent=2), flush=True)
    results["gradients"] = compare_grads(grads_t, grads_g)
    print("gradients (torch reference vs gsplat):", json.dumps(results["gradients"], indent=2), flush=True)

    # The floor: the reference in float32 against itself in float64.
    s64 = splats.to(dtype=torch.float64)
    out_64 = render(s64, cams.to(dtype=torch.float64), bg.double())
    floor = (out_t.images.double() - out_64.images).abs()
    results["float32_vs_float64_reference"] = {
        "max_abs_error": float(floor.max()),
        "mean_abs_error": float(floor.mean()),
    }
    print("reference float32 vs float64:", results["float32_vs_float64_reference"], flush=True)
    write(args.out, results)

    # 2. Speed.
    results["timing"] = {}
    for backend in ("gsplat", "torch"):
        results["timing"][backend] = time_backend(splats, cams, bg, w_rgb, w_alpha, backend, args.repeats)
        print(f"timing {backend}:", json.dumps(results["timing"][backend]), flush=True)
    ratio = results["timing"]["torch"]["median_s"] / results["timing"]["gsplat"]["median_s"]
    results["timing"]["ratio_torch_over_gsplat"] = ratio
    print(f"forward+backward: torch reference takes {ratio:.1f}x gsplat's time", flush=True)

    grads_ok = all(results["gradients"][n]["cosine"] > 0.99 for n in ("means", "quats"))
    results["verdict"] = {
        "images_max_abs_below_1e-2": results["images"]["max_abs_error"] < 1e-2,
        "images_mean_abs_below_1e-4": results["images"]["mean_abs_error"] < 1e-4,
        "means_and_quats_gradient_cosine_above_0.99": grads_ok,
    }
    print("verdict:", results["verdict"], flush=True)
    write(args.out, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
