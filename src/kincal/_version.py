"""Ground floor: the installed kincal version (``0.0.0+unknown`` in a source tree)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("kincal")
except PackageNotFoundError:  # pragma: no cover - running from a source tree without install
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
