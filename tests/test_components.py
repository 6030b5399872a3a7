"""Plugin discovery, creation, and the public API."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import autobiopsy
from autobiopsy.components import KINDS, ComponentSpec, Registry
from autobiopsy.errors import ConfigError, PluginError
from autobiopsy.hookspecs import hookimpl
from tests import fakes

ROOT = Path(__file__).resolve().parents[1]


def test_create_validates_params(registry):
    det = autobiopsy.create("detector", "fake", fail_after=2)
    assert det.config.fail_after == 2
    with pytest.raises(ConfigError, match="fial"):
        autobiopsy.create("detector", "fake", fial=True)
    with pytest.raises(PluginError, match=r"installed: .*fake"):
        autobiopsy.create("detector", "nope")
    with pytest.raises(PluginError, match="unknown kind"):
        autobiopsy.create("detectr", "fake")


def test_builtin_plugins_come_through_entry_points():
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    declared = set(pyproject["project"]["entry-points"]["autobiopsy.plugins"])
    reg = Registry()
    loaded = {name for name, _ in reg.pm.list_name_plugin()}
    assert declared <= loaded
    builtin = [c for c in reg.components() if c.distribution == "autobiopsy"]
    assert builtin, "no built-in component registered through the entry points"
    assert {c.plugin for c in builtin} <= declared


def test_conflicting_component_is_rejected():
    class Dup:
        @hookimpl
        def autobiopsy_components(self):
            return [ComponentSpec(kind="detector", name="fake", config=fakes.FakeConfig,
                                  factory=fakes.FakeDetector)]

    with pytest.raises(PluginError, match="provided by both"):
        Registry(plugins=[fakes, Dup()], autoload=False)


def test_unknown_kind_and_bad_spec_are_rejected():
    class BadKind:
        @hookimpl
        def autobiopsy_components(self):
            return [ComponentSpec(kind="gripper", name="x", config=fakes.FakeConfig,
                                  factory=fakes.FakeDetector)]

    class NotASpec:
        @hookimpl
        def autobiopsy_components(self):
            return [{"kind": "detector"}]

    with pytest.raises(PluginError, match="unknown kind 'gripper'"):
        Registry(plugins=[BadKind()], autoload=False)
    with pytest.raises(PluginError, match="not a ComponentSpec"):
        Registry(plugins=[NotASpec()], autoload=False)


def test_factory_must_return_the_kinds_base_class():
    class Wrong:
        @hookimpl
        def autobiopsy_components(self):
            return [ComponentSpec(kind="clusterer", name="wrong", config=fakes.FakeConfig,
                                  factory=fakes.FakeDetector)]

    reg = Registry(plugins=[Wrong()], autoload=False)
    with pytest.raises(PluginError, match="not a Clusterer"):
        reg.create("clusterer", "wrong")


def test_disable_autoload_keeps_builtins_only():
    code = ("from autobiopsy.components import Registry; r = Registry(); "
            "print(sorted({c.distribution for c in r.components()}))")
    env_off = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             env={"AUTOBIOPSY_DISABLE_PLUGIN_AUTOLOAD": "1", "PATH": ""},
                             check=True)
    env_on = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            env={"PATH": ""}, check=True)
    assert "autobiopsy-example-plugin" not in env_off.stdout
    assert "'autobiopsy'" in env_off.stdout
    assert "autobiopsy-example-plugin" in env_on.stdout


def test_blocking_a_plugin_by_name():
    reg = Registry(blocked=["blobs"])
    assert "blobs" not in reg.names("detector")


def test_every_kind_has_a_base_class_and_summary():
    for name, info in KINDS.items():
        assert info.name == name and info.summary
        assert isinstance(info.base, type)


def test_isolated_registry_fixture(isolated_registry):
    reg = isolated_registry(fakes)
    assert reg.names("detector") == ["fake"]
    assert autobiopsy.create("detector", "fake").config.fail is False
