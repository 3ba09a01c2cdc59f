"""Record what the controller answers today, as the reference a redesign must reproduce.

    python tools/record_baseline.py [--model talos] [--out tests/baseline/talos_experiments.npz]

Runs the paper's five experiments at full length with the three controllers (the default,
embedded backend, on the rigid plant) and stores, every :data:`EVERY`-th control step, the
torque ``tau``, the commanded ``F_bal``, the scale factors ``s`` and the status code, with the
counts of every status over all steps and the run's metrics. ``tests/sim/test_baseline.py``
runs the same 15 experiments and compares (tolerances there).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
#: Steps between stored rows (a full-resolution record of 129 000 steps would be 50 MB).
EVERY = 25
EXPERIMENTS = ("com-step", "com-rotation", "hand-step", "hand-sine", "hand-load")
HIERARCHIES = ("int-over-com", "com-over-int", "hro")
SERIES = ("tau", "F_bal", "s", "status")


def record(model: str = "talos") -> dict[str, np.ndarray]:
    """The arrays of the baseline file: ``<experiment>/<hierarchy>/<series>`` every
    :data:`EVERY`-th step, ``.../counts`` and ``.../metrics`` as JSON text."""
    from hierbal_cli.model import load_model
    from hierbal_cli.runtime import GeneratedLibrary
    from hierbal_cli.sim import SimOptions, run_simulation

    robot = load_model(model)
    lib = GeneratedLibrary(robot)
    out: dict[str, np.ndarray] = {"every": np.array(EVERY)}
    for exp in EXPERIMENTS:
        for h in HIERARCHIES:
            res = run_simulation(robot, exp, h, SimOptions(), lib=lib)
            key = f"{exp}/{h}"
            for name in SERIES:
                out[f"{key}/{name}"] = np.asarray(res.series[name])[::EVERY].copy()
            out[f"{key}/counts"] = np.array(json.dumps(res.counts, sort_keys=True))
            out[f"{key}/metrics"] = np.array(json.dumps(res.metrics, sort_keys=True))
            print(f"{key}: {len(res.series['tau'])} steps, {res.counts}", flush=True)
    return out


def main(argv: list[str]) -> int:
    """Write the baseline file."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="talos")
    ap.add_argument(
        "--out", type=Path, default=ROOT / "tests" / "baseline" / "talos_experiments.npz"
    )
    args = ap.parse_args(argv)
    arrays = record(args.model)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out, **arrays)
    print(f"wrote {args.out} ({args.out.stat().st_size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
