"""The per-decision deadline: 503 with Retry-After, the backend interrupted, service serving."""

from __future__ import annotations

from fastapi.testclient import TestClient
from servicekit import make_app, observation, slow_reasoners


def test_a_stuck_decision_is_a_503_the_backend_is_interrupted_and_service_goes_on(tmp_path):
    reasoners, slow = slow_reasoners(timeout=0.3)
    app = make_app(tmp_path, reasoners=reasoners, decision_timeout=0.3)
    body = {"backend": "asp", "observation": observation()}
    with TestClient(app) as client:
        response = client.post("/v1/decide", json=body)
        assert response.status_code == 503
        assert response.headers["content-type"] == "application/problem+json"
        assert response.headers["retry-after"] == "1"
        assert response.json()["type"] == "urn:surgkb:problem:decision-timeout"
        assert slow.interrupts == 1
        assert client.get("/health").status_code == 200

        session_id = client.post("/v1/sessions", json={"backend": "asp"}).json()["id"]
        assert (
            client.post(f"/v1/sessions/{session_id}/observations", json=observation()).status_code
            == 503
        )
        # A decision that timed out records nothing.
        assert client.get(f"/v1/sessions/{session_id}").json()["counts"]["observations"] == 0

        slow.slow.clear()
        assert client.post("/v1/decide", json=body).json()["action"] == "move_to_start"
        assert (
            client.post(f"/v1/sessions/{session_id}/observations", json=observation()).status_code
            == 200
        )
        metrics = client.get("/metrics").text
        assert 'surgkb_decision_timeouts_total{backend="asp"} 2.0' in metrics
    reasoners.close()


def test_ready_reports_a_backend_that_misses_the_deadline(tmp_path):
    reasoners, _ = slow_reasoners(timeout=0.2)
    with TestClient(make_app(tmp_path, reasoners=reasoners, decision_timeout=0.2)) as client:
        response = client.get("/ready")
        assert response.status_code == 503
        assert "did not decide within" in response.json()["backends"]["asp"]
    reasoners.close()


def test_compare_meets_the_deadline_too(tmp_path):
    reasoners, slow = slow_reasoners(timeout=0.3)
    with TestClient(make_app(tmp_path, reasoners=reasoners, decision_timeout=0.3)) as client:
        response = client.post("/v1/compare", json={"observation": observation()})
        assert response.status_code == 503 and response.headers["retry-after"] == "1"
        assert slow.interrupts == 1
    reasoners.close()


def test_a_backend_that_ignores_the_interrupt_costs_only_its_own_requests(tmp_path):
    reasoners, slow = slow_reasoners(timeout=0.2, stubborn=True)
    with TestClient(make_app(tmp_path, reasoners=reasoners, decision_timeout=0.2)) as client:
        body = {"backend": "asp", "observation": observation()}
        assert client.post("/v1/decide", json=body).status_code == 503
        assert slow.interrupts == 1
        # Still stuck: the next decision waits its turn, gives up at its deadline and is
        # withdrawn without interrupting anyone.
        assert client.post("/v1/compare", json={"observation": observation()}).status_code == 503
        assert slow.interrupts == 1
        assert client.get("/v1/backends").status_code == 200
        slow.slow.clear()
        slow.release.set()
        assert client.post("/v1/decide", json=body).status_code == 200
    reasoners.close()
