"""``surgkb compare --rings 3,5 --quick``: runs, writes its report, and the backends agree."""

from __future__ import annotations

import json

import numpy as np
from pegring import space

from knowledge.compare import fit_exponent
from surgkb.cli import main


def test_compare_quick_writes_a_report_with_full_agreement(tmp_path, owl_backend, capsys):
    code = main(
        ["compare", "--task", "peg_and_ring", "--rings", "3,5", "--quick", "--out", str(tmp_path)]
    )
    report = json.loads((tmp_path / "compare.json").read_text())
    assert code == 0
    assert set(report) >= {
        "agreement",
        "states",
        "disagreements",
        "latency_ms",
        "scaling",
        "exponents",
        "model_size",
        "sets",
    }
    assert report["task"] == "peg_and_ring"
    assert report["sets"]["exhaustive"]["disagreements"] == 0
    assert report["agreement"] == 1.0 and report["disagreements"] == 0
    assert report["states"] == sum(s["states"] for s in report["sets"].values()) > 250
    for key in ("asp/warm", "asp/cold", "owl/warm", "owl/cold"):
        assert set(report["latency_ms"][key]) == {
            "p50_ms",
            "p95_ms",
            "max_ms",
            "cpu_p50_ms",
            "decisions",
        }
    assert {(r["backend"], r["rings"]) for r in report["scaling"]} == {
        (b, n) for b in ("asp", "owl") for n in (3, 5)
    }
    for row in report["scaling"]:
        pellet = {"rule_rounds", "rete_ms", "tableau_ms"} & set(row)
        # Pellet's work is reported for owl only: rules applied in >= 1 round each decision
        assert pellet == (
            set() if row["backend"] == "asp" else {"rule_rounds", "rete_ms", "tableau_ms"}
        )
        assert row["backend"] == "asp" or row["rule_rounds"] >= 1
    assert report["model_size"]["rules_kb"]["rules"] == 6
    assert (tmp_path / "latency.svg").read_text().startswith("<svg")
    assert "Agreement" in (tmp_path / "compare.md").read_text()


def test_random_observations_are_seeded_and_sized():
    a = space.sample(np.random.default_rng(0), 7, 3)
    b = space.sample(np.random.default_rng(0), 7, 3)
    assert a == b and all(len(o.rings) == len(o.pegs) == 7 for o in a)
    task = space.sample(np.random.default_rng(0), 7, 40, one_task=True)
    given = {o.sequence for o in task} - {None}
    assert len(given) == 1 and any(o.sequence is None for o in task)
    apart = space.sample(np.random.default_rng(0), 7, 40)
    assert len({o.sequence for o in apart} - {None}) > 1


def test_unknown_task_and_bad_sizes_are_one_line_errors(capsys):
    assert main(["compare", "--task", "no_such_task"]) == 2
    assert main(["compare", "--rings", "three"]) == 2
    err = capsys.readouterr().err
    assert "unknown task" in err and "--rings" in err and "Traceback" not in err


def test_fit_exponent_recovers_a_power_law():
    n = np.array([3, 5, 10, 20, 50])
    assert abs(fit_exponent(n, 0.2 * n**1.5) - 1.5) < 1e-9
    assert fit_exponent([3], [1.0]) is None
