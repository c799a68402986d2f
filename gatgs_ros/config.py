"""Find, load and check the YAML files under ``config/``: one read-only config per file.

The same files serve a source checkout (``<repo>/config``) and an installed
package (``<prefix>/share/gatgs_ros/config``), so every default lives in YAML and
nowhere in code.  ``GATGS_CONFIG_DIR`` overrides the search.

**Checked.**  The defaults in a file are also its schema: the keys it has are the
keys there are, and each default's type is the key's type (an integer default
takes integers, a float default any number, a list default lists of its first
element's type, a mapping default a mapping of the same shape).  What the
defaults cannot say is written down here: the type of each ``null`` default
(:data:`NULL_TYPES`) and what the entries of a mapping keyed by names (presets,
variants, labels) look like (:data:`ENTRIES`).  A misspelled key or a value of
the wrong type, in a file or in an override, is one :class:`ConfigError` line
naming the file and the key.

**Read-only.**  :func:`load_config` returns a :class:`FrozenDict` (lists inside
are :class:`FrozenList`): a change is :func:`deep_update`, which checks it and
returns a new config; ``copy.deepcopy`` gives a plain, mutable copy.  Each file is
read and checked once (again when it changes on disk).
"""

from __future__ import annotations

import difflib
import numbers
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Tuple, Union

import yaml

PACKAGE = "gatgs_ros"


def _candidates():
    env = os.environ.get("GATGS_CONFIG_DIR")
    if env:
        yield Path(env)
    yield Path(__file__).resolve().parent.parent / "config"
    yield Path(sys.prefix) / "share" / PACKAGE / "config"
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            yield Path(prefix) / "share" / PACKAGE / "config"


def config_dir() -> Path:
    """Return the first existing config folder: env override, source tree, prefix."""
    for path in _candidates():
        if path.is_dir():
            return path
    raise FileNotFoundError("no gatgs_ros config folder found (set GATGS_CONFIG_DIR)")


def share_dir() -> Path:
    """Return the folder holding ``config/`` and ``models/`` (source or share)."""
    return config_dir().parent


