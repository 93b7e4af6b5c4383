"""Built-in robots (installed as ``polaris_robots``): one folder per robot."""
