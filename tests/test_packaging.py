"""The wheel must carry every package: pyproject lists them by hand (package-dir map)."""

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAP = {"polaris_cli": "polaris_cli", "polaris_plugins": "plugins", "polaris_robots": "robots"}


def test_every_package_is_listed_in_pyproject() -> None:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    found = set()
    for pkg, folder in MAP.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder).parts
            found.add(".".join((pkg, *rel)))
    assert found - listed == set(), "add these to [tool.setuptools] packages in pyproject.toml"


def test_builtin_plugins_have_entry_points() -> None:
    eps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["entry-points"]
    targets = set(eps["polaris"].values())
    for folder in (ROOT / "plugins").iterdir():
        if (folder / "__init__.py").exists() and folder.name != "__pycache__":
            assert f"polaris_plugins.{folder.name}" in targets, folder.name
