"""Loading profiles: YAML with line numbers, ``extends:`` merging, and validation of the
profile schema and of every slot's parameters by its plugin's Config.

Every problem is reported at once, as ``FILE:LINE: dotted.key: message``.
"""

from __future__ import annotations

import copy
import typing
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from autobiopsy.components import KINDS, Registry, default_registry, slot_path, suggest
from autobiopsy.errors import ConfigError, PluginError
from autobiopsy.profiles.schema import Profile, profile_model
from autobiopsy.profiles.yamlsource import Key, Origin, SourceMap, load_yaml, parse_yaml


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


BUNDLED_PROFILES = Path(__file__).resolve().parents[2] / "profiles"
"""The profiles shipped with autobiopsy (``sim-base.yaml``, ``sim-impedance.yaml``, ...)."""


def extends_candidates(ref: str, current: Path) -> list[Path]:
    """Where ``extends: ref`` in the profile ``current`` is looked for, in order: next to
    ``current``, then in the bundled :data:`BUNDLED_PROFILES`; each as written, then with
    ``.yaml`` added when ``ref`` has no suffix. An absolute ``ref`` is only itself."""
    given = Path(ref)
    bases = [given] if given.is_absolute() else [current.parent / given, BUNDLED_PROFILES / given]
    out: list[Path] = []
    for base in bases:
        for cand in (base, base.with_name(base.name + ".yaml")) if not base.suffix else (base,):
            if cand not in out:
                out.append(cand)
    return out


def load_raw(path: str | Path, _seen: tuple[Path, ...] = ()) -> tuple[dict[str, Any], SourceMap]:
    """The merged profile data (``extends:`` applied) and where each value came from.

    Raises :class:`ConfigError` for an empty file, a file that is not a mapping, a cycle of
    ``extends:``, or a parent found in none of the places :func:`extends_candidates` lists.
    """
    file = Path(path)
    data, smap = load_yaml(file)
    if data is None or data == {}:
        raise ConfigError([f"{file}:1: (profile): the profile is empty; a profile selects "
                           "at least one plugin (see profiles/sim-impedance.yaml)"])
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
    if not isinstance(parent_ref, str) or not parent_ref.strip():
        raise ConfigError([f"{where}: extends: must be a file name"])
    candidates = extends_candidates(parent_ref, file)
    parent_path = next((c for c in candidates if c.is_file()), None)
    if parent_path is None:
        looked = ", ".join(str(c) for c in candidates)
        raise ConfigError([f"{where}: extends: no such profile {parent_ref!r} "
                           f"(looked for {looked})"])
    base, base_map = load_raw(parent_path, (*_seen, resolved))
    merged = _merge(base, data, base_map, smap, ())
    top = smap.origins.get(())
    if top is not None:
        base_map.origins[()] = top
    return merged, base_map


@dataclass(frozen=True)
class Override:
    """One command-line override of a profile key, applied after ``extends:`` merging.

    Attributes:
        key: dotted path of the key (``stages.detector.params.delta_px``).
        value: the new value (plain data: a scalar, list or mapping). A mapping is merged
            into the mapping already there, as ``extends:`` merges; a slot whose ``plugin``
            changes is replaced whole; anything else replaces the value.
        place: how errors name where the value came from (``--set``, ``--seed``).
    """

    key: str
    value: Any
    place: str = "--set"


def parse_override(text: str, place: str = "--set") -> Override:
    """``dotted.key=VALUE`` as an :class:`Override`; VALUE is read as a YAML scalar or flow
    collection (``3``, ``0.5``, ``true``, ``null``, ``[0.1, 0.2]``, ``{plugin: fake}``).

    Raises :class:`ConfigError` naming ``place`` for a malformed argument."""
    key, eq, value_text = text.partition("=")
    key = key.strip()
    if not eq or not key:
        raise ConfigError([f"{place}: {text!r}: expected dotted.key=VALUE"])
    parts = key.split(".")
    if any(not p.strip() for p in parts):
        raise ConfigError([f"{place}: {key}: empty name in the dotted key"])
    try:
        value, _ = parse_yaml(value_text, place)
    except ConfigError as exc:
        detail = "; ".join(p.partition(": ")[2] for p in exc.problems)
        raise ConfigError([f"{place}: {key}: {detail}"]) from None
    return Override(".".join(p.strip() for p in parts), value, place)


