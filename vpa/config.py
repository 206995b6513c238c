"""One config base for every job: nested frozen dataclasses, one override syntax, one validator.

A config is a frozen dataclass that inherits :class:`Config`. Its fields are plain values
(``bool``, ``int``, ``float``, ``str``), closed sets (:class:`enum.StrEnum`), tuples of plain
values, or other configs (nesting: ``EvalConfig.act.plan.graph``). Every field is documented
once, in the class docstring's ``Attributes:`` section; :func:`field_help` reads it there, so
the command line shows the same text.

Bounds live beside the field::

    @dataclass(frozen=True)
    class GraphConfig(Config):
        \"\"\"...
        Attributes:
            k: nearest neighbours linked per node.
        \"\"\"
        k: int = bounded(8, ge=1)

Every float is checked to be finite, every bounded field against its bounds, every enum field
against its members, and then :meth:`Config.problems` (cross-field checks) runs; all problems of
a config are reported in one :class:`~vpa.errors.SpecError` line.

Overrides are ``a.b.c=VALUE`` with a TOML literal value (``3``, ``0.5``, ``true``, ``"text"``,
``[1, 2]``; a bare word that is not a TOML literal is taken as a string), the same on every
command (``--set``) and in experiment files (dotted keys or tables)::

    cfg = EvalConfig.from_dict(data).override(["act.plan.graph.redraw_retries=20"])
"""

from __future__ import annotations

import dataclasses
import enum
import math
import re
import tomllib
import types
import typing
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any, ClassVar, Self

from vpa.errors import SpecError

_BOUNDS = "vpa.bounds"


def bounded(default: Any = dataclasses.MISSING, *, ge: float | None = None,
            gt: float | None = None, le: float | None = None, lt: float | None = None,
            **kwargs: Any) -> Any:
    """A dataclass field with bounds (``ge`` ≥, ``gt`` >, ``le`` ≤, ``lt`` <) on its value.

    For a tuple field the bounds apply to every element.
    """
    bounds = {k: v for k, v in (("ge", ge), ("gt", gt), ("le", le), ("lt", lt)) if v is not None}
    metadata = {**kwargs.pop("metadata", {}), _BOUNDS: bounds}
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=metadata, **kwargs)
    return dataclasses.field(default=default, metadata=metadata, **kwargs)


