"""Polaris: push recovery and active balancing for inexpensive humanoid robots."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("polaris-cli")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+source"
