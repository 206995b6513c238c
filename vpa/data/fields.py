"""Numbers out of any ROS message: the numeric fields, flattened, named by their paths.

``geometry_msgs/Twist`` → ``linear.x, linear.y, linear.z, angular.x, angular.y, angular.z``;
``std_msgs/Float32MultiArray`` → ``data[0], data[1], ...``. Headers, multi-array layouts and
time stamps are bookkeeping, not values, and are left out; strings are left out.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from vpa.errors import ConvertError

SKIPPED_TYPES = ("std_msgs/msg/Header", "std_msgs/msg/MultiArrayLayout",
                 "builtin_interfaces/msg/Time", "builtin_interfaces/msg/Duration")


def flatten(msg: Any, prefix: str = "") -> list[tuple[str, float]]:
    """(path, value) of every numeric field of a deserialised message, in definition order."""
    out: list[tuple[str, float]] = []
    _walk(msg, prefix, out)
    return out


def _walk(value: Any, path: str, out: list[tuple[str, float]]) -> None:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        if getattr(value, "__msgtype__", "") in SKIPPED_TYPES:
            return
        for f in dataclasses.fields(value):
            if f.name.startswith("__"):
                continue
            _walk(getattr(value, f.name), f"{path}.{f.name}" if path else f.name, out)
    elif isinstance(value, np.ndarray):
        if value.dtype.kind in "biuf":
            flat = value.ravel()
            out.extend((f"{path}[{i}]", float(v)) for i, v in enumerate(flat.tolist()))
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            _walk(v, f"{path}[{i}]", out)
    elif isinstance(value, (bool, int, float, np.number)):
        out.append((path, float(value)))


class NumericFields:
    """Flattens messages of one topic to a fixed vector, checking every message agrees.

    Args:
        topic: the topic (for error messages).
        select: field paths to keep, in order; a path also selects everything under it
            (``linear`` → ``linear.x, linear.y, linear.z``). Empty: every numeric field.
    """

    def __init__(self, topic: str, select: Sequence[str] = ()) -> None:
        self.topic = topic
        self.select = tuple(select)
        self.names: tuple[str, ...] = ()
        self._index: list[int] | None = None
        self._all: tuple[str, ...] = ()

    def __call__(self, msg: Any) -> np.ndarray:
        """The vector (float64) of one message.

        Raises:
            ConvertError: the message has no numbers, a selected path matches nothing, or
                its fields differ from the first message's.
        """
        pairs = flatten(msg)
        names = tuple(n for n, _ in pairs)
        if self._index is None:
            self._bind(names, getattr(msg, "__msgtype__", "?"))
        elif names != self._all:
            raise ConvertError(f"{self.topic}: a message has numeric fields {list(names)[:8]} "
                               f"but the first had {list(self._all)[:8]}; variable-length "
                               "actions are not supported (select fixed fields with "
                               "[topics] action_fields)")
        assert self._index is not None
        values = np.fromiter((pairs[i][1] for i in self._index), dtype=np.float64,
                             count=len(self._index))
        return values

    def _bind(self, names: tuple[str, ...], msgtype: str) -> None:
        if not names:
            raise ConvertError(f"{self.topic}: {msgtype} has no numeric fields; an action or "
                               "state topic needs numbers (Float32MultiArray, Twist, ...)")
        if not self.select:
            index = list(range(len(names)))
        else:
            index = []
            for sel in self.select:
                hits = [i for i, n in enumerate(names)
                        if n == sel or n.startswith(sel + ".") or n.startswith(sel + "[")]
                if not hits:
                    raise ConvertError(f"{self.topic}: field {sel!r} is not a numeric field of "
                                       f"{msgtype}; its numeric fields are {list(names)}")
                index += hits
        self._all = names
        self._index = index
        self.names = tuple(names[i] for i in index)
