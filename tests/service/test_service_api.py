"""Contract suite: every endpoint and every documented error, through TestClient."""

from __future__ import annotations

import io
import json
import logging

import pytest
from fastapi.testclient import TestClient
from servicekit import full_task, make_app, observation, start_observation

from knowledge.types import BackendUnavailable, Decision
from knowledge.vocabulary import MAX_ITEMS as MAX_RINGS
from service.logs import JsonFormatter
from service.problems import PROBLEM_MEDIA_TYPE
from service.reasoning import Reasoners


@pytest.fixture
def client(tmp_path):
    with TestClient(make_app(tmp_path)) as client:
        yield client


def assert_problem(response, status: int, type_: str | None = None) -> dict:
    assert response.status_code == status, response.text
    assert response.headers["content-type"] == PROBLEM_MEDIA_TYPE
    body = response.json()
    assert body["status"] == status
    assert {"type", "title", "status", "detail", "instance"} <= set(body)
    assert body["request_id"] == response.headers["x-request-id"]
    if type_ is not None:
        assert body["type"] == type_
    return body


def test_health_and_ready(client):
    assert client.get("/health").json() == {"status": "ok"}
    assert client.get("/ready").json() == {"status": "ready", "backends": {"asp": "ready"}}


def test_ready_is_503_with_the_reason_when_a_backend_cannot_start(tmp_path):
    def factory(name, **options):
        raise BackendUnavailable("Java not found", "pip install 'surgkb[owl]'")

    reasoners = Reasoners(("asp",), 1.0, factory=factory)
    with TestClient(make_app(tmp_path, reasoners=reasoners)) as client:
        body = assert_problem(client.get("/ready"), 503, "urn:surgkb:problem:not-ready")
        assert "Java not found" in body["backends"]["asp"]
        assert client.get("/ready").headers["retry-after"]
        listed = client.get("/v1/backends").json()
        assert listed[0]["available"] is False and "Java not found" in listed[0]["detail"]
        problem = assert_problem(
            client.post("/v1/decide", json={"backend": "asp", "observation": observation()}),
            503,
            "urn:surgkb:problem:backend-unavailable",
        )
        assert problem["hint"] == "pip install 'surgkb[owl]'"


def test_backends_lists_name_version_mode(client):
    (asp,) = client.get("/v1/backends").json()
    assert asp["name"] == "asp" and asp["available"] is True
    assert asp["version"] and asp["mode"] == "warm"


def test_decide_returns_the_decision_of_design_md(client):
    step = full_task(None).steps[2]  # at start: R1 classification chains into R2
    response = client.post(
        "/v1/decide", json={"backend": "asp", "observation": step.observation.to_json()}
    )
    assert response.status_code == 200
    decision = Decision.from_json(response.json())
    assert (decision.action, decision.ring, decision.rule) == (
        step.action,
        step.expect.get("ring"),
        "R2",
    )
    assert decision.order == ("green", "red", "blue")
    assert decision.backend == "asp" and decision.elapsed_ms >= 0


def test_decide_rejects_schema_errors_naming_every_field(client):
    bad = observation()
    bad["rings"][0]["color"] = "Red"
    bad["rings"][1]["position"] = [0.1, 0.2]
    bad["robot"]["ee_at_start"] = "yes"
    bad["extra"] = 1
    body = assert_problem(
        client.post("/v1/decide", json={"backend": "asp", "observation": bad}),
        422,
        "urn:surgkb:problem:invalid-request",
    )
    fields = {error["field"] for error in body["errors"]}
    assert {
        "observation.rings[0].color",
        "observation.rings[1].position[2]",
        "observation.robot.ee_at_start",
        "observation.extra",
    } <= fields


def test_last_action_errors_point_at_its_fields(client):
    bad = observation(last_action={"name": "end", "ring": "red", "status": "done"})
    body = assert_problem(
        client.post("/v1/decide", json={"backend": "asp", "observation": bad}), 422
    )
    assert [e["field"] for e in body["errors"]] == ["observation.last_action.ring"]


@pytest.mark.parametrize(
    ("change", "conflict"),
    [
        ({"sequence": ["red", "green", "blue", "pink"]}, "sequence names unknown color pink"),
        (
            {"last_action": {"name": "drop", "ring": "pink", "status": "running"}},
            "last_action names unknown ring pink",
        ),
    ],
)
def test_decide_rejects_inconsistent_observations_naming_the_facts(client, change, conflict):
    body = assert_problem(
        client.post("/v1/decide", json={"backend": "asp", "observation": observation(**change)}),
        422,
        "urn:surgkb:problem:inconsistent-observation",
    )
    assert conflict in body["conflicts"]


def test_more_than_64_rings_is_422(client):
    ring = observation()["rings"][0]
    crowded = observation(rings=[ring] * (MAX_RINGS + 1))
    body = assert_problem(
        client.post("/v1/decide", json={"backend": "asp", "observation": crowded}), 422
    )
    assert [e["field"] for e in body["errors"]] == ["observation.rings"]


def test_body_over_one_mib_is_413(client):
    padded = json.dumps({"backend": "asp", "observation": observation(), "pad": "x" * 2**20})
    response = client.post(
        "/v1/decide", content=padded, headers={"content-type": "application/json"}
    )
    assert_problem(response, 413)


