"""Structured logs: one JSON object per line, carrying the request id.

The request id lives in a context variable set by the request middleware, so
every log line written while a request is served names it, whichever module
writes it.
"""

from __future__ import annotations

import contextvars
import json
import logging
import sys
import time

_request_id: contextvars.ContextVar[str | None] = contextvars.ContextVar(
    "surgkb_request_id", default=None
)

# Attributes every LogRecord has; anything else was passed in ``extra=``.
# (uvicorn adds ``color_message``, a copy of the message with terminal colors.)
_STANDARD_ATTRIBUTES = frozenset(vars(logging.makeLogRecord({}))) | {
    "message",
    "asctime",
    "color_message",
}


def current_request_id() -> str | None:
    """The id of the request being served by this context, if any."""
    return _request_id.get()


def set_request_id(value: str | None) -> contextvars.Token:
    """Bind ``value`` as the current request id; returns the token to reset it."""
    return _request_id.set(value)


def reset_request_id(token: contextvars.Token) -> None:
    """Undo ``set_request_id``."""
    _request_id.reset(token)


class JsonFormatter(logging.Formatter):
    """Format a record as one JSON line with ``ts``, ``level``, ``logger``, ``msg``.

    Fields passed with ``extra={...}`` and the current request id are added.
    It runs once per request (the access log), so it does the least it can: the
    timestamp's date and time are formatted once per second, and one encoder
    serves every line.
    """

    def __init__(self) -> None:
        super().__init__()
        self._encoder = json.JSONEncoder(default=str)
        self._second = -1
        self._second_text = ""

    def _timestamp(self, record: logging.LogRecord) -> str:
        """When ``record`` was made, as ISO 8601 UTC with milliseconds."""
        second = int(record.created)
        if second != self._second:
            self._second_text = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(second))
            self._second = second
        return f"{self._second_text}.{int(record.msecs):03d}+00:00"

    def format(self, record: logging.LogRecord) -> str:
        entry = {
            "ts": self._timestamp(record),
            "level": record.levelname.lower(),
            "logger": record.name,
            "msg": record.getMessage(),
        }
        request_id = current_request_id()
        if request_id is not None:
            entry["request_id"] = request_id
        for key, value in vars(record).items():
            if key not in _STANDARD_ATTRIBUTES and not key.startswith("_"):
                entry[key] = value
        if record.exc_info:
            entry["exc"] = self.formatException(record.exc_info)
        return self._encoder.encode(entry)


def configure_json_logging(level: str = "INFO") -> None:
    """Send every log record to stderr as JSON lines (replaces other handlers)."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(JsonFormatter())
    logging.basicConfig(level=level.upper(), handlers=[handler], force=True)
