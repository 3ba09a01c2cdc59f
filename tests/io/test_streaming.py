"""Streaming to a viewer (``--connect``, ``--spawn``), tested against the Rerun SDK's own gRPC
server on loopback (``rerun --serve-grpc``, the proxy a viewer would read from), which the test
starts and which saves what it receives; the flags combine with ``--rrd``; bad targets are refused
before any work with one line."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
import warnings

import pytest
from click.testing import CliRunner

from hierbal_cli.cli.main import cli
from hierbal_cli.io import recording
from hierbal_cli.io.screenshot import free_port


def run(*args):
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


class LoopbackServer:
    """``rerun --serve-grpc`` on a free loopback port, saving what it receives to ``saved``. The
    ``rerun`` command is a shim that starts the server binary as its child: both run in a process
    group of their own, which :meth:`stop` ends."""

    def __init__(self, tmp_path):
        self.port = free_port()
        self.url = f"rerun+http://127.0.0.1:{self.port}/proxy"
        self.saved = tmp_path / "received.rrd"
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "rerun",
                "--serve-grpc",
                "--bind",
                "127.0.0.1",
                "--port",
                str(self.port),
                "--save",
                str(self.saved),
            ],
            cwd=tmp_path,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        t0 = time.monotonic()
        while time.monotonic() - t0 < 30:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", self.port)) == 0:
                    return
            time.sleep(0.1)
        self.stop()
        raise RuntimeError("rerun --serve-grpc did not start")

    def stop(self):
        """End the server's process group (the shim and the server) and wait for the port to close."""
        for sig in (signal.SIGTERM, signal.SIGKILL):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, sig)
            t0 = time.monotonic()
            while time.monotonic() - t0 < 10:
                with socket.socket() as s:
                    if s.connect_ex(("127.0.0.1", self.port)) != 0:
                        self.proc.wait()
                        return
                time.sleep(0.1)

    def received(self, read_rrd, done, timeout: float = 20.0):
        """What the server got, once ``done(recording)`` holds (it writes its file as the data
        arrives); then the server is stopped."""
        t0, got = time.monotonic(), None
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="RRD file has no footer")
            while time.monotonic() - t0 < timeout:
                with contextlib.suppress(Exception):  # a file in the middle of a write
                    got = read_rrd(self.saved)
                    if done(got):
                        break
                time.sleep(0.2)
        self.stop()
        return got


@pytest.fixture
def server(tmp_path):
    srv = LoopbackServer(tmp_path)
    yield srv
    srv.stop()


def test_simulate_streams_decimated_and_writes_the_full_file(server, tmp_path, read_rrd):
    out = tmp_path / "run.rrd"
    r = run(
        "-q",
        "simulate",
        "-e",
        "com-step",
        "-H",
        "hro",
        "--duration",
        "0.5",
        "--connect",
        server.url,
        "--rrd",
        str(out),
    )
    assert r.exit_code == 0, r.output
    live = server.received(read_rrd, lambda r: "/info/summary" in r.static)
    (rec,) = live.recordings
    assert rec.application_id == "hierbal talos com-step - hro"
    assert live.static_value("/__properties", "RecordingInfo:name")[0].endswith("(live)")
    assert live.blueprints and live.views, "the blueprint goes with the stream"
    assert live.rows["/plots/hand_pos_err/hro"] == 500 // recording.LIVE_DECIMATE_PLOTS
    assert live.rows["/plots/qp_status/hro/controller"] >= 1
    n3d = len(range(0, 500, recording.LIVE_DECIMATE_3D))
    assert live.rows["/world/robots/base_link"] == n3d and live.rows["/world/hro/com/ground"] == n3d
    assert "/info/summary" in live.static, "the summary follows the run"
    full = read_rrd(out)
    assert (
        full.rows["/plots/hand_pos_err/hro"] == 500 and full.rows["/world/robots/base_link"] == 25
    )
    assert full.recordings[0].application_id == rec.application_id, "the same blueprint serves both"


def test_experiments_stream_each_run_then_the_comparison(server, tmp_path, read_rrd):
    r = run(
        "-q",
        "experiments",
        "--out",
        str(tmp_path / "e"),
        "-e",
        "com-step",
        "--duration-scale",
        "0.1",
        "--connect",
        server.url,
    )
    assert r.exit_code == 0, r.output
    got = server.received(
        read_rrd,
        lambda r: (
            len(r.recordings) == 4
            and sum(1 for c in r.chunks if c.entity_path == "/info/summary") == 4
        ),
    )
    apps = sorted(s.application_id for s in got.recordings)
    assert apps == sorted(
        [
            "hierbal talos com-step - int-over-com",
            "hierbal talos com-step - com-over-int",
            "hierbal talos com-step - hro",
            "hierbal talos com-step - int-over-com com-over-int hro",
        ]
    )
    assert not list((tmp_path / "e").glob("*.rrd")), "no file without --rrd"


def test_analyze_streams(server, read_rrd):
    r = run("-q", "analyze", "--samples", "1", "--no-closed-loop", "--connect", server.url)
    assert r.exit_code == 0, r.output
    got = server.received(read_rrd, lambda r: "/analysis/coupling_table" in r.static)
    assert [s.application_id for s in got.recordings] == ["hierbal talos analyze int-over-com"]
    assert "/analysis/coupling" in got.static


def test_bad_viewer_targets_are_refused_before_any_work(tmp_path, monkeypatch):
    js, rrd = tmp_path / "s.json", tmp_path / "s.rrd"
    dead = f"rerun+http://127.0.0.1:{free_port()}/proxy"
    for args, words in (
        (["--connect", dead], "no viewer answers"),
        (["--connect", "http://127.0.0.1:9876"], "is not a viewer URL"),
    ):
        r = run(
            "-q",
            "simulate",
            "-e",
            "com-step",
            "--duration",
            "0.05",
            "--json",
            str(js),
            "--rrd",
            str(rrd),
            *args,
        )
        assert r.exit_code == 2 and words in r.output, r.output
        assert len(r.output.strip().splitlines()) == 1 and r.output.startswith("Error: ")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if sys.platform.startswith("linux"):
        r = run("-q", "analyze", "--samples", "0", "--no-closed-loop", "--spawn")
        assert r.exit_code == 2 and "--spawn needs a display" in r.output, r.output
    assert os.listdir(tmp_path) == []


def test_a_viewer_that_goes_away_is_an_output_error(tmp_path):
    """The stream's end waits for the viewer; one that is gone raises OutputError, and no file
    stays."""
    import rerun as rr

    from hierbal_cli.errors import OutputError
    from hierbal_cli.io import rerun_sinks

    srv = LoopbackServer(tmp_path)
    targets = rerun_sinks.RerunTargets(rrd=tmp_path / "x.rrd", connect=srv.url)
    targets.check()
    srv.stop()
    with pytest.raises(OutputError, match="did not reach the viewer"):
        with rerun_sinks.open_stream(targets, "hierbal test", "gone") as rec:
            rec.log("x", rr.Points3D([[0.0, 0.0, 0.0]]), static=True)
    assert not [p for p in os.listdir(tmp_path) if p.endswith((".tmp", "x.rrd"))]