def test_malformed_json_is_422_and_unknown_backend_is_422(client):
    response = client.post(
        "/v1/decide", content=b"{not json", headers={"content-type": "application/json"}
    )
    assert_problem(response, 422)
    body = assert_problem(
        client.post("/v1/decide", json={"backend": "prolog", "observation": observation()}), 422
    )
    assert body["errors"][0]["field"] == "backend"


def test_a_backend_not_served_is_a_client_error(client):
    body = assert_problem(
        client.post("/v1/decide", json={"backend": "owl", "observation": observation()}), 422
    )
    assert "not served" in body["errors"][0]["message"]
    assert_problem(client.post("/v1/sessions", json={"backend": "owl"}), 422)


def test_compare_reports_each_backend_and_agreement(client):
    response = client.post("/v1/compare", json={"observation": start_observation()})
    assert response.status_code == 200
    body = response.json()
    assert set(body["decisions"]) == {"asp"} and body["agree"] is True
    assert body["elapsed_ms"]["asp"] == body["decisions"]["asp"]["elapsed_ms"]


def test_unknown_paths_and_methods_are_problems(client):
    assert_problem(client.get("/v1/nothing"), 404)
    response = client.put("/v1/decide", json={})
    assert_problem(response, 405)
    assert response.headers["allow"] == "POST"


def test_request_id_is_echoed_or_made(client):
    assert client.get("/health", headers={"X-Request-ID": "abc-123"}).headers["x-request-id"] == (
        "abc-123"
    )
    made = client.get("/health", headers={"X-Request-ID": "bad id with spaces"})
    assert made.headers["x-request-id"] != "bad id with spaces"


def test_metrics_expose_decision_latency_and_request_counts(client):
    client.post("/v1/decide", json={"backend": "asp", "observation": observation()})
    client.get("/v1/nothing")
    text = client.get("/metrics").text
    assert 'surgkb_decision_seconds_count{backend="asp"} 1.0' in text
    assert 'surgkb_http_requests_total{method="POST",route="/v1/decide",status="200"} 1.0' in text
    assert 'surgkb_http_requests_total{method="GET",route="unmatched",status="404"} 1.0' in text


def test_openapi_documents_every_status_with_problem_examples(client):
    document = client.get("/openapi.json").json()
    operations = [
        (path, method, operation)
        for path, item in document["paths"].items()
        for method, operation in item.items()
    ]
    assert len(operations) == 13  # /v1/tasks and /v1/tasks/{task} besides the first wave's 11
    for path, method, operation in operations:
        for status, response in operation["responses"].items():
            if int(status) >= 400:
                content = response["content"]
                assert list(content) == [PROBLEM_MEDIA_TYPE], (path, method, status)
                assert content[PROBLEM_MEDIA_TYPE]["examples"], (path, method, status)
    decide = document["paths"]["/v1/decide"]["post"]["responses"]
    assert set(decide) == {"200", "400", "404", "413", "422", "503"}
    assert document["components"]["schemas"]["BackendName"]["enum"] == ["asp"]
    assert "HTTPValidationError" not in document["components"]["schemas"]
    # what an observation may hold is each installed task's own schema
    bodies = document["components"]["schemas"]["DecideIn"]["oneOf"]
    assert {b["properties"]["task"]["const"]: b["properties"]["observation"] for b in bodies} == {
        "peg_and_ring": {"$ref": "#/components/schemas/PegAndRingObservation"},
        "ring_transfer": {"$ref": "#/components/schemas/RingTransferObservation"},
    }
    # peg_and_ring is the default task: the first wave's bodies without "task" stay valid
    assert [("task" in b["required"]) for b in bodies] == [False, True]


def test_the_tasks_are_listed_with_their_schema_actions_and_rules(client):
    listed = client.get("/v1/tasks").json()
    assert [t["name"] for t in listed] == ["peg_and_ring", "ring_transfer"]
    assert listed[0]["actions"] == [
        "move_to_start",
        "move_and_grasp",
        "carry_and_leave",
        "drop",
        "end",
        "hold",
    ]
    one = client.get("/v1/tasks/peg_and_ring").json()
    assert one["rules"] == 6 and one["parameters"] == {"ring": "rings", "peg": "pegs"}
    assert "rule R3" in one["rules_text"] and one["observation_schema"]["title"].startswith(
        "Peg-and-ring"
    )
    missing = client.get("/v1/tasks/no_such_task")
    assert missing.status_code == 404 and missing.headers["content-type"] == PROBLEM_MEDIA_TYPE
    unknown = client.post(
        "/v1/decide", json={"backend": "asp", "task": "no_such_task", "observation": observation()}
    )
    assert unknown.status_code == 404 and "no_such_task" in unknown.json()["detail"]


def test_each_request_logs_one_json_line_with_its_request_id(client):
    stream = io.StringIO()
    handler = logging.StreamHandler(stream)
    handler.setFormatter(JsonFormatter())
    access = logging.getLogger("service.access")
    access.addHandler(handler)
    previous = access.level
    access.setLevel(logging.INFO)
    try:
        response = client.post("/v1/decide", json={"backend": "asp", "observation": observation()})
    finally:
        access.removeHandler(handler)
        access.setLevel(previous)
    (line,) = stream.getvalue().splitlines()
    entry = json.loads(line)
    assert entry["request_id"] == response.headers["x-request-id"]
    assert (entry["msg"], entry["method"], entry["route"], entry["status"]) == (
        "request",
        "POST",
        "/v1/decide",
        200,
    )
    assert entry["duration_ms"] > 0
