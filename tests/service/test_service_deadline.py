"""The per-decision deadline: passed into the backend, 503 with Retry-After, service serving.

Each behaviour holds for a backend on its own thread and for one decided inline (on the
event loop). The backend stops itself at the deadline it is given; the service only
stops waiting for it.
"""

from __future__ import annotations

import asyncio
import threading
import time

import pytest
from fastapi.testclient import TestClient
from servicekit import make_app, observation, slow_reasoners

from knowledge.asp.backend import AspBackend
from knowledge.types import DecisionTimeout, Observation
from service.reasoning import Reasoners
from tests.pigeon_task import pigeon_task, with_pigeon

placements = pytest.mark.parametrize("inline", [False, True], ids=["threaded", "inline"])


@placements
def test_the_service_passes_its_deadline_into_the_backend(inline):
    reasoners, slow = slow_reasoners(timeout=5.0, inline=inline)
    slow.slow.clear()
    one = Observation.from_json(observation())
    before = time.monotonic()
    reasoners.decide("asp", one)
    asyncio.run(reasoners.decide_async("asp", one))
    after = time.monotonic()
    assert len(slow.deadlines) == 2
    assert all(before + 5.0 <= deadline <= after + 5.0 for deadline in slow.deadlines)
    reasoners.close()


@placements
def test_a_stuck_decision_is_a_503_the_backend_stops_itself_and_service_goes_on(tmp_path, inline):
    reasoners, slow = slow_reasoners(timeout=0.3, inline=inline)
    app = make_app(tmp_path, reasoners=reasoners, decision_timeout=0.3)
    body = {"backend": "asp", "observation": observation()}
    with TestClient(app) as client:
        response = client.post("/v1/decide", json=body)
        assert response.status_code == 503
        assert response.headers["content-type"] == "application/problem+json"
        assert response.headers["retry-after"] == "1"
        assert response.json()["type"] == "urn:surgkb:problem:decision-timeout"
        assert slow.timed_out.wait(timeout=10.0) and slow.timeouts == 1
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


@placements
def test_ready_reports_a_backend_that_misses_the_deadline(tmp_path, inline):
    reasoners, _ = slow_reasoners(timeout=0.2, inline=inline)
    with TestClient(make_app(tmp_path, reasoners=reasoners, decision_timeout=0.2)) as client:
        response = client.get("/ready")
        assert response.status_code == 503
        assert "did not decide within" in response.json()["backends"]["asp"]
    reasoners.close()


@placements
def test_compare_meets_the_deadline_too(tmp_path, inline):
    reasoners, slow = slow_reasoners(timeout=0.3, inline=inline)
    with TestClient(make_app(tmp_path, reasoners=reasoners, decision_timeout=0.3)) as client:
        response = client.post("/v1/compare", json={"observation": observation()})
        assert response.status_code == 503 and response.headers["retry-after"] == "1"
        assert slow.timed_out.wait(timeout=10.0) and slow.timeouts == 1
    reasoners.close()


def test_a_backend_that_overruns_its_deadline_costs_only_its_own_requests(tmp_path):
    reasoners, slow = slow_reasoners(timeout=0.2, stubborn=True)
    with TestClient(make_app(tmp_path, reasoners=reasoners, decision_timeout=0.2)) as client:
        body = {"backend": "asp", "observation": observation()}
        assert client.post("/v1/decide", json=body).status_code == 503
        # Still stuck: the next decision waits its turn, gives up at its deadline and is
        # withdrawn before the backend ever sees it.
        assert client.post("/v1/compare", json={"observation": observation()}).status_code == 503
        assert slow.calls == 1
        assert client.get("/v1/backends").status_code == 200
        slow.slow.clear()
        slow.release.set()
        assert client.post("/v1/decide", json=body).status_code == 200
    reasoners.close()


def test_an_inline_decision_runs_on_the_event_loop_thread():
    reasoners, slow = slow_reasoners(timeout=5.0, inline=True)
    slow.slow.clear()
    threads = []
    decide = slow.decide

    def recording(observation, *, deadline=None):
        threads.append(threading.get_ident())
        return decide(observation, deadline=deadline)

    slow.decide = recording

    async def main():
        await reasoners.decide_async("asp", Observation.from_json(observation()))
        await reasoners.decide_all_async(Observation.from_json(observation()))
        return threading.get_ident()

    assert threads == 2 * [asyncio.run(main())]
    reasoners.close()


def test_the_loop_waits_on_a_thread_while_a_pool_thread_holds_an_inline_backend():
    reasoners, slow = slow_reasoners(timeout=10.0, stubborn=True, inline=True)
    stuck = Observation.from_json(observation())
    decided = []
    # As a session route does, on the thread pool: holds the backend until released.
    holder = threading.Thread(target=lambda: decided.append(reasoners.decide("asp", stuck)))
    released = asyncio.Event()

    async def release_soon():  # runs only while the event loop is free
        for _ in range(3):
            await asyncio.sleep(0.01)
        slow.slow.clear()
        slow.release.set()
        released.set()

    async def main():
        holder.start()
        await asyncio.to_thread(slow.stuck.wait)
        releasing = asyncio.create_task(release_soon())
        decision = await reasoners.decide_async("asp", stuck)
        assert released.is_set()  # the loop ran while the decision waited for its turn
        await releasing
        return decision

    assert asyncio.run(main()).action == "move_to_start"
    holder.join()
    assert decided[0].action == "move_to_start" and slow.timeouts == 0
    reasoners.close()


def test_an_inline_decision_waiting_past_its_deadline_is_withdrawn_before_it_runs():
    reasoners, slow = slow_reasoners(timeout=0.2, stubborn=True, inline=True)
    stuck = Observation.from_json(observation())
    errors = []

    def decide():
        try:
            reasoners.decide("asp", stuck)
        except DecisionTimeout as exc:
            errors.append(exc)

    first = threading.Thread(target=decide)
    first.start()
    assert slow.stuck.wait(timeout=10.0)
    second = threading.Thread(target=decide)
    second.start()
    second.join()  # waited for the turn the stuck decision holds, gave up at its deadline
    assert len(errors) == 1 and slow.calls == 1
    slow.slow.clear()
    slow.release.set()
    first.join()
    # The stuck decision ended past its deadline: a 503 as well, as on a thread.
    assert len(errors) == 2 and errors[0].backend == "asp"
    assert reasoners.decide("asp", stuck).action == "move_to_start"
    reasoners.close()


@placements
def test_clingo_stops_a_search_at_the_service_deadline(tmp_path, inline):
    """The real backend, its own deadline: a search clasp would not end in minutes."""
    with pigeon_task(tmp_path) as task:
        reasoners = Reasoners(
            ("asp",),
            0.3,
            inline=("asp",) if inline else (),
            factory=lambda name, **options: AspBackend(),
        )
        reasoners.start()
        pigeon = with_pigeon(observation())
        pigeon["robot"] = {"ee_at_start": True, "gripper": "closed"}
        app = make_app(tmp_path, reasoners=reasoners, decision_timeout=0.3)
        with TestClient(app) as client:
            response = client.post(
                "/v1/decide", json={"backend": "asp", "task": task, "observation": pigeon}
            )
            assert response.status_code == 503 and response.headers["retry-after"] == "1"
            body = {"backend": "asp", "observation": observation()}
            assert client.post("/v1/decide", json=body).json()["action"] == "move_to_start"
        reasoners.close()