def apply_overrides(data: dict[str, Any], smap: SourceMap,
                    overrides: Iterable[str | Override]) -> dict[str, Any]:
    """``data`` with each override applied in order (merged as ``extends:`` merges); ``smap``
    is updated so that problems in an overridden value name its place (``--set``).

    Raises :class:`ConfigError` listing every malformed override, and every one whose path
    runs through a value that is not a mapping."""
    problems: list[str] = []
    for item in overrides:
        try:
            ov = item if isinstance(item, Override) else parse_override(item)
        except ConfigError as exc:
            problems.extend(exc.problems)
            continue
        path = tuple(ov.key.split("."))
        origin = Origin(ov.place, 0, label=ov.place)
        over_map = SourceMap({path: origin})
        node: Any = data
        new_from, blocked = len(path), ""
        for n, part in enumerate(path[:-1]):
            node = node.get(part)
            if node is None:
                new_from = n
                break
            if not isinstance(node, dict):
                what = "a list: set it whole" if isinstance(node, list) else "not a mapping"
                blocked = f"{ov.place}: {ov.key}: {'.'.join(path[: n + 1])} is {what}"
                break
        if blocked:
            problems.append(blocked)
            continue
        # Keys of a new branch were written by this override too.
        over_map.origins.update({path[: m + 1]: origin for m in range(new_from, len(path))})
        over: Any = ov.value
        for part in reversed(path):
            over = {part: over}
        data = _merge(data, over, smap, over_map, ())
    if problems:
        raise ConfigError(problems)
    return data


def _where(smap: SourceMap, loc: tuple[Any, ...], fallback: str) -> str:
    key = tuple(str(p) for p in loc)
    origin = smap.find(key)
    return str(origin) if origin is not None else fallback


def _model_at(model: type[BaseModel], loc: Sequence[str]) -> type[BaseModel] | None:
    """The pydantic model that validates the mapping at ``loc`` inside ``model`` (through
    optional, union and list fields), or None when ``loc`` leaves the models."""
    current: type[BaseModel] | None = model
    for part in loc:
        if current is None:
            return None
        info = current.model_fields.get(part)
        if info is None:
            if not part.isdigit():
                return None
            continue  # a list index: the element model is already current
        current = _model_in(info.annotation)
    return current


