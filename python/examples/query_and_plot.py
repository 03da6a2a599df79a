#!/usr/bin/env python3
"""Connect to a reach-server, query a few paths, and plot them over the graph.

    reach-server --scenario scenarios/sorting.toml --db ./reach-db --listen 127.0.0.1:50051 &
    python python/examples/query_and_plot.py --server 127.0.0.1:50051 --out paths.png

The start and goal points are graph nodes far apart (so they are reachable); a pair without a
path is reported and skipped.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

import rlgp
from rlgp.plot import plot_graph, save_figure


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--server", default="127.0.0.1:50051", help="host:port")
    parser.add_argument("--out", default="paths.png", help="image to write")
    parser.add_argument("--pairs", type=int, default=3, help="how many paths to query")
    args = parser.parse_args()

    try:
        with rlgp.ReachClient(args.server, timeout=60) as client:
            ws = client.workspace()
            print(f"{ws.robot} in {ws.scene!r}: {ws.dof} joints, box {ws.bounds_min} .. "
                  f"{ws.bounds_max}, signature {ws.signature[:12]}...")
            if not ws.built:
                done = client.build(
                    progress=lambda p: print(f"  building: {p.validated}/{p.target} nodes")
                )
                print(f"built: {done.node_count} nodes, {done.edge_count} edges")

            # Pairs of sampled nodes far apart in x-y: reachable, and interesting to look at.
            graph = client.graph(signature=ws.signature)
            pos = graph.nodes.positions
            rng = np.random.default_rng(0)
            pairs = []
            for i in rng.permutation(len(pos))[: args.pairs]:
                j = int(np.argmax(np.linalg.norm(pos[:, :2] - pos[i, :2], axis=1)))
                pairs.append((pos[i], pos[j]))

            # One batched heuristic request for all pairs, then the paths themselves (the
            # heuristic's answers are stored in the solution library, so they come from there).
            h = client.heuristic(pairs, signature=ws.signature)
            paths = []
            for (start, goal), cost, reason in zip(pairs, h.costs, h.reasons):
                if not np.isfinite(cost):
                    print(f"no path {start.round(2)} -> {goal.round(2)}: {reason}")
                    continue
                try:
                    p = client.path(start, goal, signature=ws.signature)
                except rlgp.NotFound as e:
                    print(f"no path {start.round(2)} -> {goal.round(2)}: {e.message}")
                    continue
                print(f"path {start.round(2)} -> {goal.round(2)}: {len(p)} configurations, "
                      f"cost {p.cost:.3f} (heuristic {cost:.3f}), "
                      f"{'library' if p.from_library else 'graph'}, "
                      f"{p.repairs.edges_checked} edges checked")
                paths.append(p)

            graph = client.graph()  # again: the queries repaired it
            fig = plot_graph(graph, paths=paths, workspace=ws)
            print(f"wrote {save_figure(fig, args.out)}")
            s = client.stats()
            print(f"server: {s.queries} queries, {s.library_hits} library hits, "
                  f"{s.edges_removed} edges removed")
    except rlgp.Unavailable as e:
        print(f"error: cannot reach the server at {args.server}: {e.message}", file=sys.stderr)
        return 1
    except rlgp.ReachError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
