"""mps-cli: violent liquid sloshing in tanks by the improved MPS method of Zhang & Wan (2012)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("mps-cli")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"
