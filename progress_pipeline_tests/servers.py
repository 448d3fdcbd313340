"""Real servers on 127.0.0.1 for the production tests (not tests themselves): a PostgreSQL server from Debian's
``postgresql`` package and a moto S3 server (``moto[server]``), each started in a folder of its own and stopped
at the end. ``setup.sh`` installs both; ``why_not_postgres()`` / ``why_not_s3()`` say why one cannot start here
(the tests skip with that reason)."""

from __future__ import annotations

import contextlib
import glob
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

# PostgreSQL refuses to run as root: the server then runs as this user, in a folder it owns.
SERVER_USER = "nobody"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_port(port: int, timeout: float, proc: subprocess.Popen | None = None) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"server exited with status {proc.returncode} before listening on port {port}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    raise TimeoutError(f"nothing listening on 127.0.0.1:{port} after {timeout:.0f} s")


# -------------------------------------------------------------------------------------------- PostgreSQL


def postgres_bin() -> Path | None:
    """The folder of Debian's PostgreSQL server programs (newest version), or of initdb on PATH."""
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"), key=lambda p: int(Path(p).parts[4]))
    if found:
        return Path(found[-1]).parent
    on_path = shutil.which("initdb")
    return Path(on_path).resolve().parent if on_path else None


def why_not_postgres() -> str | None:
    if postgres_bin() is None:
        return "no PostgreSQL server programs (initdb, pg_ctl): ./setup.sh installs Debian's postgresql package"
    if os.geteuid() == 0 and shutil.which("runuser") is None:
        return "running as root without runuser: PostgreSQL cannot be started as another user"
    return None


@dataclass(frozen=True)
class Postgres:
    url: str  # postgresql://... of the database made for the tests
    port: int
    data: Path

    def database_url(self, name: str) -> str:
        """Make another empty database on this server; its URL."""
        import psycopg2

        conn = psycopg2.connect(host="127.0.0.1", port=self.port, user="postgres", dbname="postgres")
        conn.autocommit = True
        with conn.cursor() as cur:
            cur.execute(f'CREATE DATABASE "{name}"')
        conn.close()
        return f"postgresql://postgres@127.0.0.1:{self.port}/{name}"


def _as_server_user(args: list[str]) -> list[str]:
    return ["runuser", "-u", SERVER_USER, "--", *args] if os.geteuid() == 0 else args


@contextlib.contextmanager
def postgres_server(base: Path | None = None) -> Iterator[Postgres]:
    """A fresh PostgreSQL cluster (trust authentication, TCP on 127.0.0.1 only, a free port) with an empty
    database ``dagster``; removed on exit."""
    bindir = postgres_bin()
    folder = Path(tempfile.mkdtemp(prefix="pg-", dir=base))
    data = folder / "data"
    if os.geteuid() == 0:
        shutil.chown(folder, SERVER_USER)
        folder.chmod(0o700)
    port = free_port()
    log = folder / "server.log"
    run = dict(check=True, capture_output=True, text=True, cwd=folder)
    try:
        subprocess.run(
            _as_server_user([str(bindir / "initdb"), "-D", str(data), "-A", "trust", "-U", "postgres", "-E", "UTF8"]),
            **run,
        )
        options = f"-p {port} -k {folder} -c listen_addresses=127.0.0.1 -c fsync=off -c max_connections=200"
        subprocess.run(
            _as_server_user([str(bindir / "pg_ctl"), "-D", str(data), "-l", str(log), "-o", options, "-w", "start"]),
            **run,
        )
        server = Postgres(f"postgresql://postgres@127.0.0.1:{port}/dagster", port, data)
        server.database_url("dagster")
        yield server
    except subprocess.CalledProcessError as err:
        raise RuntimeError(f"PostgreSQL did not start: {err.stderr.strip() or err.stdout.strip()}") from err
    finally:
        with contextlib.suppress(subprocess.CalledProcessError, FileNotFoundError):
            subprocess.run(
                _as_server_user([str(bindir / "pg_ctl"), "-D", str(data), "-m", "immediate", "-w", "stop"]), **run
            )
        shutil.rmtree(folder, ignore_errors=True)


# ---------------------------------------------------------------------------------------------------- S3


def moto_server_program() -> Path | None:
    program = Path(sys.executable).with_name("moto_server")
    return program if program.exists() else None


