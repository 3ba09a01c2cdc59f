"""Screenshots of recordings as the Rerun viewer shows them, taken by a headless viewer (no window;
it renders with Vulkan, on a GPU or Mesa's software rasteriser ``lavapipe``).

:func:`headless_viewer` starts one on a free loopback port and stops it; :func:`screenshot`
opens a recording in it, waits until it is loaded, puts the time cursor where asked and saves
what the viewer shows with the viewer's own screenshot call (an X screen grab of a viewer
window comes out black).
"""

from __future__ import annotations

import contextlib
import glob
import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path

from ..errors import OutputError

#: Where the Vulkan loader looks for drivers (``mesa-vulkan-drivers`` installs ``lvp_icd*.json``).
ICD_DIRS = ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d", "/usr/local/share/vulkan/icd.d")


def vulkan_available() -> bool:
    """A Vulkan driver is installed (on Linux: an ICD file the loader finds)."""
    if os.environ.get("VK_ICD_FILENAMES") or os.environ.get("VK_DRIVER_FILES"):
        return True
    return any(glob.glob(os.path.join(d, "*.json")) for d in ICD_DIRS)


def free_port() -> int:
    """A free TCP port on the loopback interface."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def headless_viewer(port: int | None = None) -> Iterator:
    """A headless Rerun viewer on ``port`` (a free one by default), as a ``ViewerClient``; it is
    stopped when the block ends."""
    if not vulkan_available():
        raise OutputError(
            "a headless viewer needs a Vulkan driver: install mesa-vulkan-drivers (Debian) "
            "or a GPU driver"
        )
    from rerun.experimental import ViewerClient

    os.environ.setdefault("WGPU_BACKEND", "vulkan")
    try:
        viewer = ViewerClient.spawn(
            headless=True, port=port or free_port(), hide_welcome_screen=True
        )
    except (ConnectionError, RuntimeError, OSError) as exc:
        raise OutputError(
            f"the headless Rerun viewer did not start ({exc}): check the Vulkan driver "
            f"(vulkaninfo) and WGPU_BACKEND=vulkan"
        ) from None
    try:
        yield viewer
    finally:
        viewer.quit()


def wait_loaded(viewer, timeout: float = 60.0) -> None:
    """Until the viewer has nothing left to load."""
    t0 = time.monotonic()
    while viewer.get_state().loading:
        if time.monotonic() - t0 > timeout:
            raise OutputError(f"the viewer did not finish loading in {timeout:.0f} s")
        time.sleep(0.3)


def screenshot(viewer, rrd: Path, png: Path, at: float | None = None, settle: float = 5.0) -> None:
    """Open ``rrd`` in ``viewer``, move the time cursor to ``at`` [s of sim_time] (default: the
    end) and save the whole viewer to ``png`` (absolute paths: the viewer writes the file)."""
    viewer.open(str(Path(rrd).resolve()))
    wait_loaded(viewer)
    if at is not None:
        viewer.set_time("sim_time", duration=float(at), play_state="paused")
    time.sleep(settle)  # let the views lay out, the meshes upload and the start-up notice fade
    Path(png).parent.mkdir(parents=True, exist_ok=True)
    viewer.save_screenshot(str(Path(png).resolve()))
