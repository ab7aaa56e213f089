"""Both backends behind the service: the owl (Pellet) backend next to asp."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from servicekit import full_task, make_app, scenarios, shared_reasoners

BOTH = ("asp", "owl")


@pytest.fixture(scope="module")
def reasoners():
    return shared_reasoners(BOTH)


@pytest.fixture
def client(tmp_path, reasoners):
    with TestClient(make_app(tmp_path, reasoners=reasoners, backends=BOTH)) as client:
        yield client


def test_both_backends_are_listed_ready_and_documented(client):
    listed = {info["name"]: info for info in client.get("/v1/backends").json()}
    assert set(listed) == set(BOTH) and all(info["available"] for info in listed.values())
    assert listed["owl"]["mode"] == "warm" and "Pellet" in listed["owl"]["version"]
    assert client.get("/ready").json()["backends"] == {"asp": "ready", "owl": "ready"}
    enum = client.get("/openapi.json").json()["components"]["schemas"]["BackendName"]["enum"]
    assert enum == list(BOTH)


@pytest.mark.slow
def test_the_backends_agree_on_an_episode_with_a_drop(client):
    for step in scenarios.drop_and_regrasp().steps:
        body = client.post("/v1/compare", json={"observation": step.observation.to_json()}).json()
        assert body["agree"] is True, body
        owl = body["decisions"]["owl"]
        assert (owl["action"], owl["ring"]) == (step.action, step.expect.get("ring"))
        assert set(body["elapsed_ms"]) == set(BOTH)


@pytest.mark.slow
def test_an_owl_session_fixes_the_order_like_an_asp_session(client):
    steps = full_task(None).steps[:8]
    answers = {}
    for backend in BOTH:
        session_id = client.post("/v1/sessions", json={"backend": backend}).json()["id"]
        answers[backend] = [
            client.post(
                f"/v1/sessions/{session_id}/observations", json=s.observation.to_json()
            ).json()["action"]
            for s in steps
        ]
        state = client.get(f"/v1/sessions/{session_id}").json()
        assert state["backend"] == backend and state["order"] == ["green", "red", "blue"]
    assert answers["owl"] == answers["asp"] == [s.action for s in steps]
