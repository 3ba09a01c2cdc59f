"""The generated library at run time: loaded through ctypes after its manifest, build stamp and
own hash are checked; no CasADi and none of hierbal's sources are needed.

::

    from hierbal_cli.runtime import GeneratedLibrary
    lib = GeneratedLibrary(robot)
"""

from .contexts import CoreWorkspace, StepContext
from .library import CasadiFunction, GeneratedLibrary
from .manifest import MANIFEST_VERSION, STAMP, Contract, file_sha256, load_manifest, read_stamp

__all__ = [
    "MANIFEST_VERSION",
    "STAMP",
    "CasadiFunction",
    "Contract",
    "CoreWorkspace",
    "GeneratedLibrary",
    "StepContext",
    "file_sha256",
    "load_manifest",
    "read_stamp",
]
