"""Graph planning: A* over the encodings of the recorded frames (vpa.plan.graph)."""

from __future__ import annotations

import heapq
import itertools

import numpy as np
import pytest
import torch
from support.plan_kit import DOMAIN, Kit, scene_images

from vpa.data.index import DatasetIndex
from vpa.errors import PlanError, SpecError
from vpa.plan import PlanConfig, Planner
from vpa.plan.graph import GraphConfig, LatentGraph, nearest
from vpa.plan.planner import even_waypoints


def line_graph(n: int) -> LatentGraph:
    """Nodes 0..n-1 at x = 0..n-1 on a line, each linked to its neighbours only."""
    lat = np.zeros((n, 2), np.float32)
    lat[:, 0] = np.arange(n)
    i = np.concatenate([np.arange(n - 1), np.arange(1, n)])
    j = np.concatenate([np.arange(1, n), np.arange(n - 1)])
    order = np.lexsort((j, i))
    i, j = i[order], j[order]
    indptr = np.searchsorted(i, np.arange(n + 1))
    return LatentGraph(lat, np.arange(n), indptr, j, np.ones(len(j)))


def dijkstra(graph: LatentGraph, srcs: set[int], dsts: set[int]) -> float:
    """Shortest path length from any of ``srcs`` to any of ``dsts``."""
    best = dict.fromkeys(srcs, 0.0)
    heap = [(0.0, u) for u in srcs]
    while heap:
        d, u = heapq.heappop(heap)
        if u in dsts:
            return d
        if d > best[u]:
            continue
        for v, w in zip(graph.indices[graph.indptr[u]:graph.indptr[u + 1]],
                        graph.weights[graph.indptr[u]:graph.indptr[u + 1]], strict=True):
            if d + w < best.get(int(v), np.inf):
                best[int(v)] = d + w
                heapq.heappush(heap, (d + w, int(v)))
    return np.inf


def test_search_walks_the_edges_from_start_to_goal() -> None:
    g = line_graph(12)
    found = g.search(np.array([-0.1, 0.0]), np.array([11.2, 0.0]), connect=1)
    assert found.nodes.tolist() == list(range(12))  # no shortcut: only neighbours are linked
    np.testing.assert_allclose(found.latents[0], [-0.1, 0.0])
    np.testing.assert_allclose(found.latents[-1], [11.2, 0.0])
    assert found.stats()["hops"] == 13


def test_search_cost_equals_dijkstra_on_a_random_graph(kit: Kit) -> None:
    graph = LatentGraph.build(kit.load_cigan(), DatasetIndex.open(kit.dataset),
                              GraphConfig(neighbours=3, frame_check=0))
    rng = np.random.default_rng(0)
    for _ in range(5):
        a, b = rng.choice(graph.num_nodes, 2, replace=False)
        found = graph.search(graph.latents[a], graph.latents[b], connect=1)
        nodes = [int(np.flatnonzero(graph.rows == r)[0]) for r in found.nodes]
        # frames the model encodes alike are interchangeable ends (distance 0)
        same_a = set(np.flatnonzero((graph.latents == graph.latents[a]).all(1)).tolist())
        same_b = set(np.flatnonzero((graph.latents == graph.latents[b]).all(1)).tolist())
        assert nodes[0] in same_a and nodes[-1] in same_b
        cost = sum(float(np.linalg.norm(graph.latents[u] - graph.latents[v]))
                   for u, v in itertools.pairwise(nodes))
        assert cost == pytest.approx(dijkstra(graph, same_a, same_b), rel=1e-5, abs=1e-6)


