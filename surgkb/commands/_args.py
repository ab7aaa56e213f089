"""Argument types and setting checks shared by the commands.

A bad argument or ``SURGKB_*`` setting is answered with one line naming it and exit 2,
before anything starts (a service, a scene): argparse calls these types while parsing, and
``UsageError`` raised by a handler ends the same way (``surgkb.cli.main``).
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Callable, Sequence
from pathlib import Path


class UsageError(Exception):
    """A bad argument or setting found by a command's handler; the message names it."""


def nonnegative_int(text: str) -> int:
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}")
    return value


def positive_int(text: str) -> int:
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return value


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def choice_list(choices: Sequence[str]) -> Callable[[str], list[str]]:
    """A comma-separated list of ``choices`` (e.g. ``none,drop``), each named once."""

    def parse(text: str) -> list[str]:
        items = [item.strip() for item in text.split(",") if item.strip()]
        bad = [item for item in items if item not in choices]
        if not items or bad:
            raise argparse.ArgumentTypeError(f"choose from {list(choices)}, got {text!r}")
        return list(dict.fromkeys(items))

    return parse


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None


_URL = re.compile(r"^https?://[^/\s:]+(:\d{1,5})?(/\S*)?$")
_HOST_PORT = re.compile(r"^[^/\s:]+:\d{1,5}$")


def task_name(text: str) -> str:
    """The name of an installed task (``surgkb task list``)."""
    from knowledge.tasks import installed_tasks

    names = sorted(installed_tasks())
    if text not in names:
        raise argparse.ArgumentTypeError(f"no installed task {text!r}; installed: {names}")
    return text


def service_url(text: str) -> str:
    """``http(s)://host[:port][/path]`` of a running ``surgkb serve``."""
    if not _URL.match(text):
        raise argparse.ArgumentTypeError(f"must be an http:// or https:// URL, got {text!r}")
    return text.rstrip("/")


def ray_address(text: str) -> str:
    """``local`` (a cluster of its own), ``auto`` (the running one) or ``HOST:PORT``."""
    if text not in ("local", "auto") and not _HOST_PORT.match(text):
        raise argparse.ArgumentTypeError(f"must be 'local', 'auto' or HOST:PORT, got {text!r}")
    return text


def file_with_suffix(*suffixes: str) -> Callable[[str], Path]:
    """A path type whose suffix must be one of ``suffixes`` (``.png``, ...)."""

    def parse(text: str) -> Path:
        path = Path(text)
        if path.suffix.lower() not in suffixes:
            raise argparse.ArgumentTypeError(f"must end in {' or '.join(suffixes)}, got {text!r}")
        if path.is_dir():
            raise argparse.ArgumentTypeError(f"is a directory: {text!r}")
        return path

    return parse


def output_folder(text: str) -> Path:
    """A folder to write into: it may not exist yet, but it must not be a file."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"is a file, not a folder: {text!r}")
    return path


def service_settings(backends: Sequence[str] | None = None, **overrides: object):
    """The service's ``Settings`` from ``SURGKB_*`` (and ``overrides``), checked now.

    Raises
    ------
    UsageError
        Naming the variable (or option) and what is wrong with its value.
    """
    from pydantic import ValidationError

    from service.settings import Settings

    given = {key: value for key, value in overrides.items() if value is not None}
    if backends is not None:
        given["backends"] = tuple(backends)
    try:
        return Settings(**given)
    except ValidationError as exc:
        error = exc.errors()[0]
        field = str(error["loc"][0]) if error["loc"] else "?"
        source = f"--{field}" if field in given else f"SURGKB_{field.upper()}"
        value = error.get("input")
        raise UsageError(f"setting {source}: {error['msg']} (got {value!r})") from None
