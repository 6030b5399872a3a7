"""Loading profiles: YAML with line numbers, ``extends:`` merging, and validation of the
profile schema and of every slot's parameters by its plugin's Config.

Every problem is reported at once, as ``FILE:LINE: dotted.key: message``.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from autobiopsy.components import Registry, default_registry
from autobiopsy.errors import ConfigError, PluginError
from autobiopsy.profiles.schema import Profile
from autobiopsy.profiles.yamlsource import Key, SourceMap, load_yaml


def _merge(base: Any, over: Any, smap: SourceMap, over_map: SourceMap, path: Key) -> Any:
    """Deep-merge ``over`` onto ``base``; a slot whose plugin changes is replaced whole."""
    if isinstance(base, dict) and isinstance(over, dict):
        if "plugin" in over and base.get("plugin") not in (None, over["plugin"]):
            smap.drop(path)
            smap.update(_sub(over_map, path), path)
            return copy.deepcopy(over)
        out = dict(base)
        for key, value in over.items():
            sub = (*path, key)
            if key in out:
                out[key] = _merge(out[key], value, smap, over_map, sub)
            else:
                out[key] = copy.deepcopy(value)
                smap.update(_sub(over_map, sub), sub)
        origin = over_map.origins.get(path)
        if origin is not None and path:
            smap.origins[path] = origin
        return out
    smap.drop(path)
    smap.update(_sub(over_map, path), path)
    return copy.deepcopy(over)


def _sub(smap: SourceMap, prefix: Key) -> SourceMap:
    out = SourceMap()
    n = len(prefix)
    out.origins = {k[n:]: v for k, v in smap.origins.items() if k[:n] == prefix}
    return out


def _resolve_extends(ref: str, current: Path) -> Path:
    candidate = Path(ref)
    if not candidate.is_absolute():
        candidate = current.parent / candidate
    if candidate.suffix == "" and not candidate.exists():
        candidate = candidate.with_suffix(".yaml")
    return candidate


def load_raw(path: str | Path, _seen: tuple[Path, ...] = ()) -> tuple[dict[str, Any], SourceMap]:
    """The merged profile data (``extends:`` applied) and where each value came from."""
    file = Path(path)
    data, smap = load_yaml(file)
    if not isinstance(data, dict):
        raise ConfigError([f"{file}:1: (profile): a profile must be a mapping of keys"])
    resolved = file.resolve()
    if resolved in _seen:
        chain = " -> ".join(str(p) for p in (*_seen, resolved))
        raise ConfigError([f"{file}:1: extends: cycle: {chain}"])
    parent_ref = data.pop("extends", None)
    if parent_ref is None:
        return data, smap
    line = smap.origins.get(("extends",))
    where = f"{line}" if line else str(file)
    if not isinstance(parent_ref, str):
        raise ConfigError([f"{where}: extends: must be a file name"])
    parent_path = _resolve_extends(parent_ref, file)
    if not parent_path.exists():
        raise ConfigError([f"{where}: extends: no such profile {parent_ref!r} "
                           f"(looked for {parent_path})"])
    base, base_map = load_raw(parent_path, (*_seen, resolved))
    merged = _merge(base, data, base_map, smap, ())
    top = smap.origins.get(())
    if top is not None:
        base_map.origins[()] = top
    return merged, base_map


def _where(smap: SourceMap, loc: tuple[Any, ...], fallback: str) -> str:
    key = tuple(str(p) for p in loc)
    origin = smap.find(key)
    return str(origin) if origin is not None else fallback


def _format_errors(exc: ValidationError, smap: SourceMap, prefix: tuple[str, ...],
                   fallback: str) -> list[str]:
    out = []
    for err in exc.errors():
        loc = (*prefix, *(str(p) for p in err["loc"]))
        dotted = ".".join(loc) or "(profile)"
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        elif err["type"] == "missing":
            msg = "required key is missing"
        out.append(f"{_where(smap, loc, fallback)}: {dotted}: {msg}")
    return out


def validate_data(data: dict[str, Any], smap: SourceMap, file: str,
                  registry: Registry | None = None) -> tuple[Profile | None, list[str]]:
    """Validate merged profile data; returns the profile (None if invalid) and the problems."""
    reg = registry if registry is not None else default_registry()
    problems: list[str] = []
    try:
        profile = Profile.model_validate(data)
    except ValidationError as exc:
        problems.extend(_format_errors(exc, smap, (), file))
        profile = None
    # Validate each slot's params with its plugin's Config, even when the schema failed
    # elsewhere, so that every problem is reported at once.
    for path, slot in _slots(data):
        dotted = ".".join(path)
        try:
            comp = reg.get(path[-1], slot["plugin"])
        except PluginError as exc:
            problems.append(f"{_where(smap, (*path, 'plugin'), file)}: {dotted}.plugin: {exc}")
            continue
        params = slot.get("params") or {}
        if not isinstance(params, dict):
            problems.append(f"{_where(smap, (*path, 'params'), file)}: {dotted}.params: "
                            "must be a mapping")
            continue
        try:
            comp.spec.config.model_validate(params)
        except ValidationError as exc:
            problems.extend(_format_errors(exc, smap, (*path, "params"), file))
    if problems:
        return None, sorted(set(problems), key=_line_key)
    return profile, []


def _line_key(problem: str) -> tuple[str, int, str]:
    head, _, rest = problem.partition(": ")
    file, _, line = head.rpartition(":")
    return (file, int(line) if line.isdigit() else 0, rest)


def _slots(data: dict[str, Any]) -> list[tuple[tuple[str, ...], dict[str, Any]]]:
    """Every slot written in the profile data with a plugin name: (path, slot mapping).
    Unknown slot names are left to the schema check, which reports them."""
    from autobiopsy.profiles.schema import Devices, Stages

    out: list[tuple[tuple[str, ...], dict[str, Any]]] = []
    candidates: list[tuple[tuple[str, ...], Any]] = [(("world",), data.get("world"))]
    for section, model in (("devices", Devices), ("stages", Stages)):
        group = data.get(section)
        if isinstance(group, dict):
            candidates += [((section, k), v) for k, v in group.items() if k in model.model_fields]
    for path, slot in candidates:
        if isinstance(slot, dict) and isinstance(slot.get("plugin"), str):
            out.append((path, slot))
    return out


def find_profile(ref: str | Path) -> Path:
    """A profile path: as given, or by name in ``profiles/`` (``sim-impedance``)."""
    path = Path(ref)
    if path.exists():
        return path
    for base in (Path.cwd() / "profiles", Path(__file__).resolve().parents[2] / "profiles"):
        for cand in (base / str(ref), base / f"{ref}.yaml"):
            if cand.exists():
                return cand
    return path


def load_profile(path: str | Path, registry: Registry | None = None) -> Profile:
    """Load, merge and validate a profile; raises :class:`ConfigError` with every problem."""
    file = find_profile(path)
    data, smap = load_raw(file)
    profile, problems = validate_data(data, smap, str(file), registry)
    if problems or profile is None:
        raise ConfigError(problems)
    updates: dict[str, Any] = {"source": str(file)}
    if not profile.name:
        updates["name"] = file.stem
    return profile.model_copy(update=updates)


def validate_files(paths: list[str | Path], registry: Registry | None = None) -> list[str]:
    """Every problem in every profile (empty when all are valid)."""
    problems: list[str] = []
    for p in paths:
        try:
            load_profile(p, registry)
        except ConfigError as exc:
            problems.extend(exc.problems)
    return problems
