"""Plugins: pluggy hookspecs, the registry plugins add to, and discovery.

Discovery goes through the ``polaris`` entry-point group only.  The built-in plugins
(strategies, backends, the Polaris robot) declare their entry points in the root
pyproject exactly as a third-party package would, so the door other teams use is the
one we test every day.  A plugin module provides::

    from polaris_cli.plugins import hookimpl

    @hookimpl
    def polaris_register(registry):
        registry.add_strategy(MyStrategy)            # a class with a ``name``
        registry.add_backend("mysim", "my_pkg.sim:MySimBackend")  # lazy "module:attr"
        registry.add_robot("myrobot", Path(__file__).parent / "myrobot")
        registry.add_servo("XH430-W350", Path(__file__).parent / "xh430_w350.toml")
        registry.add_imu("icm42688", Path(__file__).parent / "icm42688.toml")

    @hookimpl
    def polaris_register_commands(app):              # optional: commands of its own
        @app.command("my-command")
        def my_command(...): ...

Commands come through a hook of their own (as ``llm``'s ``register_commands(cli)``), so
the core never imports a plugin to offer its command: ``polaris tune-cmp`` is the cmp
plugin's.  A plugin that fails to import or to register is named in a warning; the rest
still work.
"""

from __future__ import annotations

import importlib
import importlib.metadata as md
import sys
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pluggy

from polaris_cli.errors import PluginError, PolarisError, UnknownNameError

if TYPE_CHECKING:
    import typer

PROJECT = "polaris"
ENTRY_POINT_GROUP = "polaris"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


class PolarisHookSpec:
    """The hooks a plugin may implement (all of them in this one class)."""

    @hookspec
    def polaris_register(self, registry: Registry) -> None:
        """Add strategies, backends, robots, surfaces, servo and IMU models to ``registry``."""

    @hookspec
    def polaris_register_commands(self, app: typer.Typer) -> None:
        """Add commands to the ``polaris`` typer ``app`` (``@app.command("name")``).

        Called once, after the core's own commands are registered; a name the core or
        an earlier plugin already has is refused with a warning (never replaced)."""


@dataclass
class Entry:
    """One registered thing, and who registered it."""

    kind: str
    name: str
    target: Any  # the object, or a lazy "module:attr" string, or a Path (robots)
    plugin: str
    description: str = ""

    def load(self) -> Any:
        """The registered object, importing a lazy ``module:attr`` target now."""
        if isinstance(self.target, str) and ":" in self.target:
            mod, _, attr = self.target.partition(":")
            try:
                obj: Any = importlib.import_module(mod)
                for part in attr.split("."):
                    obj = getattr(obj, part)
            except ImportError as exc:
                raise PluginError(
                    f"{self.kind} '{self.name}' (plugin {self.plugin}) cannot be loaded: {exc}; "
                    "install what it needs"
                ) from exc
            self.target = obj
        return self.target


@dataclass
class PluginInfo:
    """A plugin as ``polaris plugins`` lists it."""

    name: str
    source: str  # "entry point <dist> <version>", or "registered in code"
    module: str
    registers: list[str] = field(default_factory=list)
    error: str | None = None


KINDS = ("strategy", "backend", "robot", "surface", "servo", "imu")


