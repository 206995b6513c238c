"""The domain profiles: one per domain, and what the rest of vpa reads from them."""

from __future__ import annotations

import pytest

from vpa import domains
from vpa.errors import SpecError
from vpa.evaluate import paper
from vpa.sim import ENV_NAMES


def test_one_profile_per_simulated_domain() -> None:
    assert set(domains.PROFILES) == set(ENV_NAMES)
    for name, p in domains.PROFILES.items():
        assert p.name == name and p.env in ENV_NAMES
        assert p.paper_planner in ("interpolate", "astar")
        assert p.palette.expected >= 1 and p.palette.objects
        assert set(p.act) <= {"steps_per_waypoint", "max_steps"}


def test_what_the_rope_asks_for() -> None:
    rope = domains.profile("rope-moving")
    assert rope.net_defaults("cigan") == {"z_dim": 0, "recon_fg_share": 0.05}
    assert rope.net_defaults("cigan", context=True) == {"z_dim": 0, "recon_fg_share": 0.12}
    assert rope.net_defaults("inverse") == {}
    assert domains.graph_defaults("rope-static") == {"redraw_retries": 20}
    assert rope.symmetries == "none" and rope.suite.scene_per_task
    assert domains.profile("block-wall").symmetries == "d4"
    assert domains.profile("block-wall").net_defaults("cigan") == {}


def test_unknown_domains() -> None:
    with pytest.raises(SpecError, match=r"unknown domain 'mars'; domains are two-block, "):
        domains.profile("mars")
    assert domains.find("my-robot") is None
    assert domains.act_defaults("my-robot") == {"steps_per_waypoint": 1, "max_steps": 100}
    assert domains.graph_defaults("my-robot") == {"redraw_retries": 0}


def test_the_papers_numbers_come_from_the_profiles() -> None:
    assert paper.table_name("two-block") == "Table I" and paper.table_name("rope-static") is None
    assert paper.paper_row("block-wall", "vpa:hand") == domains.profile(
        "block-wall").paper_row("vpa:hand")
    assert paper.paper_row("block-wall", "vpa:hand").success_rate == 0.95  # type: ignore[union-attr]
    assert set(paper.TABLES) == {"two-block", "block-wall"}