def why_not_s3() -> str | None:
    if moto_server_program() is None:
        return "moto_server not installed in this environment: pip install -e '.[dev]' installs moto[server]"
    return None


# The credentials moto accepts (any); the tests hand these to every process through the standard variables.
S3_ENV = {"AWS_ACCESS_KEY_ID": "testing", "AWS_SECRET_ACCESS_KEY": "testing", "AWS_REGION": "us-east-1"}


@dataclass(frozen=True)
class S3Server:
    endpoint: str

    @property
    def env(self) -> dict[str, str]:
        return {**S3_ENV, "AWS_ENDPOINT_URL": self.endpoint}

    def create_bucket(self, name: str) -> None:
        import boto3

        client = boto3.client("s3", endpoint_url=self.endpoint, **_boto_credentials())
        client.create_bucket(Bucket=name)


def _boto_credentials() -> dict[str, str]:
    return {
        "aws_access_key_id": S3_ENV["AWS_ACCESS_KEY_ID"],
        "aws_secret_access_key": S3_ENV["AWS_SECRET_ACCESS_KEY"],
        "region_name": S3_ENV["AWS_REGION"],
    }


@contextlib.contextmanager
def s3_server(log_dir: Path) -> Iterator[S3Server]:
    """moto's S3 server on a free port of 127.0.0.1 (state in memory; gone when it stops)."""
    port = free_port()
    with open(Path(log_dir) / "moto.log", "wb") as log:
        proc = subprocess.Popen(
            [str(moto_server_program()), "-H", "127.0.0.1", "-p", str(port)], stdout=log, stderr=subprocess.STDOUT
        )
        try:
            wait_for_port(port, 30, proc)
            endpoint = f"http://127.0.0.1:{port}"
            with urllib.request.urlopen(endpoint, timeout=10):  # answers requests, not only accepts connections
                pass
            yield S3Server(endpoint)
        finally:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


# ------------------------------------------------------------------------------- Dagster, as deploy/ runs it


def deploy_home(home: Path, *, repo: Path) -> Path:
    """A $DAGSTER_HOME holding deploy/dagster.yaml (the production instance) as it is."""
    home.mkdir(parents=True, exist_ok=True)
    shutil.copy(repo / "deploy" / "dagster.yaml", home / "dagster.yaml")
    return home


def grpc_workspace(path: Path, port: int) -> Path:
    """A workspace.yaml naming one code server on 127.0.0.1:``port`` (as deploy/workspace.yaml names the
    code-server service)."""
    path.write_text(
        "load_from:\n  - grpc_server:\n      host: 127.0.0.1\n"
        f"      port: {port}\n      location_name: progress_pipeline\n"
    )
    return path


@dataclass
class Service:
    """A Dagster process of the deployment (code server, daemon, webserver) started by a test."""

    name: str
    proc: subprocess.Popen
    log: Path

    def stop(self, kill: bool = False, timeout: float = 30) -> None:
        if self.proc.poll() is not None:
            return
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, 9 if kill else 15)
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, 9)
            self.proc.wait()

    def tail(self, lines: int = 30) -> str:
        text = self.log.read_text(errors="replace") if self.log.exists() else ""
        return "\n".join(text.splitlines()[-lines:])


def start_service(name: str, args: list[str], env: dict[str, str], log_dir: Path, cwd: Path) -> Service:
    """``args`` (a program of this environment's bin/ folder first) in its own process group, output to
    ``log_dir/<name>.log``."""
    bindir = Path(sys.executable).parent
    log = Path(log_dir) / f"{name}.log"
    with open(log, "ab") as out:
        proc = subprocess.Popen(
            [str(bindir / args[0]), *args[1:]],
            env=env,
            cwd=cwd,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    return Service(name, proc, log)


def start_code_server(port: int, env: dict[str, str], log_dir: Path, repo: Path) -> Service:
    """The project's code location served over gRPC on 127.0.0.1:``port`` (as docker-compose runs it)."""
    return start_service(
        "code-server",
        ["dagster", "code-server", "start", "-h", "127.0.0.1", "-p", str(port)]
        + ["-m", "progress_pipeline.orchestration.definitions", "-a", "defs"],
        env,
        log_dir,
        repo,
    )
