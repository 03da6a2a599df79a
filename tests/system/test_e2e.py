"""End to end across processes: one reach-server over TLS with tokens, several ``lgp plan``
processes and the Python client using it at once, the server stopped (SIGTERM) and started
again on the same library in the middle, then more plans and questions against the new one.

What must hold: every plan is verified (plan.json says so and ``lgp verify`` agrees); the
restarted server restores its graph and answers the Python client's question of phase 1 from its
library; calls without a token, or with a query token for an admin call, are refused with the
right code; the metrics count the calls; both stops exit 0. Bounded in time; the servers bind
127.0.0.1 and are killed if a check fails.

The certificates are made at test time with openssl; the Python client comes from
``python/src`` (``pip install ./python`` or the source tree).
"""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from conftest import REPO, clean_env

sys.path.insert(0, str(REPO / "python" / "src"))
import rlgp  # noqa: E402  (after the path to the source tree)

ADMIN = "e2e-admin-token-0123456789abcdef"
QUERY = "e2e-query-token-0123456789abcdef"
SCENARIO = "scenarios/pick_place.toml"
# Each phase plans these seeds at once, in separate processes.
SEEDS = (1, 2, 3)
START_TIMEOUT = 120.0
PLAN_TIMEOUT = 600.0


def certificates(openssl: Path, folder: Path) -> tuple[Path, Path, Path]:
    """(ca.pem, server.pem, server.key): a CA and a certificate for localhost / 127.0.0.1."""
    ca_key, ca = folder / "ca.key", folder / "ca.pem"
    key, csr, cert = folder / "server.key", folder / "server.csr", folder / "server.pem"
    ext = folder / "san.ext"
    ext.write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")

    def run(*args: str) -> None:
        subprocess.run([str(openssl), *args], check=True, capture_output=True, timeout=60)

    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(ca_key), "-out",
        str(ca), "-days", "2", "-subj", "/CN=rlgp e2e CA")
    run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key), "-out", str(csr),
        "-subj", "/CN=localhost")
    run("x509", "-req", "-in", str(csr), "-CA", str(ca), "-CAkey", str(ca_key),
        "-CAcreateserial", "-out", str(cert), "-days", "2", "-extfile", str(ext))
    return ca, cert, key


