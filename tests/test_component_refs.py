"""ComponentSpec's lazy ``"package.module:attr"`` config and factory references."""

from __future__ import annotations

import sys

import pytest

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec, Registry
from autobiopsy.errors import PluginError

FAKES = "tests.fakes"


def test_references_resolve_on_first_use_only() -> None:
    sys.modules.pop("tests._lazy_target", None)
    spec = ComponentSpec("detector", "lazy", config="tests._lazy_target:LazyConfig",
                         factory="tests._lazy_target:LazyDetector")
    assert not spec.resolved
    assert "tests._lazy_target" not in sys.modules
    assert spec.config_ref == "tests._lazy_target:LazyConfig"
    cfg = spec.config
    assert cfg.__name__ == "LazyConfig" and "tests._lazy_target" in sys.modules
    assert spec.config is cfg  # cached
    assert spec.factory.__name__ == "LazyDetector"
    assert spec.resolved


def test_registry_creates_from_references() -> None:
    class Plugin:
        @hookimpl
        def autobiopsy_components(self) -> list[ComponentSpec]:
            return [ComponentSpec("detector", "lazy", config="tests._lazy_target:LazyConfig",
                                  factory="tests._lazy_target:LazyDetector")]

    reg = Registry(plugins=[Plugin()], autoload=False)
    det = reg.create("detector", "lazy", threshold=0.25)
    assert type(det).__name__ == "LazyDetector" and det.config.threshold == 0.25


def test_eager_and_lazy_specs_are_equal_when_they_name_the_same_objects() -> None:
    from tests._lazy_target import LazyConfig, LazyDetector

    eager = ComponentSpec("detector", "lazy", LazyConfig, LazyDetector)
    lazy = ComponentSpec("detector", "lazy", "tests._lazy_target:LazyConfig",
                         "tests._lazy_target:LazyDetector")
    assert eager == lazy and hash(eager) == hash(lazy)
    assert eager.factory_ref == "tests._lazy_target:LazyDetector"


def test_a_malformed_reference_is_refused_when_declared() -> None:
    with pytest.raises(PluginError, match=r"detector 'x': factory 'no colon' is not a"):
        ComponentSpec("detector", "x", config="tests._lazy_target:LazyConfig",
                      factory="no colon")


def test_an_unimportable_reference_names_the_component_and_plugin() -> None:
    class Broken:
        @hookimpl
        def autobiopsy_components(self) -> list[ComponentSpec]:
            return [ComponentSpec("detector", "ghost", config="tests._lazy_target:LazyConfig",
                                  factory="tests._no_such_module:Ghost")]

    reg = Registry(plugins=[Broken()], autoload=False)
    assert reg.names("detector") == ["ghost"]  # listing does not import it
    with pytest.raises(PluginError, match=r"detector 'ghost' \(plugin 'Broken-0'\): cannot "
                                          r"import its factory 'tests._no_such_module:Ghost'"
                                          r": ModuleNotFoundError"):
        reg.create("detector", "ghost")


def test_a_reference_to_a_non_model_config_is_refused() -> None:
    spec = ComponentSpec("detector", "x", config="tests._lazy_target:LazyDetector",
                         factory="tests._lazy_target:LazyDetector")
    with pytest.raises(PluginError, match="not a pydantic model class"):
        _ = spec.config


def test_specs_are_immutable() -> None:
    spec = ComponentSpec("detector", "x", "tests._lazy_target:LazyConfig",
                         "tests._lazy_target:LazyDetector")
    with pytest.raises(AttributeError, match="immutable"):
        spec.name = "y"  # type: ignore[misc]


def test_specs_pickle_and_copy_keeping_references_lazy() -> None:
    import copy
    import pickle

    from tests._lazy_target import LazyConfig

    lazy = ComponentSpec("detector", "x", "tests._lazy_target:LazyConfig",
                         "tests._lazy_target:LazyDetector", "s")
    again = pickle.loads(pickle.dumps(lazy))
    assert again == lazy and not again.resolved
    eager = ComponentSpec("detector", "x", LazyConfig, "tests._lazy_target:LazyDetector")
    assert copy.deepcopy(eager) == eager and copy.copy(eager).config is LazyConfig


def test_a_config_that_cannot_be_imported_is_a_profile_problem_at_its_line(tmp_path) -> None:
    from autobiopsy.errors import ConfigError
    from autobiopsy.profiles import load_profile

    class Broken:
        @hookimpl
        def autobiopsy_components(self) -> list[ComponentSpec]:
            return [ComponentSpec("detector", "ghost", config="tests._no_such_module:Cfg",
                                  factory="tests._no_such_module:Ghost")]

    reg = Registry(plugins=[Broken()], autoload=False)
    path = tmp_path / "p.yaml"
    path.write_text("stages:\n  detector:\n    plugin: ghost\n")
    with pytest.raises(ConfigError) as info:
        load_profile(path, reg)
    [problem] = info.value.problems
    assert problem.startswith(f"{path}:3: stages.detector.plugin: detector 'ghost' (plugin "
                              f"'Broken-0'): cannot import its config 'tests._no_such_module:Cfg'")
