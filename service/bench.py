"""``surgkb bench service``: ``POST /v1/decide`` throughput, client latency, server CPU.

One real uvicorn (``surgkb serve``) on loopback serves every backend; once it
is ready (``/ready``: every backend decided a probe) and every backend is warm,
for each backend and 1, 8 and 32 concurrent clients, keep-alive connections
post random consistent 3-ring peg-and-ring observations, each on its own random
layout (``knowledge.bench.consistent_sample``, seeded; nothing the project
scripted), in turn and time each request on the client side. The clients are one asyncio
loop with raw HTTP/1.1 on the sockets, so the client costs little of the 2
cores. The server's CPU time per request (all its threads, from ``/proc``)
does not depend on what else the machine runs, as throughput does.
"""

from __future__ import annotations

import asyncio
import importlib.util
import json
import logging
import os
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from knowledge.bench import SEED, consistent_sample
from knowledge.tasks import DEFAULT_TASK, get_task
from surgkb.launcher import ServiceProcess

logger = logging.getLogger(__name__)

CONCURRENCY = (1, 8, 32)
#: Requests per row (quick, full): a Pellet decision takes ~100x a clingo one.
REQUESTS = {"asp": (300, 3000), "owl": (40, 300)}


#: Random observations posted in turn.
OBSERVATIONS = 300


def _requests(host: str, backend: str, task: str) -> list[bytes]:
    """Raw ``POST /v1/decide`` requests, one per random consistent observation of the
    task's first benchmark size."""
    requests = []
    package = get_task(task)
    size = package.module("space").BENCH_SIZES[0]
    for observation in consistent_sample(package, size, OBSERVATIONS, SEED):
        body = json.dumps({"task": task, "backend": backend, "observation": observation.to_json()})
        data = body.encode()
        head = (
            f"POST /v1/decide HTTP/1.1\r\nHost: {host}\r\nContent-Type: application/json\r\n"
            f"Content-Length: {len(data)}\r\n\r\n"
        )
        requests.append(head.encode() + data)
    return requests


async def _client(
    host: str,
    port: int,
    requests: list[bytes],
    count: int,
    offset: int,
    latencies: list[float],
    failures: list[int],
) -> None:
    reader, writer = await asyncio.open_connection(host, port)
    try:
        for i in range(count):
            request = requests[(offset + i) % len(requests)]
            started = time.perf_counter()
            writer.write(request)
            await writer.drain()
            head = await reader.readuntil(b"\r\n\r\n")
            status = int(head.split(b" ", 2)[1])
            length = 0
            for line in head.split(b"\r\n")[1:]:
                name, _, value = line.partition(b":")
                if name.strip().lower() == b"content-length":
                    length = int(value)
            await reader.readexactly(length)
            if status == 200:
                latencies.append(time.perf_counter() - started)
            else:  # e.g. 503 past the decision deadline when the backend is saturated
                failures.append(status)
    finally:
        writer.close()
        await writer.wait_closed()


async def _load(
    host: str, port: int, requests: list[bytes], clients: int, per_client: int
) -> tuple[float, list[float], list[int]]:
    latencies: list[float] = []
    failures: list[int] = []
    started = time.perf_counter()
    await asyncio.gather(
        *(
            _client(host, port, requests, per_client, 7 * c, latencies, failures)
            for c in range(clients)
        )
    )
    return time.perf_counter() - started, latencies, failures


def cpu_seconds(pid: int) -> float:
    """User plus system CPU time process ``pid`` has used, all threads; NaN without ``/proc``."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return float("nan")
    fields = stat.rsplit(")", 1)[1].split()  # the name, in parentheses, may hold spaces
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure(
    url: str,
    backend: str,
    clients: int,
    total: int,
    pid: int | None = None,
    task: str = DEFAULT_TASK,
) -> dict:
    """Decisions/s and client p50/p99 (ms) of ``total`` requests over ``clients`` connections.

    Only answered decisions (200) count; ``failed`` counts the other answers.
    With the server's ``pid``, ``server_cpu_ms`` is its CPU time per request.
    """
    host, port = url.removeprefix("http://").split(":")
    requests = _requests(host, backend, task)
    per_client = max(1, total // clients)
    asyncio.run(_load(host, int(port), requests, clients, min(per_client, 20)))  # warm up
    cpu_before = cpu_seconds(pid) if pid is not None else float("nan")
    seconds, latencies, failures = asyncio.run(
        _load(host, int(port), requests, clients, per_client)
    )
    cpu = cpu_seconds(pid) - cpu_before if pid is not None else float("nan")
    answered = len(latencies) + len(failures)
    ms = 1e3 * np.asarray(latencies) if latencies else np.full(1, np.nan)
    return {
        "backend": backend,
        "clients": clients,
        "requests": answered,
        "failed": len(failures),
        "decisions_per_s": len(latencies) / seconds,
        "p50_ms": float(np.percentile(ms, 50)),
        "p99_ms": float(np.percentile(ms, 99)),
        "server_cpu_ms": 1e3 * cpu / answered,
    }


def server_stack() -> str:
    """The event loop and HTTP parser ``surgkb serve`` runs on here (uvicorn's "auto" choice)."""
    loop = "uvloop" if importlib.util.find_spec("uvloop") else "asyncio"
    http = "httptools" if importlib.util.find_spec("httptools") else "h11"
    return f"{loop} + {http}"


def run(quick: bool, task: str = DEFAULT_TASK) -> dict:
    """The benchmark table (see the module docstring)."""
    rows: list[dict] = []
    notes = [
        "Client-side latency of `POST /v1/decide` (JSON in, Decision out) against one "
        f"`surgkb serve` (uvicorn on {server_stack()}, 1 process, default settings: "
        "2 s decision deadline) on "
        "loopback; the clients share the machine's cores with the server. Requests cycle "
        f"through random consistent observations of task {task} (seeded, a new layout each, "
        "of the task's first benchmark size) over keep-alive connections, "
        "once the server is ready and every backend has decided half as many requests "
        "as warm-up; `failed` counts answers other than 200 (503: deadline missed while "
        "queued behind a saturated backend), excluded from the latencies. `server_cpu_ms`: "
        "user plus system CPU time of the server process (all threads: the event loop, "
        "decision threads, the JVM) per request, which other load on the machine changes "
        "far less than decisions/s and latency.",
    ]
    with tempfile.TemporaryDirectory(prefix="surgkb-bench-") as tmp:
        server = ServiceProcess(Path(tmp) / "bench.sqlite3")
        # /health answers once every backend is built; /ready has each decide a probe.
        with server.start(ready_path="/health", timeout=180):
            ready = httpx.get(server.url + "/ready", timeout=120)
            if ready.status_code != 200:
                notes.append(f"not ready: {ready.json().get('detail')}")
            backends = httpx.get(server.url + "/v1/backends", timeout=120).json()
            served = []
            for info in backends:
                if not info["available"]:
                    notes.append(f"backend {info['name']} skipped: {info.get('detail')}")
                    continue
                total = REQUESTS.get(info["name"], (100, 1000))[0 if quick else 1]
                served.append((info["name"], info.get("mode"), total))
            # Warm every backend before measuring any (the JVM compiles Pellet's hot paths
            # over many calls, and in the background).
            for name, _, total in served:
                measure(server.url, name, 1, total // 2, task=task)
            for name, mode, total in served:
                for clients in CONCURRENCY:
                    row = measure(server.url, name, clients, total, pid=server.pid, task=task)
                    rows.append({"backend": name, "mode": mode, **row})
                    logger.info("%s", row)
    return {"title": "Service: POST /v1/decide over HTTP", "rows": rows, "notes": notes}
