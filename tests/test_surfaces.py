"""Surfaces as data: built-ins, user TOML, registered names, clear errors, and what they do."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from polaris_cli import plugins
from polaris_cli.errors import ConfigError, UnknownNameError
from polaris_cli.surfaces import builtin_names, load_surface, surface_names

GOOD = """
[surface]
name = "gym_mat"
description = "foam mat"
lateral_friction = 0.7
contact_stiffness_n_per_m = 5.0e3
contact_damping_ns_per_m = 300
[extra]
pile_depth_m = 0.02
"""


def test_builtins_load_and_differ():
    assert {"concrete", "carpet", "turf"} <= set(builtin_names())
    c, k, t = (load_surface(n) for n in ("concrete", "carpet", "turf"))
    assert c.contact_stiffness == 0.0  # rigid
    assert 0 < t.contact_stiffness < k.contact_stiffness  # turf the softest
    assert t.extra["pile_depth_m"] >= 0.04  # thesis 5.4: a 4-5 cm pile
    assert t.extra["pile_drag_ns_per_m"] > 0
    assert all(s.lateral_friction > 0 for s in (c, k, t))


def test_user_toml_by_path(tmp_path: Path):
    f = tmp_path / "mat.toml"
    f.write_text(GOOD)
    s = load_surface(str(f))
    assert s.name == "gym_mat" and s.lateral_friction == 0.7
    assert s.contact_stiffness == 5e3 and s.contact_damping == 300
    assert s.extra == {"pile_depth_m": 0.02}


def test_registered_surface(tmp_path: Path):
    f = tmp_path / "mat.toml"
    f.write_text(GOOD)

    class P:
        @plugins.hookimpl
        def polaris_register(self, registry):
            registry.add_surface("gym_mat", f, "foam")

    plugins.register_plugin(P(), "surface_fixture")
    try:
        assert "gym_mat" in surface_names()
        assert load_surface("gym_mat").contact_stiffness == 5e3
    finally:
        plugins.unregister_plugin("surface_fixture")


def test_unknown_name_lists_choices():
    with pytest.raises(UnknownNameError) as e:
        load_surface("lava")
    assert "concrete" in str(e.value) and "turf" in str(e.value)


@pytest.mark.parametrize("text,key", [
    ("[surface\nname=1", None),  # malformed TOML
    ("name = 'x'", "surface"),  # no [surface] table
    ("[surface]\nname='x'", "surface.lateral_friction"),
    ("[surface]\nlateral_friction = 'high'", "surface.lateral_friction"),
    ("[surface]\nlateral_friction = -1", "surface.lateral_friction"),
    ("[surface]\nlateral_friction = 1\nbounciness = 2", "surface.bounciness"),
    ("[surface]\nlateral_friction = 1\ncontact_stiffness_n_per_m = 1e4",
     "surface.contact_damping_ns_per_m"),
    ("[surface]\nlateral_friction = 1\nrestitution = 2", "surface.restitution"),
    ("[surface]\nlateral_friction = 1\n[extra]\ndepth = 'deep'", "extra.depth"),
])
def test_malformed_files_name_file_and_key(tmp_path: Path, text: str, key: str | None):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_surface(f)
    msg = str(e.value)
    assert str(f) in msg
    if key:
        assert f"[{key}]" in msg
    assert ";" in msg  # problem; fix


def test_missing_file_is_a_config_error(tmp_path: Path):
    with pytest.raises(ConfigError):
        load_surface(tmp_path / "nope.toml")


def test_surfaces_act_in_pybullet(polaris_spec):
    """Standing sinkage: rigid concrete ~0, carpet about a millimetre, turf deeper."""
    pytest.importorskip("pybullet")
    from polaris_cli.backends.pybullet import PybulletBackend
    from polaris_cli.control import ControlLoop
    from polaris_cli.gait import SingleStepEngine

    sink = {}
    for name in ("concrete", "carpet", "turf"):
        be = PybulletBackend()
        be.reset(polaris_spec, load_surface(name), 0)
        gait = SingleStepEngine(polaris_spec)
        gait.walking = False
        ControlLoop(be, polaris_spec, gait).run(0.8)
        sink[name] = -float(np.mean(be.sole_positions()[:, 2]))
        be.close()
    assert sink["concrete"] < 0.0005
    assert 0.0005 < sink["carpet"] < 0.003
    assert sink["carpet"] < sink["turf"] < 0.01
