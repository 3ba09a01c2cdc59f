"""Tasks in flight and the workers' use of a bisection study on many workers, plain chains
against a coarse grid (:mod:`hierbal_cli.perf.bisect_bench`: stand-in runs that sleep).

    python tools/measure_bisection.py studies/push_recovery.toml [--workers 100] [--coarse 8]
                                      [--scale 1.0] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys

from hierbal_cli.perf.bisect_bench import bench_bisection
from hierbal_cli.sweep import load_study


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study")
    ap.add_argument("--workers", type=int, default=100)
    ap.add_argument("--coarse", type=int, default=8)
    ap.add_argument("--scale", type=float, default=1.0, help="times the run time of each plant")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    r = bench_bisection(
        load_study(args.study),
        args.workers,
        args.coarse,
        args.scale,
        progress=lambda text: print(text, file=sys.stderr, flush=True),
    )
    print(f"{args.study} on {r['workers']} stand-in workers (run time x {r['scale']:g}):")
    print(
        "| way | chains | runs | Dask tasks | wall s | tasks in flight: most | mean | workers' use |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for label, w in r["ways"].items():
        print(
            f"| {label} | {w['chains']} | {w['runs']} | {w['dask_tasks']} | {w['wall_s']:.2f} | "
            f"{w['peak_in_flight']} | {w['mean_in_flight']:.1f} | {100 * w['worker_use']:.0f} % |"
        )
    print(f"same limits: {r['same_limits']}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(r, fh, indent=1)
    return 0 if r["same_limits"] else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
