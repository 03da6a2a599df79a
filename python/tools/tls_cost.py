#!/usr/bin/env python3
"""What TLS and a token add to a cached QueryPath round trip, side by side on loopback.

    python3 python/tools/tls_cost.py --binary target/release/reach-server \\
        --scenario scenarios/pick_place.toml --calls 2000 --rounds 5

Starts two servers on the same scenario, each with a fresh temporary db: one in plaintext
without tokens, one with TLS (a CA and a certificate for localhost made with the ``openssl``
command) and a query token. Each server answers one pair from its graph, then, for each round,
``--calls`` cached QueryPath calls of that pair are timed on each server in turn (so that the
machine's load falls on both alike). Prints each round's median round trip per server and the
ratio of the medians (TLS over plaintext) over all calls. Exit 0, or 1 on bad input.
"""
import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

import rlgp  # noqa: E402
from load_mix import start, stop_server  # noqa: E402  (beside this file)

TOKEN = "tls-cost-token-0123456789abcdef"


def certificates(folder: Path) -> tuple[Path, Path, Path]:
    ca_key, ca = folder / "ca.key", folder / "ca.pem"
    key, csr, cert = folder / "server.key", folder / "server.csr", folder / "server.pem"
    ext = folder / "san.ext"
    ext.write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    for args in (
        ["req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", ca_key, "-out", ca,
         "-days", "2", "-subj", "/CN=tls-cost CA"],
        ["req", "-newkey", "rsa:2048", "-nodes", "-keyout", key, "-out", csr, "-subj",
         "/CN=localhost"],
        ["x509", "-req", "-in", csr, "-CA", ca, "-CAkey", ca_key, "-CAcreateserial", "-out",
         cert, "-days", "2", "-extfile", ext],
    ):
        subprocess.run(["openssl", *map(str, args)], check=True, capture_output=True)
    return ca, cert, key


def timed(client: rlgp.ReachClient, pair, calls: int) -> list[float]:
    out = []
    for _ in range(calls):
        t0 = time.perf_counter()
        r = client.path(*pair)
        out.append(time.perf_counter() - t0)
        assert r.from_library
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--binary", required=True)
    p.add_argument("--scenario", required=True)
    p.add_argument("--calls", type=int, default=2000)
    p.add_argument("--rounds", type=int, default=5)
    args = p.parse_args()
    if not (1 <= args.calls <= 100_000 and 1 <= args.rounds <= 50):
        print("error: --calls 1-100000, --rounds 1-50", file=sys.stderr)
        return 1
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        ca, cert, key = certificates(tmp)
        (tmp / "tokens").write_text(f"admin {TOKEN}\n")
        plain, plain_addr = start(args.binary, args.scenario, tmp / "plain", [])
        tls, tls_addr = start(
            args.binary, args.scenario, tmp / "tls",
            ["--tls-cert", str(cert), "--tls-key", str(key), "--token-file", str(tmp / "tokens")],
        )
        port = tls_addr.rsplit(":", 1)[1]
        try:
            clients = {
                "plaintext": rlgp.ReachClient(plain_addr, timeout=60),
                "tls+token": rlgp.ReachClient(
                    f"https://localhost:{port}", timeout=60, tls_ca=ca, token=TOKEN
                ),
            }
            pairs = {}
            for name, c in clients.items():
                c.build(timeout=600)
                nodes = c.graph().nodes.positions
                for i in range(len(nodes) // 2):
                    pair = (tuple(nodes[i]), tuple(nodes[-1 - i]))
                    try:
                        c.path(*pair)
                    except rlgp.NotFound:
                        continue
                    pairs[name] = pair
                    break
                else:
                    raise SystemExit(f"error: no pair with a path on the {name} server")
                timed(c, pairs[name], 100)  # warm-up
            samples = {name: [] for name in clients}
            for rnd in range(args.rounds):
                line = []
                for name, c in clients.items():
                    t = timed(c, pairs[name], args.calls)
                    samples[name].extend(t)
                    line.append(f"{name} {statistics.median(t) * 1e6:.0f} us")
                print(f"round {rnd + 1}: " + ", ".join(line), flush=True)
            med = {n: statistics.median(s) for n, s in samples.items()}
            print(
                f"median over {args.rounds * args.calls} calls each: plaintext "
                f"{med['plaintext'] * 1e6:.0f} us, tls+token {med['tls+token'] * 1e6:.0f} us, "
                f"ratio {med['tls+token'] / med['plaintext']:.2f}"
            )
        finally:
            for proc in (plain, tls):
                stop_server(proc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
