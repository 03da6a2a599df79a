"""TLS and tokens from the Python client against the real server: certificates made at test
time with the ``openssl`` command (a CA and a server certificate for localhost / 127.0.0.1)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

import rlgp
from conftest import start_server

ADMIN = "admin-token-0123456789abcdef"
QUERY = "query-token-0123456789abcdef"


def make_certificates(folder: Path) -> tuple[Path, Path, Path]:
    """(ca.pem, server.pem, server.key) made by openssl."""
    if shutil.which("openssl") is None:
        pytest.fail("the openssl command is needed to make test certificates", pytrace=False)
    ca_key, ca = folder / "ca.key", folder / "ca.pem"
    key, csr, cert = folder / "server.key", folder / "server.csr", folder / "server.pem"
    ext = folder / "san.ext"
    ext.write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")

    def run(*args: str) -> None:
        subprocess.run(["openssl", *args], check=True, capture_output=True, timeout=60)

    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(ca_key), "-out", str(ca),
        "-days", "2", "-subj", "/CN=rlgp test CA")
    run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key), "-out", str(csr),
        "-subj", "/CN=localhost")
    run("x509", "-req", "-in", str(csr), "-CA", str(ca), "-CAkey", str(ca_key),
        "-CAcreateserial", "-out", str(cert), "-days", "2", "-extfile", str(ext))
    return ca, cert, key


def test_tls_and_tokens_from_python(tmp_path: Path) -> None:
    ca, cert, key = make_certificates(tmp_path)
    tokens = tmp_path / "tokens"
    tokens.write_text(f"admin {ADMIN}\nquery {QUERY}\n")
    server = start_server(
        tmp_path / "tls", "--no-build", "--tls-cert", str(cert), "--tls-key", str(key),
        "--token-file", str(tokens),
    )
    port = server.address.rsplit(":", 1)[1]
    url = f"https://localhost:{port}"
    try:
        with rlgp.ReachClient(url, tls_ca=ca, token=ADMIN, timeout=60) as admin:
            admin.build()
            assert admin.workspace().built
            assert len(admin.graph().nodes) >= 60
        with rlgp.ReachClient(url, tls_ca=ca, token=QUERY) as query:
            assert query.stats().node_count >= 60
            with pytest.raises(rlgp.ReachError) as denied:
                query.graph()
            assert denied.value.code == "PERMISSION_DENIED"
        with rlgp.ReachClient(url, tls_ca=ca) as anonymous:
            with pytest.raises(rlgp.ReachError) as unauthenticated:
                anonymous.workspace()
            assert unauthenticated.value.code == "UNAUTHENTICATED"
        with pytest.raises(rlgp.InvalidArgument):
            rlgp.ReachClient(server.address, tls_ca=ca)
    finally:
        server.terminate()
