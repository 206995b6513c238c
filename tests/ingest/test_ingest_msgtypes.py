"""Message type names in every spelling bags use."""

from __future__ import annotations

import pytest
from rosbags.typesys.msg import normalize_msgtype

from vpa.ingest.msgtypes import IMAGE_TYPES, canonical, is_image


@pytest.mark.parametrize("name", ["sensor_msgs/Image", "sensor_msgs/msg/Image", "tf/tfMessage",
                                  "a/b/c/Type", "pkg/action/Do", "foxglove.RawImage"])
def test_type_names_normalise_as_rosbags_does(name: str) -> None:
    assert canonical(name) == (normalize_msgtype(name) if "/" in name else name)


def test_image_types_in_every_spelling() -> None:
    for name in ("sensor_msgs/Image", "sensor_msgs/msg/Image", "sensor_msgs/CompressedImage",
                 "foxglove.CompressedImage", "foxglove.RawImage"):
        assert is_image(name)
    assert not is_image("std_msgs/String") and not is_image("sensor_msgs/msg/Imu")
    assert all(canonical(t) == t for t in IMAGE_TYPES)
