"""``animus3d animate canonical.ply --prompt "a walking giraffe" -o walk.usdc [--also walk.glb]``.

Animates a canonical splat object (any format animus3d_io reads) with Motion Score Distillation
and writes the result through ``animus3d_io.save`` to every output asked for.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
from pathlib import Path

import animus3d_io

from ..config import RunConfig
from ..priors.motions import MOTIONS
from ..priors.reference import REFERENCE_NOTICE


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``animus3d animate``."""
    parser.add_argument("input", type=Path, help="canonical splats: any file animus3d_io reads")
    parser.add_argument("--prompt", required=True, help='the motion prompt, e.g. "a walking giraffe"')
    parser.add_argument("-o", "--output", type=Path, required=True, help="output file (.usdc, .usda, .glb, .ply …)")
    parser.add_argument("--also", type=Path, action="append", default=[], help="another output (repeatable)")
    parser.add_argument(
        "--prior",
        choices=("reference", "modelscope"),
        default="reference",
        help="reference: an exact Gaussian denoiser for testing, NOT a video model; "
        "modelscope: the text-to-video model (later issue)",
    )
    parser.add_argument(
        "--motion",
        choices=sorted(MOTIONS),
        default="sway",
        help="the reference prior's ground-truth motion (default sway)",
    )
    parser.add_argument("--iters", type=int, default=None, help="stage-2 iterations (default 5000, the paper's)")
    parser.add_argument("--adapter-iters", type=int, default=None, help="stage-1 iterations (default 3000)")
    parser.add_argument("--frames", type=int, default=None, help="frames T (default 16)")
    parser.add_argument("--resolution", type=int, default=None, help="render size (default 256)")
    parser.add_argument("--device", default=None, help="cpu, cuda or cuda:N (default cpu)")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument(
        "--static-branch",
        choices=("lora", "text", "none"),
        default=None,
        help="MSD's static branch; none = SDS (ablation)",
    )
    parser.add_argument("--noise", choices=("inversion", "random"), default=None, help="ablation: noise")
    parser.add_argument("--cfg", type=float, default=None, help="CFG scale (default 7.5)")
    parser.add_argument("--config", type=Path, default=None, help="a config.json to start from")
    parser.add_argument(
        "--run-dir",
        type=Path,
        default=None,
        help="log, previews and checkpoints (default: <output>.run beside the output)",
    )
    parser.add_argument("--resume", type=Path, default=None, help="continue from a run folder or checkpoint")


def config_from_args(args: argparse.Namespace) -> RunConfig:
    """The run config: ``--config`` (or the checkpoint's when resuming) or the defaults, then the flags."""
    from ..checkpoint import find_checkpoint

    if args.config is not None:
        cfg = RunConfig.load(args.config)
    elif args.resume is not None:
        cfg = RunConfig.load(find_checkpoint(args.resume) / "config.json")
    else:
        cfg = RunConfig()
    train = {
        k: v
        for k, v in (
            ("iters", args.iters),
            ("adapter_iters", args.adapter_iters),
            ("frames", args.frames),
            ("resolution", args.resolution),
            ("device", args.device),
            ("seed", args.seed),
        )
        if v is not None
    }
    guide = {"prompt": args.prompt}
    guide.update(
        {
            k: v
            for k, v in (("static_branch", args.static_branch), ("noise", args.noise), ("cfg_scale", args.cfg))
            if v is not None
        }
    )
    options = dict(cfg.prior_options)
    if args.prior == "reference" and (args.resume is None or "motion" not in options):
        options["motion"] = args.motion
    return cfg.replace(
        train=dataclasses.replace(cfg.train, **train),
        guidance=dataclasses.replace(cfg.guidance, **guide),
        prior=args.prior,
        prior_options=options if args.prior == "reference" else {},
    )


def run(args: argparse.Namespace) -> int:
    """Train, export and report; non-zero when any output failed."""
    from ..trainer import Trainer, save_outputs

    if args.prior == "modelscope" and importlib.util.find_spec("animus3d_train.priors.modelscope") is None:
        print(
            "animus3d animate: error: the ModelScope prior arrives in a later issue; "
            f"use --prior reference ({REFERENCE_NOTICE})"
        )
        return 2
    config = config_from_args(args)
    if args.prior == "reference":
        print(
            f"animus3d animate: {REFERENCE_NOTICE}; it animates with the known '{config.prior_options['motion']}' "
            "motion, whatever the prompt says"
        )
    asset = animus3d_io.load(args.input)
    outputs = [args.output, *args.also]
    run_dir = args.run_dir or args.output.with_name(args.output.name + ".run")
    trainer = Trainer(config, asset, run_dir, quiet=getattr(args, "quiet", False))
    result = trainer.run(resume=args.resume)
    written, failures = save_outputs(result.asset, outputs, config)
    print(
        f"animus3d animate: {asset.count} splats, {result.steps} MSD steps in {result.seconds:.1f} s "
        f"(prior: {trainer.prior.describe()})"
    )
    if result.recovery is not None:
        r = result.recovery
        print(
            f"  recovery error vs ground truth: {r['error']:.4f} (no motion: {r['baseline']:.4f}, "
            f"relative {r['relative']:.3f})"
        )
    for p in written:
        print(f"  wrote {p}")
    for p, why in failures.items():
        print(f"  FAILED {p}: {why}")
    print(f"  run folder (log, previews, checkpoints, config.json): {run_dir}")
    return 1 if failures else 0
