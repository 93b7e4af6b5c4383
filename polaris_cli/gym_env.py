"""Gymnasium environment wrapping one push trial (being written)."""


def register_envs() -> None:
    """Called by Gymnasium's plugin loader (entry point group ``gymnasium.envs``)."""
