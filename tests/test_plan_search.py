"""The planner's graph search against an exhaustive one, on the real stance graph with
synthetic edge costs.

`ocp.plan.search_graph` runs Dijkstra and solves an edge's OCP only when it expands the
edge's stance.  Here every OCP is replaced by a cost drawn from the transition's name
(deterministic, some edges failing), so the search can be checked against Bellman-Ford
relaxation over every edge of the graph: the same cheapest cost to the height, a path
that is a chain of the graph's edges from home, and no failed edge on it."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

import ocp.plan as plan
from climbot.gait.stance import HOME, Reach
from climbot.model.params import Params
from ocp.plan import PlanOptions, TransitionCache, reachable_graph, search_graph
from ocp.problem import OCPOptions

PARAMS = Params()


def synthetic(label: str, salt: str, N: int = 6, coarse: bool = False) -> dict:
    """A record as _solve_transition gives it: J in (0.1, 1.1), one edge in five failed.
    With `coarse`, one valid edge in three is not resolved at N = 6: it costs half there
    what it costs resolved, at N = 12, or fails to resolve even at N = 48 (one in twelve)."""
    h = int(hashlib.sha256((salt + label).encode()).hexdigest()[:12], 16)
    valid = h % 5 != 0
    J = 0.1 + (h % 10007) / 10007 if valid else math.nan
    chatters = coarse and valid and (h // 5) % 3 == 0
    never = chatters and (h // 15) % 4 == 0
    resolved = not chatters or (N >= 12 and not never)
    return {"transition": label, "J": J / 2 if chatters and N == 6 else J,
            "valid": valid, "status": "Solve_Succeeded" if valid else "Infeasible",
            "iterations": 0, "solve_time_s": 0.0, "solver": None, "N": N,
            "resolved": resolved, "q_miss": 1e-6 if resolved else 1e-2}


def synthetic_solve(label: str, salt: str, N: int = 6, coarse: bool = False):
    """What _solve_transition returns for that record: it, and a motion of zeros at the
    2N+1 points where it is valid."""
    rec = synthetic(label, salt, N, coarse)
    motion = ({name: np.zeros((2 * N + 1, cols)) for name, cols in
               zip(plan.EDGE_MOTION, (9, 9, 9, 6, 4))} if rec["valid"] else None)
    return rec, motion


def exhaustive(graph: dict, cost, height: float) -> float:
    """The cheapest cost from home to any stance at the height, relaxing every edge until
    nothing changes (no ordering, no early stop: independent of Dijkstra's)."""
    dist = {HOME: 0.0}
    for _ in range(len(graph) + 1):
        changed = False
        for stance, moves in graph.items():
            if stance not in dist or stance.reaches(height):
                continue
            for t in moves:
                rec = cost(t)
                if rec["valid"] and dist[stance] + rec["J"] < dist.get(t.end, math.inf) - 1e-12:
                    dist[t.end] = dist[stance] + rec["J"]
                    changed = True
        if not changed:
            break
    return min((d for s, d in dist.items() if s.reaches(height)), default=math.inf)


HEIGHT = 0.2


@pytest.fixture(scope="module")
def graph():
    """The stance graph to 0.2 m (its poses are solved once: the costly part)."""
    return reachable_graph(PARAMS, PlanOptions(HEIGHT), Reach(PARAMS))


@pytest.mark.parametrize("salt", ["a", "b", "c", "d"])
def test_the_search_finds_the_exhaustive_optimum(monkeypatch, tmp_path, graph, salt):
    monkeypatch.setattr(plan, "_solve_transition", lambda task: synthetic_solve(task["label"],
                                                                              salt))
    monkeypatch.setattr(plan, "transition_gait", lambda *args: None)  # no OCP: no guess
    monkeypatch.setattr(plan, "reachable_graph", lambda *args: graph)
    height = HEIGHT
    found = search_graph(PARAMS, OCPOptions(N=6), PlanOptions(height),
                         TransitionCache(tmp_path), progress=False)
    best = exhaustive(graph, lambda t: synthetic(str(t.relative()[0]), salt), height)
    assert found.cost == pytest.approx(best, abs=1e-12)
    assert found.goal.reaches(height)
    # the path is a chain of the graph's edges from home, each valid, costs as drawn
    stance = HOME
    for t, c in zip(found.transitions, found.costs):
        assert t in graph[stance]
        rec = synthetic(str(t.relative()[0]), salt)
        assert rec["valid"] and c == pytest.approx(rec["J"])
        stance = t.end
    assert stance == found.goal and sum(found.costs) == pytest.approx(found.cost)
    # Dijkstra solves only what it expands: fewer edges than the graph has
    assert found.solved < sum(map(len, graph.values()))
    assert found.refined == []


@pytest.mark.parametrize("salt", ["a", "b", "c"])
def test_a_path_edge_that_chatters_is_solved_again_until_the_path_is_resolved(
        monkeypatch, tmp_path, graph, salt):
    """Edges that chatter at N = 6 look half as dear as they are: the search must give
    the cheapest path of resolved costs (some edges never resolve: dropped), solving
    again only edges of a cheapest path, each on N = 12 first."""
    solves = []

    def solve(task):
        solves.append((task["label"], task["opts"].N))
        return synthetic_solve(task["label"], salt, task["opts"].N, coarse=True)
    monkeypatch.setattr(plan, "_solve_transition", solve)
    monkeypatch.setattr(plan, "transition_gait", lambda *args: None)
    monkeypatch.setattr(plan, "reachable_graph", lambda *args: graph)
    found = search_graph(PARAMS, OCPOptions(N=6), PlanOptions(HEIGHT),
                         TransitionCache(tmp_path), progress=False)

    def resolved(t):
        rec = synthetic(str(t.relative()[0]), salt, 12, coarse=True)
        return {**rec, "valid": rec["valid"] and rec["resolved"]}
    assert found.cost == pytest.approx(exhaustive(graph, resolved, HEIGHT), abs=1e-12)
    assert found.refined, "no edge of the cheapest coarse path chattered: pick another salt"
    assert all(resolved(t)["valid"] and c == pytest.approx(resolved(t)["J"])
               for t, c in zip(found.transitions, found.costs))
    again = [label for label, n in solves if n > 6]
    assert [n for _, n in solves if n > 6][:1] == [12]
    assert set(again) == {r["transition"] for r in found.refined}
    chatter = {str(t.relative()[0]) for moves in graph.values() for t in moves
               if not synthetic(str(t.relative()[0]), salt, coarse=True)["resolved"]}
    assert len(set(again)) < len(chatter)  # lazily: not every edge that chatters
    # a rerun on the same cache solves nothing, and finds the same path
    solves.clear()
    warm = search_graph(PARAMS, OCPOptions(N=6), PlanOptions(HEIGHT),
                        TransitionCache(tmp_path), progress=False)
    assert solves == [] and warm.transitions == found.transitions
