"""What a run's bits depend on besides its inputs: the Python, the libraries and this
package's own code. A campaign's rows are bit-identical across executors only within one
such environment, so a worker whose fingerprint differs from the client's is refused.

The package's version string does not change with an edit of an editable install, so the
fingerprint holds a SHA-256 of the package's files as installed (every .py, .dbc and .toml
under controller/ and plant_emulator/, by relative path and content).
"""

from __future__ import annotations

import functools
import hashlib
import platform
import sys
from importlib import metadata
from pathlib import Path

from controller.errors import GimbalError

LIBRARIES = ("numpy", "scipy", "cantools", "python-can", "crccheck", "cryptography",
             "pyarrow", "dask", "distributed", "numba", "llvmlite")
"""The distributions whose versions a run's bits or a campaign's results depend on."""
_PACKAGES = ("controller", "plant_emulator")
_SUFFIXES = (".py", ".dbc", ".toml", ".key")


class EnvironmentMismatch(GimbalError):
    """A worker's environment is not the client's (the differences named)."""


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "absent"


def source_hash() -> str:
    """SHA-256 of this package's files (relative path and bytes, sorted)."""
    import controller
    import plant_emulator

    h = hashlib.sha256()
    for pkg in (controller, plant_emulator):
        root = Path(pkg.__file__).parent
        for path in sorted(p for p in root.rglob("*") if p.suffix in _SUFFIXES and
                           "__pycache__" not in p.parts):
            h.update(str(path.relative_to(root.parent)).encode())
            h.update(path.read_bytes())
    # the data packages (dbc/, scenarios/, configs/) live beside the code in a checkout
    from controller.resources import DBC_PACKAGE, package_dir

    for path in sorted(package_dir(DBC_PACKAGE).glob("*.dbc")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


@functools.cache
def fingerprint() -> dict[str, str]:
    """Python, the LIBRARIES' versions, gimbal-hil's version and its source hash."""
    fp = {"python": platform.python_version(), "implementation": sys.implementation.name,
          "machine": platform.machine(), "gimbal-hil": _version("gimbal-hil"),
          "gimbal-hil-source": source_hash()}
    fp.update({lib: _version(lib) for lib in LIBRARIES})
    return fp


def differences(expected: dict[str, str], actual: dict[str, str]) -> list[str]:
    """``name: expected -> actual`` for each entry that differs."""
    return [f"{k}: {expected.get(k)} -> {actual.get(k)}"
            for k in sorted(set(expected) | set(actual)) if expected.get(k) != actual.get(k)]


def check_environment(expected: dict[str, str]) -> None:
    """Raise EnvironmentMismatch unless this process's fingerprint is `expected`."""
    diff = differences(expected, fingerprint())
    if diff:
        raise EnvironmentMismatch("worker environment differs from the client's: "
                                  + "; ".join(diff))
