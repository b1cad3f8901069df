"""Ground floor: the installed kincal version (``0.0.0+unknown`` in a source tree), and the
versions of the numerical libraries a result was computed with."""

import platform
from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("kincal")
except PackageNotFoundError:  # pragma: no cover - running from a source tree without install
    __version__ = "0.0.0+unknown"

#: the packages whose versions can move a result's last digits (BLAS through numpy and scipy,
#: the compiled kernels through numba and llvmlite)
NUMERIC_PACKAGES = ("numpy", "scipy", "numba", "llvmlite")


def environment() -> dict[str, str]:
    """``{"python": ..., "numpy": ..., ..., "machine": ...}``: what a study or calibration was
    computed with (a package that is not installed is ``"not installed"``)."""
    out = {"python": platform.python_version()}
    for name in NUMERIC_PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    out["machine"] = platform.machine()
    return out


__all__ = ["NUMERIC_PACKAGES", "__version__", "environment"]
