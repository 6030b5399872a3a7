"""YAML with provenance: every value's file and line, keyed by its dotted path.

PyYAML's composer gives each node a start mark; we keep them so that a validation error can be
reported as ``FILE:LINE: dotted.key: message``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from autobiopsy.errors import ConfigError

Key = tuple[str, ...]


@dataclass(frozen=True)
class Origin:
    """Where a value was written: file path and 1-based line."""

    file: str
    line: int

    def __str__(self) -> str:
        return f"{self.file}:{self.line}"


@dataclass
class SourceMap:
    """Origins of every mapping key and value, by dotted path (tuple of keys/indices)."""

    origins: dict[Key, Origin] = field(default_factory=dict)

    def find(self, path: Key) -> Origin | None:
        """Origin of ``path`` or of its nearest written ancestor."""
        for n in range(len(path), -1, -1):
            hit = self.origins.get(path[:n])
            if hit is not None:
                return hit
        return None

    def update(self, other: SourceMap, prefix: Key = ()) -> None:
        """Take ``other``'s origins (under ``prefix``), overriding ours."""
        for k, v in other.origins.items():
            self.origins[prefix + k] = v

    def drop(self, prefix: Key) -> None:
        """Forget the origins at and below ``prefix``."""
        for k in [k for k in self.origins if k[: len(prefix)] == prefix]:
            del self.origins[k]


def _construct(node: yaml.Node, path: Key, file: str, smap: SourceMap) -> Any:
    smap.origins[path] = Origin(file, node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        out: dict[str, Any] = {}
        for key_node, value_node in node.value:
            key_txt = str(_scalar(key_node))
            if key_txt in out:
                raise ConfigError([f"{file}:{key_node.start_mark.line + 1}: "
                                   f"{'.'.join((*path, key_txt))}: duplicate key"])
            sub = (*path, key_txt)
            out[key_txt] = _construct(value_node, sub, file, smap)
            smap.origins[sub] = Origin(file, key_node.start_mark.line + 1)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_construct(n, (*path, str(i)), file, smap) for i, n in enumerate(node.value)]
    return _scalar(node)


def _scalar(node: yaml.Node) -> Any:
    return yaml.SafeLoader("").construct_object(node, deep=True)


def load_yaml(path: Path) -> tuple[Any, SourceMap]:
    """Parse ``path`` into plain Python data and its :class:`SourceMap`.

    Raises :class:`ConfigError` naming the file and line for unreadable or malformed YAML.
    """
    file = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError([f"{file}: no such profile"]) from None
    except OSError as exc:
        raise ConfigError([f"{file}: cannot read: {exc.strerror}"]) from None
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else 1
        raise ConfigError([f"{file}:{line}: invalid YAML: {exc.problem or exc}"]) from None
    smap = SourceMap()
    if node is None:
        return {}, smap
    return _construct(node, (), file, smap), smap
