"""The build stamp, shared by the build (which writes it) and the runtime (which trusts a library
only through it). Standard library only: the runtime loads this and no other part of codegen's
build.

``<build>/hierbal_build.json`` records the formulation hash the library was built from, its file
name and SHA-256, the SHA-256 of the manifest it was built with, and whether it was tuned for the
building CPU (``native``, with that CPU's :func:`cpu_signature`).
"""

from __future__ import annotations

import hashlib
import json
import os
import stat
from pathlib import Path

STAMP = "hierbal_build.json"
#: The stamp's keys and their types.
STAMP_KEYS: dict[str, type | tuple[type, ...]] = {
    "hash": str,
    "library": str,
    "sha256": str,
    "manifest_sha256": (str, type(None)),
    "native": bool,
    "cpu": (str, type(None)),
}


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes (read in 1 MiB chunks)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def cpu_signature() -> str:
    """A digest of this CPU's instruction-set flags (``/proc/cpuinfo``): a ``--native`` library
    runs only where the flags are the same (elsewhere it could stop on an illegal instruction)."""
    try:
        with open("/proc/cpuinfo") as fh:
            flags = next(
                (ln.split(":", 1)[1] for ln in fh if ln.startswith(("flags", "Features"))), ""
            )
    except OSError:
        flags = ""
    return hashlib.sha256(" ".join(sorted(flags.split())).encode()).hexdigest()[:16]


#: The largest build stamp and manifest read [bytes] (theirs are ~0.3 kB and ~25 kB).
MAX_STAMP_BYTES = 64 * 1024
MAX_MANIFEST_BYTES = 16 * 1024 * 1024


class JsonFileError(Exception):
    """Why a small JSON file could not be read (a short phrase)."""


def read_json_file(path: Path, max_bytes: int):
    """The JSON document in ``path``, read only if it is a regular file of at most ``max_bytes``
    (a FIFO would block, ``/dev/zero`` never end, a huge file fill the memory), UTF-8, and not
    nested deeper than the parser can take. Raises :class:`JsonFileError`."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise JsonFileError("missing") from None
    except OSError as exc:
        raise JsonFileError(f"unreadable: {exc.strerror}") from None
    if not stat.S_ISREG(st.st_mode):
        raise JsonFileError("not a regular file")
    if st.st_size > max_bytes:
        raise JsonFileError(f"{st.st_size} bytes, more than the {max_bytes} a valid one can have")
    try:
        with open(path, "rb") as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise JsonFileError(f"unreadable: {exc.strerror}") from None
    if len(data) > max_bytes:
        raise JsonFileError(f"more than the {max_bytes} bytes a valid one can have")
    try:
        return json.loads(data.decode("utf-8"))
    except UnicodeDecodeError:
        raise JsonFileError("not UTF-8") from None
    except (ValueError, RecursionError) as exc:
        raise JsonFileError(f"not valid JSON ({type(exc).__name__})") from None


def read_stamp(path: Path) -> dict | None:
    """The stamp at ``path`` (the file, or the build folder holding it), or None if it is missing
    or unusable (not UTF-8 JSON, not an object with exactly the keys of :data:`STAMP_KEYS` and
    their types)."""
    path = Path(path)
    if path.is_dir():
        path = path / STAMP
    try:
        data = read_json_file(path, MAX_STAMP_BYTES)
    except JsonFileError:
        return None
    if not isinstance(data, dict) or set(data) != set(STAMP_KEYS):
        return None
    if not all(isinstance(data[k], t) for k, t in STAMP_KEYS.items()):
        return None
    return data


def stamp_text(
    formulation_hash: str, library: Path, manifest_sha256: str | None, native: bool
) -> str:
    """The build stamp: formulation hash, library digest, manifest digest and CPU signature."""
    return (
        json.dumps(
            {
                "hash": formulation_hash,
                "library": Path(library).name,
                "sha256": file_sha256(library),
                "manifest_sha256": manifest_sha256,
                "native": native,
                "cpu": cpu_signature() if native else None,
            }
        )
        + "\n"
    )