class Server:
    """A reach-server process: its gRPC and metrics addresses; killed by :meth:`kill`."""

    def __init__(self, binary: Path, folder: Path, ca: Path, cert: Path, key: Path,
                 tokens: Path, name: str):
        self.log = folder / f"{name}.log"
        with open(self.log, "w") as log:
            self.process = subprocess.Popen(
                [str(binary), "--scenario", SCENARIO, "--db", str(folder / "db"),
                 "--listen", "127.0.0.1:0", "--metrics-listen", "127.0.0.1:0",
                 "--tls-cert", str(cert), "--tls-key", str(key), "--token-file", str(tokens)],
                cwd=REPO, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=log,
                text=True, env={**clean_env(), "RUST_LOG": "info"},
            )
        self.lines: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=self._pump, daemon=True).start()
        self.addr = self._line("listening on ")
        self.metrics = self._line("metrics on http://").removesuffix("/metrics")
        self.port = self.addr.rsplit(":", 1)[1]
        # The certificate names localhost.
        self.url = f"https://localhost:{self.port}"

    def _pump(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self.lines.put(line.rstrip("\n"))
        self.lines.put(None)

    def _line(self, prefix: str) -> str:
        try:
            line = self.lines.get(timeout=START_TIMEOUT)
        except queue.Empty:
            pytest.fail(f"reach-server printed no `{prefix}` line in {START_TIMEOUT} s; "
                        f"log: {self.log.read_text()[-2000:]}")
        if line is None or not line.startswith(prefix):
            pytest.fail(f"expected `{prefix}...`, got {line!r}; log: {self.log.read_text()[-2000:]}")
        return line[len(prefix):]

    def stop(self) -> int:
        """SIGTERM and the exit code (bounded)."""
        self.process.send_signal(signal.SIGTERM)
        return self.process.wait(timeout=60)

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait(timeout=30)


def wait_serving(probe: Path, server: Server, ca: Path) -> None:
    """reach-probe until the server is SERVING (the graph built or restored)."""
    deadline = time.monotonic() + START_TIMEOUT
    while True:
        out = subprocess.run([str(probe), "--addr", server.url, "--tls-ca", str(ca)],
                             capture_output=True, text=True, timeout=60, env=clean_env())
        if out.returncode == 0:
            return
        if time.monotonic() > deadline:
            pytest.fail(f"not SERVING in {START_TIMEOUT} s: {out.stdout}{out.stderr}")
        time.sleep(0.2)


def plan(lgp: Path, server: Server, ca: Path, seed: int, out: Path,
         token: str | None = QUERY) -> subprocess.CompletedProcess[str]:
    env = {**clean_env(), "RLGP_TLS_CA": str(ca)}
    if token is not None:
        env["RLGP_TOKEN"] = token
    return subprocess.run(
        [str(lgp), "plan", SCENARIO, "--seed", str(seed), "--server", server.url,
         "--out", str(out), "-q"],
        cwd=REPO, capture_output=True, text=True, timeout=PLAN_TIMEOUT, env=env,
    )


def verified(lgp: Path, out: Path, seed: int) -> dict:
    """plan.json of a verified plan, checked again by ``lgp verify``."""
    doc = json.loads((out / "plan.json").read_text())
    assert doc["status"] == "solved" and doc["success"], doc.get("failure")
    again = subprocess.run(
        [str(lgp), "verify", str(out / "plan.json"), "--scenario", SCENARIO, "--seed", str(seed)],
        cwd=REPO, capture_output=True, text=True, timeout=PLAN_TIMEOUT, env=clean_env(),
    )
    assert again.returncode == 0, again.stdout + again.stderr
    return doc


def metric(server: Server, name: str) -> float:
    with urllib.request.urlopen(f"http://{server.metrics}/metrics", timeout=10) as r:
        body = r.read().decode()
    for line in body.splitlines():
        if line.startswith(name + " "):
            return float(line.split()[-1])
    return 0.0


def test_planners_and_python_share_a_restarted_tls_server(tmp_path, binary, openssl):
    ca, cert, key = certificates(openssl, tmp_path)
    tokens = tmp_path / "tokens"
    tokens.write_text(f"admin {ADMIN}\nquery {QUERY}\n")
    lgp, probe, server_bin = binary("lgp"), binary("reach-probe"), binary("reach-server")
    servers: list[Server] = []
    try:
        # Phase 1: three planner processes and the Python client at once.
        first = Server(server_bin, tmp_path, ca, cert, key, tokens, "first")
        servers.append(first)
        wait_serving(probe, first, ca)
        with rlgp.ReachClient(first.url, tls_ca=ca, token=QUERY, timeout=120) as client:
            ws = client.workspace()
            lo, hi = ws.bounds_min, ws.bounds_max
            a = [lo[0] + 0.3 * (hi[0] - lo[0]), lo[1] + 0.3 * (hi[1] - lo[1]), (lo[2] + hi[2]) / 2]
            b = [lo[0] + 0.7 * (hi[0] - lo[0]), lo[1] + 0.7 * (hi[1] - lo[1]), (lo[2] + hi[2]) / 2]

            def python_side() -> tuple[bool, bool]:
                firsts = client.path(a, b)
                again = client.path(a, b)
                client.heuristic([(a, b)] * 8)
                return firsts.from_library, again.from_library

            with ThreadPoolExecutor(max_workers=len(SEEDS) + 1) as pool:
                planners = {s: pool.submit(plan, lgp, first, ca, s, tmp_path / f"p1-{s}")
                            for s in SEEDS}
                py = pool.submit(python_side)
                for s, f in planners.items():
                    r = f.result()
                    assert r.returncode == 0, f"seed {s}: {r.stdout}{r.stderr}"
                    verified(lgp, tmp_path / f"p1-{s}", s)
                _, again_from_library = py.result()
            assert again_from_library, "the same question twice was not answered from the library"
            # Who may call what.
            with rlgp.ReachClient(first.url, tls_ca=ca) as anonymous:
                with pytest.raises(rlgp.ReachError) as e:
                    anonymous.stats()
                assert e.value.code == "UNAUTHENTICATED"
            with pytest.raises(rlgp.ReachError) as e:
                client.graph()
            assert e.value.code == "PERMISSION_DENIED"
        no_token = plan(lgp, first, ca, SEEDS[0], tmp_path / "no-token", token=None)
        assert no_token.returncode == 1, no_token.stdout + no_token.stderr
        assert "token" in no_token.stderr.lower(), no_token.stderr
        # The metrics saw the planners' heuristic batches and the refusals.
        assert metric(first, 'rlgp_rpc_duration_seconds_count{rpc="QueryHeuristic",code="OK"}') > 0
        assert metric(first, 'rlgp_rpc_duration_seconds_count{rpc="GetStats",code="UNAUTHENTICATED"}') == 1
        assert first.stop() == 0

        # Phase 2: the same library, a new process; the graph restored, the answer kept.
        second = Server(server_bin, tmp_path, ca, cert, key, tokens, "second")
        servers.append(second)
        wait_serving(probe, second, ca)
        assert "graph restored from the db" in second.log.read_text()
        with rlgp.ReachClient(second.url, tls_ca=ca, token=QUERY, timeout=120) as client:
            kept = client.path(a, b)
            assert kept.from_library, "the restarted server lost phase 1's answer"
            with ThreadPoolExecutor(max_workers=len(SEEDS)) as pool:
                runs = {s: pool.submit(plan, lgp, second, ca, s, tmp_path / f"p2-{s}")
                        for s in SEEDS}
                for s, f in runs.items():
                    r = f.result()
                    assert r.returncode == 0, f"seed {s}: {r.stdout}{r.stderr}"
                    verified(lgp, tmp_path / f"p2-{s}", s)
            stats = client.stats()
            assert stats.library_hits >= 1
        assert second.stop() == 0
    finally:
        for s in servers:
            s.kill()
