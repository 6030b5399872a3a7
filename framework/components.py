"""Component registry: discovery of plugins through pluggy and entry points, and creation of
configured components.

Kinds are the profile's slot names. Built-in plugins are registered through the same
entry-point group (``autobiopsy.plugins``) as third-party ones. With
``AUTOBIOPSY_DISABLE_PLUGIN_AUTOLOAD=1`` only the entry points of the ``autobiopsy``
distribution itself are loaded; third-party plugins must then be registered explicitly
(``Registry(plugins=[...])``), as pytest does with ``-p``.
"""

from __future__ import annotations

import difflib
import importlib
import importlib.metadata as md
import logging
import os
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, Literal

import pluggy
from pydantic import BaseModel, ValidationError

from autobiopsy import devices, hookspecs, stages
from autobiopsy.context import BuildContext
from autobiopsy.errors import ConfigError, PluginError

ENTRY_POINT_GROUP = "autobiopsy.plugins"
DISABLE_ENV = "AUTOBIOPSY_DISABLE_PLUGIN_AUTOLOAD"
DISTRIBUTION = "autobiopsy"

log = logging.getLogger("autobiopsy.plugins")


@dataclass(frozen=True)
class KindInfo:
    """A component kind: the one place a kind is declared.

    Everything else is derived from :data:`KINDS`: the profile's ``devices``/``stages``
    models and its top-level slots (:func:`autobiopsy.profiles.schema.profile_model`), the
    JSON Schema, the rig the engine builds, and the conformance kit's per-kind checks.

    Attributes:
        name: the kind, also the slot name in a profile (``detector``).
        section: ``devices`` or ``stages`` (the profile section holding the slot), or ``""``
            for a top-level slot (``world``).
        base: the abstract base class every component of the kind is an instance of.
        summary: one line for ``autobiopsy plugins`` and the schema.
        many: the slot may hold a list of components (each result names its component).
    """

    name: str
    section: Literal["devices", "stages", ""]
    base: type
    summary: str
    many: bool = False


KINDS: dict[str, KindInfo] = {
    k.name: k
    for k in [
        KindInfo("world", "", devices.World, "shared simulated world (simulation only)"),
        KindInfo("arm", "devices", devices.Arm, "robot arm with the tool on its flange"),
        KindInfo("camera", "devices", devices.DepthCamera, "RGB-D camera"),
        KindInfo("ultrasound", "devices", devices.UltrasoundSource, "B-mode image source"),
        KindInfo("needle_driver", "devices", devices.NeedleDriver, "2-DOF needle guide"),
        KindInfo("keypoints", "stages", stages.KeypointDetector, "landmarks in RGB-D"),
        KindInfo("registration", "stages", stages.Registration, "atlas registration + ROI"),
        KindInfo("planner", "stages", stages.ScanPlanner, "scan path over the ROI"),
        KindInfo("controller", "stages", stages.Controller, "probe motion control"),
        KindInfo("detector", "stages", stages.LesionDetector, "lesions in a US frame"),
        KindInfo("clusterer", "stages", stages.Clusterer, "3-D points to lesions"),
        KindInfo("needle_planner", "stages", stages.NeedlePlanner, "needle plan per lesion"),
        KindInfo("evaluator", "stages", stages.Evaluator, "targeting error", many=True),
        KindInfo("calibration", "stages", stages.Calibrator,
                 "rig calibration (autobiopsy calibrate)", many=True),
    ]
}
"""Every component kind, in build order (top-level, then devices, then stages)."""


def slot_path(kind: str) -> tuple[str, ...]:
    """Where a kind's slot sits in a profile: ``("stages", "detector")``, ``("world",)``."""
    info = KINDS[kind]
    return (info.section, kind) if info.section else (kind,)


