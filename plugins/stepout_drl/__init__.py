"""Learned step-out with a neural reward model (thesis section 3.4.5.3)."""

from __future__ import annotations

from polaris_cli.plugins import Registry, hookimpl


@hookimpl
def polaris_register(registry: Registry) -> None:
    """Registers the drl strategy once it exists (being written)."""
