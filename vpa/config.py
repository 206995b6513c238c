"""What every job config shares: building a frozen dataclass from a dict, refusing unknown keys.

(The model configs have their own richer base, :class:`vpa.models.common.ConfigBase`.)
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from vpa.errors import SpecError


def known_fields(cls: type, data: Mapping[str, Any], what: str) -> dict[str, Any]:
    """``data`` as a dict, after checking every key is a field of the dataclass ``cls``.

    Raises:
        SpecError: naming the unknown keys and the allowed ones.
    """
    allowed = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise SpecError(f"{what}: unknown key(s) {unknown}; allowed: {allowed}")
    return dict(data)
