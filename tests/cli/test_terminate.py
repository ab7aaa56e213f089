"""A killed command stops what it started: an evaluation's workers and its private service."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path


def _state_and_parent(pid: int | str) -> tuple[str, int] | None:
    """A process's state letter and parent pid, from /proc; None once it has gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return fields[0], int(fields[1])


def _children(pid: int) -> set[int]:
    """Live (not zombie) processes whose parent is ``pid``."""
    found = set()
    for entry in Path("/proc").glob("[0-9]*"):
        stat = _state_and_parent(entry.name)
        if stat is not None and stat[0] != "Z" and stat[1] == pid:
            found.add(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    stat = _state_and_parent(pid)
    return stat is not None and stat[0] != "Z"


def test_a_killed_evaluation_stops_its_workers_and_its_service(tmp_path):
    command = [sys.executable, "-m", "surgkb", "eval", "--backend", "asp", "--inject", "none"]
    command += ["--episodes", "4", "--workers", "2", "--out", str(tmp_path / "eval")]
    environment = {k: v for k, v in os.environ.items() if not k.startswith("SURGKB_")}
    evaluation = subprocess.Popen(
        command, env=environment, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        deadline = time.monotonic() + 120.0
        while len(_children(evaluation.pid)) < 3:  # the service and two workers
            assert evaluation.poll() is None, "the evaluation ended before it was killed"
            assert time.monotonic() < deadline, "no service and workers after 120 s"
            time.sleep(0.5)
        started = _children(evaluation.pid)
        evaluation.send_signal(signal.SIGTERM)
        assert evaluation.wait(timeout=60) == 128 + signal.SIGTERM
        deadline = time.monotonic() + 30.0
        while any(_alive(pid) for pid in started) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not [pid for pid in started if _alive(pid)]
    finally:
        if evaluation.poll() is None:
            evaluation.kill()
