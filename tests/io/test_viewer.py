"""The recordings in a real Rerun viewer: a headless one (no window; Vulkan on Mesa's lavapipe)
opens two recordings one after another and each shows its own titles and filled views, streamed
recordings likewise, and its screenshot is not black; ``--spawn`` opens a viewer window (on Xvfb).

These tests need a Vulkan driver (Debian: ``mesa-vulkan-drivers``), and ``--spawn`` an X server
(``xvfb``); without them they are skipped, while the recording's entities and blueprint are
checked without a viewer in ``test_recording.py``.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import time

import numpy as np
import pytest
from click.testing import CliRunner

from hierbal_cli.cli.main import cli
from hierbal_cli.io import recording, rerun_sinks
from hierbal_cli.io.screenshot import (
    free_port,
    headless_viewer,
    screenshot,
    vulkan_available,
    wait_loaded,
)

pytestmark = pytest.mark.skipif(
    not vulkan_available(),
    reason="the headless Rerun viewer needs a Vulkan driver: apt-get install mesa-vulkan-drivers",
)


def _titles(viewer) -> list[str]:
    return sorted(v.name for v in viewer.get_state().views if v.view_class == "3D")


def _check_views(viewer, title_part: str) -> None:
    state = viewer.get_state()
    assert state.views, "no views"
    assert any(title_part in t for t in _titles(viewer)), (title_part, _titles(viewer))
    bad = [(v.name, r.summary) for v in state.views for r in v.reports if r.severity == "error"]
    assert not bad, bad


def test_two_recordings_one_after_another(tmp_path, robot, lib, short_runs, visual):
    from hierbal_cli.sim import SimOptions, run_simulation

    load = run_simulation(
        robot, "hand-load", "hro", SimOptions(duration=0.3, backend="daqp"), lib=lib
    )
    a, b = tmp_path / "a.rrd", tmp_path / "b.rrd"
    recording.write_rrd(a, robot, short_runs, visual=visual)
    recording.write_rrd(b, robot, [load], visual=visual)
    png = tmp_path / "shot.png"
    with headless_viewer() as viewer:
        for path, title in ((a, "Fig. 3"), (b, "Fig. 7")):
            viewer.open(str(path))
            wait_loaded(viewer)
            time.sleep(1.0)
            _check_views(viewer, title)
        first = next(
            r for r in viewer.get_state().recordings if r.store_id.endswith(recording_id(a))
        )
        viewer.set_location(first.location)
        time.sleep(1.0)
        _check_views(viewer, "Fig. 3")
        screenshot(viewer, a, png, at=0.2)
    _not_black(png)


def recording_id(path) -> str:
    from rerun.chunk import RrdReader

    return RrdReader(path).recordings()[0].recording_id


def _not_black(png) -> None:
    from PIL import Image

    with Image.open(png) as im:
        a = np.asarray(im.convert("L"), dtype=float)
    assert a.shape[0] >= 600 and a.std() > 10 and a.mean() > 8, (
        f"screenshot looks blank: {a.mean()}, {a.std()}"
    )


def test_streamed_recordings_keep_their_own_blueprints():
    """Two runs streamed one after the other to one viewer: each recording, shown again, has its
    own titles (their application ids differ, so one blueprint never replaces the other's)."""
    with headless_viewer() as viewer:
        for e, h in (("com-step", "hro"), ("hand-step", "com-over-int")):
            r = CliRunner().invoke(
                cli,
                ["-q", "simulate", "-e", e, "-H", h, "--duration", "0.3", "--connect", viewer.url],
                catch_exceptions=False,
            )
            assert r.exit_code == 0, r.output
        time.sleep(1.0)
        recs = viewer.get_state().recordings
        assert len(recs) == 2
        for rec in recs:
            viewer.set_location(rec.location)
            time.sleep(1.0)
            _check_views(viewer, "Fig. 3" if "com-step" in rec.store_id else "Fig. 5")


@pytest.mark.skipif(
    shutil.which("Xvfb") is None,
    reason="--spawn opens a viewer window: needs Xvfb (apt-get install xvfb)",
)
def test_spawn_opens_a_viewer_and_streams(monkeypatch, tmp_path):
    display = f":{free_port() % 1000 + 100}"
    xvfb = subprocess.Popen(
        ["Xvfb", display, "-screen", "0", "1600x1000x24", "-nolisten", "tcp"],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    port = free_port()
    monkeypatch.setattr(rerun_sinks, "SPAWN_PORT", port)
    monkeypatch.setenv("DISPLAY", display)
    monkeypatch.setenv("WGPU_BACKEND", "vulkan")
    try:
        time.sleep(1.0)
        r = CliRunner().invoke(
            cli,
            ["-q", "simulate", "-e", "com-step", "--duration", "0.3", "--spawn"],
            catch_exceptions=False,
        )
        assert r.exit_code == 0, r.output
        from rerun.experimental import ViewerClient

        viewer = ViewerClient.connect(f"rerun+http://127.0.0.1:{port}/proxy")
        t0 = time.monotonic()
        while not viewer.get_state().recordings and time.monotonic() - t0 < 20:
            time.sleep(0.3)
        assert any("com-step" in rec.store_id for rec in viewer.get_state().recordings)
    finally:
        _stop_listener(port)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(xvfb.pid, signal.SIGTERM)
        xvfb.wait(timeout=10)


def _stop_listener(port: int) -> None:
    """End the viewer this test spawned: the process group of what listens on ``port``."""
    import psutil

    for conn in psutil.net_connections(kind="tcp"):
        if (
            conn.laddr
            and conn.laddr.port == port
            and conn.status == psutil.CONN_LISTEN
            and conn.pid
        ):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(os.getpgid(conn.pid), signal.SIGTERM)
