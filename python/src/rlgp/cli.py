"""Command-line tools over a running reach-server.

    python -m rlgp stats --server 127.0.0.1:50051
    python -m rlgp workspace --server 127.0.0.1:50051
    python -m rlgp plot-graph --server 127.0.0.1:50051 --out graph.png [--path X,Y,Z X,Y,Z]...

A ``--path`` without a path (NOT_FOUND) is left out of the plot with a warning on stderr.
Exit codes: 0 done; 1 the server failed or could not be reached, or bad command-line
arguments (one ``error: ...`` line on stderr either way). Output cut short by its reader
(``python -m rlgp stats | head``) ends quietly.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

import numpy as np

from rlgp.client import ReachClient
from rlgp.errors import ReachError, Unavailable


def _xyz(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z (three numbers), got {text!r}")
    try:
        x, y, z = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z (three numbers), got {text!r}") from None
    return (x, y, z)


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


class _Parser(argparse.ArgumentParser):
    """argparse with a usage error as one ``error: ...`` line and exit 1, like any bad input."""

    def error(self, message: str) -> NoReturn:
        print(f"error: {self.prog}: {message} (--help for usage)", file=sys.stderr)
        sys.exit(1)


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="python -m rlgp", description="Tools for the R-LGP reachability server."
    )
    common = _Parser(add_help=False)
    common.add_argument(
        "--server", required=True, metavar="ADDR", help="reach-server address, host:port"
    )
    common.add_argument(
        "--timeout", type=float, default=30.0, metavar="S", help="deadline of each call, seconds"
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    sub.add_parser(
        "stats", parents=[common], help="print the server's statistics as JSON"
    )
    sub.add_parser(
        "workspace", parents=[common], help="print the served workspace as JSON"
    )
    plot = sub.add_parser(
        "plot-graph",
        parents=[common],
        help="plot the graph from above (nodes by origin, edges, removed edges, paths)",
    )
    plot.add_argument("--out", required=True, metavar="FILE", help="image to write (.png)")
    plot.add_argument(
        "--path",
        nargs=2,
        type=_xyz,
        action="append",
        default=[],
        metavar=("START", "GOAL"),
        help="also query and draw the path START -> GOAL (X,Y,Z each; repeatable)",
    )
    plot.add_argument("--title", help="figure title")
    plot.add_argument("--dpi", type=int, default=120, help="resolution (default 120)")
    return parser


def _stats(client: ReachClient, _args: argparse.Namespace) -> int:
    print(json.dumps(_jsonable(client.stats().to_dict()), indent=2))
    return 0


def _workspace(client: ReachClient, _args: argparse.Namespace) -> int:
    ws = client.workspace()
    out = {
        "signature": ws.signature,
        "robot": ws.robot,
        "scene": ws.scene,
        "joint_names": ws.joint_names,
        "bounds_min": ws.bounds_min,
        "bounds_max": ws.bounds_max,
        "node_count": ws.node_count,
        "edge_count": ws.edge_count,
        "built": ws.built,
        "params": ws.params,
    }
    print(json.dumps(_jsonable(out), indent=2))
    return 0


def _plot_graph(client: ReachClient, args: argparse.Namespace) -> int:
    from rlgp.plot import plot_graph, save_figure

    ws = client.workspace()
    paths = []
    for start, goal in args.path:
        try:
            paths.append(client.path(start, goal))
        except ReachError as e:
            if isinstance(e, Unavailable):
                raise
            print(f"warning: no path {start} -> {goal}: {e}", file=sys.stderr)
    graph = client.graph()
    fig = plot_graph(graph, paths=paths, workspace=ws, title=args.title)
    out = save_figure(fig, args.out, dpi=args.dpi)
    print(
        f"wrote {out}: {len(graph.nodes)} nodes, {len(graph.edges)} edges, "
        f"{len(graph.removed_edges)} removed, {len(paths)} path(s)"
    )
    return 0


_COMMANDS = {"stats": _stats, "workspace": _workspace, "plot-graph": _plot_graph}


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        with ReachClient(args.server, timeout=args.timeout) as client:
            code = _COMMANDS[args.command](client, args)
            sys.stdout.flush()
            return code
    except BrokenPipeError:
        # The reader went away (`| head`): what it did not read is not wanted. Point stdout at
        # nothing so the interpreter's own flush at exit stays quiet too.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except Unavailable as e:
        print(f"error: cannot reach the server at {args.server}: {e.message}", file=sys.stderr)
        return 1
    except ReachError as e:
        print(f"error: {args.command}: {e}", file=sys.stderr)
        return 1
    except OSError as e:
        print(f"error: {args.command}: {e}", file=sys.stderr)
        return 1
