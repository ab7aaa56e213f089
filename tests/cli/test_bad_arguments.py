"""Every command answers a bad argument or setting with one line naming it and exit 2.

Each case runs the real command line in a fresh process (as a user would): nothing is
started (no service, no scene), no traceback is printed, and the line names the culprit.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

CASES = [
    (["run", "--seed", "-1"], {}, "--seed"),
    (["run", "--control-period", "0"], {}, "--control-period"),
    (["run", "--control-period", "5", "--max-time", "1"], {}, "--control-period"),
    (["run", "--service", "localhost:8000"], {}, "--service"),
    (["run", "--backend", "prolog"], {}, "--backend"),
    (["run"], {"SURGKB_DECISION_TIMEOUT": "-1"}, "SURGKB_DECISION_TIMEOUT"),
    (["eval", "--episodes", "0"], {}, "--episodes"),
    (["eval", "--workers", "0"], {}, "--workers"),
    (["eval", "--ray", "not an address"], {}, "--ray"),
    (["eval", "--backend", "asp,prolog"], {}, "--backend"),
    (["eval"], {"SURGKB_OWL_MODE": "lukewarm"}, "SURGKB_OWL_MODE"),
    (["serve", "--port", "99999"], {}, "--port"),
    (["serve"], {"SURGKB_PORT": "http"}, "SURGKB_PORT"),
    (["serve"], {"SURGKB_BACKENDS": "prolog"}, "SURGKB_BACKENDS"),
    (["serve", "--db", "/"], {}, "--db"),
    (["demo", "--seed", "x"], {}, "--seed"),
    (["demo", "--max-time", "-3"], {}, "--max-time"),
    (["scene", "--seed", "-4"], {}, "--seed"),
    (["scene", "--settle", "many"], {}, "--settle"),
    (["perceive", "--image", "view.jpg"], {}, "--image"),
    (["perceive", "--seed", "1.5"], {}, "--seed"),
    (["perceive", "--accuracy", "0", "--task", "ring_transfer"], {}, "--accuracy"),
    (["perceive", "--accuracy", "3"], {}, "--accuracy"),
    (["run", "--task", "tic_tac_toe"], {}, "--task"),
    (["run", "--drop-during", "handover"], {}, "--drop-during"),
    (["eval", "--task", "ring_transfer", "--control-period", "200"], {}, "--control-period"),
    (["demo", "--workers", "0"], {}, "--workers"),
    (["demo", "--transfer-seed", "-2"], {}, "--transfer-seed"),
    (["plot", "dmp", "--gesture", "wave"], {}, "--gesture"),
    (["plot", "dmp", "--dpi", "0"], {}, "--dpi"),
    (["plot", "dmp", "--out", "fig.bmp"], {}, "--out"),
    (["dataset", "--out", "data", "--episodes", "0"], {}, "--episodes"),
    (["dataset", "--out", "data", "--inject", "none,fire"], {}, "--inject"),
    (["dataset", "--out", "/etc/hostname"], {}, "--out"),
    (["summarize"], {}, "FOLDER"),
    (["summarize", "no_such_run"], {}, "no_such_run"),
    (["bench", "telepathy"], {}, "telepathy"),
    (["bench", "--out", "/etc/hostname"], {}, "--out"),
]


@pytest.mark.parametrize(("argv", "env", "named"), CASES, ids=[" ".join(c[0]) for c in CASES])
def test_a_bad_argument_is_one_line_naming_it_and_exit_2(argv, env, named, tmp_path):
    environment = {k: v for k, v in os.environ.items() if not k.startswith("SURGKB_")}
    environment.update(env)
    done = subprocess.run(
        [sys.executable, "-m", "surgkb", *argv],
        capture_output=True,
        text=True,
        env=environment,
        cwd=tmp_path,  # nothing may be written here either
        timeout=120,
    )
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, done.stderr
    assert named in lines[0]
    assert "starting" not in done.stderr and done.stdout == ""
    assert list(tmp_path.iterdir()) == []