def load_yaml(path) -> dict:
    """Read one YAML mapping, with a clear error for a missing or malformed file."""
    path = Path(path)
    try:
        with path.open() as fh:
            data = yaml.safe_load(fh)
    except FileNotFoundError:
        raise FileNotFoundError(f"config file not found: {path}") from None
    except yaml.YAMLError as err:
        raise ValueError(f"malformed YAML in {path}: {err}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ValueError(f"{path} must hold a mapping at the top level")
    return data


ROS_PARAMETERS = "ros__parameters"


def is_params_file(doc: dict) -> bool:
    """Tell whether ``doc`` has a ROS 2 params file's layout (``<node>: ros__parameters:``)."""
    return bool(doc) and all(isinstance(v, dict) and ROS_PARAMETERS in v
                             for v in doc.values())


def node_parameters(doc: dict, path="") -> dict:
    """Return the parameters of a ROS 2 params file with one node entry (e.g. ``/**``).

    ``{"/**": {"ros__parameters": {...}}}`` gives the inner mapping, as the
    node sees it.  Raises ``ValueError`` for any other layout.
    """
    if not is_params_file(doc) or len(doc) != 1:
        raise ValueError(f"{path or 'config'} must be a ROS 2 params file with one node "
                         f"entry ('/**:' then '{ROS_PARAMETERS}:')")
    (entry,) = doc.values()
    if set(entry) != {ROS_PARAMETERS} or not isinstance(entry[ROS_PARAMETERS], dict):
        raise ValueError(f"{path or 'config'}: the node entry must hold only a "
                         f"'{ROS_PARAMETERS}' mapping")
    return entry[ROS_PARAMETERS]


# -- what the defaults cannot say ---------------------------------------------------

# The type of every key whose default is null (file -> dotted key -> type).
NULL_TYPES: Dict[str, Dict[str, type]] = {
    "bench": {"expert_time_limit_s": float, "horizon": int, "task_seed": int},
    "sim": {"expert_time_limit_s": float},
    "training": {"dataset.workers": int, "dataset.expert_node_limit": int,
                 "train.init_from": str, "train.time_budget_min": float,
                 "train.workers": int},
}


@dataclass(frozen=True)
class Entries:
    """A mapping keyed by names: its entries take the keys every entry has, plus ``extra``.

    A key's type is the one most entries give it.  ``extra`` maps an optional key
    to its type, or to the dotted path of the section whose keys it takes (a
    variant's ``model:`` is a partial top-level ``model:``).
    """

    extra: Mapping[str, Union[type, str]] = field(default_factory=dict)


# Mappings keyed by names (file -> dotted key -> how an entry looks): ``Entries``,
# or the dotted path of the section whose keys an entry overrides (a preset; the
# keys every preset has and the section lacks are the presets' own).
ENTRIES: Dict[str, Dict[str, Union[Entries, str]]] = {
    "cases": {"presets": Entries({"density": float, "map": str})},
    "policy": {"variants": Entries({"model": "model", "switching": "switching",
                                    "comm_range": float})},
    "bench": {"labels": Entries(), "shield_labels": Entries(), "paper.table2": Entries()},
    "training": {"dataset.presets": "dataset", "train.presets": "train"},
}


class ConfigError(ValueError):
    """A config file or override with an unknown key or a value of the wrong type."""


# -- specs: the shape and types a file's defaults give ------------------------------

_TYPE_NAMES = {bool: "a boolean", int: "an integer", float: "a number", str: "a string"}


@dataclass(frozen=True)
class _Scalar:
    kind: type
    nullable: bool = False

    def accepts(self, value) -> bool:
        if value is None:
            return self.nullable
        if isinstance(value, bool) or self.kind is bool:
            return isinstance(value, bool) and self.kind is bool
        if self.kind is int:
            return isinstance(value, numbers.Integral)
        if self.kind is float:
            return isinstance(value, numbers.Real)
        return isinstance(value, self.kind)

    def describe(self) -> str:
        return _TYPE_NAMES[self.kind] + (" or null" if self.nullable else "")


@dataclass(frozen=True)
class _List:
    item: Any  # a spec, or None: any elements (an empty default)


@dataclass(frozen=True)
class _Map:
    fields: Mapping[str, Any]
    entry: Any = None  # a spec: the mapping is keyed by names, every value is one

    def child(self, key):
        return self.entry if self.entry is not None else self.fields.get(key)


def _scalar_of(value, where: str) -> _Scalar:
    for kind in (bool, int, float, str):
        if isinstance(value, kind):
            return _Scalar(kind)
    raise ConfigError(f"{where}: a default must be a boolean, number, string, list or "
                      f"mapping, not {type(value).__name__}")


def _dotted(path: Tuple[str, ...]) -> str:
    return ".".join(str(k) for k in path) or "(top level)"


def _at(doc, path: Tuple[str, ...]):
    for key in path:
        doc = doc[key]
    return doc


def _most_common(specs):
    """Return the spec most of ``specs`` have (ties: the first), so the odd entry is blamed."""
    return max(specs, key=lambda spec: sum(spec == other for other in specs))


class _Deriver:
    """Build the spec of one file from its defaults and the notes above."""

    def __init__(self, name: str, source: str, doc: dict):
        self.source, self.doc = source, doc
        self.nulls = {tuple(k.split(".")): v for k, v in NULL_TYPES.get(name, {}).items()}
        self.entries = {tuple(k.split(".")): v for k, v in ENTRIES.get(name, {}).items()}

    def spec(self, value, path: Tuple[str, ...] = (), skip: str = None):
        where = f"{self.source}: {_dotted(path)}"
        if path in self.entries and skip is None:
            return self._entries(value, path, where)
        if path in self.nulls:
            return _Scalar(self.nulls[path], nullable=True)
        if value is None:
            raise ConfigError(f"{where}: a null default needs its type in "
                              "gatgs_ros.config.NULL_TYPES")
        if isinstance(value, dict):
            return _Map({k: self.spec(v, path + (k,)) for k, v in value.items() if k != skip})
        if isinstance(value, list):
            return _List(self.spec(value[0], path + ("0",)) if value else None)
        return _scalar_of(value, where)

    def _entries(self, value, path, where):
        if not isinstance(value, dict):
            raise ConfigError(f"{where} must be a mapping")
        note = self.entries[path]
        specs = [self.spec(item, path + (name,)) for name, item in value.items()]
        common: Dict[str, Any] = {}
        if specs and all(isinstance(spec, _Map) for spec in specs):
            # the keys every entry has, each of the type most entries give it
            for key in specs[0].fields:
                if all(key in spec.fields for spec in specs):
                    common[key] = _most_common([spec.fields[key] for spec in specs])
        elif specs:
            return _Map({}, _most_common(specs))  # entries are values (labels)
        if isinstance(note, str):  # entries override the keys of that section
            ref = tuple(note.split("."))
            section = self.spec(_at(self.doc, ref), ref, skip=path[-1])
            return _Map({}, _Map({**common, **section.fields}))
        for key, kind in note.extra.items():
            ref = tuple(kind.split(".")) if isinstance(kind, str) else None
            common[key] = self.spec(_at(self.doc, ref), ref) if ref else _Scalar(kind)
        return _Map({}, _Map(common))


def _check(spec, value, source: str, path: Tuple[str, ...]) -> None:
    """Raise :class:`ConfigError` unless ``value`` fits ``spec`` (keys may be left out)."""
    where = f"{source}: {_dotted(path)}"
    if spec is None:
        return
    if isinstance(spec, _Map):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where} must be a mapping, got {value!r}")
        for key, child in value.items():
            sub = spec.child(key)
            if sub is None:
                known = sorted(spec.fields)
                close = difflib.get_close_matches(str(key), known, n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                raise ConfigError(f"{source}: unknown key {_dotted(path + (key,))!r}{hint} "
                                  f"(known here: {', '.join(known)})")
            _check(sub, child, source, path + (key,))
        return
    if isinstance(spec, _List):
        if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where} must be a list, got {value!r}")
        for i, item in enumerate(value):
            _check(spec.item, item, source, path + (str(i),))
        return
    if not spec.accepts(value):
        raise ConfigError(f"{where} must be {spec.describe()}, got {value!r} "
                          f"({type(value).__name__})")


