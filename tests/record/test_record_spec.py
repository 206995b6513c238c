"""Recorder specs: the shipped ones parse, and every kind of bad spec is refused, naming the
file, the key and the allowed values."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from support.record_kit import tiny_spec_text

from vpa.errors import SpecError
from vpa.log.metadata import sha256_text
from vpa.record.policies import POLICIES, make_policy
from vpa.record.spec import check_env, load_spec, parse_spec
from vpa.sim import ENV_NAMES

RECORDERS = Path(__file__).resolve().parents[2] / "recorders"
SHIPPED = sorted(RECORDERS.glob("*.toml"))


def test_a_tiny_spec_parses_with_defaults() -> None:
    text = tiny_spec_text(domain="two-block", policy="human", episodes=7, steps=5, seed=3)
    text = text.replace("image_size = 64\n", "").replace("flush_every = 2\n", "")
    text = text.replace('stream = "observation"\n', "")  # the policy's stream is the default
    spec = parse_spec(text, name="tiny", path="specs/tiny.toml")
    assert (spec.name, spec.domain, spec.policy, spec.stream) == (
        "tiny", "two-block", "human", "observation")
    assert (spec.episodes, spec.steps_per_episode, spec.seed) == (7, 5, 3)
    assert (spec.image_size, spec.flush_every, spec.compression) == (64, 8, "lz4")
    assert spec.transitions == 35
    assert spec.sha256 == sha256_text(text)
    assert spec.text == text
    assert spec.env_params == {}
    assert spec.description == "tiny test spec"


def test_env_params_are_kept() -> None:
    spec = parse_spec(tiny_spec_text(params='wall = "random"\nmax_offset_m = 0.04'), "t")
    assert spec.env_params == {"wall": "random", "max_offset_m": 0.04}


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_every_shipped_spec_parses_and_builds_its_env(path: Path) -> None:
    spec = load_spec(path)
    assert spec.name == path.stem
    assert spec.path == str(path)
    assert spec.domain in ENV_NAMES
    assert path.stem == f"{spec.domain}-{spec.policy}"
    assert spec.stream == make_policy(spec.policy).stream
    assert 20 <= spec.steps_per_episode <= 50
    env = check_env(spec)
    try:
        assert env.name == spec.domain
    finally:
        env.close()


def test_every_domain_and_policy_has_a_shipped_spec() -> None:
    names = {p.stem for p in SHIPPED}
    assert names == {f"{d}-{p}" for d in ENV_NAMES for p in POLICIES}


def test_two_block_mirrors_the_paper() -> None:
    human = load_spec(RECORDERS / "two-block-human.toml")
    poke = load_spec(RECORDERS / "two-block-random-poke.toml")
    assert poke.transitions == 2000 and poke.stream == "labelled"
    assert human.transitions + poke.transitions == 30000 and human.stream == "observation"
    assert human.seed != poke.seed  # the two streams do not share start states


def _spec(**kw: object) -> str:
    return tiny_spec_text(**kw)  # type: ignore[arg-type]


BAD = {
    "unknown top-level key": (
        "foo = 1\n" + _spec(),
        r"unknown key 'foo'; allowed: \[source\], \[policy\], \[record\], description"),
    "unknown key in a table": (
        _spec().replace("episodes = 3", "episode = 3"),
        r"unknown key record\.episode; allowed in \[record\]: stream, episodes, "
        r"steps_per_episode, seed, flush_every, compression"),
    "wrong type": (
        _spec().replace("episodes = 3", 'episodes = "3"'),
        r"record\.episodes = '3' must be an integer, not str"),
    "bool is not an integer": (
        _spec().replace("seed = 0", "seed = true"),
        r"record\.seed = True must be an integer, not bool"),
    "domain not a string": (
        _spec().replace('domain = "block-wall"', "domain = 3"),
        r"source\.domain = 3 must be a string"),
    "unknown domain": (
        _spec(domain="three-block"),
        r"source\.domain = 'three-block': unknown domain; allowed: 'two-block', "
        r"'block-wall', 'rope-static', 'rope-moving'"),
    "unknown policy": (
        _spec().replace('name = "random-poke"', 'name = "expert"'),
        r"policy\.name = 'expert': unknown policy; allowed: 'random-poke', 'human'"),
    "unknown stream": (
        _spec().replace('stream = "labelled"', 'stream = "execution"'),
        r"record\.stream = 'execution': unknown stream; allowed: 'labelled', 'observation'"),
    "stream does not match the policy": (
        _spec().replace('stream = "labelled"', 'stream = "observation"'),
        r"record\.stream = 'observation' does not match policy\.name = 'random-poke', which "
        r"records the 'labelled' stream; allowed: 'labelled'"),
    "human cannot be labelled": (
        _spec(policy="human").replace('stream = "observation"', 'stream = "labelled"'),
        r"record\.stream = 'labelled' does not match policy\.name = 'human'.*allowed: "
        r"'observation'"),
    "missing key": (
        _spec().replace("seed = 0\n", ""),
        r"missing key record\.seed \(an integer\)"),
    "missing table": (
        _spec().replace('[policy]\nname = "random-poke"\n', ""),
        r"missing key policy\.name \(a string\)"),
    "table that is not a table": (
        'source = "block-wall"\n' + _spec().split("[policy]")[1].join(["[policy]", ""]),
        r"source must be a table \(\[source\]\), got str"),
    "zero episodes": (
        _spec(episodes=0), r"record\.episodes = 0: must be in \[1, 1000000\]"),
    "too many episodes": (
        _spec(episodes=10**20), r"record\.episodes = 100000000000000000000: must be in "
                                r"\[1, 1000000\]"),
    "zero steps": (
        _spec(steps=0), r"record\.steps_per_episode = 0: must be in \[1, 10000\]"),
    "too many steps": (
        _spec(steps=10**9), r"record\.steps_per_episode = 1000000000: must be in \[1, 10000\]"),
    "negative seed": (
        _spec(seed=-1), r"record\.seed = -1: must be in \[0, 9223372036854775807\]"),
    "zero flush_every": (
        _spec(flush_every=0), r"record\.flush_every = 0: must be >= 1"),
    "zero image size": (
        _spec().replace("image_size = 64", "image_size = 0"),
        r"source\.image_size = 0: must be >= 1"),
    "unknown compression": (
        _spec() + 'compression = "gzip"\n',
        r"record\.compression = 'gzip': unknown compression; allowed: 'none', 'lz4', 'zstd'"),
    "unknown env param": (
        _spec(params='wal = "random"'),
        r"unknown key source\.params\.wal for domain 'block-wall'; allowed in "
        r"\[source\.params\]: wall, wall_x_m, .*renderer"),
    "params not a table": (
        _spec().replace("[source.params]\n", "").replace("image_size = 64",
                                                          "image_size = 64\nparams = 3"),
        r"source\.params = 3 must be a table, not int"),
    "not TOML": (
        _spec().replace("episodes = 3", "episodes = = 3"), r"not valid TOML"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_spec_names_file_key_and_allowed_values(case: str, tmp_path: Path) -> None:
    text, pattern = BAD[case]
    path = tmp_path / "bad-spec.toml"
    path.write_text(text)
    with pytest.raises(SpecError, match=re.escape(str(path)) + r": .*" + pattern):
        load_spec(path)


def test_every_problem_is_reported_at_once(tmp_path: Path) -> None:
    text = (_spec(domain="three-block", episodes=0).replace("seed = 0\n", "")
            + "colour = 'red'\n")
    path = tmp_path / "many.toml"
    path.write_text(text)
    with pytest.raises(SpecError) as info:
        load_spec(path)
    message = str(info.value)
    assert message.startswith(f"{path}: 4 problems: ")
    for part in ("unknown key record.colour", "source.domain = 'three-block'",
                 "record.episodes = 0", "missing key record.seed"):
        assert part in message
    assert "\n" not in message  # the command prints it as one line


def test_missing_file_is_a_spec_error(tmp_path: Path) -> None:
    with pytest.raises(SpecError, match=r"nope\.toml: cannot read the recorder spec"):
        load_spec(tmp_path / "nope.toml")


def test_bad_env_param_value_is_reported_when_the_env_is_built(tmp_path: Path) -> None:
    path = tmp_path / "sideways.toml"
    path.write_text(_spec(params='wall = "sideways"'))
    spec = load_spec(path)  # the name is fine; the value is the domain's to judge
    with pytest.raises(SpecError, match=re.escape(str(path)) +
                       r": source\.params: block-wall: wall='sideways' is not allowed; "
                       r"choose one of \('fixed', 'random'\)"):
        check_env(spec)


def test_image_size_must_match_the_domain(tmp_path: Path) -> None:
    path = tmp_path / "small.toml"
    path.write_text(_spec().replace("image_size = 64", "image_size = 32"))
    with pytest.raises(SpecError, match=r"source\.image_size = 32: the block-wall domain "
                                        r"renders 64x64 images; allowed: 64"):
        check_env(load_spec(path))


def test_overrides_make_a_new_spec_and_are_recorded() -> None:
    spec = parse_spec(_spec(episodes=3, seed=0), "t")
    same = spec.with_overrides(episodes=3, seed=0)
    assert same is spec and same.overrides == {}
    more = spec.with_overrides(episodes=9, seed=5)
    assert (more.episodes, more.seed, more.overrides) == (9, 5, {"episodes": 9, "seed": 5})
    assert (spec.episodes, spec.seed) == (3, 0)  # frozen: the original is untouched
    assert more.sha256 == spec.sha256  # the text stays as written
    with pytest.raises(SpecError,
                       match=r"--episodes 0: must be in \[1, 1000000\]; --seed -2: must be"):
        spec.with_overrides(episodes=0, seed=-2)


def test_unknown_policy_name_in_the_registry() -> None:
    with pytest.raises(SpecError, match=r"unknown policy 'nope'; allowed: 'random-poke', "
                                        r"'human'"):
        make_policy("nope")
    assert make_policy("random-poke").stream == "labelled"
    assert make_policy("human").stream == "observation"
