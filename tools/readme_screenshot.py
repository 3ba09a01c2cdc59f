"""Regenerate the README's screenshot of the Rerun viewer's default view (``docs/viewer-com-step.png``).

    python tools/readme_screenshot.py [--out docs/viewer-com-step.png] [--at 1.2]

Runs com-step (Fig. 3) on Talos with the model's controllers (its hierarchies), records them side by side as
``hierbal experiments --rrd`` does, opens the recording in a headless viewer and saves what it
shows with the time cursor at ``--at`` seconds. Needs a Vulkan driver (Debian:
``mesa-vulkan-drivers``); no display.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from hierbal_cli.io.recording import write_rrd
from hierbal_cli.io.screenshot import headless_viewer, screenshot
from hierbal_cli.model import load_model, workspace
from hierbal_cli.runtime import GeneratedLibrary
from hierbal_cli.sim import SimOptions, run_simulation

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "viewer-com-step.png")
    ap.add_argument("--at", type=float, default=1.2, help="time cursor [s]")
    ap.add_argument("--experiment", default="com-step")
    args = ap.parse_args()
    robot = load_model("talos")
    lib = GeneratedLibrary(robot, ws=workspace(robot))
    runs = [
        run_simulation(robot, args.experiment, h, SimOptions(), lib=lib)
        for h in robot.structure.hierarchy_names
    ]
    with tempfile.TemporaryDirectory() as tmp:
        rrd = Path(tmp) / f"{args.experiment}.rrd"
        write_rrd(rrd, robot, runs)
        with headless_viewer() as viewer:
            screenshot(viewer, rrd, args.out, at=args.at)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
