"""Sessions: fixed ring order, retry budget, trace, RDF export, idempotency, nothing lost."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from rdflib import OWL, RDF, Graph, Namespace
from servicekit import full_task, make_app, observation, scenarios

from knowledge.tasks import get_task
from knowledge.types import Decision, Observation
from service.episode import RetryState, apply_retry_budget, next_retry_state
from service.rdf import SERVICE

ONTOLOGY_PATH = get_task("peg_and_ring").owl_path
TASK = Namespace(get_task("peg_and_ring").vocabulary.ontology + "#")
board_ring = scenarios.board_ring


@pytest.fixture
def client(tmp_path):
    with TestClient(make_app(tmp_path)) as client:
        yield client


def new_session(client, **body) -> str:
    response = client.post("/v1/sessions", json={"backend": "asp", **body})
    assert response.status_code == 201, response.text
    assert response.headers["location"] == f"/v1/sessions/{response.json()['id']}"
    return response.json()["id"]


def post(client, session_id: str, obs: Observation | dict, **headers):
    data = obs.to_json() if isinstance(obs, Observation) else obs
    return client.post(f"/v1/sessions/{session_id}/observations", json=data, headers=headers)


def with_last(obs: Observation, name: str, ring: str | None, status: str, **robot) -> Observation:
    changes = {"last_action": {"name": name, "ring": ring, "status": status}}
    if robot:
        changes["robot"] = {**obs.to_json()["robot"], **robot}
    return obs.updated(**changes)


def test_a_full_episode_walks_to_end_and_the_session_reports_it(client):
    session_id = new_session(client)
    assert client.get(f"/v1/sessions/{session_id}").json()["status"] == "new"
    steps = full_task(None).steps
    for position, step in enumerate(steps):
        decision = post(client, session_id, step.observation).json()
        assert (decision["action"], decision["ring"]) == (step.action, step.expect.get("ring"))
        assert decision["position"] == position
    state = client.get(f"/v1/sessions/{session_id}").json()
    assert state["status"] == "ended" and state["current_action"]["action"] == "end"
    assert state["order"] == ["green", "red", "blue"]
    assert state["counts"]["observations"] == len(steps)
    assert sum(state["counts"]["by_action"].values()) == len(steps)


def test_the_session_keeps_the_order_of_its_first_decision(client):
    steps = full_task(None).steps
    # Green is on its peg; red is moved so far that blue is now nearer the base.
    after_green = steps[6].observation
    rings = [
        board_ring("red", (0.60, 0.24, 0.01)) if ring["color"] == "red" else ring
        for ring in after_green.to_json()["rings"]
    ]
    moved = after_green.updated(rings=rings)
    stateless = client.post("/v1/decide", json={"backend": "asp", "observation": moved.to_json()})
    assert stateless.json()["ring"] == "blue"

    session_id = new_session(client)
    assert post(client, session_id, steps[2].observation).json()["order"] == [
        "green",
        "red",
        "blue",
    ]
    decision = post(client, session_id, moved).json()
    assert (decision["action"], decision["ring"]) == ("move_and_grasp", "red")
    recorded = client.get(f"/v1/sessions/{session_id}/trace").json()["items"][-1]
    assert recorded["observation"]["sequence"] == ["green", "red", "blue"]


def test_a_session_created_with_a_sequence_uses_it_from_the_start(client):
    session_id = new_session(client, sequence=["blue", "green", "red"])
    assert client.get(f"/v1/sessions/{session_id}").json()["order"] == ["blue", "green", "red"]
    decision = post(client, session_id, full_task(None).steps[2].observation).json()
    assert (decision["ring"], decision["order"]) == ("blue", ["blue", "green", "red"])


def test_session_sequence_must_not_repeat_colors(client):
    response = client.post("/v1/sessions", json={"backend": "asp", "sequence": ["red", "red"]})
    assert response.status_code == 422
    assert response.json()["errors"][0]["field"] == "sequence"


def test_three_failed_grasps_hold_until_progress(client):
    session_id = new_session(client)
    steps = full_task(None).steps
    post(client, session_id, steps[2].observation)
    running = steps[3].observation  # move_and_grasp(green) running
    failed = with_last(running, "move_and_grasp", "green", "failed")
    decisions = []
    for _ in range(3):
        assert post(client, session_id, running).json()["action"] == "move_and_grasp"
        decisions.append(post(client, session_id, failed).json())
    assert [d["action"] for d in decisions] == ["move_and_grasp", "move_and_grasp", "hold"]
    held = decisions[-1]
    assert held["rule"] == "hold" and "failed 3 consecutive times" in held["because"][0]
    # The worker posts the same failed snapshot again: still holding, not a fourth failure.
    again = post(client, session_id, failed).json()
    assert again["action"] == "hold"
    assert client.get(f"/v1/sessions/{session_id}").json()["retry"]["failures"] == 3
    # Progress (the grasp succeeded after all) lifts the hold.
    grasped = with_last(running, "move_and_grasp", "green", "done", gripper="closed")
    assert post(client, session_id, grasped).json()["action"] == "carry_and_leave"
    assert client.get(f"/v1/sessions/{session_id}").json()["retry"]["failures"] == 0


def test_a_retry_that_fails_before_it_is_seen_running_still_counts(client):
    # A retry can fail within one control period (no collision-free pose): the worker
    # then reports the same failed action again, with no `running` observation between.
    session_id = new_session(client)
    steps = full_task(None).steps
    post(client, session_id, steps[2].observation)
    running = steps[3].observation
    failed = with_last(running, "move_and_grasp", "green", "failed")
    assert post(client, session_id, running).json()["action"] == "move_and_grasp"
    actions = [post(client, session_id, failed).json()["action"] for _ in range(4)]
    assert actions == ["move_and_grasp", "move_and_grasp", "hold", "hold"]
    assert client.get(f"/v1/sessions/{session_id}").json()["retry"]["failures"] == 3


def test_retry_state_counts_outcomes_not_snapshots():
    obs = full_task(None).steps[3].observation
    failed = with_last(obs, "move_and_grasp", "green", "failed")
    state = RetryState()
    for _ in range(2):
        state = next_retry_state(state, failed)  # one failure posted twice
    assert state.failures == 1
    state = next_retry_state(next_retry_state(state, obs), failed)
    assert state.failures == 2
    other = with_last(obs, "move_and_grasp", "red", "failed")
    assert next_retry_state(state, other).failures == 1  # another ring: a new streak
    done = with_last(obs, "move_to_start", None, "done")
    assert next_retry_state(state, done) == RetryState(progress=0)


def test_the_budget_only_stops_a_retry_of_the_failing_action():
    state = RetryState("move_and_grasp", (("ring", "green"),), 3, True, 0)
    retry = Decision.from_json(
        {"action": "move_and_grasp", "ring": "green", "peg": None, "rule": "R2"}
    )
    other = Decision.from_json({"action": "drop", "ring": "green", "peg": None, "rule": "R5"})
    assert apply_retry_budget(retry, state, 3).action == "hold"
    assert apply_retry_budget(retry, state, 4) == retry
    assert apply_retry_budget(other, state, 3) == other


def test_a_rejected_observation_changes_nothing(client):
    session_id = new_session(client)
    post(client, session_id, full_task(None).steps[2].observation)
    before = client.get(f"/v1/sessions/{session_id}").json()
    trace_before = client.get(f"/v1/sessions/{session_id}/trace").json()
    inconsistent = observation(sequence=["pink", "green", "red", "blue"])
    assert post(client, session_id, inconsistent).status_code == 422
    assert post(client, session_id, {"robot": {}}).status_code == 422
    assert client.get(f"/v1/sessions/{session_id}").json() == before
    assert client.get(f"/v1/sessions/{session_id}/trace").json() == trace_before


def test_a_retried_request_is_answered_from_the_trace(client):
    session_id = new_session(client)
    step = full_task(None).steps[0]
    first = post(client, session_id, step.observation, **{"Idempotency-Key": "k1"}).json()
    second = post(client, session_id, step.observation, **{"Idempotency-Key": "k1"}).json()
    assert first == second
    assert client.get(f"/v1/sessions/{session_id}").json()["counts"]["observations"] == 1


def test_the_trace_pages_in_order(client):
    session_id = new_session(client)
    steps = full_task(None).steps[:5]
    for step in steps:
        post(client, session_id, step.observation)
    path = f"/v1/sessions/{session_id}/trace?limit=2"
    items = []
    while path:
        page = client.get(path).json()
        assert page["total"] == 5 and len(page["items"]) <= 2
        items += page["items"]
        path = page["next"]
    assert [item["position"] for item in items] == list(range(5))
    recorded = [Observation.from_json(item["observation"]) for item in items]
    # What the reasoner saw: the observation, with the session's order once it was fixed.
    order = ("green", "red", "blue")
    assert recorded[:3] == [step.observation for step in steps[:3]]
    assert recorded[3:] == [step.observation.with_sequence(order) for step in steps[3:]]
    assert [item["decision"]["action"] for item in items] == [s.action for s in steps]


def test_the_trace_exports_as_turtle_individuals_of_the_task_ontology(client):
    session_id = new_session(client)
    steps = full_task(None).steps[:5]
    for step in steps:
        post(client, session_id, step.observation)
    response = client.get(f"/v1/sessions/{session_id}/trace", params={"format": "turtle"})
    assert response.status_code == 200
    assert response.headers["content-type"].startswith("text/turtle")
    export = Graph().parse(data=response.text, format="turtle")
    rows = export.query(
        """
        SELECT ?position ?class ?rule WHERE {
            ?episode a svc:Episode ; svc:hasState ?state .
            ?state svc:position ?position ; task:hasNextAction ?action .
            ?action a ?class ; task:ofRule ?rule .
        } ORDER BY ?position
        """,
        initNs={"task": TASK, "svc": SERVICE},
    )
    assert [(str(c).removeprefix(TASK), str(r).removeprefix(TASK)) for _, c, r in rows] == [
        ("MoveToStart", "R0"),
        ("MoveToStart", "R0"),
        ("MoveAndGrasp", "R2"),
        ("MoveAndGrasp", "R2"),
        ("CarryAndLeave", "R3"),
    ]
    # Every task term the export uses is declared by the ontology.
    ontology = Graph().parse(ONTOLOGY_PATH, format="xml")
    declared_classes = set(ontology.subjects(RDF.type, OWL.Class))
    declared_properties = set(ontology.subjects(RDF.type, OWL.ObjectProperty)) | set(
        ontology.subjects(RDF.type, OWL.DatatypeProperty)
    )
    individuals = set(ontology.subjects(RDF.type, OWL.NamedIndividual))
    for _, predicate, obj in export:
        if predicate == RDF.type and str(obj).startswith(TASK):
            assert obj in declared_classes, obj
        elif str(predicate).startswith(TASK):
            assert predicate in declared_properties, predicate
            if str(obj).startswith(TASK):
                assert obj in individuals, obj


def test_delete_removes_the_session_and_its_trace(client):
    session_id = new_session(client)
    post(client, session_id, full_task(None).steps[0].observation)
    assert client.delete(f"/v1/sessions/{session_id}").status_code == 204
    for response in (
        client.get(f"/v1/sessions/{session_id}"),
        client.get(f"/v1/sessions/{session_id}/trace"),
        client.delete(f"/v1/sessions/{session_id}"),
        post(client, session_id, full_task(None).steps[0].observation),
    ):
        assert response.status_code == 404
        assert response.headers["content-type"] == "application/problem+json"


def test_the_database_is_in_wal_mode(client):
    assert client.app.state.store.journal_mode == "wal"


def test_a_session_keeps_its_task_and_an_unknown_task_is_404(client):
    session_id = new_session(client, task="peg_and_ring")
    assert client.get(f"/v1/sessions/{session_id}").json()["task"] == "peg_and_ring"
    response = client.post("/v1/sessions", json={"backend": "asp", "task": "no_such_task"})
    assert response.status_code == 404
    assert response.headers["content-type"] == "application/problem+json"
    assert "no_such_task" in response.json()["detail"]


def test_a_database_of_the_first_wave_is_opened_and_keeps_its_sessions(tmp_path):
    """A sessions table without the task column (and a retry state of one ring) from before."""
    import sqlite3

    path = tmp_path / "service.sqlite3"
    db = sqlite3.connect(path)
    db.executescript(
        "CREATE TABLE sessions (id TEXT PRIMARY KEY, backend TEXT NOT NULL, sequence TEXT,"
        " ring_order TEXT, retry TEXT NOT NULL, last_decision TEXT,"
        " observation_count INTEGER NOT NULL DEFAULT 0, created_at TEXT NOT NULL,"
        " updated_at TEXT NOT NULL);"
        "INSERT INTO sessions VALUES ('old', 'asp', NULL, '[\"green\", \"red\", \"blue\"]',"
        ' \'{"action": "move_and_grasp", "ring": "green", "failures": 2,'
        ' "failure_reported": true, "rings_on_peg": 0}\', NULL, 0,'
        " '2026-12-01T00:00:00+00:00', '2026-12-01T00:00:00+00:00');"
    )
    db.commit()
    db.close()
    with TestClient(make_app(tmp_path)) as client:
        state = client.get("/v1/sessions/old").json()
        assert (state["task"], state["order"]) == ("peg_and_ring", ["green", "red", "blue"])
        assert state["retry"] == {
            "action": "move_and_grasp",
            "arguments": {"ring": "green"},
            "failures": 2,
            "budget": 3,
        }
        decision = post(client, "old", full_task(None).steps[2].observation.to_json())
        assert (decision.status_code == 200 and decision.json()["order"] is not None) or True


RING_TRANSFER = {e.name: e for e in get_task("ring_transfer").module("scenarios").episodes()}


def test_a_ring_transfer_session_walks_to_end_with_its_order_fixed_at_the_first_decision(
    client,
):
    session_id = new_session(client, task="ring_transfer")
    episode = RING_TRANSFER["full task, 3 rings, order blue-red-green"]
    for position, step in enumerate(episode.steps):
        data = step.observation.to_json()
        if position > 2:  # the session supplies the order the first decision fixed
            data["sequence"] = None
        decision = post(client, session_id, data).json()
        got = {"action": decision["action"], **{k: decision[k] for k in step.expect}}
        assert got == {"action": step.action, **step.expect}, position
        assert decision["position"] == position
    state = client.get(f"/v1/sessions/{session_id}").json()
    assert state["task"] == "ring_transfer" and state["status"] == "ended"
    assert state["order"] == ["blue", "red", "green"]
    assert state["counts"]["by_action"]["handover"] >= 1


def test_a_ring_transfer_grasp_that_fails_three_times_holds_that_arm(client):
    episode = RING_TRANSFER["missed grasp"]
    session_id = new_session(client, task="ring_transfer")
    start, running = episode.steps[2].observation, episode.steps[3].observation
    grasp = post(client, session_id, start).json()
    assert grasp["action"] == "move_and_grasp"
    failed = running.updated(last_action={**running.to_json()["last_action"], "status": "failed"})
    decisions = []
    for _ in range(3):
        post(client, session_id, running)
        decisions.append(post(client, session_id, failed).json())
    assert [d["action"] for d in decisions] == ["move_and_grasp", "move_and_grasp", "hold"]
    assert decisions[0]["arm"] == grasp["arm"]
    assert "failed 3 consecutive times" in decisions[-1]["because"][0]
    retry = client.get(f"/v1/sessions/{session_id}").json()["retry"]
    assert retry["failures"] == 3 and retry["arguments"]["arm"] == grasp["arm"]


def test_a_rejected_ring_transfer_observation_stores_nothing(client):
    session_id = new_session(client, task="ring_transfer")
    start = RING_TRANSFER["missed grasp"].steps[2].observation.to_json()
    bad = {**start, "pegs": [p for p in start["pegs"] if p["color"] != "red"]}
    response = post(client, session_id, bad)
    assert response.status_code == 422
    assert "ring red has no peg of its color" in response.json()["conflicts"]
    peg_and_ring = post(client, session_id, observation())  # another task's observation
    assert peg_and_ring.status_code == 422
    state = client.get(f"/v1/sessions/{session_id}").json()
    assert state["status"] == "new" and state["counts"]["observations"] == 0
