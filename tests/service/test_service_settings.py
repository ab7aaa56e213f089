"""``SURGKB_INLINE_BACKENDS``: which backends decide on the event loop, which on their thread."""

from __future__ import annotations

import threading

import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError
from servicekit import observation

from knowledge.asp.backend import AspBackend
from service.app import create_app
from service.settings import Settings


def test_inline_backends_are_read_from_the_environment(monkeypatch):
    monkeypatch.delenv("SURGKB_INLINE_BACKENDS", raising=False)
    assert Settings().inline_backends == ("asp",)
    monkeypatch.setenv("SURGKB_INLINE_BACKENDS", "")
    assert Settings().inline_backends == ()
    monkeypatch.setenv("SURGKB_INLINE_BACKENDS", "asp, owl")
    assert Settings().inline_backends == ("asp", "owl")
    monkeypatch.setenv("SURGKB_INLINE_BACKENDS", "prolog")
    with pytest.raises(ValidationError, match="inline_backends must be among"):
        Settings()


@pytest.mark.parametrize(("inline", "on_loop"), [(("asp",), True), ((), False)])
def test_the_app_decides_on_the_loop_or_on_the_backends_thread_as_configured(
    tmp_path, monkeypatch, inline, on_loop
):
    threads = []
    decide = AspBackend.decide

    def recording(self, observation, *, deadline=None):
        threads.append(threading.current_thread().name)
        return decide(self, observation, deadline=deadline)

    monkeypatch.setattr(AspBackend, "decide", recording)
    settings = Settings(db=tmp_path / "s.sqlite3", backends=("asp",), inline_backends=inline)
    with TestClient(create_app(settings)) as client:
        body = {"backend": "asp", "observation": observation()}
        assert client.post("/v1/decide", json=body).json()["action"] == "move_to_start"
    (thread,) = threads
    assert thread.startswith("decide-asp") is not on_loop