def test_build_links_recorded_transitions_and_neighbours_both_ways(kit: Kit) -> None:
    index = DatasetIndex.open(kit.dataset)
    graph = LatentGraph.build(kit.load_cigan(), index, GraphConfig(neighbours=2, frame_check=0))
    assert graph.num_nodes == len(index.frames)
    edges = {(u, int(v)) for u in range(graph.num_nodes)
             for v in graph.indices[graph.indptr[u]:graph.indptr[u + 1]]}
    assert all((v, u) in edges for u, v in edges)  # symmetric
    assert all(u != v for u, v in edges)
    frame, nxt = index.column("frame"), index.column("next_frame")
    ok = nxt >= 0
    assert all((int(a), int(b)) in edges for a, b in zip(frame[ok], nxt[ok], strict=True)
               if a != b)
    knn = nearest(graph.latents, 2)
    assert all((u, int(v)) in edges for u in range(graph.num_nodes) for v in knn[u])
    d = np.linalg.norm(graph.latents[:, None] - graph.latents[None], axis=2)
    np.fill_diagonal(d, np.inf)
    np.testing.assert_allclose(np.sort(d, axis=1)[:, :2],
                               np.take_along_axis(d, knn, axis=1), rtol=1e-4, atol=1e-5)
    sub = LatentGraph.build(kit.load_cigan(), index, GraphConfig(neighbours=2, max_frames=20))
    assert sub.num_nodes == 20 and len(set(sub.rows.tolist())) == 20


def test_disconnected_goal_is_one_clear_error() -> None:
    lat = np.array([[0, 0], [1, 0], [10, 0], [11, 0]], np.float32)
    g = LatentGraph(lat, np.arange(4), np.array([0, 1, 2, 3, 4]), np.array([1, 0, 3, 2]),
                    np.ones(4))
    with pytest.raises(PlanError, match="no path from the start's nearest frames"):
        g.search(lat[0], lat[3], connect=1)


def test_even_waypoints_keep_path_points_and_both_ends() -> None:
    pts = np.stack([np.arange(41.0), np.zeros(41)], 1)
    assert even_waypoints(pts, 4).tolist() == [0, 10, 20, 30, 40]
    assert even_waypoints(pts[:3], 4).tolist() == [0, 1, 2]  # short path: every point
    bent = np.concatenate([pts[:5], np.stack([np.full(36, 4.0), np.arange(1, 37.0)], 1)])
    assert even_waypoints(bent, 2).tolist() == [0, 20, 40]  # by length along the path


def test_planner_decodes_a_graph_path(kit: Kit) -> None:
    g = kit.load_cigan()
    graph = LatentGraph.build(g, DatasetIndex.open(kit.dataset), GraphConfig(neighbours=3))
    start, goal, _, _, _ = scene_images(2)
    cfg = PlanConfig(planner="graph", waypoints=4, samples=2)
    result = Planner(g, cfg, classifier=kit.load_classifier(), domain=DOMAIN,
                     graph=graph).plan(start, goal)
    plan = result.plan
    assert result.planner == "graph" and 2 <= plan.latents.shape[0] <= 5
    with torch.no_grad():
        q = g.encode_q(torch.as_tensor(np.stack([start, goal])).permute(0, 3, 1, 2)
                       .float().mul(2 / 255).sub(1)).numpy()
    np.testing.assert_allclose(plan.latents[0], q[0], atol=1e-5)  # Q's mean, like the nodes
    np.testing.assert_allclose(plan.latents[-1], q[1], atol=1e-5)
    inner = plan.latents[1:-1]
    assert all(np.abs(graph.latents - row).sum(1).min() < 1e-6 for row in inner)
    assert result.search["nodes"] >= 1
    with pytest.raises(PlanError, match="graph planner needs"):
        Planner(g, cfg, domain=DOMAIN)
    with pytest.raises(SpecError, match="graph: neighbours must be >= 1, got 0"):
        PlanConfig.from_dict({"planner": "graph", "graph": {"neighbours": 0}})


