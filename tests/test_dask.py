"""The batch commands on a Dask cluster (`--scheduler`, `climbot.runtime.pool.on_dask`):
the same records as the local pool, every task on the cluster's workers, and a lost
worker reported, never a partial result passed off as one.  The clusters run on
loopback, two worker processes of one thread each."""

import json
import os

import pytest

from climbot.cli import main
from climbot.runtime.errors import SolveFailed
from climbot.runtime.pool import THREAD_VARIABLES, concurrency, on_dask, run_parallel

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address="127.0.0.1:0") as c:
        yield c


def _where(task):
    return task, os.getpid(), {var: os.environ.get(var) for var in THREAD_VARIABLES}


def _kill_worker(task):
    os._exit(9)


def test_inside_on_dask_every_task_runs_on_the_clusters_workers(cluster):
    """Even one task, or one worker asked for: on_dask sends it to the cluster, whose
    processes are not this one; the cluster's threads are the concurrency."""
    with distributed.Client(cluster.scheduler_address) as client:
        pids = set(client.run(os.getpid).values())
        with on_dask(client):
            assert concurrency(1) == 2
            for workers, tasks in ((1, [1]), (2, [1, 2, 3, 4])):
                out = [result for _, result in run_parallel(_where, tasks, workers)]
                assert sorted(t for t, _, _ in out) == tasks
                assert {pid for _, pid, _ in out} <= pids and os.getpid() not in pids
                # the workers inherit this process's variables; those unset become 1
                assert all(env == {v: os.environ.get(v) or "1" for v in THREAD_VARIABLES}
                           for _, _, env in out)
        assert concurrency(3) == 3  # outside the block: the local pool again
        assert list(run_parallel(_where, [5], 1))[0][1][1] == os.getpid()


def test_a_task_whose_workers_all_die_is_a_failure_not_a_result(cluster):
    """A task that kills each worker it runs on: Dask gives up (KilledWorker) and
    run_parallel raises SolveFailed, saying so; the cluster comes back for what follows."""
    with distributed.Client(cluster.scheduler_address) as client, on_dask(client):
        with pytest.raises(SolveFailed, match="Dask lost every worker"):
            list(run_parallel(_kill_worker, [1], 1))
        client.wait_for_workers(2, timeout=60)
        assert [t for t, _ in run_parallel(_where, [7], 1)] == [7]


def _candidates(folder):
    summary = json.loads((folder / "summary.json").read_text())
    return summary["best"], sorted((c["label"], c["status"], c["J"], c["iterations"])
                                   for c in summary["candidates"])


def test_optimise_on_dask_gives_the_local_pools_result(cluster, tmp_path, capsys):
    """The same step-1 search (every schedule, N = 6) on two local workers and on the
    cluster: the same best schedule, and every candidate's status, J and iterations equal
    to the last bit."""
    argv = ["optimise", "--step", "1", "--N", "6", "--policy", "enumerate",
            "--collisions", "off", "--no-animation", "--no-fly"]
    assert main(argv + ["--workers", "2", "--out", str(tmp_path / "local")]) == 0
    assert main(argv + ["--scheduler", cluster.scheduler_address,
                        "--out", str(tmp_path / "dask")]) == 0
    capsys.readouterr()
    best_local, local = _candidates(tmp_path / "local")
    best_dask, remote = _candidates(tmp_path / "dask")
    assert len(local) == 2 and remote == local  # tau_d and tau_e
    assert best_dask["schedule"] == best_local["schedule"]
    assert best_dask["J"] == best_local["J"]


def _locally_then_on_dask(cluster, argv, tmp_path, capsys) -> int:
    """Run the command `argv` on two local workers into tmp_path/local, then on the
    cluster into tmp_path/dask, each exiting 0: how many tasks the cluster finished."""
    def solved_on_cluster():
        prefix = cluster.scheduler.task_prefixes.get("on_dask_worker")  # dask drops the "_"
        return 0 if prefix is None else prefix.state_counts["memory"]  # tasks done
    assert main(argv + ["--workers", "2", "--out", str(tmp_path / "local")]) == 0
    before = solved_on_cluster()
    assert main(argv + ["--scheduler", cluster.scheduler_address,
                        "--out", str(tmp_path / "dask")]) == 0
    capsys.readouterr()
    return solved_on_cluster() - before


