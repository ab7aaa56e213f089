"""A private ``surgkb serve`` for one run: free loopback port, temporary database.

When the user gives no ``--service URL``, an episode (or an evaluation) starts
its own reasoning service as a child process, waits until ``GET /ready``
answers 200, and stops it at the end. The database lives in a temporary
directory, so a :meth:`LocalService.restart` on the same port and database
keeps every session (the service stores them on disk) — which is how the
worker's survival of a service restart is tested.
"""

from __future__ import annotations

import logging
import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

import httpx

logger = logging.getLogger(__name__)

READY_TIMEOUT_S = 120.0
"""How long to wait for ``/ready`` (a cold JVM for the owl backend takes seconds)."""


def free_port(host: str = "127.0.0.1") -> int:
    """Return a TCP port on ``host`` that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


def wait_ready(
    url: str, timeout: float = READY_TIMEOUT_S, process: subprocess.Popen | None = None
) -> None:
    """Poll ``GET {url}/ready`` until it answers 200.

    Raises
    ------
    RuntimeError
        If ``process`` exits first or ``timeout`` seconds pass.
    """
    deadline = time.monotonic() + timeout
    last = "no answer"
    delay = 0.05
    with httpx.Client(timeout=2.0) as http:
        while time.monotonic() < deadline:
            if process is not None and process.poll() is not None:
                raise RuntimeError(
                    f"surgkb serve exited with code {process.returncode} before ready"
                )
            try:
                response = http.get(f"{url}/ready")
                if response.status_code == 200:
                    return
                last = f"{response.status_code} {response.text[:200]}"
            except httpx.TransportError as exc:
                last = repr(exc)
            time.sleep(delay)
            delay = min(delay * 1.5, 0.5)
    raise RuntimeError(f"service at {url} not ready after {timeout:.0f} s: {last}")


class LocalService:
    """``surgkb serve`` on a free loopback port with a temporary database.

    Use as a context manager::

        with LocalService() as service:
            client = ServiceClient(service.url)

    Parameters
    ----------
    host : str
        Loopback address to bind.
    log_path : Path or None
        File receiving the service's stdout and stderr (default: inside the
        temporary directory, removed at the end).
    backends : sequence of str or None
        The backends to serve (``SURGKB_BACKENDS``); default: the service's own
        default (all). Serving only ``asp`` skips starting a JVM.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        log_path: Path | None = None,
        backends: Sequence[str] | None = None,
    ) -> None:
        self.host = host
        self.backends = None if backends is None else tuple(backends)
        self.port = free_port(host)
        self._tmp = tempfile.TemporaryDirectory(prefix="surgkb-service-")
        self.db_path = Path(self._tmp.name) / "surgkb.sqlite3"
        self.log_path = log_path or Path(self._tmp.name) / "service.log"
        self._process: subprocess.Popen | None = None
        self._log = None

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def start(self) -> LocalService:
        """Start the process and block until it is ready."""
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
            str(self.db_path),
        ]
        self._log = open(self.log_path, "ab")  # noqa: SIM115 - closed in stop()
        env = dict(os.environ)
        env.pop("SURGKB_TOKEN", None)  # a private service needs no auth
        if self.backends is not None:
            env["SURGKB_BACKENDS"] = ",".join(self.backends)
        logger.info("starting %s", " ".join(command))
        self._process = subprocess.Popen(
            command, stdout=self._log, stderr=subprocess.STDOUT, env=env
        )
        try:
            wait_ready(self.url, process=self._process)
        except RuntimeError:
            self.stop()
            raise RuntimeError(
                f"could not start surgkb serve; its log:\n{self._tail_log()}"
            ) from None
        return self

    def stop(self, timeout: float = 10.0) -> None:
        """Terminate the process (SIGTERM, then SIGKILL after ``timeout``)."""
        process, self._process = self._process, None
        if process is not None and process.poll() is None:
            process.terminate()
            try:
                process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        if self._log is not None:
            self._log.close()
            self._log = None

    def restart(self) -> None:
        """Stop and start again on the same port and database."""
        self.stop()
        self.start()

    def close(self) -> None:
        self.stop()
        self._tmp.cleanup()

    def _tail_log(self, n_bytes: int = 4000) -> str:
        try:
            return self.log_path.read_bytes()[-n_bytes:].decode(errors="replace")
        except OSError:
            return "(no log)"

    def __enter__(self) -> LocalService:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