def suggest(word: str, choices: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest of ``choices``, or ``""``."""
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


Factory = Callable[[Any, BuildContext], Any]

_REF = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(\.[A-Za-z_]\w*)*$")


def resolve_ref(ref: str) -> Any:
    """The object a ``"package.module:attr"`` reference names (``attr`` may be dotted).

    Raises:
        ImportError: the module cannot be imported (as the import raised it).
        AttributeError: the module has no such attribute.
    """
    module_name, _, attr = ref.partition(":")
    obj: Any = importlib.import_module(module_name)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


class ComponentSpec:
    """What a plugin declares for one component.

    ``config`` and ``factory`` may be given as the objects themselves or, so that listing
    and validating plugins imports nothing heavy, as ``"package.module:attr"`` strings
    resolved (once) on first use of :attr:`config` / :attr:`factory`. A reference that
    cannot be imported raises :class:`~autobiopsy.errors.PluginError` naming the component
    and the plugin that declared it.

    Attributes:
        kind: profile slot kind (a key of :data:`KINDS`).
        name: unique within the kind, lowercase with dashes (``cht-cir``).
        config: pydantic model of the parameters; should forbid unknown keys. Its module
            should be light (pydantic, numpy, ``autobiopsy.model``): ``autobiopsy validate``
            imports it.
        factory: ``factory(config, context)`` returning an instance of the kind's base class;
            only :meth:`Registry.create` resolves it.
        summary: one line for ``autobiopsy plugins``.
    """

    __slots__ = ("_config", "_factory", "_plugin", "kind", "name", "summary")
    kind: str
    name: str
    summary: str
    _config: type[BaseModel] | str
    _factory: Factory | str
    _plugin: str

    def __init__(self, kind: str, name: str, config: type[BaseModel] | str,
                 factory: Factory | str, summary: str = "") -> None:
        for what, value in (("config", config), ("factory", factory)):
            if isinstance(value, str) and not _REF.match(value):
                raise PluginError(f"{kind} {name!r}: {what} {value!r} is not a "
                                  f"'package.module:attr' reference")
        object.__setattr__(self, "kind", kind)
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "summary", summary)
        object.__setattr__(self, "_config", config)
        object.__setattr__(self, "_factory", factory)
        object.__setattr__(self, "_plugin", "")

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"ComponentSpec is immutable (cannot set {name!r})")

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        # pickle and copy rebuild through __init__ (a reference stays a reference)
        return (_restore_spec, (self.kind, self.name, self._config, self._factory,
                                self.summary, self._plugin))

    def __repr__(self) -> str:
        return (f"ComponentSpec(kind={self.kind!r}, name={self.name!r}, "
                f"config={self.config_ref!r}, factory={self.factory_ref!r}, "
                f"summary={self.summary!r})")

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ComponentSpec):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def _key(self) -> tuple[str, str, str, str, str]:
        return (self.kind, self.name, self.config_ref, self.factory_ref, self.summary)

    @staticmethod
    def _ref_of(value: Any) -> str:
        if isinstance(value, str):
            return value
        module = getattr(value, "__module__", None) or "?"
        return f"{module}:{getattr(value, '__qualname__', None) or type(value).__qualname__}"

    @property
    def config_ref(self) -> str:
        """``"package.module:attr"`` of the Config (without importing it)."""
        return self._ref_of(self._config)

    @property
    def factory_ref(self) -> str:
        """``"package.module:attr"`` of the factory (without importing it)."""
        return self._ref_of(self._factory)

    @property
    def resolved(self) -> bool:
        """Whether both the config and the factory are objects (imported)."""
        return not isinstance(self._config, str) and not isinstance(self._factory, str)

    def _resolve(self, what: str, ref: str) -> Any:
        by = f" (plugin {self._plugin!r})" if self._plugin else ""
        try:
            return resolve_ref(ref)
        except Exception as exc:  # an optional dependency missing, a typo in the reference
            raise PluginError(f"{self.kind} {self.name!r}{by}: cannot import its {what} "
                              f"{ref!r}: {type(exc).__name__}: {exc}") from exc

    @property
    def config(self) -> type[BaseModel]:
        """The pydantic Config model (imported on first use)."""
        value = self._config
        if isinstance(value, str):
            value = self._resolve("config", value)
            if not (isinstance(value, type) and issubclass(value, BaseModel)):
                by = f" (plugin {self._plugin!r})" if self._plugin else ""
                raise PluginError(f"{self.kind} {self.name!r}{by}: config {self._config!r} "
                                  f"is {value!r}, not a pydantic model class")
            object.__setattr__(self, "_config", value)
        return value

    @property
    def factory(self) -> Factory:
        """``factory(config, context)`` (imported on first use)."""
        value = self._factory
        if isinstance(value, str):
            value = self._resolve("factory", value)
            if not callable(value):
                by = f" (plugin {self._plugin!r})" if self._plugin else ""
                raise PluginError(f"{self.kind} {self.name!r}{by}: factory "
                                  f"{self._factory!r} is {value!r}, not callable")
            object.__setattr__(self, "_factory", value)
        return value


def _restore_spec(kind: str, name: str, config: type[BaseModel] | str, factory: Factory | str,
                  summary: str, plugin: str) -> ComponentSpec:
    """A :class:`ComponentSpec` from its pickled fields (``__reduce__``)."""
    spec = ComponentSpec(kind, name, config, factory, summary)
    object.__setattr__(spec, "_plugin", plugin)
    return spec


@dataclass(frozen=True)
class Component:
    """A registered component: its spec and where it came from."""

    spec: ComponentSpec
    plugin: str
    distribution: str
    version: str


@dataclass
class Registry:
    """The plugin manager and the components its plugins declare.

    Args:
        plugins: extra plugin objects or modules to register (tests, scripts).
        autoload: load entry points (honours ``AUTOBIOPSY_DISABLE_PLUGIN_AUTOLOAD``).
        blocked: entry-point names not to load (like pytest's ``-p no:name``).
    """

    plugins: Iterable[Any] = ()
    autoload: bool = True
    blocked: Iterable[str] = ()
    pm: pluggy.PluginManager = field(init=False)
    _components: dict[tuple[str, str], Component] = field(init=False, default_factory=dict)
    _sources: dict[str, tuple[str, str]] = field(init=False, default_factory=dict)

    def __post_init__(self) -> None:
        self.pm = pluggy.PluginManager(hookspecs.PROJECT)
        self.pm.add_hookspecs(hookspecs)
        for name in self.blocked:
            self.pm.set_blocked(name)
        sources: dict[str, tuple[str, str]] = {}
        if self.autoload:
            third_party = os.environ.get(DISABLE_ENV, "").strip() not in ("1", "true", "yes")
            for ep in md.entry_points(group=ENTRY_POINT_GROUP):
                dist = ep.dist.name if ep.dist is not None else "?"
                if not third_party and dist != DISTRIBUTION:
                    continue
                if self.pm.is_blocked(ep.name) or self.pm.get_plugin(ep.name) is not None:
                    continue
                try:
                    module = ep.load()
                except Exception as exc:  # a broken plugin must not take the framework down
                    raise PluginError(f"plugin {ep.name!r} from {dist} failed to load: "
                                      f"{type(exc).__name__}: {exc}") from exc
                self.pm.register(module, name=ep.name)
                version = ep.dist.version if ep.dist is not None else "?"
                sources[ep.name] = (dist, version)
        for i, plugin in enumerate(self.plugins):
            name = getattr(plugin, "__name__", None) or f"{type(plugin).__name__}-{i}"
            if self.pm.get_plugin(name) is None and not self.pm.is_registered(plugin):
                self.pm.register(plugin, name=name)
            sources.setdefault(name, ("(registered)", ""))
        try:
            self.pm.check_pending()
        except pluggy.PluginValidationError as exc:
            # A hook implementation whose name matches no hook spec (a misspelt observer).
            name = self.pm.get_name(exc.plugin) or repr(exc.plugin)
            bad = [h for h in dir(exc.plugin) if h.startswith(f"{hookspecs.PROJECT}_")
                   and h not in self.hook_names()]
            hook = bad[0] if bad else "?"
            raise PluginError(f"plugin {name!r}: {hook!r} is not a hook"
                              f"{suggest(hook, self.hook_names())}; hooks: "
                              f"{', '.join(self.hook_names())}") from None
        self._sources = sources
        self._collect(sources)

    def hook_names(self) -> list[str]:
        """The hooks plugins may implement (from :mod:`autobiopsy.hookspecs`)."""
        return [n for n in dir(hookspecs) if n.startswith(f"{hookspecs.PROJECT}_")]

    def plugin_source(self, plugin_name: str) -> tuple[str, str]:
        """(distribution, version) a registered plugin came from."""
        return self._sources.get(plugin_name, ("?", "?"))

    def hook_implementations(self) -> list[tuple[str, str, str]]:
        """(hook, plugin, distribution) for every hook implementation, hooks in spec order."""
        rows = []
        for hook in self.hook_names():
            for impl in getattr(self.pm.hook, hook).get_hookimpls():
                rows.append((hook, impl.plugin_name, self.plugin_source(impl.plugin_name)[0]))
        return rows

    def _collect(self, sources: dict[str, tuple[str, str]]) -> None:
        """Ask every plugin for its components, through the hook, one plugin at a time so
        that each spec is attributed to the plugin (and distribution) that declared it."""
        self._components.clear()
        caller = self.pm.hook.autobiopsy_components
        plugins = [impl.plugin for impl in caller.get_hookimpls()]
        for plugin in plugins:
            name = self.pm.get_name(plugin) or repr(plugin)
            only = self.pm.subset_hook_caller("autobiopsy_components",
                                              [p for p in plugins if p is not plugin])
            try:
                results = only()
            except Exception as exc:
                raise PluginError(f"plugin {name!r}: autobiopsy_components() raised "
                                  f"{type(exc).__name__}: {exc}") from exc
            dist, version = sources.get(name, ("?", "?"))
            for specs in results:
                for spec in specs or []:
                    self._add(spec, name, dist, version)

    def _add(self, spec: ComponentSpec, plugin: str, dist: str, version: str) -> None:
        if not isinstance(spec, ComponentSpec):
            raise PluginError(f"plugin {plugin!r} returned {spec!r}, not a ComponentSpec")
        if spec.kind not in KINDS:
            raise PluginError(f"plugin {plugin!r}: unknown kind {spec.kind!r} for "
                              f"{spec.name!r}{suggest(spec.kind, KINDS)}; kinds: "
                              f"{', '.join(KINDS)}")
        key = (spec.kind, spec.name)
        if not spec._plugin:
            object.__setattr__(spec, "_plugin", plugin)  # named by a failed lazy import
        if key in self._components:
            other = self._components[key].plugin
            raise PluginError(f"{spec.kind} {spec.name!r} is provided by both {other!r} "
                              f"and {plugin!r}")
        self._components[key] = Component(spec, plugin, dist, version)

    # --- queries --------------------------------------------------------------------------
    def components(self, kind: str | None = None) -> list[Component]:
        """Registered components, sorted by kind then name; only ``kind`` when given."""
        return sorted((c for c in self._components.values()
                       if kind is None or c.spec.kind == kind),
                      key=lambda c: (list(KINDS).index(c.spec.kind), c.spec.name))

    def names(self, kind: str) -> list[str]:
        """Names of the components of ``kind``."""
        return [c.spec.name for c in self.components(kind)]

    def get(self, kind: str, name: str) -> Component:
        """The component, or :class:`PluginError` naming the installed alternatives."""
        if kind not in KINDS:
            raise PluginError(f"unknown kind {kind!r}{suggest(kind, KINDS)}; kinds: "
                              f"{', '.join(KINDS)}")
        try:
            return self._components[(kind, name)]
        except KeyError:
            names = self.names(kind)
            installed = ", ".join(names) or "none"
            raise PluginError(f"unknown {kind} plugin {name!r}{suggest(name, names)}; "
                              f"installed: {installed}") from None

    def validate_params(self, kind: str, name: str, params: dict[str, Any]) -> BaseModel:
        """The component's Config built from ``params`` (pydantic ``ValidationError`` on bad
        values)."""
        return self.get(kind, name).spec.config.model_validate(params)

    def create(self, kind: str, name: str, context: BuildContext | None = None,
               **params: Any) -> Any:
        """A configured component. Raises :class:`ConfigError` on invalid parameters."""
        component = self.get(kind, name)
        try:
            config = component.spec.config.model_validate(params)
        except ValidationError as exc:
            raise ConfigError([f"{kind}.{name}: {'.'.join(map(str, e['loc'])) or '(params)'}: "
                               f"{e['msg']}" for e in exc.errors()]) from None
        ctx = context if context is not None else BuildContext(slot=kind)
        if not ctx.slot:
            ctx = ctx.for_slot(kind)
        instance = component.spec.factory(config, ctx)
        base = KINDS[kind].base
        if not isinstance(instance, base):
            raise PluginError(f"{kind} {name!r} factory returned {type(instance).__name__}, "
                              f"not a {base.__name__}")
        return instance

    def notify(self, hook: str, **kwargs: Any) -> None:
        """Call an observer hook on every plugin that implements it.

        Each implementation is guarded on its own (pluggy's own call stops at the first
        exception, so one broken observer would silence the ones after it): an exception is
        logged with the plugin's name and the next observer still runs. Like pluggy, an
        implementation receives only the arguments it names.
        """
        for impl in reversed(getattr(self.pm.hook, hook).get_hookimpls()):
            try:
                impl.function(*[kwargs[a] for a in impl.argnames],
                              **{k: kwargs[k] for k in impl.kwargnames if k in kwargs})
            except Exception:  # observers must never break a run
                log.exception("observer %s of plugin %r raised", hook, impl.plugin_name)


_default: Registry | None = None


def default_registry() -> Registry:
    """The process-wide registry (entry points loaded once)."""
    global _default
    if _default is None:
        _default = Registry()
    return _default


def reset_default_registry() -> None:
    """Forget the process-wide registry (tests)."""
    global _default
    _default = None


def create(kind: str, name: str, **params: Any) -> Any:
    """A configured component from the default registry: ``create("detector", "cht-cir")``."""
    return default_registry().create(kind, name, **params)