class Registry:
    """What plugins have registered, by kind and name; names are unique per kind."""

    def __init__(self) -> None:
        self.entries: dict[str, dict[str, Entry]] = {k: {} for k in KINDS}
        self.plugins: dict[str, PluginInfo] = {}
        self._current = "<code>"

    # -- what plugins call -----------------------------------------------------------
    def _add(self, kind: str, name: str, target: Any, description: str) -> None:
        if not name or not isinstance(name, str):
            raise PluginError(f"plugin {self._current} registered a {kind} without a name")
        table = self.entries[kind]
        if name in table:
            raise PluginError(
                f"{kind} '{name}' is registered by both plugin {table[name].plugin} and "
                f"plugin {self._current}; rename one of them or uninstall one plugin"
            )
        table[name] = Entry(kind, name, target, self._current, description)
        if self._current in self.plugins:
            self.plugins[self._current].registers.append(f"{kind}:{name}")

    def add_strategy(self, strategy: Any, name: str | None = None,
                     description: str | None = None) -> None:
        """A Strategy subclass, or ``name`` plus a lazy ``"module:Class"`` string."""
        self._add("strategy", name or getattr(strategy, "name", ""), strategy,
                  description or getattr(strategy, "description", ""))

    def add_backend(self, backend: Any, target: Any = None, description: str = "") -> None:
        """``add_backend(Cls)`` or ``add_backend("name", "module:Class", "words")``."""
        if target is None:
            self._add("backend", getattr(backend, "name", ""), backend,
                      description or getattr(backend, "description", ""))
        else:
            self._add("backend", backend, target, description)

    def add_robot(self, name: str, folder: Path | str, description: str = "") -> None:
        """A robot folder (robot.toml + URDF) under a name for ``--robot NAME``."""
        self._add("robot", name, Path(folder), description)

    def add_surface(self, name: str, toml_path: Path | str, description: str = "") -> None:
        """A surface TOML file under a name for ``--surface NAME``."""
        self._add("surface", name, Path(toml_path), description)

    def add_servo(self, name: str, toml_path: Path | str, description: str = "") -> None:
        """A servo model's TOML file (``[datasheet]`` and control tables, as
        ``polaris_cli/data/servos/mx28.toml``) under its name for robot.toml's
        ``servo = NAME``; the file's ``model`` must be the same name."""
        self._add("servo", name, Path(toml_path), description)

    def add_imu(self, name: str, toml_path: Path | str, description: str = "") -> None:
        """An IMU noise model's TOML file (as ``polaris_cli/data/imus/mpu6050.toml``)
        under its name for robot.toml's ``[imu] model = NAME`` and ``--imu-model``."""
        self._add("imu", name, Path(toml_path), description)

    # -- what the core calls ---------------------------------------------------------
    def names(self, kind: str) -> list[str]:
        return sorted(self.entries[kind])

    def get(self, kind: str, name: str) -> Any:
        """The registered object; an unknown name lists the valid ones."""
        entry = self.entries[kind].get(name)
        if entry is None:
            raise UnknownNameError(kind, name, self.names(kind))
        return entry.load()

    def robot_folder(self, name: str) -> Path:
        return Path(self.get("robot", name))


def kind_files(kind: str, shipped: dict[str, Path]) -> dict[str, Path]:
    """Every name of a data-file ``kind`` (``servo``, ``imu``) and its file: what the
    registry holds (the built-in plugin registers the shipped files; a team's plugin
    adds its own), over ``shipped`` (a source tree run without entry points)."""
    reg = get_registry()
    files = dict(shipped)
    files.update({n: Path(reg.get(kind, n)) for n in reg.names(kind)})
    return files


# ------------------------------------------------------------------------- discovery

_manual: dict[str, Any] = {}  # plugins registered in code (test fixtures)
_registry: Registry | None = None


def register_plugin(plugin: Any, name: str) -> None:
    """Add a plugin object or module by hand (tests); the registry is rebuilt."""
    global _registry
    _manual[name] = plugin
    _registry = None


def unregister_plugin(name: str) -> None:
    global _registry
    _manual.pop(name, None)
    _registry = None


def _entry_points() -> Iterable[md.EntryPoint]:
    return md.entry_points(group=ENTRY_POINT_GROUP)


def _warn(msg: str) -> None:
    print(f"polaris: warning: {msg}", file=sys.stderr)


#: entry-point plugins once loaded: (name, module or None, source, value, error)
_loaded: list[tuple[str, Any, str, str, str | None]] | None = None


