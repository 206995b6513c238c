"""Command-line flags read from the config dataclasses: defaults and help live there, once.

    add_flags(p, TrainConfig, ("epochs", "lr", "threads"))   # --epochs N, --lr X, --threads N
    add_set(p, "net.z_dim=0")                                  # --set KEY=VALUE (repeatable)
    given = flag_values(args, TrainConfig, ("epochs", "lr", "threads"))  # only those given

A flag is given or absent: absent flags leave the config's default (or a preset's, or a
domain's) in place, so no default is typed twice. Values are checked by the config
(:mod:`vpa.config`): ``--lr nan`` or ``--threads -2`` is one line and exit code 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import typing
from collections.abc import Sequence
from typing import Any

from vpa.config import choices_of, default_of, field_help, field_types, parse_value


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _dest(cls: type, name: str) -> str:
    return f"cfg__{cls.__name__}__{name}"


def add_flags(p: argparse.ArgumentParser | argparse._ArgumentGroup, cls: type,
              names: Sequence[str], *, flags: dict[str, str] | None = None,
              defaults: dict[str, str] | None = None) -> None:
    """One flag per field of ``cls`` in ``names``: its type, choices and help text.

    Args:
        p: the parser (or argument group).
        cls: a config dataclass.
        names: its fields to expose.
        flags: field -> flag name, where it differs from ``--field-name``.
        defaults: field -> what the help says the default is, where it is not the field's
            own (a preset's or a domain's).
    """
    types = field_types(cls)
    for name in names:
        hint = types[name]
        args = typing.get_args(hint)
        if type(None) in args:
            hint = next(a for a in args if a is not type(None))
        help_text = plain(field_help(cls, name))
        shown = (defaults or {}).get(name)
        if shown is None:
            shown = _shown(cls, name)
        if shown:
            help_text = f"{help_text} (default: {shown})"
        help_text = help_text.replace("%", "%%")
        flag = (flags or {}).get(name, _flag(name))
        kw: dict[str, Any] = {"dest": _dest(cls, name), "default": None, "help": help_text}
        choices = choices_of(cls, name)
        if hint is bool:
            kw["action"] = argparse.BooleanOptionalAction
        elif choices is not None:
            # no argparse choices: the config's validator names a bad value in one line
            kw["metavar"] = "{" + ",".join(choices) + "}"
        elif hint is str:
            kw["metavar"] = name.split("_")[0].upper()
        elif hint in (int, float):
            # read as a TOML literal and left to the config's validator, which names a bad
            # value (``nan``, ``-2``, ``1.5`` for a count) in its one line
            kw["type"] = parse_value
            kw["metavar"] = "N" if hint is int else "X"
        p.add_argument(flag, **kw)


def plain(text: str) -> str:
    """A docstring's text without its reStructuredText marks (for ``--help``)."""
    text = re.sub(r":\w+:`~?([^`]*)`", r"\1", text)
    return text.replace("``", "")


def _shown(cls: type, name: str) -> str:
    """The default of a field as the help shows it ('' for a required field)."""
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
        return ""
    value = default_of(cls, name)
    if isinstance(value, bool):
        return str(value).lower()
    return repr(value) if value == "" else str(value)


def flag_values(args: argparse.Namespace, cls: type, names: Sequence[str] | None = None
                ) -> dict[str, Any]:
    """The fields of ``cls`` whose flags were given (``names``: all of ``cls``'s flags)."""
    names = names if names is not None else [f.name for f in dataclasses.fields(cls)]
    out = {}
    for name in names:
        value = getattr(args, _dest(cls, name), None)
        if value is not None:
            out[name] = value
    return out


def add_set(p: argparse.ArgumentParser, example: str, what: str = "setting") -> None:
    """``--set KEY=VALUE``: a dotted key of the command's config, a TOML literal value."""
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help=f"any {what} by its dotted key, the value a TOML literal (repeatable; "
                        f"after the other flags), e.g. --set {example}; an unknown key lists "
                        "the valid ones")
