"""pytest fixtures for plugin authors: ``pytest_plugins = ["autobiopsy.testing.fixtures"]``."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest

from autobiopsy import components
from autobiopsy.components import Registry


@pytest.fixture
def isolated_registry() -> Iterator[Callable[..., Registry]]:
    """A factory for registries that load no entry points but the given plugins:
    ``reg = isolated_registry(my_plugin_module)``. The process-wide registry is restored
    afterwards."""
    saved = components._default

    def make(*plugins: Any, builtins: bool = False) -> Registry:
        reg = Registry(plugins=plugins, autoload=builtins)
        components._default = reg
        return reg

    yield make
    components._default = saved
