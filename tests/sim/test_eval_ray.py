"""``surgkb eval`` on Ray: the same per-seed results as the local process pool.

A session-scoped local Ray cluster of 2 CPUs runs a 2-seed evaluation as Ray tasks
(``ray_address="auto"`` joins the cluster this process is connected to, as ``--ray auto``
joins a running one); the process pool runs the same episodes; the deterministic part of
every episode must be equal.
"""

from __future__ import annotations

import json
import os

import pytest

from sim.episode import EpisodeConfig
from sim.evaluate import deterministic_part, evaluate
from surgkb.launcher import ServiceProcess

ray = pytest.importorskip("ray")

pytestmark = pytest.mark.slow

# Short episodes (the first grasp and the start of its carry), as in test_eval_workers.
BASE = EpisodeConfig(control_period=0.2, max_time=4.0)


@pytest.fixture(scope="session")
def ray_cluster():
    os.environ.setdefault("RAY_AUTH_MODE", "disabled")  # no token written under ~/.ray
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield
    finally:
        ray.shutdown()


def _per_seed(out) -> list[dict]:
    lines = (out / "episodes.jsonl").read_text().splitlines()
    return [deterministic_part(json.loads(line)) for line in lines]


def test_a_ray_evaluation_gives_the_process_pools_per_seed_results(ray_cluster, tmp_path):
    runs = {}
    with ServiceProcess(backends=("asp",)) as service:
        for label, ray_address in (("ray", "auto"), ("pool", None)):
            summary = evaluate(
                backends=["asp"],
                injects=["none"],
                episodes=2,
                seed=8,
                out=tmp_path / label,
                service_url=service.url,
                workers=2,
                ray_address=ray_address,
                base=BASE,
                progress=False,
            )
            assert summary["ray"] == ray_address
            runs[label] = _per_seed(tmp_path / label)
    assert [r["seed"] for r in runs["ray"]] == [8, 9]
    assert runs["ray"] == runs["pool"]
    assert all(r["decisions"] > 5 for r in runs["ray"])
    assert ray.is_initialized()  # it used the session's cluster and left it running