class Config:
    """Base of the frozen config dataclasses: dict round trip, overrides, validation.

    Subclasses are ``@dataclass(frozen=True)`` and may implement :meth:`problems`; a config
    with named presets sets ``PRESET_TABLE`` (name -> config) after the class body.
    """

    PRESET_TABLE: ClassVar[Mapping[str, Any]] = {}

    def __post_init__(self) -> None:
        # Lossless conversions first, so that ``PlanConfig(planner="astar")`` holds the enum
        # member and ``(1, 2)`` a tuple, as ``from_dict`` gives them.
        hints = _hints(type(self))
        data = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}  # type: ignore[arg-type]
        for name, value in data.items():
            sub = type(self).field_config(name, data) if isinstance(value, Mapping) else None
            coerced = _coerce(value, hints[name], name, sub)
            if coerced is not value:
                object.__setattr__(self, name, coerced)
        # Cross-field checks assume well-typed fields, so they run only when those pass.
        found = self.field_problems() or self.problems()
        if found:
            raise SpecError(f"{config_name(type(self))}: " + "; ".join(found))

    # -- checks ---------------------------------------------------------------------------

    def field_problems(self) -> list[str]:
        """Type, finiteness, bounds and enum problems of the fields themselves."""
        found: list[str] = []
        hints = _hints(type(self))
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            found += _value_problems(f.name, getattr(self, f.name), hints[f.name],
                                     f.metadata.get(_BOUNDS, {}))
        return found

    def problems(self) -> list[str]:
        """Cross-field problems, every one (so that all are reported at once)."""
        return []

    # -- dicts ----------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The config as JSON/TOML-able data: enums as their values, tuples as lists."""
        return {f.name: _plain(getattr(self, f.name))
                for f in dataclasses.fields(self)}  # type: ignore[arg-type]

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "") -> Self:
        """A config from (possibly partial, possibly nested) data.

        Args:
            data: field name -> value; a nested config's value is a mapping of its fields
                (or a config); missing fields take their defaults.
            where: the dotted path of this config in a larger one, for messages.

        Raises:
            SpecError: an unknown key (listing the valid keys at that level), a value of the
                wrong type, or an invalid value.
        """
        if isinstance(data, cls):
            return data
        if not isinstance(data, Mapping):
            raise SpecError(f"{where or config_name(cls)}: expected a table of settings, "
                            f"got {data!r}")
        check_keys(cls, data, where)
        hints = _hints(cls)
        values = {k: _coerce(v, hints[k], _join(where, k), cls.field_config(k, data))
                  for k, v in data.items()}
        try:
            return cls(**values)
        except SpecError as exc:
            head = f"{config_name(cls)}: "
            if where and str(exc).startswith(head):  # name the path in the larger config
                raise SpecError(f"{where}: {str(exc)[len(head):]}") from None
            raise

    @classmethod
    def field_config(cls, name: str, data: Mapping[str, Any]) -> type[Config] | None:
        """The config class of field ``name`` (None: not a nested config), given the data of
        the whole table: its type, unless a subclass picks one by another field's value
        (``TrainConfig.net`` is the table of ``model``'s config fields)."""
        return _config_class(_hints(cls)[name])

    # -- overrides ------------------------------------------------------------------------

    def override(self, sets: Iterable[str]) -> Self:
        """This config with ``a.b.c=VALUE`` overrides applied (see the module docstring)."""
        data = self.to_dict()
        for item in sets:
            path, value = parse_set(item)
            merge_path(data, path, value, type(self))
        return type(self).from_dict(data)

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> Self:
        """A named preset (``PRESET_TABLE``) with some fields replaced.

        Raises:
            SpecError: an unknown preset (naming the presets) or key, or an invalid value.
        """
        if name not in cls.PRESET_TABLE:
            raise SpecError(f"{config_name(cls)}: unknown preset {name!r}; presets are "
                            f"{', '.join(sorted(cls.PRESET_TABLE))}")
        base = cls.PRESET_TABLE[name]
        return base.replace(**overrides) if overrides else base

    def replace(self, **changes: Any) -> Self:
        """``dataclasses.replace``, validated (nested values may be mappings)."""
        return type(self).from_dict({**self.to_dict(), **{k: _plain(v)
                                                          for k, v in changes.items()}})

    def get_path(self, dotted: str) -> Any:
        """The value at a dotted path (``act.plan.graph.k``)."""
        node: Any = self
        for part in dotted.split("."):
            node = getattr(node, part)
        return node


class Preset(enum.StrEnum):
    """A job's size, from seconds (``debug``, for tests) to the paper's."""

    DEBUG = "debug"
    SMALL = "small"
    PAPER = "paper"


class Device(enum.StrEnum):
    """Where a job computes (``auto``: CUDA when torch sees it)."""

    CPU = "cpu"
    CUDA = "cuda"
    AUTO = "auto"


def torch_device(name: str) -> str:
    """The torch device of a :class:`Device` value (``auto``: ``cuda`` when available)."""
    if name == Device.AUTO:
        import torch

        return "cuda" if torch.cuda.is_available() else "cpu"
    return str(name)


@dataclass(frozen=True)
class Compute(Config):
    """Where and how fast a command computes (``vpa plan``, ``vpa act``).

    Attributes:
        device: ``cpu``, ``cuda`` or ``auto`` (CUDA when torch sees it).
        threads: torch CPU threads (0: torch's default).
    """

    device: Device = Device.CPU
    threads: int = bounded(0, ge=0)

    @property
    def torch_device(self) -> str:
        """The torch device name."""
        return torch_device(self.device)


# -- helpers used by configs and the command line ---------------------------------------------


def config_name(cls: type) -> str:
    """``EvalConfig`` → ``eval config`` (the start of every message about it)."""
    name = re.sub(r"Config$", "", cls.__name__)
    words = re.sub(r"(?<=[a-z0-9])(?=[A-Z])", " ", name).lower()
    return f"{words} config"


def check_keys(cls: type, data: Mapping[str, Any], where: str = "") -> None:
    """Raise if ``data`` has a key that is not a field of ``cls``, listing the valid keys."""
    allowed = [f.name for f in dataclasses.fields(cls)]
    unknown = [k for k in data if k not in allowed]
    if unknown:
        what = where or config_name(cls)
        raise SpecError(f"{what}: unknown key(s) {', '.join(map(repr, unknown))}; valid keys "
                        f"here: {', '.join(allowed)}")


