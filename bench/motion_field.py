"""Benchmark: numpy motion-field evaluation against the torch module on CPU, and baking.

Run: ``python bench/motion_field.py [--splats 1000000] [--bake-splats 100000] [--frames 31]``.
It prints times and the ratio numpy / torch (target ≤ 2) measured in the same run, with the
default (4D-GS-sized) config, and checks that both agree.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from animus3d_io import Splats
from animus3d_io.field import MotionField, MotionFieldConfig, bake_field, evaluate
from animus3d_io.progress import set_enabled


def _best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def _random_field(config: MotionFieldConfig, seed: int = 0) -> MotionField:
    rng = np.random.default_rng(seed)
    arrays = {k: ((1.0 if ".plane_" in k else 0.0) + 0.1 * rng.standard_normal(s)).astype(np.float32)
              for k, s in config.array_shapes().items()}
    return MotionField(config, arrays)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--splats", type=int, default=1_000_000)
    parser.add_argument("--bake-splats", type=int, default=100_000)
    parser.add_argument("--frames", type=int, default=31)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's choice)")
    args = parser.parse_args()
    set_enabled(False)

    config = MotionFieldConfig()
    field = _random_field(config)
    rng = np.random.default_rng(1)
    means = rng.uniform(-1, 1, (args.splats, 3)).astype(np.float32)
    print(f"config: resolution {list(config.grid.resolution)}, multires {list(config.grid.multires)}, "
          f"{config.grid.features} features, {config.num_parameters:,} parameters")

    evaluate(field, means[:1000], 0.3)  # build the cached tables
    t_np = _best(lambda: evaluate(field, means, 0.3), args.repeat)
    print(f"numpy  evaluate {args.splats:,} splats at one time: {t_np:.3f} s")

    try:
        import torch

        from animus3d_train.motion_field import TorchMotionField
    except ImportError:
        print("torch not installed: no baseline")
        torch = None
    if torch is not None:
        if args.threads:
            torch.set_num_threads(args.threads)
        module = TorchMotionField.from_field(field).eval()
        pts, times = torch.from_numpy(means), torch.tensor([0.3], dtype=torch.float64)

        def run_torch():
            with torch.no_grad():
                return module(pts, times)

        run_torch()
        t_torch = _best(run_torch, args.repeat)
        print(f"torch  evaluate {args.splats:,} splats at one time (CPU, {torch.get_num_threads()} threads): "
              f"{t_torch:.3f} s")
        print(f"ratio numpy / torch-CPU: {t_np / t_torch:.2f} (target ≤ 2)")
        check = evaluate(field, means[:20000], 0.3).dmeans
        diff = np.abs(check - run_torch().dmeans[0, :20000].numpy()).max()
        print(f"max |numpy − torch| on 20k splats: {diff:.2e}")

    n = args.bake_splats
    rng = np.random.default_rng(2)
    q = rng.standard_normal((n, 4))
    splats = Splats(means=means[:n], quats=q / np.linalg.norm(q, axis=1, keepdims=True),
                    scales=np.full((n, 3), 0.01), opacities=np.full(n, 0.5), sh=np.zeros((n, 1, 3)))
    frame_times = config.frame_times(args.frames)
    t_bake = _best(lambda: bake_field(field, splats, frame_times), 1)
    per_frame = t_np * n / args.splats
    print(f"numpy  bake {n:,} splats × {args.frames} frames: {t_bake:.3f} s "
          f"({t_bake / args.frames * 1e3:.1f} ms/frame; {args.frames} separate evaluations would take "
          f"≈{per_frame * args.frames:.3f} s, ratio {t_bake / (per_frame * args.frames):.2f})")
    if torch is not None:
        pts_b, times_b = torch.from_numpy(means[:n]), torch.from_numpy(frame_times)

        def torch_bake():
            with torch.no_grad():
                return module.apply(pts_b, torch.from_numpy(splats.quats), torch.from_numpy(splats.scales),
                                    torch.from_numpy(splats.opacities), times_b)

        t_tb = _best(torch_bake, 1)
        print(f"torch  apply {n:,} splats × {args.frames} frames (CPU): {t_tb:.3f} s; "
              f"ratio numpy bake / torch: {t_bake / t_tb:.2f}")


if __name__ == "__main__":
    main()
