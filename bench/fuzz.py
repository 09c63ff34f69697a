"""The long fuzz run: every reader fed mutated copies of our own files, for minutes or a count of inputs.

Every input runs in a worker process with a memory cap and a timeout (see ``tests/fuzz``); only
``valid`` and ``our-error`` outcomes are acceptable. Prints a progress line now and then, then the
inputs tried per kind and per outcome and the throughput; writes the whole report as JSON, and saves
every other input under ``--findings`` so that it can be replayed. Exits 1 when any outcome lies
outside ``valid`` / ``our-error``.

    python bench/fuzz.py --minutes 30 --seed 0 --out fuzz_report.json
    python bench/fuzz.py --inputs-per-kind 500 --formats usd gltf --jobs 2
    python bench/fuzz.py --replay fuzz_findings/usda/raw-exception-0000042-1a2b3c4d5e6f
    python bench/fuzz.py --list
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.fuzz import findings, outcomes  # noqa: E402
from tests.fuzz.campaign import Campaign, FuzzConfig  # noqa: E402
from tests.fuzz.seeds import all_kinds, select, write_seeds  # noqa: E402


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    budget = p.add_mutually_exclusive_group()
    budget.add_argument("--minutes", type=float, help="run this long (default 30 when no budget is given)")
    budget.add_argument("--inputs-per-kind", type=int, help="run this many inputs of each kind (deterministic)")
    p.add_argument("--seed", type=int, default=0, help="campaign seed (default 0)")
    p.add_argument(
        "--formats",
        nargs="+",
        metavar="NAME",
        help="kinds (ply-ascii, usdz, checkpoint …) or registry formats (usd, gltf …); default all",
    )
    p.add_argument("--out", type=Path, default=Path("fuzz_report.json"), help="the JSON report")
    p.add_argument("--findings", type=Path, default=Path("fuzz_findings"), help="folder for the findings")
    p.add_argument("--timeout", type=float, default=10.0, help="seconds one input may take (default 10)")
    p.add_argument(
        "--memory-mb",
        type=int,
        default=2048,
        help="address space a worker may allocate beyond its imports (default 2048)",
    )
    p.add_argument("--jobs", type=int, default=1, help="inputs run side by side (default 1)")
    p.add_argument("--progress", type=float, default=60.0, help="seconds between progress lines (default 60)")
    p.add_argument("--replay", type=Path, metavar="FINDING", help="run one saved finding again and print its outcome")
    p.add_argument("--list", action="store_true", help="list the kinds (and the skipped ones) and exit")
    return p.parse_args(argv)


def print_summary(report: dict, skipped: dict[str, str]) -> None:
    """Inputs per kind and outcome, throughput, and the findings."""
    shown = [o for o in outcomes.OUTCOMES if report["outcomes"][o] or o in outcomes.OK]
    width = max(len(k) for k in report["kinds"]) if report["kinds"] else 8
    print(f"\n{'kind':<{width}} {'inputs':>8} " + " ".join(f"{o:>15}" for o in shown))
    for name, row in report["kinds"].items():
        print(f"{name:<{width}} {row['inputs']:>8,} " + " ".join(f"{row['outcomes'].get(o, 0):>15,}" for o in shown))
    print(f"{'all':<{width}} {report['inputs']:>8,} " + " ".join(f"{report['outcomes'][o]:>15,}" for o in shown))
    contained = sum(r["contained_crashes"] for r in report["kinds"].values())
    print(
        f"\n{report['inputs']:,} inputs in {report['seconds']:.0f} s: {report['inputs_per_second']:.1f} inputs/s "
        f"({report['limits']['jobs']} job(s), timeout {report['limits']['timeout_s']:g} s, "
        f"memory cap +{report['limits']['memory_mb']} MiB)"
    )
    if contained:
        print(f"{contained} USD parser crash(es) contained by isolate=True (counted as our-error, saved as findings)")
    for name, why in skipped.items():
        print(f"skipped {name}: {why}")
    for f in report["findings"]:
        where = f" e.g. {f['saved'][0]}" if f["saved"] else ""
        print(f"FINDING x{f['count']}: {f['signature']}: {f['message'][:200]!r}{where}")
    print("OK: every outcome is valid or our-error" if report["ok"] else "FAILED: outcomes outside valid/our-error")


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.replay is not None:
        recorded, now = findings.replay(args.replay, timeout=args.timeout, memory_bytes=args.memory_mb << 20)
        print(json.dumps({"recorded": recorded, "now": now}, indent=1))
        return 0 if now["outcome"] in outcomes.OK else 1
    kinds, skipped = all_kinds()
    if args.list:
        for kind in kinds:
            print(f"{kind.name:<14} format {kind.format or '-':<13} target {kind.target}")
        for name, why in skipped.items():
            print(f"{name:<14} skipped: {why}")
        return 0
    kinds = select(kinds, args.formats)
    with tempfile.TemporaryDirectory(prefix="animus3d-fuzz-seeds-") as tmp:
        seeds, unwritten = write_seeds(kinds, Path(tmp))
    skipped.update(unwritten)
    minutes = args.minutes if args.minutes is not None or args.inputs_per_kind is not None else 30.0
    config = FuzzConfig(
        seed=args.seed,
        inputs_per_kind=args.inputs_per_kind,
        minutes=minutes,
        timeout_s=args.timeout,
        memory_mb=args.memory_mb,
        jobs=args.jobs,
        findings=args.findings,
        progress_s=args.progress,
    )
    print(
        f"[fuzz] seed {args.seed}, {len(seeds)} kinds ({', '.join(seeds)}), "
        + (f"{minutes:g} minutes" if minutes is not None else f"{args.inputs_per_kind} inputs per kind"),
        flush=True,
    )
    campaign = Campaign(config, kinds, seeds)
    report = campaign.run(progress=lambda line: print(line, flush=True))
    report["skipped"] = skipped
    args.out.write_text(json.dumps(report, indent=1) + "\n")
    print_summary(report, skipped)
    print(f"report: {args.out}" + (f"; findings: {args.findings}" if report["findings"] else ""))
    return 0 if report["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
