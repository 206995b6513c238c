"""Numbers out of any ROS message: the numeric fields, flattened, named by their paths.

``geometry_msgs/Twist`` → ``linear.x, linear.y, linear.z, angular.x, angular.y, angular.z``;
``std_msgs/Float32MultiArray`` → ``data[0], data[1], ...``. Headers, multi-array layouts and
time stamps are bookkeeping, not values, and are left out; strings are left out.
``sensor_msgs/JointState`` → ``position.<joint>, ..., velocity.<joint>, ..., effort.<joint>``
(the arrays a message fills, by joint name: a driver may list its joints in another order from
one message to the next, or publish a subset, as a gripper beside an arm does). :func:`delta`
turns two such vectors of a pose stream into the change between them; :func:`has_numbers`
tells from a type definition whether a type has numbers.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vpa.errors import ConvertError

SKIPPED_TYPES = ("std_msgs/msg/Header", "std_msgs/msg/MultiArrayLayout",
                 "builtin_interfaces/msg/Time", "builtin_interfaces/msg/Duration")
JOINT_STATE_TYPES = ("sensor_msgs/msg/JointState", "sensor_msgs/JointState")
JOINT_ARRAYS = ("position", "velocity", "effort")


def joint_values(msg: Any, topic: str = "") -> dict[str, float]:
    """``{"position.<joint>": value, ...}`` of a ``sensor_msgs/JointState`` message, for each
    of ``position``, ``velocity``, ``effort`` that it fills (an empty array is left out).

    Raises:
        ConvertError: a filled array's length differs from the number of names, or a joint
            name repeats.
    """
    names = [str(n) for n in msg.name]
    if len(set(names)) != len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        raise ConvertError(f"{topic}: a JointState message names joint(s) {twice} twice; "
                           "its values cannot be told apart")
    out: dict[str, float] = {}
    for kind in JOINT_ARRAYS:
        values = np.asarray(getattr(msg, kind), dtype=np.float64).ravel()
        if not values.size:
            continue
        if values.size != len(names):
            raise ConvertError(f"{topic}: a JointState message has {values.size} {kind} "
                               f"value(s) for {len(names)} joint name(s); the message is "
                               "malformed")
        out.update((f"{kind}.{n}", float(v)) for n, v in zip(names, values, strict=True))
    return out


def flatten(msg: Any, prefix: str = "") -> list[tuple[str, float]]:
    """(path, value) of every numeric field of a deserialised message, in definition order."""
    out: list[tuple[str, float]] = []
    _walk(msg, prefix, out)
    return out


def _value_fields(msg: Any) -> list[dataclasses.Field[Any]]:
    """The fields of a message that carry values: not its type name, not its constants
    (rosbags' message classes declare constants as ``ClassVar`` fields, which a dataclass
    built from string annotations lists among its fields)."""
    return [f for f in dataclasses.fields(msg) if not f.name.startswith("__")
            and not str(f.type).startswith(("ClassVar", "typing.ClassVar"))]


def _walk(value: Any, path: str, out: list[tuple[str, float]]) -> None:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        if getattr(value, "__msgtype__", "") in SKIPPED_TYPES:
            return
        for f in _value_fields(value):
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
        self._plan: list[tuple[tuple[str, ...], int]] | None = None
        self._planned = False
        self._joints: bool | None = None  # a JointState topic: values by joint name
        self.skipped = 0  # JointState messages without every selected joint (left out)
        self.seen: tuple[str, ...] = ()  # the fields of the first message (for messages)

    def __call__(self, msg: Any) -> np.ndarray | None:
        """The vector (float64) of one message; None for a ``JointState`` message that lacks
        a selected joint (counted in ``skipped``; with no selection that is an error).

        Raises:
            ConvertError: the message has no numbers, a selected path matches nothing, or
                its fields differ from the first message's.
        """
        if self._joints is None:
            self._joints = getattr(msg, "__msgtype__", "") in JOINT_STATE_TYPES
        if self._joints:
            return self._joint_vector(msg)
        if self._plan is not None:
            fast = self._read_plan(msg, self._plan)
            if fast is not None:
                return fast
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
        if not self._planned:
            self._plan, self._planned = _plan(msg), True
        return values

    def _joint_vector(self, msg: Any) -> np.ndarray | None:
        named = joint_values(msg, self.topic)
        if not self.seen:
            self.seen = tuple(named)
        if self._index is None:
            if self.select and not all(any(_selects(sel, n) for n in named)
                                       for sel in self.select):
                self.skipped += 1  # bind to the first message that has every selected joint
                return None
            self._bind(tuple(named), "sensor_msgs/msg/JointState")
        missing = [n for n in self.names if n not in named]
        if missing:
            if self.select:
                self.skipped += 1
                return None
            raise ConvertError(
                f"{self.topic}: a JointState message has {_some(tuple(named))} but the first had "
                f"{_some(self.names)}; pick the joints to keep with [topics] action_fields "
                f"(e.g. {self.names[0]!r}), and messages without them are left out")
        return np.array([named[n] for n in self.names], dtype=np.float64)

    def unmatched(self) -> str:
        """Why no message was used ('' when one was, or none came): a selection that no
        ``JointState`` message satisfies."""
        if self._index is not None or not self.skipped:
            return ""
        return (f"{self.topic}: none of its {self.skipped} JointState message(s) has every "
                f"field of {list(self.select)}; the first had {_some(self.seen)}")

    def _read_plan(self, msg: Any, plan: list[tuple[tuple[str, ...], int]]
                   ) -> np.ndarray | None:
        """The vector through the plan of the first message (None: the message differs from
        it; the caller then takes the slow path, which reports how)."""
        parts: list[np.ndarray] = []
        for attrs, size in plan:
            v = msg
            for a in attrs:
                v = getattr(v, a, None)
            if size < 0:
                if not isinstance(v, (bool, int, float, np.number)):
                    return None
                parts.append(np.array([v], np.float64))
            else:
                if not isinstance(v, np.ndarray) or v.size != size:
                    return None
                parts.append(v.ravel().astype(np.float64))
        values = np.concatenate(parts) if parts else np.zeros(0)
        assert self._index is not None
        return values[self._index]

    def _bind(self, names: tuple[str, ...], msgtype: str) -> None:
        if not names:
            raise ConvertError(f"{self.topic}: {msgtype} has no numeric fields; an action or "
                               "state topic needs numbers (Float32MultiArray, Twist, ...)")
        if not self.select:
            index = list(range(len(names)))
        else:
            index = []
            for sel in self.select:
                hits = [i for i, n in enumerate(names) if _selects(sel, n)]
                if not hits:
                    raise ConvertError(f"{self.topic}: field {sel!r} is not a numeric field of "
                                       f"{msgtype}; its numeric fields are {list(names)}")
                index += hits
        self._all = names
        self._index = index
        self.names = tuple(names[i] for i in index)


def _selects(path: str, name: str) -> bool:
    """Whether field ``path`` selects the field ``name`` (itself, or anything under it)."""
    return name == path or name.startswith(path + ".") or name.startswith(path + "[")


def _some(names: Sequence[str], n: int = 6) -> str:
    shown = ", ".join(list(names)[:n])
    return f"[{shown}{', ...' if len(names) > n else ''}]"


def _plan(msg: Any) -> list[tuple[tuple[str, ...], int]] | None:
    """How to read a message's numbers without walking it: (attribute path, array size or -1
    for a scalar) per numeric field, in :func:`flatten` order; None when the message holds
    lists of messages (their lengths may vary: those take the walk)."""
    plan: list[tuple[tuple[str, ...], int]] = []

    def walk(value: Any, attrs: tuple[str, ...]) -> bool:
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            if getattr(value, "__msgtype__", "") in SKIPPED_TYPES:
                return True
            return all(walk(getattr(value, f.name), (*attrs, f.name))
                       for f in _value_fields(value))
        if isinstance(value, np.ndarray):
            if value.dtype.kind in "biuf":
                plan.append((attrs, int(value.size)))
            return True
        if isinstance(value, (list, tuple)):
            return all(isinstance(v, str) for v in value)  # strings carry no numbers
        if isinstance(value, (bool, int, float, np.number)):
            plan.append((attrs, -1))
        return True

    return plan if walk(msg, ()) else None


_NUMERIC_BASES = {"bool", "byte", "char", "int8", "uint8", "int16", "uint16", "int32", "uint32",
                  "int64", "uint64", "float32", "float64"}


def has_numbers(fielddefs: Mapping[str, Any], msgtype: str) -> bool:
    """Whether messages of ``msgtype`` carry numbers (outside headers and layouts), from a
    rosbags typestore's ``fielddefs`` (False for a type it does not define)."""
    seen: set[str] = set()

    def walk(name: str) -> bool:
        if name in SKIPPED_TYPES or name in seen or name not in fielddefs:
            return False
        seen.add(name)
        return any(node(desc) for _, desc in fielddefs[name][1])

    def node(desc: Any) -> bool:
        kind, detail = desc
        kind = int(kind)
        if kind == 1:  # BASE: (type name, bound)
            return str(detail[0]) in _NUMERIC_BASES
        if kind == 2:  # NAME: a nested message
            return walk(str(detail))
        return node(detail[0])  # ARRAY / SEQUENCE: (element, count)

    return walk(msgtype)


