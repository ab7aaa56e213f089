"""A real uvicorn process: sessions survive restarts; 64 interleaved sessions answer as alone."""

from __future__ import annotations

import signal
import threading

import httpx
import pytest
from servicekit import full_task, scenarios

from surgkb.launcher import ServiceProcess

ASP_ONLY = {"SURGKB_BACKENDS": "asp"}


def _decisions(client: httpx.Client, session_id: str, observations: list[dict]) -> list[dict]:
    answers = []
    for data in observations:
        response = client.post(f"/v1/sessions/{session_id}/observations", json=data)
        assert response.status_code == 200, response.text
        answers.append({k: v for k, v in response.json().items() if k != "elapsed_ms"})
    return answers


def test_sessions_and_traces_survive_restarts(tmp_path):
    server = ServiceProcess(tmp_path / "restart.sqlite3", env=ASP_ONLY)
    steps = [step.observation.to_json() for step in full_task(None).steps]
    with server:
        with httpx.Client(base_url=server.url) as client:
            session_id = client.post("/v1/sessions", json={"backend": "asp"}).json()["id"]
            _decisions(client, session_id, steps[:4])
            state = client.get(f"/v1/sessions/{session_id}").json()
            trace = client.get(f"/v1/sessions/{session_id}/trace").json()
        # Graceful shutdown; uvicorn re-raises SIGTERM once it has shut down.
        assert server.stop() in (0, -signal.SIGTERM)

    with server:  # same database, same port
        with httpx.Client(base_url=server.url) as client:
            assert client.get(f"/v1/sessions/{session_id}").json() == state
            assert client.get(f"/v1/sessions/{session_id}/trace").json() == trace
            later = _decisions(client, session_id, steps[4:8])
        server.kill()  # no shutdown at all: committed observations stay

    with server, httpx.Client(base_url=server.url) as client:
        restored = client.get(f"/v1/sessions/{session_id}").json()
        assert restored["counts"]["observations"] == 8
        assert restored["order"] == ["green", "red", "blue"]
        items = client.get(f"/v1/sessions/{session_id}/trace").json()["items"]
        assert [item["decision"]["action"] for item in items[4:]] == [d["action"] for d in later]


@pytest.mark.slow
def test_64_concurrent_sessions_get_the_answers_they_get_alone(tmp_path):
    scripts = [
        [step.observation.to_json() for step in episode.steps] for episode in scenarios.episodes()
    ]
    plans = [scripts[i % len(scripts)] for i in range(64)]
    with ServiceProcess(tmp_path / "concurrency.sqlite3", env=ASP_ONLY) as server:
        with httpx.Client(base_url=server.url) as client:
            alone = []
            for plan in plans[: len(scripts)]:
                session_id = client.post("/v1/sessions", json={"backend": "asp"}).json()["id"]
                alone.append(_decisions(client, session_id, plan))

        together: list[list[dict] | None] = [None] * len(plans)
        errors: list[BaseException] = []
        start = threading.Barrier(len(plans))

        def run(index: int) -> None:
            try:
                with httpx.Client(base_url=server.url, timeout=60) as client:
                    created = client.post("/v1/sessions", json={"backend": "asp"})
                    start.wait()
                    together[index] = _decisions(client, created.json()["id"], plans[index])
            except BaseException as exc:  # reported below, with the others
                errors.append(exc)

        threads = [threading.Thread(target=run, args=(i,)) for i in range(len(plans))]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
    assert not errors, errors[:3]
    for index, answers in enumerate(together):
        assert answers == alone[index % len(scripts)], f"session {index} differs"
