"""``surgkb eval``: per-seed results do not depend on the number of worker processes."""

from __future__ import annotations

import json

import pytest

from sim.episode import EpisodeConfig
from sim.evaluate import (
    deterministic_part,
    evaluate,
    make_tasks,
    markdown_table,
    same_across_backends,
    summarize,
)
from surgkb.launcher import ServiceProcess

pytestmark = pytest.mark.slow


def test_two_workers_give_the_same_per_seed_results_as_one(tmp_path):
    # Short episodes (4 s simulated: the first grasp and the start of its carry) keep
    # this affordable; determinism does not need a whole episode.
    base = EpisodeConfig(control_period=0.2, max_time=4.0)
    runs = {}
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        with ServiceProcess(backends=("asp",)) as service:
            evaluate(
                backends=["asp"],
                injects=["none", "move"],
                episodes=1,
                seed=5,
                out=out,
                service_url=service.url,
                workers=workers,
                base=base,
                progress=False,
            )
        lines = (out / "episodes.jsonl").read_text().splitlines()
        runs[workers] = [deterministic_part(json.loads(line)) for line in lines]
        summary = json.loads((out / "summary.json").read_text())
        assert [(r["backend"], r["inject"], r["episodes"]) for r in summary["rows"]] == [
            ("asp", "move", 1),
            ("asp", "none", 1),
        ]
        assert (out / "summary.png").stat().st_size > 0
        assert "| asp | none | 1 |" in (out / "summary.md").read_text()
    assert runs[1] == runs[2]
    assert all(r["decisions"] > 5 for r in runs[1])


def test_tasks_cover_every_backend_fault_and_seed():
    tasks = make_tasks(["asp", "owl"], ["none", "drop"], 3, 10, EpisodeConfig(), "http://x")
    keys = [(t.config.backend, t.config.inject, t.config.seed) for t in tasks]
    assert len(set(keys)) == 12
    assert {k[2] for k in keys} == {10, 11, 12}
    with pytest.raises(ValueError, match="injects"):
        make_tasks(["asp"], ["fire"], 1, 0, EpisodeConfig(), "http://x")
    with pytest.raises(ValueError, match="backends"):
        make_tasks(["prolog"], ["none"], 1, 0, EpisodeConfig(), "http://x")


def _result(backend: str, inject: str, seed: int, success: bool) -> dict:
    return {
        "backend": backend,
        "inject": inject,
        "seed": seed,
        "success": success,
        "rings_on_peg": 3 if success else 1,
        "fault_injected": inject != "none",
        "recoveries": 1 if inject == "drop" and success else 0,
        "retargets": 1 if inject == "move" else 0,
        "sim_time": 24.0,
        "wall_time": 40.0,
        "latency_ms": [3.0, 5.0],
        "reasoner_ms": [0.5, 0.7],
    }


def test_summary_rows_count_successes_per_backend_and_fault():
    results = [_result("asp", "drop", s, s != 2) for s in range(4)]
    results += [_result("owl", "none", s, True) for s in range(2)]
    rows = summarize(results)
    assert [(r["backend"], r["inject"]) for r in rows] == [("asp", "drop"), ("owl", "none")]
    assert rows[0]["success"] == 3 and rows[0]["success_rate"] == 0.75
    assert rows[0]["recoveries"] == 3
    assert rows[1]["sim_s_per_ring"] == pytest.approx(8.0)
    assert "75.0 %" in markdown_table(rows)


def test_seeds_are_compared_across_backends_without_names_and_wall_clock():
    results = [_result(b, "drop", s, True) for b in ("asp", "owl") for s in range(3)]
    for r in results:
        r["config"] = {"backend": r["backend"], "seed": r["seed"]}
        r["wall_time"] = 40.0 if r["backend"] == "asp" else 55.0
    results.append(_result("asp", "none", 0, True))  # one backend only: not compared
    assert same_across_backends(results) == {"drop": {"seeds": 3, "identical": 3}}
    results[4]["rings_on_peg"] = 2  # owl, seed 1 ended differently
    assert same_across_backends(results) == {"drop": {"seeds": 3, "identical": 2}}


def test_an_evaluation_stopped_early_keeps_the_episodes_it_ran(tmp_path, monkeypatch):
    import sim.evaluate as evaluation

    ran = []

    def episode(task):
        if len(ran) == 2:
            raise KeyboardInterrupt  # the user stops the evaluation at its third episode
        ran.append(task.config.seed)
        return {"backend": task.config.backend, "inject": task.config.inject, "seed": ran[-1]}

    monkeypatch.setattr(evaluation, "_run_task", episode)
    with pytest.raises(KeyboardInterrupt):
        evaluate(["asp"], ["none"], 4, 10, tmp_path, "http://x", workers=1, progress=False)
    kept = [json.loads(line) for line in (tmp_path / "episodes.jsonl").read_text().splitlines()]
    assert [r["seed"] for r in kept] == ran == [10, 11]