def _quaternion_groups(names: Sequence[str]) -> list[int]:
    """Start indices of ``<p>.x, <p>.y, <p>.z, <p>.w`` runs whose ``<p>`` is an orientation."""
    starts = []
    for i in range(len(names) - 3):
        stem = names[i][:-2]
        if (stem.endswith("orientation") or stem.endswith("rotation")) and \
                list(names[i : i + 4]) == [f"{stem}.{c}" for c in "xyzw"]:
            starts.append(i)
    return starts


def delta(names: Sequence[str], before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """The change from ``before`` to ``after`` (vectors named ``names``): ``after - before``,
    except that an orientation quaternion (``*.orientation.x..w``) becomes the rotation from
    one to the other, ``q_after * conj(q_before)`` (x, y, z, w; w >= 0)."""
    out = np.asarray(after, np.float64) - np.asarray(before, np.float64)
    for i in _quaternion_groups(names):
        out[i : i + 4] = _relative_rotation(before[i : i + 4], after[i : i + 4])
    return out


def _relative_rotation(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """q1 * conj(q0) for quaternions (x, y, z, w), normalised, with w >= 0."""
    x0, y0, z0, w0 = (float(v) for v in q0)
    x1, y1, z1, w1 = (float(v) for v in q1)
    x0, y0, z0 = -x0, -y0, -z0  # conj(q0)
    q = np.array([w1 * x0 + x1 * w0 + y1 * z0 - z1 * y0,
                  w1 * y0 - x1 * z0 + y1 * w0 + z1 * x0,
                  w1 * z0 + x1 * y0 - y1 * x0 + z1 * w0,
                  w1 * w0 - x1 * x0 - y1 * y0 - z1 * z0])
    n = float(np.linalg.norm(q))
    if n > 0:
        q /= n
    return -q if q[3] < 0 else q