def _model_in(annotation: Any) -> type[BaseModel] | None:
    """The first pydantic model inside a field annotation (``Slot | None``, ``list[Slot]``)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        found = _model_in(arg)
        if found is not None:
            return found
    return None


def _unknown_key(key: str, model: type[BaseModel] | None) -> str:
    """``unknown key`` with a difflib suggestion among the keys ``model`` accepts, or the list
    of valid keys when none is close."""
    if model is None:
        return "unknown key"
    names = list(model.model_fields)
    hint = suggest(key, names)
    if hint:
        return "unknown key" + hint
    return "unknown key; valid keys: " + (", ".join(names) or "none")


def _format_errors(exc: ValidationError, smap: SourceMap, prefix: tuple[str, ...],
                   fallback: str, model: type[BaseModel] | None = None) -> list[str]:
    """One ``PLACE: dotted.key: message`` per pydantic error of ``exc``, raised by ``model``
    (the profile model when not given and ``prefix`` is empty) on the data at ``prefix``.
    An unknown key comes with "did you mean" the closest valid key."""
    if model is None and not prefix:
        model = profile_model()
    out = []
    for err in exc.errors():
        rel = tuple(str(p) for p in err["loc"])
        loc = (*prefix, *rel)
        dotted = ".".join(loc) or "(profile)"
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            parent = _model_at(model, rel[:-1]) if model is not None else None
            msg = _unknown_key(rel[-1], parent)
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
        profile: Profile | None = profile_model().model_validate(data)
    except ValidationError as exc:
        problems.extend(_format_errors(exc, smap, (), file))
        profile = None
    # Validate each slot's params with its plugin's Config, even when the schema failed
    # elsewhere, so that every problem is reported at once.
    for path, kind, slot in _slots(data):
        dotted = ".".join(path)
        try:
            comp = reg.get(kind, slot["plugin"])
        except PluginError as exc:
            problems.append(f"{_where(smap, (*path, 'plugin'), file)}: {dotted}.plugin: {exc}")
            continue
        params = slot.get("params") or {}
        if not isinstance(params, dict):
            problems.append(f"{_where(smap, (*path, 'params'), file)}: {dotted}.params: "
                            "must be a mapping")
            continue
        try:
            config = comp.spec.config  # a "module:attr" reference is imported here
        except PluginError as exc:
            problems.append(f"{_where(smap, (*path, 'plugin'), file)}: {dotted}.plugin: {exc}")
            continue
        try:
            config.model_validate(params)
        except ValidationError as exc:
            problems.extend(_format_errors(exc, smap, (*path, "params"), file, config))
    if profile is not None and profile.calibration is not None:
        problems.extend(_calibration_problems(profile.calibration, smap, file))
    if problems:
        return None, sorted(set(problems), key=_line_key)
    return profile, []


def _calibration_problems(ref: str, smap: SourceMap, file: str) -> list[str]:
    """The problems of the calibration file ``calibration: ref`` names (none when it reads)."""
    from autobiopsy.calibration import file as calfile

    try:
        calfile.read(calfile.resolve(ref, file))
    except ConfigError as exc:
        where = _where(smap, ("calibration",), file)
        return [f"{where}: calibration: {p}" for p in exc.problems]
    return []


def _line_key(problem: str) -> tuple[str, int, str]:
    head, _, rest = problem.partition(": ")
    file, _, line = head.rpartition(":")
    return (file, int(line) if line.isdigit() else 0, rest)


def _slots(data: dict[str, Any]) -> list[tuple[tuple[str, ...], str, dict[str, Any]]]:
    """Every slot written in the profile data with a plugin name: (path, kind, slot mapping),
    for the kinds of :data:`~autobiopsy.components.KINDS` (a list slot gives one entry per
    item, its index in the path). Unknown slot names are left to the schema check, which
    reports them."""
    out: list[tuple[tuple[str, ...], str, dict[str, Any]]] = []
    for kind, info in KINDS.items():
        holder = data.get(info.section) if info.section else data
        if not isinstance(holder, dict) or kind not in holder:
            continue
        path = slot_path(kind)
        value = holder[kind]
        items = (list(enumerate(value)) if info.many and isinstance(value, list)
                 else [(None, value)])
        for i, slot in items:
            if isinstance(slot, dict) and isinstance(slot.get("plugin"), str):
                out.append((path if i is None else (*path, str(i)), kind, slot))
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


def load_profile(path: str | Path, registry: Registry | None = None,
                 overrides: Iterable[str | Override] = ()) -> Profile:
    """Load, merge (``extends:``) and validate a profile; raises :class:`ConfigError` with
    every problem.

    Args:
        path: a profile file, or the name of one in ``profiles/`` (``sim-impedance``).
        registry: the plugins to validate against (default: the installed ones).
        overrides: ``dotted.key=VALUE`` strings (or :class:`Override`) applied in order after
            ``extends:`` merging, as ``autobiopsy run --set`` does; validated like the file,
            their problems named by their place (``--set: seed: ...``).
    """
    file = find_profile(path)
    data, smap = load_raw(file)
    data = apply_overrides(data, smap, overrides)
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
