"""Optional bearer auth: every /v1/* request needs the token; /health stays open."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from servicekit import make_app, observation

TOKEN = "s3cret-token"


@pytest.fixture
def client(tmp_path):
    with TestClient(make_app(tmp_path, token=TOKEN)) as client:
        yield client


@pytest.mark.parametrize(
    ("method", "path", "body"),
    [
        ("GET", "/v1/backends", None),
        ("POST", "/v1/decide", {"backend": "asp", "observation": observation()}),
        ("POST", "/v1/compare", {"observation": observation()}),
        ("POST", "/v1/sessions", {"backend": "asp"}),
        ("GET", "/v1/sessions/abc", None),
    ],
)
def test_v1_needs_the_bearer_token(client, method, path, body):
    missing = client.request(method, path, json=body)
    assert missing.status_code == 401
    assert missing.headers["content-type"] == "application/problem+json"
    assert missing.headers["www-authenticate"].startswith("Bearer")
    wrong = client.request(method, path, json=body, headers={"Authorization": "Bearer nope"})
    assert wrong.status_code == 401
    assert wrong.json()["detail"] == "the bearer token is not valid"
    right = client.request(method, path, json=body, headers={"Authorization": f"Bearer {TOKEN}"})
    assert right.status_code in (200, 201, 404)


def test_health_ready_and_metrics_stay_open(client):
    for path in ("/health", "/ready", "/metrics"):
        assert client.get(path).status_code == 200


def test_the_openapi_document_declares_the_scheme_only_when_a_token_is_set(client, tmp_path):
    guarded = client.get("/openapi.json").json()
    assert guarded["components"]["securitySchemes"]["HTTPBearer"]["scheme"] == "bearer"
    assert "401" in guarded["paths"]["/v1/decide"]["post"]["responses"]
    assert "401" not in guarded["paths"]["/health"]["get"]["responses"]
    with TestClient(make_app(tmp_path / "open")) as open_client:
        document = open_client.get("/openapi.json").json()
    assert "securitySchemes" not in document.get("components", {})