def test_graph_frames_plan_shows_the_recorded_frames_at_its_nodes(kit: Kit) -> None:
    g = kit.load_cigan()
    index = DatasetIndex.open(kit.dataset)
    graph = LatentGraph.build(g, index, GraphConfig(neighbours=3))
    start, goal, _, _, _ = scene_images(2)
    cfg = PlanConfig(planner="graph-frames", waypoints=4, samples=3)
    result = Planner(g, cfg, classifier=kit.load_classifier(), domain=DOMAIN,
                     graph=graph).plan(start, goal)
    assert len(result.candidates) == 1 and result.planner == "graph-frames"
    images = result.plan.images
    np.testing.assert_array_equal(images[0], start)
    np.testing.assert_array_equal(images[-1], goal)
    frames = np.asarray(index.frames)
    for img in images[1:-1]:  # every inner waypoint is a recorded frame
        assert (frames == img).all(axis=(1, 2, 3)).any()
    assert result.plan.classifier.shape == (len(images) - 1,)
    with pytest.raises(PlanError, match="one candidate"):
        Planner(g, PlanConfig(planner="graph-frames", select="index:2"), domain=DOMAIN,
                graph=graph).plan(start, goal)


def test_graph_for_run_caches_the_graph_in_the_run_and_rebuilds_a_bad_cache(
        kit: Kit, tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import shutil

    from vpa.plan.graph import CACHE_DIR, graph_for_run

    run = tmp_path / "cigan"
    shutil.copytree(kit.cigan, run)
    shutil.rmtree(run / CACHE_DIR, ignore_errors=True)  # another test's graph of the kit
    g = kit.load_cigan()
    cfg = GraphConfig(neighbours=3)
    first = graph_for_run(g, cfg, str(kit.dataset), run)
    (cached,) = (run / CACHE_DIR).glob("*.npz")
    with monkeypatch.context() as m:  # read back, not rebuilt
        m.setattr(LatentGraph, "build", classmethod(lambda *a, **k: pytest.fail("rebuilt")))
        again = graph_for_run(g, cfg, str(kit.dataset), run)
    for name in ("latents", "rows", "indptr", "indices", "weights"):
        np.testing.assert_array_equal(getattr(again, name), getattr(first, name))
    np.testing.assert_array_equal(again.frame(int(again.rows[0])),
                                  DatasetIndex.open(kit.dataset).frames[again.rows[0]])
    graph_for_run(g, GraphConfig(neighbours=4), str(kit.dataset), run)  # other settings
    assert len(list((run / CACHE_DIR).glob("*.npz"))) == 2
    good = cached.read_bytes()
    for damaged in (b"not a graph", good[: len(good) // 2]):  # a damaged cache is rebuilt
        cached.write_bytes(damaged)
        rebuilt = graph_for_run(g, cfg, str(kit.dataset), run)
        np.testing.assert_array_equal(rebuilt.indices, first.indices)
    assert LatentGraph.load(cached) is not None
    assert not list((run / CACHE_DIR).glob("*.partial"))


def test_frame_check_flags_neighbour_links_whose_frames_differ_more_than_recorded_moves(
        kit: Kit) -> None:
    from vpa.plan.graph import FLAGGED_LINK_FACTOR, changed_pixels

    index = DatasetIndex.open(kit.dataset)
    frames = np.asarray(index.frames)
    g = kit.load_cigan()
    full = LatentGraph.build(g, index, GraphConfig(neighbours=4, frame_check=0))
    checked = LatentGraph.build(g, index, GraphConfig(neighbours=4, frame_check=0.5))
    np.testing.assert_array_equal(checked.indices, full.indices)  # every link is kept ...
    flagged = ~np.isclose(checked.weights, full.weights)
    np.testing.assert_allclose(checked.weights[flagged],  # ... some cost more
                               FLAGGED_LINK_FACTOR * full.weights[flagged])
    assert flagged.any() and not flagged.all()
    i = np.repeat(np.arange(full.num_nodes), np.diff(full.indptr))
    j = full.indices
    pairs = dict(zip(zip(i.tolist(), j.tolist(), strict=True), flagged.tolist(), strict=True))
    assert all(pairs[(b, a)] == f for (a, b), f in pairs.items())  # both ways alike
    frame, nxt = index.column("frame"), index.column("next_frame")
    ok = (nxt >= 0) & (frame != nxt)
    assert not any(pairs[(int(a), int(b))] for a, b in zip(frame[ok], nxt[ok], strict=True))
    cap = np.quantile(changed_pixels(frames, frame[ok], nxt[ok]), 0.5)
    moved = changed_pixels(frames, full.rows[i], full.rows[j])
    recorded = {(int(a), int(b)) for a, b in zip(frame[ok], nxt[ok], strict=True)}
    recorded |= {(b, a) for a, b in recorded}
    knn = np.array([(a, b) not in recorded for a, b in zip(i.tolist(), j.tolist(),
                                                            strict=True)])
    seen = full.weights > 0  # a link of length 0 costs 0 flagged or not
    np.testing.assert_array_equal(flagged[seen], (knn & (moved > cap))[seen])
    assert GraphConfig(frame_check=0.5).key() != GraphConfig(frame_check=0).key()
    with pytest.raises(SpecError, match=r"graph: frame_check must be <= 1, got 1.5"):
        PlanConfig.from_dict({"planner": "graph", "graph": {"frame_check": 1.5}})


def test_a_flagged_link_is_taken_only_where_nothing_else_joins() -> None:
    g = line_graph(6)
    g.weights[:] = 1.0
    u = np.repeat(np.arange(6), np.diff(g.indptr))
    bridge = ((u == 2) & (g.indices == 3)) | ((u == 3) & (g.indices == 2))
    g.weights[bridge] = 1000.0  # 2-3 flagged, and the only way across
    found = g.search(g.latents[0], g.latents[5], connect=1)
    assert found.nodes.tolist() == list(range(6))


def test_changed_pixels_counts_pixels_moved_beyond_the_tolerance() -> None:
    from vpa.plan.graph import PIXEL_TOLERANCE, changed_pixels

    frames = np.zeros((3, 8, 8, 3), np.uint8)
    frames[1, :2, :3, 0] = 255  # 6 pixels
    frames[2, :2, :3, 1] = PIXEL_TOLERANCE  # within the tolerance: unchanged
    np.testing.assert_array_equal(changed_pixels(frames, np.array([0, 0, 1]),
                                                 np.array([1, 2, 2])), [6, 0, 6])


def test_search_goes_around_avoided_nodes_and_through_them_when_it_must() -> None:
    # a 2 x 5 ladder: the bottom row 0..4 is the straight way, the top row 5..9 a detour
    lat = np.array([[x, 0.0] for x in range(5)] + [[x, 1.5] for x in range(5)], np.float32)
    links = [(x, x + 1) for x in range(4)] + [(5 + x, 6 + x) for x in range(4)] + [(0, 5), (4, 9)]
    i = np.array([a for a, b in links] + [b for a, b in links])
    j = np.array([b for a, b in links] + [a for a, b in links])
    order = np.lexsort((j, i))
    i, j = i[order], j[order]
    g = LatentGraph(lat, np.arange(10) + 100, np.searchsorted(i, np.arange(11)), j,
                    np.linalg.norm(lat[i] - lat[j], axis=1).astype(np.float64))
    start, goal = np.array([-0.5, 0.0]), np.array([4.5, 0.0])
    plain = g.search(start, goal, connect=1)
    assert plain.node_ids.tolist() == [0, 1, 2, 3, 4] and plain.nodes.tolist()[0] == 100
    avoid = np.zeros(10, bool)
    avoid[2] = True
    around = g.search(start, goal, connect=1, avoid=avoid)
    assert around.node_ids.tolist() == [0, 5, 6, 7, 8, 9, 4]
    avoid[7] = True  # both ways blocked: the cheaper of the two avoided nodes is taken
    through = g.search(start, goal, connect=1, avoid=avoid)
    assert 2 in through.node_ids.tolist() or 7 in through.node_ids.tolist()
    np.testing.assert_array_equal(through.nodes, through.node_ids + 100)


def test_redraw_check_avoids_the_nodes_g_draws_wrong_and_keeps_the_best_attempt(
        kit: Kit, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    from vpa.plan import planner as planner_mod

    g = kit.load_cigan()
    graph = LatentGraph.build(g, DatasetIndex.open(kit.dataset), GraphConfig(neighbours=3))
    start, goal, _, _, _ = scene_images(2)
    plain = Planner(g, PlanConfig(planner="graph", waypoints=4), domain=DOMAIN,
                    graph=graph).plan(start, goal)
    assert "redraw_attempts" not in plain.search  # off by default
    seen: list[list[int]] = []
    calls = {"n": 0}

    def fake_checks(images, recorded, palette, *args, **kwargs):  # type: ignore[no-untyped-def]
        ok = np.ones(len(images), bool)  # the first two attempts: inner waypoints drawn wrong
        if len(seen) + calls["n"] <= 2:
            ok[1:-1] = False
        return ok

    real_search = LatentGraph.search

    def spy(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        found = real_search(self, *args, **kwargs)
        seen.append(found.node_ids.tolist())
        avoid = kwargs.get("avoid")
        if avoid is not None and len(seen) > 1:
            assert avoid[seen[0]].any()  # the first path's blamed nodes are avoided
        return found

    monkeypatch.setattr(planner_mod.scoring, "redraw_checks", fake_checks)
    monkeypatch.setattr(LatentGraph, "search", spy)
    cfg = PlanConfig(planner="graph", waypoints=4, graph=GraphConfig(redraw_retries=5))
    result = Planner(g, cfg, domain=DOMAIN, graph=graph).plan(start, goal)
    assert result.search["redraw_attempts"] == 3  # two failing attempts, then a clean one
    assert result.search["redraw_failures"] == 0
    assert result.search["nodes"] == len(seen[-1])
    calls["n"] = -100  # nothing ever passes: stops when no new node can be blamed
    seen.clear()
    result = Planner(g, cfg, domain=DOMAIN, graph=graph).plan(start, goal)
    assert 1 <= result.search["redraw_attempts"] <= 6 and result.search["redraw_failures"] > 0
    with pytest.raises(SpecError, match="redraw_retries"):
        PlanConfig.from_dict({"planner": "graph", "graph": {"redraw_retries": -1}})
    assert GraphConfig(redraw_retries=3).key() == GraphConfig().key()


def test_redraw_check_avoids_nodes_whose_object_lies_on_the_scenes_obstacles(
        kit: Kit, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import dataclasses

    from vpa.plan import planner as planner_mod

    g = kit.load_cigan()
    graph = LatentGraph.build(g, DatasetIndex.open(kit.dataset), GraphConfig(neighbours=3))
    start, goal, context, _, _ = scene_images(2)
    plain = graph.search(*(e.latent for e in Planner(g, PlanConfig(), domain=DOMAIN)
                           .encode(np.stack([start, goal]))))
    used = plain.node_ids.tolist()
    palette = planner_mod.palette_of(DOMAIN)
    assert palette is not None
    with_obstacles = dataclasses.replace(palette, obstacles=(palette.others[-1],))
    monkeypatch.setattr(planner_mod, "palette_of", lambda domain: with_obstacles)
    seen = []

    def fake_on(frames, ctx, pal, rows):  # type: ignore[no-untyped-def]
        seen.append(len(rows))
        out = np.zeros(len(rows), bool)
        out[used] = True  # the plain path's nodes are "on an obstacle"
        return out

    monkeypatch.setattr(planner_mod.scoring, "on_obstacles", fake_on)
    monkeypatch.setattr(Planner, "_redraw_failures", lambda self, *a: (0, []))
    cfg = PlanConfig(planner="graph", waypoints=4, graph=GraphConfig(redraw_retries=2))
    planner = Planner(g, cfg, domain=DOMAIN, graph=graph)
    s_enc, g_enc = planner.encode(np.stack([start, goal]))
    # a C3IGAN's planner passes the scene's context image on (this kit's CIGAN has none)
    path, _, stats = planner._graph_search(s_enc, g_enc, start, goal, context, 4, True)
    assert seen == [graph.num_nodes] and len(used) >= 1
    assert stats["blocked_nodes"] == len(set(used))
    assert not set(path.node_ids.tolist()) & set(used)  # around them (the graph allows it)
    planner._graph_search(s_enc, g_enc, start, goal, context, 4, True)
    assert seen == [graph.num_nodes]  # kept for the same scene
    *_, stats = planner._graph_search(s_enc, g_enc, start, goal, None, 4, True)
    assert stats["blocked_nodes"] == 0
