"""Benchmark: numpy motion-field evaluation and baking against the torch module on CPU, same run.

Two groups, each run interleaved (A, B, C, B, C, A, …; ``bench/_timing.py``) after one untimed
warm-up round, every call timed by ``time.perf_counter`` the same way, in this process, on the
default (4D-GS-sized) config with random weights:

- evaluate ``--splats`` splats at one time: ``animus3d_io.field.evaluate`` against
  ``TorchMotionField`` (``torch.no_grad``); target numpy ≤ 2× torch;
- bake ``--bake-splats`` splats × ``--frames`` frames: ``bake_field`` against the torch module's
  ``apply`` (the same outputs: positions, rotations, scales, opacities per frame), and against
  ``--frames`` separate ``evaluate`` + ``apply_offsets`` calls (what baking saves by sharing the
  spatial-plane lookups across frames).

Printed: median seconds, the ratio of medians against the baseline, the range of per-round
ratios (the noise), torch's thread count and the load average before and after; and the largest
|numpy − torch| on 20k splats.

    python bench/motion_field.py
    python bench/motion_field.py --splats 200000 --bake-splats 20000 --frames 16 --repeats 9

Flags: ``--splats`` (default 500,000), ``--bake-splats`` (default 50,000), ``--frames``
(default 31), ``--repeats`` timed rounds per group (default 5), ``--threads`` torch threads
(default: torch's choice).
"""

from __future__ import annotations

import argparse

import numpy as np
from _timing import footer, header, interleaved, ratios, report

from animus3d_io import Splats
from animus3d_io.field import MotionField, MotionFieldConfig, apply_offsets, bake_field, evaluate
from animus3d_io.progress import set_enabled


def _random_field(config: MotionFieldConfig, seed: int = 0) -> MotionField:
    rng = np.random.default_rng(seed)
    arrays = {
        k: ((1.0 if ".plane_" in k else 0.0) + 0.1 * rng.standard_normal(s)).astype(np.float32)
        for k, s in config.array_shapes().items()
    }
    return MotionField(config, arrays)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--splats", type=int, default=500_000, help="splats evaluated at one time")
    parser.add_argument("--bake-splats", type=int, default=50_000, help="splats baked")
    parser.add_argument("--frames", type=int, default=31, help="frames baked")
    parser.add_argument("--repeats", type=int, default=5, help="interleaved timed rounds per group (default 5)")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's choice)")
    args = parser.parse_args()
    set_enabled(False)
    try:
        import torch

        from animus3d_train.motion_field import TorchMotionField
    except ImportError:
        raise SystemExit("torch (animus3d[train]) is not installed: no baseline, nothing to compare") from None
    if args.threads:
        torch.set_num_threads(args.threads)

    config = MotionFieldConfig()
    field = _random_field(config)
    header(
        f"motion field: resolution {list(config.grid.resolution)}, multires {list(config.grid.multires)}, "
        f"{config.grid.features} features, {config.num_parameters:,} parameters",
        torch=f"{torch.__version__} ({torch.get_num_threads()} threads)",
    )
    rng = np.random.default_rng(1)
    means = rng.uniform(-1, 1, (args.splats, 3)).astype(np.float32)
    module = TorchMotionField.from_field(field).eval()
    pts, t_one = torch.from_numpy(means), torch.tensor([0.3], dtype=torch.float64)

    def torch_evaluate():
        with torch.no_grad():
            return module(pts, t_one)

    evals = interleaved(
        {"torch": torch_evaluate, "numpy": lambda: evaluate(field, means, 0.3)},
        repeats=args.repeats,
    )
    print(f"evaluate {args.splats:,} splats at one time")
    report(evals, "torch", {"torch": "torch TorchMotionField (CPU)", "numpy": "numpy evaluate"}, unit="× torch")
    r, lo, hi = ratios(evals, "numpy", "torch")
    print(f"ratio numpy / torch: {r:.2f} (per round {lo:.2f}–{hi:.2f}; target ≤ 2: {'met' if r <= 2 else 'NOT met'})")
    check = evaluate(field, means[:20000], 0.3).dmeans
    diff = np.abs(check - torch_evaluate().dmeans[0, :20000].numpy()).max()
    print(f"max |numpy − torch| on 20k splats: {diff:.2e}")

    n = args.bake_splats
    rng = np.random.default_rng(2)
    q = rng.standard_normal((n, 4))
    splats = Splats(
        means=means[:n],
        quats=(q / np.linalg.norm(q, axis=1, keepdims=True)).astype(np.float32),
        scales=np.full((n, 3), 0.01, np.float32),
        opacities=np.full(n, 0.5, np.float32),
        sh=np.zeros((n, 1, 3), np.float32),
    )
    frame_times = config.frame_times(args.frames)
    pts_b, times_b = torch.from_numpy(splats.means), torch.from_numpy(frame_times)
    quats_b, scales_b = torch.from_numpy(splats.quats), torch.from_numpy(splats.scales)
    opac_b = torch.from_numpy(splats.opacities)

    def torch_bake():
        with torch.no_grad():
            return module.apply(pts_b, quats_b, scales_b, opac_b, times_b)

    def separate():
        return [apply_offsets(splats, evaluate(field, splats.means, float(t))) for t in frame_times]

    bakes = interleaved(
        {"torch": torch_bake, "bake": lambda: bake_field(field, splats, frame_times), "separate": separate},
        repeats=args.repeats,
    )
    print(f"bake {n:,} splats × {args.frames} frames")
    report(
        bakes,
        "torch",
        {
            "torch": "torch apply (CPU)",
            "bake": "numpy bake_field",
            "separate": f"numpy {args.frames} × (evaluate + apply_offsets)",
        },
        unit="× torch",
    )
    r, lo, hi = ratios(bakes, "bake", "torch")
    print(f"ratio numpy bake / torch apply: {r:.2f} (per round {lo:.2f}–{hi:.2f})")
    r, lo, hi = ratios(bakes, "bake", "separate")
    print(f"ratio bake / {args.frames} separate evaluations: {r:.2f} (per round {lo:.2f}–{hi:.2f})")
    footer()


if __name__ == "__main__":
    main()
