"""Numbers out of ROS messages: flattening, the fast read of later messages, deltas."""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from vpa.data.fields import NumericFields, delta, flatten, has_numbers
from vpa.errors import ConvertError

STORE = get_typestore(Stores.ROS2_HUMBLE)
T = STORE.types


def _joint_state(pos: list[float], vel: list[float]) -> object:
    stamp = T["builtin_interfaces/msg/Time"](sec=1, nanosec=2)
    return T["sensor_msgs/msg/JointState"](
        header=T["std_msgs/msg/Header"](stamp=stamp, frame_id="base"), name=["a", "b"],
        position=np.array(pos), velocity=np.array(vel), effort=np.zeros(0))


def test_later_messages_read_like_the_first() -> None:
    fields = NumericFields("/joints")
    first = fields(_joint_state([1, 2], [3, 4]))
    assert fields.names == ("position[0]", "position[1]", "velocity[0]", "velocity[1]")
    np.testing.assert_array_equal(first, [1, 2, 3, 4])
    for k in range(5):
        msg = _joint_state([k, -k], [2 * k, 0.5])
        np.testing.assert_array_equal(fields(msg), [v for _, v in flatten(msg)])
    with pytest.raises(ConvertError, match="variable-length actions are not supported"):
        fields(_joint_state([1, 2, 3], [1, 2, 3]))


def test_selected_fields_keep_their_order() -> None:
    fields = NumericFields("/joints", ["velocity", "position[0]"])
    np.testing.assert_array_equal(fields(_joint_state([1, 2], [3, 4])), [3, 4, 1])
    np.testing.assert_array_equal(fields(_joint_state([5, 6], [7, 8])), [7, 8, 5])
    with pytest.raises(ConvertError, match=r"field 'effort\[0\]' is not a numeric field"):
        NumericFields("/joints", ["effort[0]"])(_joint_state([1, 2], [3, 4]))


def test_has_numbers_from_type_definitions() -> None:
    defs = STORE.fielddefs
    assert has_numbers(defs, "geometry_msgs/msg/Twist")
    assert has_numbers(defs, "sensor_msgs/msg/JointState")
    assert not has_numbers(defs, "std_msgs/msg/String")
    assert not has_numbers(defs, "std_msgs/msg/Header")  # bookkeeping only
    assert not has_numbers(defs, "acme/msg/Unknown")


def test_delta_of_positions_and_orientations() -> None:
    names = ("p.position.x", "p.position.y", "p.orientation.x", "p.orientation.y",
             "p.orientation.z", "p.orientation.w")

    def pose(x: float, yaw: float) -> np.ndarray:
        return np.array([x, 2 * x, 0, 0, np.sin(yaw / 2), np.cos(yaw / 2)])

    d = delta(names, pose(1.0, 0.3), pose(1.5, 0.5))
    np.testing.assert_allclose(d, [0.5, 1.0, 0, 0, np.sin(0.1), np.cos(0.1)], atol=1e-12)
    # a turn through +-pi: the shorter way round, w >= 0
    d = delta(names, pose(0, 3.0), pose(0, -3.0))
    np.testing.assert_allclose(d[2:], [0, 0, np.sin((2 * np.pi - 6.0) / 2),
                                       np.cos((2 * np.pi - 6.0) / 2)], atol=1e-12)
    # names that are not an orientation are plain differences
    np.testing.assert_array_equal(delta(("a.x", "a.y", "a.z", "a.w"), np.zeros(4),
                                        np.ones(4)), np.ones(4))
