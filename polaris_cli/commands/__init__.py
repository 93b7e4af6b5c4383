"""One module per ``polaris`` command; each exposes ``register(app)``."""
