"""Real-time factor of the closed loop with and without live streaming to a viewer.

    python tools/measure_streaming.py [--experiment com-rotation] [--hierarchy int-over-com] [--pairs 3]
                                      [--viewer server|headless]

Alternates runs without and with a :class:`~hierbal_cli.io.recording.LiveRun` streaming to a
receiver on loopback: the Rerun SDK's gRPC server (``rerun --serve-grpc``, default) or a headless
viewer (which also renders, on the CPU with lavapipe, so it competes with the loop for the cores).
Prints each run's real-time factor and the medians.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time

from hierbal_cli.io.recording import LiveRun
from hierbal_cli.io.rerun_sinks import RerunTargets
from hierbal_cli.io.screenshot import free_port, headless_viewer
from hierbal_cli.model import load_model, workspace
from hierbal_cli.runtime import GeneratedLibrary
from hierbal_cli.sim import SimOptions, run_simulation


@contextlib.contextmanager
def grpc_server():
    """``rerun --serve-grpc`` on a free loopback port (its own process group, ended after)."""
    port = free_port()
    with tempfile.TemporaryDirectory() as tmp:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "rerun",
                "--serve-grpc",
                "--bind",
                "127.0.0.1",
                "--port",
                str(port),
            ],
            cwd=tmp,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        try:
            for _ in range(300):
                with socket.socket() as s:
                    if s.connect_ex(("127.0.0.1", port)) == 0:
                        break
                time.sleep(0.1)
            yield f"rerun+http://127.0.0.1:{port}/proxy"
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=20)


@contextlib.contextmanager
def receiver(kind: str):
    if kind == "headless":
        with headless_viewer() as viewer:
            yield viewer.url
    else:
        with grpc_server() as url:
            yield url


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--experiment", default="com-rotation")
    ap.add_argument("--hierarchy", default="int-over-com")
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--viewer", choices=("server", "headless"), default="server")
    args = ap.parse_args()
    robot = load_model("talos")
    lib = GeneratedLibrary(robot, ws=workspace(robot))
    opts = SimOptions()
    run_simulation(
        robot, args.experiment, args.hierarchy, SimOptions(duration=0.5), lib=lib
    )  # warm up
    rtf = {"without": [], "with": []}
    with receiver(args.viewer) as url:
        targets = RerunTargets(connect=url)
        for _ in range(args.pairs):
            res = run_simulation(robot, args.experiment, args.hierarchy, opts, lib=lib)
            rtf["without"].append(res.sim_time_s / res.wall_time_s)
            with LiveRun(targets, robot, args.experiment, args.hierarchy, opts.as_dict()) as live:
                res = run_simulation(
                    robot, args.experiment, args.hierarchy, opts, lib=lib, monitor=live
                )
                live.finish(res)
            rtf["with"].append(res.sim_time_s / res.wall_time_s)
            print(
                f"without {rtf['without'][-1]:5.2f}x   with streaming {rtf['with'][-1]:5.2f}x",
                flush=True,
            )
    med = {k: statistics.median(v) for k, v in rtf.items()}
    print(
        f"{args.experiment} / {args.hierarchy}, {args.viewer}: median real-time factor without streaming "
        f"{med['without']:.2f}x, with {med['with']:.2f}x ({100 * (1 - med['with'] / med['without']):.0f} % slower)"
    )


if __name__ == "__main__":
    main()
