"""``surgkb eval``: per-seed results do not depend on the number of worker processes."""

from __future__ import annotations

import json

import pytest

from sim.episode import EpisodeConfig
from sim.evaluate import (
    code_version,
    deterministic_part,
    evaluate,
    make_tasks,
    markdown_table,
    merge_runs,
    same_across_backends,
    summarize,
    write_summary,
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
        assert json.loads((out / "run.json").read_text())["code"] == code_version()
        assert len((out / "episodes.csv").read_text().splitlines()) == 1 + 2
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


def _folder(path, results, commit="a" * 40, dirty=False):
    """An evaluation folder as `surgkb eval` leaves it."""
    path.mkdir()
    for r in results:
        r["config"] = {"backend": r["backend"], "seed": r["seed"], "inject": r["inject"]}
        r["config"] |= {"task": "ring_transfer", "control_period": 0.1}
    (path / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in results))
    (path / "run.json").write_text(json.dumps({"code": {"commit": commit, "dirty": dirty}}))
    return path


def test_runs_of_seed_ranges_join_into_one_summary(tmp_path):
    first = _folder(
        tmp_path / "a", [_result(b, "drop", s, True) for b in ("asp", "owl") for s in (0, 1)]
    )
    # the second run repeats seed 1 (alike) and goes on with seeds 2 and 3, one failed
    second = _folder(tmp_path / "b", [_result("asp", "drop", s, s != 3) for s in (1, 2, 3)])
    header, results = merge_runs([first, second])
    for r in results:  # ring_transfer's: hand-overs attempted and completed
        r |= {"handovers": 3, "handovers_done": 2}
    assert [(r["backend"], r["seed"]) for r in results] == [
        ("asp", 0),
        ("asp", 1),
        ("asp", 2),
        ("asp", 3),
        ("owl", 0),
        ("owl", 1),
    ]
    assert header["seeds"] == [0, 1, 2, 3] and header["code"]["commit"] == "a" * 40
    assert [r["episodes"] for r in header["runs"]] == [4, 3]
    (tmp_path / "out").mkdir()
    summary = write_summary(tmp_path / "out", header, results)
    assert [(r["backend"], r["episodes"], r["success"]) for r in summary["rows"]] == [
        ("asp", 4, 3),
        ("owl", 2, 2),
    ]
    assert summary["same_across_backends"] == {"drop": {"seeds": 2, "identical": 2}}
    assert summary["rows"][0]["handovers_done_per_episode"] == 2.0
    assert (
        "| faults fired | recoveries | hand-overs / episode | completed / episode |"
        in (tmp_path / "out" / "summary.md").read_text()
    )
    table = (tmp_path / "out" / "episodes.csv").read_text().splitlines()
    assert len(table) == 7 and table[0].endswith(",digest")
    digests = {line.split(",")[0]: line.split(",")[-1] for line in table[1:] if ",drop,0," in line}
    assert digests["asp"] == digests["owl"]  # the same episode on both backends


def test_runs_that_disagree_are_not_joined(tmp_path):
    base = _folder(tmp_path / "a", [_result("asp", "none", 0, True)])
    other_end = _folder(tmp_path / "b", [_result("asp", "none", 0, False)])
    with pytest.raises(ValueError, match=r"asp none seed 0 ran in .* with different episodes"):
        merge_runs([base, other_end])
    slower = _folder(tmp_path / "c", [_result("asp", "none", 1, True)])
    lines = (
        (slower / "episodes.jsonl")
        .read_text()
        .replace('"control_period": 0.1', '"control_period": 0.2')
    )
    (slower / "episodes.jsonl").write_text(lines)
    with pytest.raises(ValueError, match=r"set up differently: control_period 0\.2 against 0\.1"):
        merge_runs([base, slower])
    newer = _folder(tmp_path / "d", [_result("asp", "none", 2, True)], commit="b" * 40)
    with pytest.raises(ValueError, match=r"different code: .*aaaaaaa; .*bbbbbbb"):
        merge_runs([base, newer])
    edited = _folder(tmp_path / "e", [_result("asp", "none", 3, True)], dirty=True)
    with pytest.raises(ValueError, match="with uncommitted changes"):
        merge_runs([base, edited])
    header, results = merge_runs([base, newer, edited], mixed_code=True)
    assert len(results) == 3 and header["code"] is None
    assert [run["code"]["commit"][0] for run in header["runs"]] == ["a", "b", "a"]
    (tmp_path / "f").mkdir()
    (tmp_path / "f" / "episodes.jsonl").write_text('{"backend": "asp"')
    with pytest.raises(ValueError, match=r"episodes\.jsonl, line 1: not JSON"):
        merge_runs([tmp_path / "f"])


def test_an_evaluation_names_the_commit_of_its_code(tmp_path):
    import subprocess

    def git(*args):
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "code.py").write_text("x = 1\n")
    git("add", "code.py")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "c")
    head = subprocess.run(
        ["git", "-C", str(tmp_path), "rev-parse", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    assert code_version(tmp_path) == {"commit": head, "dirty": False}
    (tmp_path / "code.py").write_text("x = 2\n")
    assert code_version(tmp_path) == {"commit": head, "dirty": True}
    outside = tmp_path.parent / f"{tmp_path.name}-not-git"
    outside.mkdir()
    assert code_version(outside) == {"commit": None, "dirty": None}