# -- read-only configs --------------------------------------------------------------


def _read_only(self, *args, **kwargs):
    raise TypeError(f"{_label(self)} is a read-only config: change it with "
                    "gatgs_ros.config.deep_update, or copy.deepcopy it")


def _label(obj) -> str:
    source = getattr(obj, "source", "")
    return f"{source}: {_dotted(getattr(obj, 'path', ()))}" if source else "this"


class FrozenList(list):
    """A read-only list of a config (compares, iterates and serialises as a list)."""

    append = extend = insert = pop = remove = clear = sort = reverse = _read_only
    __setitem__ = __delitem__ = __iadd__ = __imul__ = _read_only

    def __reduce__(self):
        return (FrozenList, (list(self),))

    def __deepcopy__(self, memo):
        return thaw(self)


class FrozenDict(dict):
    """A read-only mapping of one config file (a ``dict`` to ``json`` and comparisons).

    ``source`` is the file, ``path`` the keys leading here and ``spec`` what
    :func:`deep_update` checks an override against.
    """

    __setitem__ = __delitem__ = __ior__ = _read_only
    clear = pop = popitem = setdefault = update = _read_only

    def __init__(self, items=(), source: str = "", path: Tuple[str, ...] = (), spec=None):
        super().__init__(items)
        self.source, self.path, self.spec = source, tuple(path), spec

    def __reduce__(self):
        return (FrozenDict, (dict(self), self.source, self.path, self.spec))

    def __deepcopy__(self, memo):
        return thaw(self)


def freeze(value, spec=None, source: str = "", path: Tuple[str, ...] = ()):
    """Return ``value`` with its mappings as :class:`FrozenDict`, its lists :class:`FrozenList`."""
    if isinstance(value, Mapping):
        return FrozenDict({k: freeze(v, spec.child(k) if isinstance(spec, _Map) else None,
                                     source, path + (k,))
                           for k, v in value.items()}, source, path, spec)
    if isinstance(value, (list, tuple)):
        item = spec.item if isinstance(spec, _List) else None
        return FrozenList(freeze(v, item, source, path + (str(i),))
                          for i, v in enumerate(value))
    return value


