"""``python -m rlgp`` against the real reach-server, and the example script."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from conftest import PYTHON_DIR, RunningServer, free_port

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
CLI_TIMEOUT = 120


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, *args],
        capture_output=True,
        text=True,
        timeout=CLI_TIMEOUT,
        stdin=subprocess.DEVNULL,
    )


def fmt(p: object) -> str:
    return ",".join(f"{v:.6f}" for v in p)  # type: ignore[attr-defined]


def test_plot_graph_writes_a_png(server: RunningServer, connected_pair: tuple, tmp_path: Path) -> None:
    a, b, _ = connected_pair
    out = tmp_path / "plots" / "graph.png"
    r = run("-m", "rlgp", "plot-graph", "--server", server.address, "--out", str(out),
            "--path", fmt(a), fmt(b))
    assert r.returncode == 0, r.stderr
    assert "1 path(s)" in r.stdout, r.stdout
    data = out.read_bytes()
    assert data.startswith(PNG_MAGIC)
    assert len(data) > 20_000, len(data)


def test_plot_graph_without_a_path_warns(server: RunningServer, connected_pair: tuple, tmp_path: Path) -> None:
    a, _, _ = connected_pair
    out = tmp_path / "g.png"
    r = run("-m", "rlgp", "plot-graph", "--server", server.address, "--out", str(out),
            "--path", fmt(a), "1.5,0,0.7")
    assert r.returncode == 0, r.stderr
    assert "warning: no path" in r.stderr and "NOT_FOUND" in r.stderr
    assert out.read_bytes().startswith(PNG_MAGIC)


def test_stats_prints_json(server: RunningServer) -> None:
    r = run("-m", "rlgp", "stats", "--server", server.address)
    assert r.returncode == 0, r.stderr
    stats = json.loads(r.stdout)
    assert stats["node_count"] >= 60 and "graph_latency" in stats
    r = run("-m", "rlgp", "workspace", "--server", server.address)
    assert r.returncode == 0, r.stderr
    ws = json.loads(r.stdout)
    assert ws["robot"] == "pr2" and ws["built"] and len(ws["bounds_min"]) == 3


def test_connection_failure_is_one_error_line(tmp_path: Path) -> None:
    addr = f"127.0.0.1:{free_port()}"
    for args in (["stats"], ["plot-graph", "--out", str(tmp_path / "x.png")]):
        r = run("-m", "rlgp", *args, "--server", addr, "--timeout", "10")
        assert r.returncode == 1, (r.stdout, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"error: cannot reach the server at {addr}")
        assert r.stdout == ""
    assert not (tmp_path / "x.png").exists()


def test_bad_arguments_are_one_error_line(server: RunningServer) -> None:
    r = run("-m", "rlgp", "plot-graph", "--server", server.address, "--out", "x.png",
            "--path", "1,2", "3,4,5")
    assert r.returncode == 1 and "X,Y,Z" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert r.stderr.startswith("error: ")
    # A missing argument and an unknown command alike.
    for args in (["stats"], ["nope", "--server", server.address]):
        r = run("-m", "rlgp", *args)
        assert r.returncode == 1, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    # Help is not an error.
    r = run("-m", "rlgp", "--help")
    assert r.returncode == 0 and "stats" in r.stdout


def test_a_reader_that_goes_away_is_not_an_error(server: RunningServer) -> None:
    # `python -m rlgp stats | head -0`: the pipe is closed before anything is written.
    p = subprocess.Popen(
        [sys.executable, "-m", "rlgp", "stats", "--server", server.address],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
    )
    assert p.stdout is not None and p.stderr is not None
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(timeout=60) == 0, err
    assert "BrokenPipe" not in err and "Traceback" not in err, err


def test_example_script(server: RunningServer, tmp_path: Path) -> None:
    out = tmp_path / "paths.png"
    r = run(str(PYTHON_DIR / "examples" / "query_and_plot.py"), "--server", server.address,
            "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert out.read_bytes().startswith(PNG_MAGIC)
    assert "path" in r.stdout
