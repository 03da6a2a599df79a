"""Fixtures that run the real ``reach-server`` binary on 127.0.0.1:0.

The binary is ``$RLGP_REACH_SERVER``, or else the newer of ``../target/debug/reach-server`` and
``../target/release/reach-server`` relative to ``python/`` (``cargo build -p reach-server``, with
or without ``--release``). Each server gets a small scenario (the PR2 and one table,
60 nodes) in its own temporary folder, is started with ``--no-build``, and is stopped with
SIGTERM at teardown (killed if it does not exit in time).
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

import rlgp

PYTHON_DIR = Path(__file__).resolve().parent.parent
ROBOT = (Path(__file__).resolve().parent / ".." / ".." / "robots" / "pr2").resolve()
N_NODES = 60
#: The table's centre: inside an obstacle, so unreachable (and inside the sampling box).
INSIDE_TABLE = (1.5, 0.0, 0.7)
START_TIMEOUT = 60.0
STOP_TIMEOUT = 30.0

SCENARIO = """\
robot = {robot}
name = "pytest"

[[box]]
name = "table"
kind = "table"
size = [0.8, 1.2, 0.05]
position = [1.5, 0.0, 0.7]

[graph]
n_nodes = {n_nodes}
"""


def server_binary() -> Path:
    env = os.environ.get("RLGP_REACH_SERVER")
    target = (PYTHON_DIR / ".." / "target").resolve()
    if env:
        candidates = [Path(env).resolve()]
    else:
        candidates = [target / profile / "reach-server" for profile in ("debug", "release")]
    built = [p for p in candidates if p.is_file() and os.access(p, os.X_OK)]
    if not built:
        pytest.fail(
            f"reach-server binary not found at {' or '.join(str(p) for p in candidates)}: run "
            "`cargo build -p reach-server` or set RLGP_REACH_SERVER to the binary",
            pytrace=False,
        )
    # The newest build: a stale debug binary does not shadow a fresh release one.
    return max(built, key=lambda p: p.stat().st_mtime)


@dataclass
class RunningServer:
    """A reach-server child process."""

    process: subprocess.Popen[str]
    address: str
    folder: Path
    stderr_path: Path

    def client(self, timeout: float = 30.0) -> rlgp.ReachClient:
        return rlgp.ReachClient(self.address, timeout=timeout)

    def stderr_tail(self, lines: int = 30) -> str:
        try:
            text = self.stderr_path.read_text(errors="replace")
        except OSError:
            return ""
        return "\n".join(text.splitlines()[-lines:])

    def terminate(self) -> int:
        """SIGTERM, then the exit status (killed after STOP_TIMEOUT)."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout=STOP_TIMEOUT)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=STOP_TIMEOUT)
        if self.process.stdout is not None:
            self.process.stdout.close()
        return self.process.returncode


def write_scenario(folder: Path, n_nodes: int = N_NODES) -> Path:
    # A TOML basic string: escape backslashes and quotes of the absolute path.
    robot = '"' + str(ROBOT).replace("\\", "\\\\").replace('"', '\\"') + '"'
    path = folder / "scenario.toml"
    path.write_text(SCENARIO.format(robot=robot, n_nodes=n_nodes))
    return path


def start_server(folder: Path, *extra: str) -> RunningServer:
    """Start the binary on 127.0.0.1:0 and wait (bounded) for its ``listening on`` line."""
    binary = server_binary()
    folder.mkdir(parents=True, exist_ok=True)
    scenario = write_scenario(folder)
    stderr_path = folder / "server.stderr"
    with open(stderr_path, "w") as stderr:
        process = subprocess.Popen(
            [
                str(binary),
                "--scenario",
                str(scenario),
                "--db",
                str(folder / "db"),
                "--listen",
                "127.0.0.1:0",
                *extra,
            ],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=stderr,
            text=True,
            env={**os.environ, "RUST_LOG": "info"},
        )
    lines: queue.Queue[str | None] = queue.Queue()

    def pump() -> None:
        assert process.stdout is not None
        for line in process.stdout:
            lines.put(line.rstrip("\n"))
        lines.put(None)

    threading.Thread(target=pump, daemon=True).start()
    server = RunningServer(process, "", folder, stderr_path)
    deadline = time.monotonic() + START_TIMEOUT
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no `listening on` line within {START_TIMEOUT} s")
            try:
                line = lines.get(timeout=left)
            except queue.Empty:
                continue
            if line is None:
                raise RuntimeError(f"reach-server exited (status {process.wait()}) before listening")
            if line.startswith("listening on "):
                server.address = line[len("listening on ") :].strip()
                break
    except Exception as e:
        server.terminate()
        pytest.fail(f"reach-server did not start: {e}\n{server.stderr_tail()}", pytrace=False)
    assert server.address.startswith("127.0.0.1:"), server.address
    return server


@pytest.fixture
def fresh_server(tmp_path: Path) -> Iterator[RunningServer]:
    """A server of its own, graph not built (``--no-build``)."""
    server = start_server(tmp_path / "fresh", "--no-build")
    try:
        yield server
    finally:
        server.terminate()


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[RunningServer]:
    """A server shared by a test module, its graph built."""
    srv = start_server(tmp_path_factory.mktemp("reach"), "--no-build")
    try:
        with srv.client() as c:
            c.build()
        yield srv
    finally:
        srv.terminate()


@pytest.fixture
def client(server: RunningServer) -> Iterator[rlgp.ReachClient]:
    with server.client() as c:
        yield c


@pytest.fixture(scope="module")
def connected_pair(server: RunningServer) -> tuple[tuple[float, ...], tuple[float, ...], rlgp.Path]:
    """Two graph nodes with a path between them, and that first (graph) answer. The graph repairs
    itself lazily, so some pairs turn out to have none: try a few."""
    with server.client() as c:
        g = c.graph()
        n = len(g.nodes)
        tried = 0
        for i in range(n // 2):
            for j in range(n - 1, n // 2, -1):
                a = tuple(g.nodes.positions[i].tolist())
                b = tuple(g.nodes.positions[j].tolist())
                tried += 1
                try:
                    return a, b, c.path(a, b)
                except rlgp.NotFound:
                    if tried >= 20:
                        raise
    raise AssertionError("no pair of nodes with a path")


def free_port() -> int:
    """A port nothing listens on (bound, then released)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