def parse_set(item: str) -> tuple[list[str], Any]:
    """``a.b.c=VALUE`` → (``["a", "b", "c"]``, the TOML literal VALUE).

    Raises:
        SpecError: not KEY=VALUE, or an empty key part.
    """
    key, sep, text = item.partition("=")
    path = key.strip().split(".")
    if not sep or not all(path):
        raise SpecError(f"--set {item!r}: expected KEY=VALUE with a dotted KEY, e.g. "
                        "--set act.plan.graph.redraw_retries=20")
    return path, parse_value(text.strip())


def parse_value(text: str) -> Any:
    """A TOML literal (``3``, ``0.5``, ``true``, ``"s"``, ``[1, 2]``, ``nan``); else the text."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def merge_path(data: dict[str, Any], path: Sequence[str], value: Any,
               cls: type[Config] | None = None) -> None:
    """Set ``data[path[0]]...[path[-1]] = value`` in nested dicts, checking keys against the
    config class ``cls`` (and its nested configs) when given.

    Raises:
        SpecError: a key that is not a field at its level (the valid keys listed), or a path
            that goes through a value that is not a group of settings.
    """
    node = data
    for i, part in enumerate(path):
        where = ".".join(path[:i])
        if cls is not None:
            check_keys(cls, {part: None}, where)
            cls = cls.field_config(part, node)
        if i == len(path) - 1:
            node[part] = value
            return
        if cls is None and not isinstance(node.get(part, {}), dict):
            raise SpecError(f"{'.'.join(path)}: {'.'.join(path[:i + 1])} is a value, not a "
                            "group of settings")
        child = node.get(part)
        if not isinstance(child, dict):
            child = {}
            node[part] = child
        node = child


def first_difference(a: Any, b: Any, where: str = "") -> str | None:
    """The first dotted key at which two ``to_dict()`` trees differ, or None."""
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        for key in list(a) + [k for k in b if k not in a]:
            found = first_difference(a.get(key), b.get(key), _join(where, str(key)))
            if found is not None:
                return found
        return None
    return None if a == b else (where or "(the whole config)")


def describe_difference(old: Mapping[str, Any], new: Mapping[str, Any],
                        skip: Iterable[str] = ()) -> str | None:
    """``key: OLD there, NEW now`` for the first dotted key at which two ``to_dict()`` trees
    differ, top-level keys in ``skip`` left out; None when they agree."""
    left = set(skip)
    differ = first_difference({k: v for k, v in old.items() if k not in left},
                              {k: v for k, v in new.items() if k not in left})
    if differ is None:
        return None
    return f"{differ}: {value_at(old, differ)!r} there, {value_at(new, differ)!r} now"


def value_at(tree: Any, dotted: str) -> Any:
    """The value at a dotted key of a ``to_dict()`` tree (None where there is none)."""
    for part in dotted.split("."):
        tree = tree.get(part) if isinstance(tree, Mapping) else None
    return tree


def field_help(cls: type, name: str) -> str:
    """The text of field ``name`` in ``cls``'s docstring ``Attributes:`` section ('' if none)."""
    return _docstring_fields(cls).get(name, "")


def choices_of(cls: type, name: str) -> list[str] | None:
    """The allowed values of an enum field (None for other fields)."""
    hint = _strip_optional(_hints(cls)[name])
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return [str(m.value) for m in hint]
    return None


