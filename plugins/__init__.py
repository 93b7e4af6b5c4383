"""Built-in plugins (installed as ``polaris_plugins``), each found by its entry point."""