def _load_entry_points() -> list[tuple[str, Any, str, str, str | None]]:
    """Import every entry-point plugin once per process, naming each failure once (the
    command line loads them for their commands, then again for the registry)."""
    global _loaded
    if _loaded is None:
        _loaded = []
        for ep in sorted(_entry_points(), key=lambda e: e.name):
            dist = ep.dist
            source = f"entry point of {dist.name} {dist.version}" if dist else "entry point"
            try:
                _loaded.append((ep.name, ep.load(), source, ep.value, None))
            except Exception as exc:  # any import failure: name the plugin, keep going
                _loaded.append((ep.name, None, source, ep.value, repr(exc)))
                _warn(f"plugin '{ep.name}' ({ep.value}) failed to load: {exc!r}; "
                      "other commands still work")
    return _loaded


def _plugin_manager(reg: Registry) -> pluggy.PluginManager:
    """A plugin manager holding every plugin that loaded; each is listed in ``reg``."""
    pm = pluggy.PluginManager(PROJECT)
    pm.add_hookspecs(PolarisHookSpec)
    found: list[tuple[str, Any, str]] = []
    for name, module, source, value, error in _load_entry_points():
        if error is not None:
            reg.plugins[name] = PluginInfo(name, source, value, error=error)
        else:
            found.append((name, module, source))
    found += [(n, p, "registered in code") for n, p in _manual.items()]
    for name, module, source in found:
        if pm.has_plugin(name):
            _warn(f"plugin name '{name}' is used twice; the second one is ignored")
            continue
        pm.register(module, name=name)
        mod_name = getattr(module, "__name__", type(module).__name__)
        reg.plugins[name] = PluginInfo(name, source, mod_name)
    return pm


def build_registry() -> Registry:
    """Load every entry-point plugin (and hand-registered ones) into a new registry."""
    reg = Registry()
    pm = _plugin_manager(reg)
    for impl in reversed(pm.hook.polaris_register.get_hookimpls()):
        reg._current = impl.plugin_name
        try:
            impl.function(registry=reg)
        except PolarisError:
            raise
        except Exception as exc:
            reg.plugins[impl.plugin_name].error = repr(exc)
            _warn(f"plugin '{impl.plugin_name}' failed to register: {exc!r}")
    reg._current = "<code>"
    return reg


def _name_of(item: Any) -> str:
    """The name typer gives a registered command or group: its own, else the function's
    with ``_`` as ``-`` (typer's rule)."""
    if getattr(item, "typer_instance", None) is not None:  # a group (app.add_typer)
        return item.name or item.typer_instance.info.name or ""
    return item.name or item.callback.__name__.lower().replace("_", "-")


def register_commands(app: typer.Typer) -> None:
    """Let every plugin add its commands to ``app`` (``polaris_register_commands``), in
    plugin-name order, after the core's.  A plugin that fails is named in a warning and
    the other commands still work; a command whose name is taken is dropped, so no
    plugin can replace a core command."""
    pm = _plugin_manager(Registry())
    for impl in reversed(pm.hook.polaris_register_commands.get_hookimpls()):
        lists = (app.registered_commands, app.registered_groups)
        sizes = [len(items) for items in lists]
        taken = {_name_of(item) for items in lists for item in items}
        try:
            impl.function(app=app)
        except Exception as exc:  # one plugin must not take the command line down
            for items, n in zip(lists, sizes, strict=True):
                del items[n:]
            _warn(f"plugin '{impl.plugin_name}' failed to add its commands: {exc!r}")
            continue
        for items, n in zip(lists, sizes, strict=True):
            added, items[n:] = items[n:], []
            for item in added:
                name = _name_of(item)
                if name in taken:
                    _warn(f"plugin '{impl.plugin_name}' adds command '{name}', which "
                          "polaris already has; the plugin's is ignored")
                    continue
                taken.add(name)
                items.append(item)


def get_registry() -> Registry:
    """The process-wide registry, built on first use."""
    global _registry
    if _registry is None:
        _registry = build_registry()
    return _registry
