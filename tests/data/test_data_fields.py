"""Numbers out of ROS messages: flattening, the fast read of later messages, deltas."""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from vpa.data.fields import NumericFields, delta, flatten, has_numbers
from vpa.errors import ConvertError

STORE = get_typestore(Stores.ROS2_HUMBLE)
T = STORE.types


def _joint_state(pos: list[float], vel: list[float], names: tuple[str, ...] = ("a", "b"),
                 effort: list[float] | None = None) -> object:
    stamp = T["builtin_interfaces/msg/Time"](sec=1, nanosec=2)
    return T["sensor_msgs/msg/JointState"](
        header=T["std_msgs/msg/Header"](stamp=stamp, frame_id="base"), name=list(names),
        position=np.array(pos, float), velocity=np.array(vel, float),
        effort=np.array(effort or [], float))


def _array(values: list[float]) -> object:
    layout = T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
    return T["std_msgs/msg/Float64MultiArray"](layout=layout, data=np.array(values, float))


def _twist(lx: float, az: float) -> object:
    v3 = T["geometry_msgs/msg/Vector3"]
    return T["geometry_msgs/msg/Twist"](linear=v3(x=lx, y=0.0, z=0.0), angular=v3(x=0.0, y=0.0,
                                                                                  z=az))


def test_later_messages_read_like_the_first() -> None:
    fields = NumericFields("/cmd")
    first = fields(_array([1, 2, 3]))
    assert fields.names == ("data[0]", "data[1]", "data[2]")
    np.testing.assert_array_equal(first, [1, 2, 3])
    for k in range(5):
        msg = _array([k, -k, 0.5])
        np.testing.assert_array_equal(fields(msg), [v for _, v in flatten(msg)])
    with pytest.raises(ConvertError, match="variable-length actions are not supported"):
        fields(_array([1, 2, 3, 4]))


def test_selected_fields_keep_their_order() -> None:
    fields = NumericFields("/cmd", ["angular", "linear.x"])
    np.testing.assert_array_equal(fields(_twist(1, 2)), [0, 0, 2, 1])
    np.testing.assert_array_equal(fields(_twist(5, 6)), [0, 0, 6, 5])
    assert fields.names == ("angular.x", "angular.y", "angular.z", "linear.x")
    with pytest.raises(ConvertError, match=r"field 'twist' is not a numeric field"):
        NumericFields("/cmd", ["twist"])(_twist(1, 2))


def test_joint_states_are_read_by_joint_name_in_any_order() -> None:
    fields = NumericFields("/joint_states")
    np.testing.assert_array_equal(fields(_joint_state([1, 2], [3, 4])), [1, 2, 3, 4])
    assert fields.names == ("position.a", "position.b", "velocity.a", "velocity.b")
    # the driver lists its joints the other way round: the values follow the names
    np.testing.assert_array_equal(fields(_joint_state([2, 1], [4, 3], ("b", "a"))),
                                  [1, 2, 3, 4])
    # more joints or arrays than the first message: the first one's are kept
    np.testing.assert_array_equal(
        fields(_joint_state([5, 6, 7], [8, 9, 10], ("a", "b", "c"), [0, 0, 0])), [5, 6, 8, 9])
    # fewer: with no selection that is one line naming the fix
    with pytest.raises(ConvertError, match=r"/joint_states: a JointState message has "
                       r"\[position.c, velocity.c\] but the first had \[position.a, .*"
                       r"action_fields \(e.g. 'position.a'\)"):
        fields(_joint_state([1], [2], ("c",)))
    with pytest.raises(ConvertError, match="3 position value"):
        NumericFields("/j")(_joint_state([1, 2, 3], [1, 2]))
    with pytest.raises(ConvertError, match=r"names joint\(s\) \['a'\] twice"):
        NumericFields("/j")(_joint_state([1, 2], [1, 2], ("a", "a")))


def test_selected_joints_skip_the_messages_without_them() -> None:
    # an arm and a gripper publish on one topic: select the arm's joints
    fields = NumericFields("/joint_states", ["position.a", "velocity.b"])
    assert fields(_joint_state([9], [9], ("grip",))) is None  # before any arm message
    np.testing.assert_array_equal(fields(_joint_state([1, 2], [3, 4])), [1, 4])
    assert fields(_joint_state([9], [9], ("grip",))) is None
    np.testing.assert_array_equal(fields(_joint_state([2, 1], [4, 3], ("b", "a"))), [1, 4])
    assert fields.skipped == 2 and fields.unmatched() == ""
    typo = NumericFields("/joint_states", ["position.shoulder"])
    assert typo(_joint_state([1, 2], [3, 4])) is None
    assert typo.unmatched() == ("/joint_states: none of its 1 JointState message(s) has every "
                                "field of ['position.shoulder']; the first had [position.a, "
                                "position.b, velocity.a, velocity.b]")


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


def test_message_constants_are_not_values() -> None:
    log = get_typestore(Stores.ROS1_NOETIC).types["rosgraph_msgs/msg/Log"]
    stamp = T["builtin_interfaces/msg/Time"](sec=1, nanosec=2)
    msg = log(header=T["std_msgs/msg/Header"](stamp=stamp, frame_id=""), level=2, name="n",
              msg="m", file="f", function="g", line=7, topics=[])
    assert [n for n, _ in flatten(msg)] == ["level", "line"]  # not DEBUG, INFO, ...
    fields = NumericFields("/rosout")
    np.testing.assert_array_equal(fields(msg), [2, 7])
    np.testing.assert_array_equal(fields(msg), [2, 7])  # the planned read too
