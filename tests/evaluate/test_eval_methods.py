"""Method names: parsing, the batch-RL variants, the row label read back from an episode."""

from __future__ import annotations

import pytest

from vpa.baselines.batch_rl import PAPER_VARIANTS, BatchRLVariant
from vpa.errors import SpecError
from vpa.evaluate.methods import outcome_label, parse_methods, split_methods, title


def test_split_keeps_batch_rl_parts_together() -> None:
    text = "vpa,batch-rl:positions,real-r,2k,inverse-only,batch-rl:image,embedded-r,30k"
    assert split_methods(text) == ["vpa", "batch-rl:positions,real-r,2k", "inverse-only",
                                   "batch-rl:image,embedded-r,30k"]


def test_parse_methods_expands_and_deduplicates() -> None:
    ms = parse_methods(["vpa,vpa:hand", "batch-rl", "batch-rl:real-r,positions,2000"])
    names = [m.name for m in ms]
    assert names[:2] == ["vpa", "vpa:hand"]
    assert names[2:] == [v.name for v in PAPER_VARIANTS]  # the repeat is dropped
    assert ms[1].select == "hand" and ms[0].select == "auto"
    assert [v.title for v in PAPER_VARIANTS][-1] == "Batch RL (image, embedded r, 30k)"


@pytest.mark.parametrize("variant", PAPER_VARIANTS)
def test_variant_names_round_trip(variant: BatchRLVariant) -> None:
    assert BatchRLVariant.parse(variant.name) == variant


@pytest.mark.parametrize(("text", "match"), [
    ("batch-rl:positions", "names a state"),
    ("batch-rl:positions,real-r,lots", "unknown method 'lots'"),
    ("batch-rl:positions,image,real-r", "did not understand"),
    ("batch-rl:image,real-r,2k,5k", "did not understand"),
    ("dqn", "unknown method"),
])
def test_bad_method_names(text: str, match: str) -> None:
    with pytest.raises(SpecError, match=match):
        parse_methods(text)


def test_outcome_label() -> None:
    assert outcome_label("vpa", "auto", "interpolate", "block-wall") == ("vpa", -1)
    assert outcome_label("vpa", "index:3", "interpolate", "block-wall") == ("vpa:hand", 3)
    assert outcome_label("vpa", "auto", "astar", "block-wall") == ("vpa+astar", -1)
    assert outcome_label("vpa", "index:0", "astar", "block-wall") == ("vpa+astar:hand", 0)
    assert outcome_label("vpa", "auto", "astar", "rope-static") == ("vpa", -1)
    assert outcome_label("inverse-only", "auto", "astar", "rope-static") == ("inverse-only", -1)
    assert title("vpa+astar:hand") == "VPA [astar] (hand-selected)"
    assert outcome_label("vpa", "index:2", "astar", "block-wall", True) == (
        "vpa+astar+final:hand", 2)
    assert outcome_label("vpa", "auto", "interpolate", "two-block", True) == ("vpa+final", -1)
    assert outcome_label("inverse-only", "auto", "", "two-block", True) == ("inverse-only", -1)
    assert title("vpa+astar+final:hand") == "VPA [astar] + final approach (hand-selected)"
    assert title("vpa+final") == "VPA + final approach (autoselected plan)"


def test_final_approach_methods() -> None:
    from vpa.evaluate.run import EvalConfig, act_config_for

    got = parse_methods("vpa+final,vpa+final:hand,vpa+final:first,vpa")
    assert [(m.name, m.select, m.final) for m in got] == [
        ("vpa+final", "auto", True), ("vpa+final:hand", "hand", True),
        ("vpa+final:first", "first", True), ("vpa", "auto", False)]
    with pytest.raises(SpecError, match=r"unknown method 'inverse-only\+final'"):
        parse_methods("inverse-only+final")
    cfg = EvalConfig(suite="two-block", methods=("vpa+final:hand",), out="x", cigan="c",
                     inverse="i")
    act = act_config_for("two-block", cfg, got[1], 3)
    assert act.final_approach and act.plan.select == "index:3"
    assert not act_config_for("two-block", cfg, got[3], 0).final_approach
    assert title("batch-rl:image,real-r,2k") == "Batch RL (image, real r, 2k)"


def test_variant_parse_names_what_it_did_not_understand() -> None:
    with pytest.raises(SpecError, match=r"did not understand \['lots'\]"):
        BatchRLVariant.parse("batch-rl:positions,real-r,lots")


def test_planner_methods() -> None:
    from vpa.evaluate.run import EvalConfig, act_config_for

    got = parse_methods("vpa+graph,vpa+graph+final:hand,vpa+astar:first")
    assert [(m.name, m.planner, m.select, m.final) for m in got] == [
        ("vpa+graph", "graph", "auto", False), ("vpa+graph+final:hand", "graph", "hand", True),
        ("vpa+astar:first", "astar", "first", False)]
    for bad in ("vpa+final+graph", "vpa+graph+astar", "vpa+dijkstra", "inverse-only+graph"):
        with pytest.raises(SpecError, match="unknown method"):
            parse_methods(bad)
    cfg = EvalConfig(suite="block-wall", methods=("vpa+graph",), out="x", cigan="c",
                     inverse="i")
    act = act_config_for("block-wall", cfg, got[1], 2)
    assert act.plan.planner == "graph" and act.final_approach and act.plan.select == "index:2"
    paper = act_config_for("block-wall", cfg, parse_methods("vpa")[0], 0)
    assert (paper.plan.planner, paper.final_approach) == ("interpolate", False)
    assert act_config_for("rope-static", cfg, parse_methods("vpa")[0], 0).plan.planner == "astar"
    # the best configuration measured: a graph plan and the final approach
    (best,) = parse_methods("best")
    assert best.name == "vpa+graph+final" and (best.planner, best.final) == ("graph", True)
    rope = act_config_for("rope-moving", cfg, best, -1)
    assert (rope.plan.planner, rope.final_approach, rope.plan.graph.redraw_retries,
            rope.reconstruct_observation) == ("graph", True, 20, "auto")
    assert EvalConfig(suite="block-wall", out="x", cigan="c", inverse="i").methods == (
        "vpa+graph+final", "inverse-only")
    # the row label read back from an episode is the method's name
    assert outcome_label("vpa", "index:2", "graph", "block-wall", True) == (
        "vpa+graph+final:hand", 2)
    assert title("vpa+graph+final") == "VPA [graph] + final approach (autoselected plan)"


def test_graph_frames_hand_runs_its_one_candidate() -> None:
    from vpa.evaluate.run import jobs_of
    from vpa.evaluate.suites import load_suite

    suite = load_suite("block-wall").head(2)
    jobs = jobs_of(suite, parse_methods("vpa+graph-frames:hand,vpa+graph:hand"), 8)
    per = {m: sorted(j.candidate for j in jobs if j.method.name == m and
                     j.task.task_id == suite.tasks[0].task_id)
           for m in ("vpa+graph-frames:hand", "vpa+graph:hand")}
    assert per == {"vpa+graph-frames:hand": [0], "vpa+graph:hand": list(range(8))}
