"""The config base: nested round trips, dotted overrides, one-line errors, help from docstrings."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import pytest

from vpa.config import (
    Config,
    bounded,
    choices_of,
    default_of,
    field_help,
    first_difference,
    parse_set,
)
from vpa.errors import SpecError


class Mode(enum.StrEnum):
    FAST = "fast"
    SLOW = "slow"


@dataclass(frozen=True)
class Inner(Config):
    """Inner settings.

    Attributes:
        k: neighbours per node,
            over two lines.
        rate: a rate in (0, 1].
    """

    k: int = bounded(8, ge=1)
    rate: float = bounded(0.5, gt=0.0, le=1.0)


@dataclass(frozen=True)
class Outer(Config):
    """Outer settings.

    Attributes:
        mode: how fast.
        sizes: a list of sizes.
        inner: the inner settings.
        label: a name.
    """

    mode: Mode = Mode.FAST
    sizes: tuple[int, ...] = bounded((1, 2), ge=0)
    inner: Inner = field(default_factory=Inner)
    label: str = ""

    def problems(self) -> list[str]:
        return ["label 'bad' is reserved"] if self.label == "bad" else []


def test_round_trip_nested_and_enums() -> None:
    cfg = Outer.from_dict({"mode": "slow", "sizes": [3], "inner": {"k": 2}})
    assert cfg.mode is Mode.SLOW and cfg.sizes == (3,) and cfg.inner == Inner(k=2)
    assert Outer.from_dict(cfg.to_dict()) == cfg
    assert cfg.to_dict()["mode"] == "slow" and cfg.to_dict()["inner"]["rate"] == 0.5


def test_dotted_overrides_take_toml_literals() -> None:
    cfg = Outer().override(["inner.k=3", "inner.rate=1", "mode=slow", 'label="x y"',
                            "sizes=[4, 5]"])
    assert cfg.inner.k == 3 and cfg.inner.rate == 1.0 and isinstance(cfg.inner.rate, float)
    assert cfg.mode is Mode.SLOW and cfg.label == "x y" and cfg.sizes == (4, 5)
    assert parse_set("a.b=word") == (["a", "b"], "word")


@pytest.mark.parametrize(("item", "message"), [
    ("inner.kk=3", r"inner: unknown key\(s\) 'kk'; valid keys here: k, rate"),
    ("nope=1", r"outer config: unknown key\(s\) 'nope'; valid keys here: mode, sizes, inner"),
    ("inner.k=-2", r"^inner: k must be >= 1, got -2$"),
    ("inner.rate=nan", r"rate must be a finite number, got nan"),
    ("inner.rate=inf", r"rate must be a finite number, got inf"),
    ("inner.rate=2", r"rate must be <= 1, got 2"),
    ("inner.k=1.5", r"k must be an integer, got 1.5"),
    ("mode=medium", r"mode 'medium' is not one of fast, slow"),
    ("sizes=[-1]", r"sizes\[0\] must be >= 0, got -1"),
    ("label=bad", r"label 'bad' is reserved"),
    ("inner=3", r"inner: expected a table of settings, got 3"),
    ("=3", r"expected KEY=VALUE"),
    ("inner.k", r"expected KEY=VALUE"),
])
def test_bad_overrides_are_one_line(item: str, message: str) -> None:
    with pytest.raises(SpecError, match=message) as info:
        Outer().override([item])
    assert "\n" not in str(info.value)


def test_every_problem_reported_at_once() -> None:
    with pytest.raises(SpecError, match="k must be >= 1, got 0; rate must be > 0, got 0"):
        Inner(k=0, rate=0.0)


def test_help_defaults_choices_and_differences() -> None:
    assert field_help(Inner, "k") == "neighbours per node, over two lines."
    assert field_help(Outer, "inner") == "the inner settings."
    assert default_of(Outer, "mode") == "fast" and default_of(Outer, "inner")["k"] == 8
    assert choices_of(Outer, "mode") == ["fast", "slow"] and choices_of(Outer, "label") is None
    a, b = Outer().to_dict(), Outer().override(["inner.rate=0.25"]).to_dict()
    assert first_difference(a, b) == "inner.rate" and first_difference(a, a) is None
    assert math.isclose(Outer().get_path("inner.rate"), 0.5)


@dataclass(frozen=True)
class WithPresets(Config):
    """Presets.

    Attributes:
        k: a count.
        mode: how fast.
    """

    k: int = bounded(1, ge=1)
    mode: Mode = Mode.FAST


WithPresets.PRESET_TABLE = {"big": WithPresets(k=9)}


def test_presets_and_direct_construction_take_plain_values() -> None:
    assert WithPresets.preset("big") == WithPresets(k=9)
    assert WithPresets.preset("big", mode="slow").mode is Mode.SLOW
    with pytest.raises(SpecError, match="with presets config: unknown preset 'huge'; presets "
                                        "are big"):
        WithPresets.preset("huge")
    with pytest.raises(SpecError, match=r"unknown key\(s\) 'kk'"):
        WithPresets.preset("big", kk=1)
    # a str for an enum and a mapping for a nested config are converted, as from_dict does
    cfg = Outer(mode="slow", inner={"k": 3}, sizes=[4])  # type: ignore[arg-type]
    assert cfg.mode is Mode.SLOW and cfg.inner == Inner(k=3) and cfg.sizes == (4,)
    with pytest.raises(SpecError, match="mode 'medium' is not one of fast, slow"):
        Outer(mode="medium")  # type: ignore[arg-type]


def test_a_nested_table_may_depend_on_another_field() -> None:
    from vpa.train.config import TrainConfig

    cfg = TrainConfig.from_dict({"model": "vae", "dataset": "d", "out": "o"})
    assert cfg.override(["net.latent_dim=3"]).net.to_dict() == {"latent_dim": 3}
    assert TrainConfig.from_dict(cfg.override(["net.latent_dim=3"]).to_dict()).net.to_dict() == {
        "latent_dim": 3}
    with pytest.raises(SpecError, match=r"^net: unknown key\(s\) 'z_dim'; valid keys here: "
                                        r"channels, width, latent_dim, beta$"):
        cfg.override(["net.z_dim=0"])  # a CIGAN field, not the VAE's
    gan = TrainConfig.from_dict({"model": "cigan", "dataset": "d", "out": "o"})
    assert gan.override(["net.z_dim=0"]).net.to_dict() == {"z_dim": 0}
    with pytest.raises(SpecError, match="net: z_dim must be >= 0, got -1"):
        gan.override(["net.z_dim=-1"])
