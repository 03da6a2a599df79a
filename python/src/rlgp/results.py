"""What :class:`rlgp.ReachClient` returns: plain dataclasses with numpy arrays.

Units and frames are the service's (``proto/reach/v1/reach.proto``): metres in the world frame
(z up), radians for angles; configurations are ``[base_x, base_y, base_yaw, chain joints...]`` in
the order of :attr:`Workspace.joint_names`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "Workspace",
    "BuildProgress",
    "Repairs",
    "Path",
    "Heuristic",
    "Nodes",
    "Edges",
    "RemovedEdges",
    "Graph",
    "Latency",
    "Stats",
]


@dataclass(frozen=True, eq=False)
class Workspace:
    """The workspace a server serves: one robot in one static world with its graph parameters."""

    #: Hex blake3 scoping the graph and the library; pass it as ``signature=`` to refuse a
    #: server that serves another workspace.
    signature: str
    #: Robot name (from its URDF).
    robot: str
    #: Scene (static world) name.
    scene: str
    #: Names of the configuration entries: ``base_x``, ``base_y``, ``base_yaw``, chain joints.
    joint_names: list[str]
    #: Lower corner of the sampling box (query points must lie in the box), shape (3,).
    bounds_min: np.ndarray
    #: Upper corner of the sampling box, shape (3,).
    bounds_max: np.ndarray
    #: Nodes in the graph now (0 while not built).
    node_count: int
    #: Edges in the graph now (0 while not built).
    edge_count: int
    #: Whether the graph is built (queries are answered only then).
    built: bool
    #: The graph parameters (``GraphParams`` fields: ``n_nodes``, ``k``, ``seed``, ...).
    params: dict[str, Any]

    @property
    def dof(self) -> int:
        """Length of a configuration."""
        return len(self.joint_names)


@dataclass(frozen=True)
class BuildProgress:
    """One progress message of a graph build; the last one has ``done = True``."""

    validated: int
    rejected: int
    target: int
    elapsed_s: float
    done: bool
    #: Nodes in the finished graph (set when ``done``).
    node_count: int
    #: Edges in the finished graph (set when ``done``).
    edge_count: int


@dataclass(frozen=True)
class Repairs:
    """What the graph repaired while answering one query (all zero for a library answer)."""

    edges_checked: int = 0
    edges_removed: int = 0
    nodes_enhanced: int = 0
    replans: int = 0


@dataclass(frozen=True, eq=False)
class Path:
    """A collision-free path between two end-effector positions."""

    #: Configurations from start to goal, shape (n, dof).
    configurations: np.ndarray
    #: End-effector position of each configuration, shape (n, 3).
    positions: np.ndarray
    #: Sum of the edge costs (dimensionless).
    cost: float
    #: Whether the answer came from the solution library.
    from_library: bool
    repairs: Repairs = field(default_factory=Repairs)

    def __len__(self) -> int:
        return int(self.configurations.shape[0])


@dataclass(frozen=True, eq=False)
class Heuristic:
    """Heuristic costs of many pairs, in request order."""

    #: Cost of each pair, shape (n,); ``inf`` when the pair has no path.
    costs: np.ndarray
    #: Why a pair has no path: non-empty exactly where the cost is ``inf``.
    reasons: list[str]
    #: Whether each answer came from the solution library, shape (n,) bool.
    from_library: np.ndarray
    #: Whether both points of each pair can be reached by the robot at all, shape (n,) bool.
    #: ``inf`` with ``True`` here: the graph as it stands has no path (no proof none exists).
    points_reachable: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    @property
    def reachable(self) -> np.ndarray:
        """Which pairs have a path, shape (n,) bool."""
        return np.isfinite(self.costs)

    def __len__(self) -> int:
        return int(self.costs.shape[0])


@dataclass(frozen=True, eq=False)
class Nodes:
    """The graph's nodes, by ascending id."""

    #: Node ids, shape (n,) int64.
    ids: np.ndarray
    #: End-effector positions, shape (n, 3).
    positions: np.ndarray
    #: Configurations reaching them, shape (n, dof).
    q: np.ndarray
    #: IK costs, shape (n,).
    ik_cost: np.ndarray
    #: How each node came in: ``"sampled"``, ``"enhanced"`` or ``"endpoint"``.
    origin: list[str]

    def __len__(self) -> int:
        return int(self.ids.shape[0])


@dataclass(frozen=True, eq=False)
class Edges:
    """The graph's undirected edges."""

    #: Node ids of both ends, shape (m, 2) int64.
    ids: np.ndarray
    #: Edge costs, shape (m,).
    costs: np.ndarray
    #: Whether each edge's motion has been collision-checked, shape (m,) bool.
    checked: np.ndarray

    def __len__(self) -> int:
        return int(self.ids.shape[0])


@dataclass(frozen=True, eq=False)
class RemovedEdges:
    """Edges removed because their motion collides, oldest first."""

    #: Node ids of both ends (the nodes may be gone since), shape (k, 2) int64.
    ids: np.ndarray
    #: What each motion hit.
    reasons: list[str]

    def __len__(self) -> int:
        return int(self.ids.shape[0])


@dataclass(frozen=True, eq=False)
class Graph:
    """A copy of the whole reachability graph."""

    nodes: Nodes
    edges: Edges
    removed_edges: RemovedEdges
    workspace_signature: str
    built: bool

    def positions_of(self, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions of the nodes ``ids`` (any shape): ``(positions, known)`` where ``positions``
        has shape ``ids.shape + (3,)`` (NaN for ids not in the graph) and ``known`` marks the
        ids found."""
        ids = np.asarray(ids, dtype=np.int64)
        order = self.nodes.ids
        idx = np.searchsorted(order, ids)
        idx = np.clip(idx, 0, max(len(order) - 1, 0))
        known = (order[idx] == ids) if len(order) else np.zeros(ids.shape, dtype=bool)
        out = np.full(ids.shape + (3,), np.nan)
        if len(order):
            out[known] = self.nodes.positions[idx[known]]
        return out, known


@dataclass(frozen=True)
class Latency:
    """A latency summary over the most recent answers, microseconds."""

    count: int = 0
    p50_us: float = 0.0
    p99_us: float = 0.0
    max_us: float = 0.0


@dataclass(frozen=True)
class Stats:
    """Server counters since it started (graph counters persist with the graph)."""

    queries: int
    library_hits: int
    failures: int
    edges_checked: int
    edges_removed: int
    nodes_enhanced: int
    nodes_replaced: int
    nodes_removed: int
    graph_queries: int
    build_time_s: float
    node_count: int
    edge_count: int
    library_latency: Latency
    graph_latency: Latency
    #: Query-added nodes evicted under the server's node cap (``--max-nodes``) since it started.
    nodes_evicted: int = 0
    #: Library paths evicted under the server's cap (``--max-library-paths``) since it started.
    library_paths_evicted: int = 0

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (JSON-serialisable)."""
        return dataclasses.asdict(self)