@pytest.mark.slow
def test_pareto_on_dask_gives_the_local_pools_front(cluster, tmp_path, capsys):
    """pareto's schedule search (N = 8, the cycle) on two local workers and on the
    cluster: the same candidates to the last bit, so the same schedule and front; every
    candidate but the relaxation (solved here) solved on the cluster."""
    argv = ["pareto", "--points", "2", "--N", "8", "--collisions", "off"]

    on_cluster = _locally_then_on_dask(cluster, argv, tmp_path, capsys)

    def front(folder):
        summary = json.loads((folder / "pareto.json").read_text())
        records = sorted((r["label"], r["status"], r["J"], r["iterations"]) for r in (
            json.loads(p.read_text()) for p in (folder / "candidates").glob("*.json")))
        points = [{k: v for k, v in p.items() if not k.endswith("time_s")}  # wall times
                  for p in summary["points"]]
        return summary["schedule"], points, records

    local, remote = front(tmp_path / "local"), front(tmp_path / "dask")
    assert len(local[2]) >= 5 and remote[2] == local[2]
    assert remote[:2] == local[:2]
    assert on_cluster == len(remote[2]) - 1


def test_the_planners_transitions_on_dask_are_the_local_pools(cluster, tmp_path):
    """The planner's catalogue: home's transitions solved on two local workers and on the
    cluster give the same records (status, J, iterations, resolution) to the last bit.
    (The whole `plan` at a coarse N spends minutes re-solving its path's edges in this
    process, which is the same code either way.)"""
    from dataclasses import replace
    from climbot.gait.stance import HOME, Reach
    from climbot.model.params import Params
    from ocp.plan import PlanOptions, TransitionCache, _EdgeCosts, reachable_graph
    from ocp.problem import OCPOptions
    params = Params(collision=replace(Params().collision, enabled=False))
    popts, reach, opts = PlanOptions(0.1), Reach(params), OCPOptions(N=6, backend="sx")
    moves = reachable_graph(params, popts, reach)[HOME]

    def catalogue(folder, client=None):
        edges = _EdgeCosts(params, opts, popts, TransitionCache(folder), reach, 2)
        with on_dask(client):
            assert edges.cost_edges(moves)
        return {str(rel): {k: r[k] for k in ("status", "J", "iterations", "resolved",
                                              "q_miss")}
                for rel, r in edges.costs.items()}

    local = catalogue(tmp_path / "local")
    with distributed.Client(cluster.scheduler_address) as client:
        remote = catalogue(tmp_path / "dask", client)
    assert len(local) >= 2 and remote == local


@pytest.mark.slow
def test_design_on_dask_gives_the_local_pools_design(cluster, tmp_path, capsys):
    """A co-design (robot.L2 free, N = 6, the schedule fixed) on two local workers and on
    the cluster: the same design, J and rounds to the last bit, and every candidate solve
    of its searches (the start's and the check's at the design) run on the cluster."""
    argv = ["design", "--free", "robot.L2", "--N", "6", "--collisions", "off",
            "--schedule", "tau_d,tau_e,tau_d,tau_d,tau_d", "--no-pictures"]

    on_cluster = _locally_then_on_dask(cluster, argv, tmp_path, capsys)

    def design(folder):
        summary = json.loads((folder / "design.json").read_text())
        cases = [{k: c[k] for k in ("case", "design_J", "start_J", "resolve_J")}
                 for c in summary["cases"]]
        rounds = [{k: r[k] for k in ("round", "status", "objective", "design", "J",
                                     "iterations")} for r in summary["rounds"]]
        labelled = sorted((r["label"], r["status"], r["J"], r["iterations"]) for r in (
            json.loads(p.read_text()) for p in folder.glob("*/*/*/*.json"))
            if r.get("label"))  # the searches' candidates (start/ and design/)
        return summary["status"], summary["design"], cases, rounds, labelled

    local, remote = design(tmp_path / "local"), design(tmp_path / "dask")
    assert local[0] == "ok" and remote == local
    assert on_cluster == len(remote[4]) >= 2


def test_an_unreachable_scheduler_is_one_line_exit_2(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("CLIMBOT_DASK_TIMEOUT", "1")
    for command in (["optimise", "--step", "1"], ["plan", "--to-height", "0.1"],
                    ["pareto", "--x", "peak", "--y", "effort"],
                    ["design", "--free", "robot.L2"]):
        out = tmp_path / command[0]
        assert main(command + ["--scheduler", "tcp://127.0.0.1:1", "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--scheduler tcp://127.0.0.1:1: no Dask scheduler" in err[0]
        assert not out.exists()
