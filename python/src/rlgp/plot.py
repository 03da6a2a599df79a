"""Top-down (x-y) plots of a reachability graph and paths, with matplotlib's Agg backend.

No pyplot state is touched: figures are plain :class:`matplotlib.figure.Figure` objects on an Agg
canvas, so this works without a display and alongside other matplotlib users.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path as FsPath

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle

from rlgp.results import Graph, Path, Workspace

__all__ = ["plot_graph", "save_figure", "ORIGIN_COLOURS"]

#: Node colour by origin.
ORIGIN_COLOURS = {
    "sampled": "tab:blue",
    "enhanced": "tab:orange",
    "endpoint": "tab:green",
    "unspecified": "tab:gray",
}

_PATH_COLOURS = ["black", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan"]


def _segments(graph: Graph, ids: np.ndarray) -> np.ndarray:
    """(k, 2, 2) x-y segments of the id pairs whose both ends are in the graph."""
    if len(ids) == 0:
        return np.zeros((0, 2, 2))
    pos, known = graph.positions_of(ids)
    keep = known.all(axis=1)
    return pos[keep][:, :, :2]


def plot_graph(
    graph: Graph,
    *,
    paths: Sequence[Path] = (),
    workspace: Workspace | None = None,
    title: str | None = None,
    size: tuple[float, float] = (10.0, 8.0),
) -> Figure:
    """A figure of ``graph`` seen from above: nodes coloured by origin, checked edges dark,
    unchecked edges light and dashed, removed (colliding) edges faint red, each of ``paths``
    overlaid (start ○, goal ×), and the workspace's sampling box when ``workspace`` is given."""
    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    handles: list[Line2D] = []

    removed = _segments(graph, graph.removed_edges.ids)
    if len(removed):
        ax.add_collection(
            LineCollection(list(removed), colors="red", alpha=0.25, linewidths=0.8, zorder=1)
        )
    handles.append(Line2D([], [], color="red", alpha=0.4, lw=1, label=f"removed ({len(removed)})"))

    checked = graph.edges.checked
    styles = (
        (~checked, "0.75", 0.5, "dashed", "unchecked"),
        (checked, "0.25", 0.9, "solid", "checked"),
    )
    for mask, colour, width, linestyle, label in styles:
        segs = _segments(graph, graph.edges.ids[mask])
        if len(segs):
            ax.add_collection(
                LineCollection(
                    list(segs), colors=colour, linewidths=width, linestyles=linestyle, zorder=2
                )
            )
        handles.append(
            Line2D(
                [],
                [],
                color=colour,
                lw=width + 0.5,
                ls="--" if linestyle == "dashed" else "-",
                label=f"{label} edges ({len(segs)})",
            )
        )

    pos = graph.nodes.positions
    origins = np.array(graph.nodes.origin, dtype=object)
    for origin, colour in ORIGIN_COLOURS.items():
        sel = origins == origin
        if not sel.any():
            continue
        ax.scatter(pos[sel, 0], pos[sel, 1], s=14, c=colour, zorder=3, edgecolors="none")
        handles.append(
            Line2D(
                [], [], ls="", marker="o", color=colour, label=f"{origin} nodes ({sel.sum()})"
            )
        )

    for i, p in enumerate(paths):
        colour = _PATH_COLOURS[i % len(_PATH_COLOURS)]
        xy = p.positions[:, :2]
        if len(xy) == 0:
            continue
        ax.plot(xy[:, 0], xy[:, 1], "-", color=colour, lw=2.2, zorder=4)
        ax.plot(*xy[0], "o", mfc="none", mec=colour, ms=10, mew=2, zorder=5)
        ax.plot(*xy[-1], "x", color=colour, ms=10, mew=2, zorder=5)
        src = "library" if p.from_library else "graph"
        handles.append(
            Line2D(
                [], [], color=colour, lw=2.2, label=f"path {i + 1}: cost {p.cost:.3g} ({src})"
            )
        )

    if workspace is not None:
        lo, hi = workspace.bounds_min, workspace.bounds_max
        ax.add_patch(
            Rectangle(
                (lo[0], lo[1]),
                hi[0] - lo[0],
                hi[1] - lo[1],
                fill=False,
                ls=":",
                ec="0.4",
                zorder=0,
            )
        )
        handles.append(Line2D([], [], color="0.4", ls=":", label="sampling box"))

    ax.autoscale_view()
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, lw=0.3, alpha=0.5)
    if title is None:
        built = "built" if graph.built else "not built"
        title = f"reachability graph ({built}): {len(graph.nodes)} nodes, {len(graph.edges)} edges"
    ax.set_title(title)
    ax.legend(
        handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize="small", frameon=False
    )
    return fig


def save_figure(fig: Figure, out: str | FsPath, dpi: int = 120) -> FsPath:
    """Write ``fig`` to ``out`` (format from the suffix, PNG by default); returns the path."""
    out = FsPath(out)
    if out.parent and not out.parent.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi, format=(out.suffix[1:] or "png") if out.suffix else "png")
    return out
