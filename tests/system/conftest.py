"""Fixtures for the system tests: the repository, the project's binaries and outside tools.

A binary NAME (``reach-server``, ``reach-probe``, ``lgp``) is the newer of
``target/debug/NAME`` and ``target/release/NAME``, or ``$RLGP_BIN_DIR/NAME`` when
``RLGP_BIN_DIR`` is set. A tool (``kubectl``, ``openssl``) is the one on PATH, or the file
``RLGP_<TOOL>`` names (e.g. ``RLGP_KUBECTL=/opt/bin/kubectl``). A missing one fails the test
with what to do: these tests never skip.

    python3 -m pytest tests/system -q
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from functools import lru_cache
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

# How to get each binary when it is missing.
BUILD = {
    "reach-server": "cargo build -p reach-server",
    "reach-probe": "cargo build -p reach-server",
    "lgp": "cargo build -p lgp-client",
}

# An option line of clap's help: two spaces, then `-x, --long` or `    --long`.
OPTION_LINE = re.compile(r"^  (?:(-[A-Za-z0-9]), |    )(--[A-Za-z0-9][A-Za-z0-9-]*)")
# `[env: NAME=...]` after an option.
ENV_NAME = re.compile(r"\[env: ([A-Z][A-Z0-9_]*)=")


def find_binary(name: str) -> Path:
    """The binary ``name`` of this workspace (see the module's text); fails when missing."""
    bin_dir = os.environ.get("RLGP_BIN_DIR")
    if bin_dir:
        path = Path(bin_dir) / name
        if not (path.is_file() and os.access(path, os.X_OK)):
            pytest.fail(f"RLGP_BIN_DIR={bin_dir} holds no executable {name}")
        return path
    candidates = [REPO / "target" / profile / name for profile in ("debug", "release")]
    found = [p for p in candidates if p.is_file() and os.access(p, os.X_OK)]
    if not found:
        hint = BUILD.get(name, "cargo build --workspace")
        pytest.fail(
            f"{name} not found: neither {candidates[0]} nor {candidates[1]} exists; run "
            f"`{hint}` (or `{hint} --release`), or set RLGP_BIN_DIR to a folder holding it"
        )
    return max(found, key=lambda p: p.stat().st_mtime)


def find_tool(name: str) -> Path:
    """An outside command: ``$RLGP_<NAME>`` if set, else the one on PATH; fails when missing."""
    var = "RLGP_" + re.sub(r"[^A-Za-z0-9]", "_", name).upper()
    given = os.environ.get(var)
    if given:
        path = Path(given)
        if not (path.is_file() and os.access(path, os.X_OK)):
            pytest.fail(f"{var}={given} is not an executable file")
        return path
    on_path = shutil.which(name)
    if on_path is None:
        pytest.fail(f"{name} not found on PATH: install it, or set {var} to its path")
    return Path(on_path)


def clean_env() -> dict[str, str]:
    """This process's environment without RLGP_* settings (a binary reads them as settings)."""
    return {k: v for k, v in os.environ.items() if not k.startswith("RLGP_")}


class Program:
    """A binary and what its ``--help`` says: long and short flags, subcommands, variables."""

    def __init__(self, path: Path):
        self.path = path
        self.name = path.name

    @lru_cache(maxsize=None)
    def help(self, *subcommand: str) -> str:
        """``BINARY SUBCOMMAND... --help``; fails the test when it does not exit 0."""
        cmd = [str(self.path), *subcommand, "--help"]
        out = subprocess.run(
            cmd, capture_output=True, text=True, timeout=60, env=clean_env(), check=False
        )
        if out.returncode != 0:
            pytest.fail(f"`{' '.join(cmd)}` exited {out.returncode}: {out.stderr.strip()}")
        return out.stdout

    @lru_cache(maxsize=None)
    def flags(self, *subcommand: str) -> frozenset[str]:
        """The flags (``--long`` and ``-s``) the help of ``subcommand`` lists as options."""
        found: set[str] = set()
        for line in self.help(*subcommand).splitlines():
            m = OPTION_LINE.match(line)
            if m:
                found.update(f for f in m.groups() if f)
        return frozenset(found)

    @lru_cache(maxsize=None)
    def subcommands(self, *subcommand: str) -> frozenset[str]:
        """The names under ``Commands:`` in the help of ``subcommand``."""
        names: set[str] = set()
        in_commands = False
        for line in self.help(*subcommand).splitlines():
            if line.strip() == "Commands:":
                in_commands = True
                continue
            if in_commands:
                m = re.match(r"^  ([a-z][a-z0-9-]*)(\s|$)", line)
                if m:
                    names.add(m.group(1))
                elif line.strip() and not line.startswith("   "):
                    in_commands = False
        return frozenset(names)

    @lru_cache(maxsize=None)
    def env_names(self, *subcommand: str) -> frozenset[str]:
        """The environment variables the help names as settings (``[env: NAME=]``)."""
        return frozenset(ENV_NAME.findall(self.help(*subcommand)))

    def command_path(self, words: list[str]) -> tuple[str, ...]:
        """The subcommands that ``words`` (the arguments after the binary) start with."""
        path: list[str] = []
        for w in words:
            if w.startswith("-") or w not in self.subcommands(*path):
                break
            path.append(w)
        return tuple(path)


@pytest.fixture(scope="session")
def repo() -> Path:
    """The repository's root."""
    return REPO


@pytest.fixture(scope="session")
def binary():
    """``binary(NAME)``: the path of this workspace's binary NAME (fails when missing)."""
    return find_binary


@pytest.fixture(scope="session")
def program():
    """``program(NAME)``: a :class:`Program` of this workspace's binary NAME."""
    cache: dict[str, Program] = {}

    def get(name: str) -> Program:
        if name not in cache:
            cache[name] = Program(find_binary(name))
        return cache[name]

    return get


@pytest.fixture(scope="session")
def tool():
    """``tool(NAME)``: the path of an outside command such as kubectl (fails when missing)."""
    return find_tool


@pytest.fixture(scope="session")
def kubectl() -> Path:
    """kubectl (``RLGP_KUBECTL`` or PATH); ``kubectl kustomize`` works without a cluster."""
    return find_tool("kubectl")


@pytest.fixture(scope="session")
def openssl() -> Path:
    """openssl (``RLGP_OPENSSL`` or PATH)."""
    return find_tool("openssl")