def default_of(cls: type, name: str) -> Any:
    """The default value of field ``name`` (plain: an enum's value)."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            if f.default is not dataclasses.MISSING:
                return _plain(f.default)
            if f.default_factory is not dataclasses.MISSING:
                return _plain(f.default_factory())
            raise SpecError(f"{config_name(cls)}: {name} has no default")
    raise SpecError(f"{config_name(cls)}: no field {name!r}")


# -- internals ---------------------------------------------------------------------------------


def field_types(cls: type) -> dict[str, Any]:
    """The resolved type of every field of the dataclass ``cls``."""
    return dict(_hints(cls))


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    """The resolved field types of ``cls`` (annotations are strings under ``__future__``)."""
    if cls not in _HINTS:  # each class's annotations in its own module's names
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


def _strip_optional(hint: Any) -> Any:
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        return rest[0] if len(rest) == 1 else hint
    return hint


def _config_class(hint: Any) -> type[Config] | None:
    hint = _strip_optional(hint)
    return hint if isinstance(hint, type) and issubclass(hint, Config) else None


def _plain(value: Any) -> Any:
    if isinstance(value, Config):
        return value.to_dict()
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _coerce(value: Any, hint: Any, where: str, sub: type[Config] | None = None) -> Any:
    """Value as the field's type where that is lossless (list → tuple, int → float, str →
    enum, mapping → config ``sub``, by default the field's type); wrong types are left for
    the validator to name."""
    hint = _strip_optional(hint)
    if value is None:
        return value
    sub = sub or _config_class(hint)
    if sub is not None:
        return sub.from_dict(value, where)
    origin = typing.get_origin(hint)
    if origin is tuple and isinstance(value, list | tuple):
        args = typing.get_args(hint)
        elem = args[0] if args else Any
        return tuple(_coerce(v, elem, where) for v in value)
    if isinstance(hint, type) and issubclass(hint, enum.Enum) and not isinstance(value, hint):
        try:
            return hint(value)  # a str, or what the enum's _missing_ reads (true/false)
        except ValueError:
            return value  # named by the validator, with the allowed values
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def _value_problems(name: str, value: Any, hint: Any, bounds: Mapping[str, float]) -> list[str]:
    if value is None:
        return [] if _allows_none(hint) else [f"{name} must be set, got nothing"]
    hint = _strip_optional(hint)
    if _config_class(hint) is not None:
        return [] if isinstance(value, hint) else [f"{name} must be a table of settings, "
                                                   f"got {value!r}"]
    origin = typing.get_origin(hint)
    if origin is tuple:
        if not isinstance(value, tuple):
            return [f"{name} must be a list, got {value!r}"]
        args = typing.get_args(hint)
        elem = args[0] if args else Any
        found = []
        for i, v in enumerate(value):
            found += _value_problems(f"{name}[{i}]", v, elem, bounds)
        return found
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        if not isinstance(value, hint):
            return [f"{name} {value!r} is not one of {', '.join(str(m.value) for m in hint)}"]
        return []
    if hint is bool:
        return [] if isinstance(value, bool) else [f"{name} must be true or false, got {value!r}"]
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            return [f"{name} must be an integer, got {value!r}"]
        return _bound_problems(name, value, bounds)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            return [f"{name} must be a number, got {value!r}"]
        if not math.isfinite(value):
            return [f"{name} must be a finite number, got {value!r}"]
        return _bound_problems(name, value, bounds)
    if hint is str:
        return [] if isinstance(value, str) else [f"{name} must be a string, got {value!r}"]
    return []


def _allows_none(hint: Any) -> bool:
    return hint is Any or (typing.get_origin(hint) in (typing.Union, types.UnionType)
                           and type(None) in typing.get_args(hint))


def _bound_problems(name: str, value: float, bounds: Mapping[str, float]) -> list[str]:
    checks = {"ge": (value >= bounds.get("ge", -math.inf), ">="),
              "gt": (value > bounds.get("gt", -math.inf), ">"),
              "le": (value <= bounds.get("le", math.inf), "<="),
              "lt": (value < bounds.get("lt", math.inf), "<")}
    return [f"{name} must be {sym} {bounds[k]:g}, got {value!r}"
            for k, (ok, sym) in checks.items() if k in bounds and not ok]


@cache
def _docstring_fields(cls: type) -> dict[str, str]:
    out: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        doc = klass.__doc__ or ""
        m = re.search(r"^(\s*)Attributes:\s*$", doc, re.M)
        if not m:
            continue
        body = doc[m.end():]
        indent: int | None = None
        last: list[str] = []
        for line in body.splitlines():
            if not line.strip():
                continue
            lead = len(line) - len(line.lstrip())
            if indent is None:
                indent = lead
            if lead < indent:
                break
            fm = re.match(r"(\w+(?:\s*/\s*\w+)*)\s*:\s*(.*)", line.strip())
            if lead == indent and fm:
                last = re.split(r"\s*/\s*", fm.group(1))  # "cigan / inverse: ..." names both
                for key in last:
                    out[key] = fm.group(2)
            else:
                for key in last:
                    out[key] = f"{out[key]} {line.strip()}"
    return {k: re.sub(r"\s+", " ", v).strip() for k, v in out.items()}
