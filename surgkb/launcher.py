"""``surgkb serve`` as a child process: the one launcher of the reasoning service.

Commands that need a service and got no ``--service URL`` (``run``, ``eval``, ``demo``),
the benchmarks and the tests start one here: on a free loopback port, with the given or a
temporary database, waiting until ``GET /ready`` answers 200. A restart on the same port
and database keeps every session (the service stores them on disk).

Why here: this module runs the command line's own ``serve`` command, and ``surgkb/`` is
the layer DESIGN.md lets import everything. ``sim/`` may not import ``service/`` (nor the
other way round), so the simulation only ever takes a service URL; whoever starts a
service passes it in.
"""

from __future__ import annotations

import logging
import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType

import httpx

logger = logging.getLogger(__name__)

READY_TIMEOUT_S = 120.0
"""How long to wait for ``/ready`` (a cold JVM for the owl backend takes seconds)."""


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port on ``host`` that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind((host, 0))
        return int(probe.getsockname()[1])


class ServiceProcess:
    """A real uvicorn (``python -m surgkb serve``) serving one database.

    Parameters
    ----------
    db : path, optional
        The SQLite file; default: one in a temporary directory removed by :meth:`close`.
    backends : sequence of str, optional
        The backends to serve (``SURGKB_BACKENDS``); default: the service's own (all).
        Serving only ``asp`` skips starting a JVM.
    env : mapping, optional
        Extra ``SURGKB_*`` settings.
    log_path : path, optional
        File receiving the service's output (default: inside the temporary directory, or
        discarded when ``db`` is given).
    host, port :
        Where to listen; the default port is a free one. Keep it to restart on the same
        address.

    Use as a context manager (:meth:`close` at the end)::

        with ServiceProcess(backends=("asp",)) as service:
            client = ServiceClient(service.url)
    """

    def __init__(
        self,
        db: str | Path | None = None,
        *,
        backends: Sequence[str] | None = None,
        env: Mapping[str, str] | None = None,
        log_path: str | Path | None = None,
        host: str = "127.0.0.1",
        port: int | None = None,
    ) -> None:
        self.host = host
        self.port = port or free_port(host)
        self._tmp = None
        if db is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="surgkb-service-")
            db = Path(self._tmp.name) / "surgkb.sqlite3"
            log_path = log_path or Path(self._tmp.name) / "service.log"
        self.db = Path(db)
        self.log_path = Path(log_path) if log_path is not None else None
        # An inherited SURGKB_TOKEN would lock the caller out; only ``env`` sets one.
        self.env = {k: v for k, v in os.environ.items() if k != "SURGKB_TOKEN"}
        if backends is not None:
            self.env["SURGKB_BACKENDS"] = ",".join(backends)
        self.env.update(env or {})
        self._process: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    @property
    def pid(self) -> int | None:
        """The server's process id while it runs."""
        return self._process.pid if self._process is not None else None

    def start(
        self, wait: bool = True, ready_path: str = "/ready", timeout: float = READY_TIMEOUT_S
    ) -> ServiceProcess:
        """Start the process (unless it runs); with ``wait``, block until it is ready.

        ``wait=False`` lets the caller build what it needs meanwhile (a scene, the
        kinematics) and call :meth:`wait_ready` before its first request.
        """
        if self._process is not None and self._process.poll() is None:
            return self
        command = [
            sys.executable,
            "-m",
            "surgkb",
            "serve",
            "--host",
            self.host,
            "--port",
            str(self.port),
            "--db",
            str(self.db),
        ]
        log = open(self.log_path, "ab") if self.log_path else subprocess.DEVNULL  # noqa: SIM115
        try:
            logger.info("starting %s", " ".join(command))
            self._process = subprocess.Popen(
                command, stdout=log, stderr=subprocess.STDOUT, env=self.env
            )
        finally:
            if self.log_path:
                log.close()
        if wait:
            self.wait_ready(ready_path, timeout)
        return self

    def wait_ready(self, ready_path: str = "/ready", timeout: float = READY_TIMEOUT_S) -> None:
        """Poll ``ready_path`` until it answers 200.

        Raises
        ------
        RuntimeError
            If the process exits first or ``timeout`` seconds pass (the process is stopped;
            the message ends with the tail of its log).
        """
        if self._process is None:
            raise RuntimeError("the service was not started")
        deadline = time.monotonic() + timeout
        last = "no answer"
        delay = 0.02
        with httpx.Client(timeout=5.0, verify=False) as http:  # plain http on loopback
            while time.monotonic() < deadline:
                if self._process.poll() is not None:
                    last = f"surgkb serve exited with code {self._process.returncode}"
                    break
                try:
                    response = http.get(self.url + ready_path)
                    if response.status_code == 200:
                        return
                    last = f"{response.status_code} {response.text[:200]}"
                except httpx.TransportError as exc:
                    last = repr(exc)
                time.sleep(delay)
                delay = min(delay * 1.5, 0.25)
        self.stop()
        raise RuntimeError(f"surgkb serve on {self.url} not ready ({last}){self._tail_log()}")

    def stop(self, timeout: float = 15.0) -> int | None:
        """SIGTERM (uvicorn shuts down gracefully), SIGKILL after ``timeout``; the exit code."""
        process, self._process = self._process, None
        if process is None:
            return None
        if process.poll() is None:
            process.terminate()
            try:
                process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        return process.returncode

    def kill(self) -> None:
        """SIGKILL: the process gets no chance to shut down."""
        process, self._process = self._process, None
        if process is not None:
            process.kill()
            process.wait()

    def restart(self) -> None:
        """Stop and start again on the same port and database."""
        self.stop()
        self.start()

    def close(self) -> None:
        """Stop the process and remove the temporary database, if any."""
        self.stop()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def _tail_log(self, n_bytes: int = 4000) -> str:
        if self.log_path is None:
            return ""
        try:
            tail = self.log_path.read_bytes()[-n_bytes:].decode(errors="replace")
        except OSError:
            return ""
        return f"; its log ends:\n{tail}"

    def __enter__(self) -> ServiceProcess:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
