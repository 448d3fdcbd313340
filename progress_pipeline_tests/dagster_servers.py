"""Helpers for tests that run the real Dagster webserver and daemon (not tests themselves): free loopback
ports, GraphQL queries, processes started in their own group and stopped with everything they spawned."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import time
import urllib.request
from pathlib import Path


def graphql(port: int, query: str, variables: dict | None = None) -> dict:
    req = urllib.request.Request(
        f"http://127.0.0.1:{port}/graphql",
        data=json.dumps({"query": query, "variables": variables or {}}).encode(),
        headers={"Content-Type": "application/json"},
    )
    with urllib.request.urlopen(req, timeout=60) as resp:
        body = json.loads(resp.read())
    assert "errors" not in body, body
    return body["data"]


def webserver_up(port: int) -> bool:
    """Whether a Dagster webserver answers on 127.0.0.1:``port``."""
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/server_info", timeout=2) as resp:
            return resp.status == 200
    except OSError:
        return False


def start(argv: list[str], log: Path, env: dict, cwd: Path) -> subprocess.Popen:
    """``argv`` in its own process group (so its code servers and run workers stop with it), output to ``log``."""
    with open(log, "w") as out:
        return subprocess.Popen(argv, cwd=cwd, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)


def group_members(pgid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if os.getpgid(int(entry.name)) == pgid:
                    out.append(int(entry.name))
            except (ProcessLookupError, PermissionError):
                pass
    return out


def stop(proc: subprocess.Popen, timeout: float = 30) -> list[int]:
    """SIGTERM the process group, SIGKILL what is left after ``timeout``; the pids that had to be killed."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
    except ProcessLookupError:
        return []
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=timeout)
    deadline = time.monotonic() + 15
    while group_members(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.2)
    stray = group_members(proc.pid)
    if stray:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    return stray


def wait_for(predicate, timeout: float, what: str, every: float = 1.0, alive=()):
    """Poll ``predicate`` until it returns something truthy (returned); fail naming ``what`` after ``timeout`` s
    or as soon as a process in ``alive`` (pairs of (Popen, log path)) has exited."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        for proc, log in alive:
            if proc.poll() is not None:
                raise AssertionError(f"{log.name} exited while waiting for {what}:\n{log.read_text()[-3000:]}")
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(every)