def thaw(value):
    """Return a plain, mutable deep copy of ``value`` (dicts and lists, frozen or not)."""
    if isinstance(value, Mapping):
        return {k: thaw(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [thaw(v) for v in value]
    return value


def _merge(base: Mapping, overrides: Mapping) -> dict:
    out = {k: thaw(v) for k, v in base.items()}
    for key, value in overrides.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = thaw(value)
    return out


def deep_update(base: Mapping, overrides: Optional[Mapping]) -> Mapping:
    """Return ``base`` with ``overrides`` merged in, nested mappings recursively.

    A config (a :class:`FrozenDict` from :func:`load_config`) checks the
    overrides against its file's keys and types first (:class:`ConfigError`) and
    gives a new read-only config; a plain dict gives a plain dict.
    """
    overrides = overrides or {}
    if not isinstance(base, FrozenDict):
        return _merge(base, overrides)
    _check(base.spec, overrides, f"{base.source} (override)", base.path)
    return freeze(_merge(base, overrides), base.spec, base.source, base.path)


# -- loading -------------------------------------------------------------------------

_LOADED: Dict[Tuple[str, str], Tuple[tuple, FrozenDict]] = {}


def _load(name: str, node: Optional[bool]) -> FrozenDict:
    """Return ``config/<name>.yaml`` checked and frozen (``node``: must be a params file)."""
    path = config_dir() / f"{name}.yaml"
    try:
        stat = path.stat()
        stamp = (stat.st_mtime_ns, stat.st_size, stat.st_ino)
    except OSError:
        stamp = None
    key = (str(path), "node" if node else "any")
    cached = _LOADED.get(key)
    if cached is not None and stamp is not None and cached[0] == stamp:
        return cached[1]
    doc = load_yaml(path)
    if node or is_params_file(doc):
        doc = node_parameters(doc, path)
    source = str(path)
    spec = _Deriver(name, source, doc).spec(doc)
    _check(spec, doc, source, ())
    frozen = freeze(doc, spec, source)
    if stamp is not None:
        _LOADED[key] = (stamp, frozen)
    return frozen


def load_node_config(name: str, overrides: dict = None) -> Mapping[str, Any]:
    """Load the parameters of node params file ``config/<name>.yaml`` (agent, grid_sim).

    The file is a ROS 2 params file (``/**: ros__parameters: ...``, so
    ``--ros-args --params-file`` takes it); this returns the mapping inside, the
    node's parameters and their defaults, with ``overrides`` merged in (checked).
    """
    return deep_update(_load(name, True), overrides)


def load_config(name: str, overrides: dict = None) -> Mapping[str, Any]:
    """Load ``config/<name>.yaml``, checked and read-only, with ``overrides`` merged in.

    A node's params file (see :func:`load_node_config`) gives its parameters.
    Raises :class:`ConfigError` for an unknown key or a wrong type in the file
    or in ``overrides``.
    """
    return deep_update(_load(name, None), overrides)


def load_preset(name: str, section: str, preset: str, overrides: dict = None
                ) -> Mapping[str, Any]:
    """Resolve ``config/<name>.yaml``'s ``section`` for one of its ``presets``.

    The section's keys are the defaults, ``presets[preset]`` is merged over them,
    then the ``overrides`` that are not ``None`` (unset command-line flags); the
    result (read-only) adds ``preset``.  Raises ``KeyError`` naming the known
    presets for an unknown one, :class:`ConfigError` for a bad override.
    """
    cfg = load_config(name)[section]
    presets = cfg["presets"]
    if preset not in presets:
        raise KeyError(f"unknown {section} preset {preset!r}; known: {', '.join(presets)}")
    spec = cfg.spec.fields["presets"].entry  # the section's keys and the presets' own
    base = FrozenDict({k: v for k, v in cfg.items() if k != "presets"}, cfg.source,
                      cfg.path, spec)
    cfg = deep_update(base, presets[preset])
    cfg = deep_update(cfg, {k: v for k, v in (overrides or {}).items() if v is not None})
    spec = _Map({**spec.fields, "preset": _Scalar(str)})
    return freeze({**cfg, "preset": preset}, spec, cfg.source, cfg.path)
