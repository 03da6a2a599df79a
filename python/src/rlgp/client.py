"""The typed client of the reachability service ``rlgp.reach.v1.Reachability``."""

from __future__ import annotations

import os
import pathlib
import re
from collections.abc import Callable, Iterable, Iterator, Sequence
from types import EllipsisType
from typing import Any, TypeVar, Union

import grpc
import numpy as np
from grpc_health.v1 import health_pb2, health_pb2_grpc

from rlgp._proto.reach.v1 import reach_pb2 as pb
from rlgp._proto.reach.v1 import reach_pb2_grpc as pb_grpc
from rlgp.errors import InvalidArgument, ReachError, from_rpc_error
from rlgp.results import (
    BuildProgress,
    Edges,
    Graph,
    Heuristic,
    Latency,
    Nodes,
    Path,
    RemovedEdges,
    Repairs,
    Stats,
    Workspace,
)

__all__ = ["ReachClient", "SERVICE_NAME", "MAX_HEURISTIC_PAIRS", "PointLike"]

#: Full name of the service (also its name for health checks).
SERVICE_NAME = "rlgp.reach.v1.Reachability"

#: Most pairs the server takes in one QueryHeuristic request; :meth:`ReachClient.heuristic`
#: splits bigger batches into requests of this size.
MAX_HEURISTIC_PAIRS = 100_000

#: A point: any sequence of three numbers (tuple, list, numpy array), metres, world frame.
PointLike = Union[tuple[float, float, float], list[float], np.ndarray]

# The server refuses requests over 16 MiB and answers up to 64 MiB (reach-server/server/src/service.rs).
_MAX_SEND = 16 * 1024 * 1024
_MAX_RECEIVE = 64 * 1024 * 1024 + 1024 * 1024

_ORIGINS = {
    pb.NODE_ORIGIN_UNSPECIFIED: "unspecified",
    pb.NODE_ORIGIN_SAMPLED: "sampled",
    pb.NODE_ORIGIN_ENHANCED: "enhanced",
    pb.NODE_ORIGIN_ENDPOINT: "endpoint",
}

T = TypeVar("T")

#: A call's timeout in seconds; ``None``: no deadline; ``...`` (the default): the client's.
Timeout = Union[float, None, EllipsisType]


def _point(p: PointLike | None, name: str) -> pb.Point3 | None:
    """A ``Point3`` from three numbers; ``None`` stays unset (the server says it is required).
    Only the shape is checked here: finiteness and the workspace box are the server's."""
    if p is None:
        return None
    try:
        a = np.asarray(p, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise InvalidArgument(
            "INVALID_ARGUMENT", f"{name} must be three numbers (x, y, z): {e}"
        ) from None
    if a.shape != (3,):
        raise InvalidArgument(
            "INVALID_ARGUMENT",
            f"{name} must be three numbers (x, y, z), got shape {a.shape}",
        )
    x, y, z = a.tolist()
    return pb.Point3(x=x, y=y, z=z)


def _configuration(q: Sequence[float], name: str) -> list[float]:
    """Joint values as a flat list of floats (lengths and limits are the server's to check)."""
    try:
        a = np.asarray(q, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise InvalidArgument("INVALID_ARGUMENT", f"{name} must be numbers: {e}") from None
    if a.ndim != 1 or a.size == 0:
        raise InvalidArgument(
            "INVALID_ARGUMENT",
            f"{name} must be a non-empty list of joint values, got shape {a.shape}",
        )
    return [float(v) for v in a]


def _xyz(p: pb.Point3) -> list[float]:
    return [p.x, p.y, p.z]


def _points(ps: Iterable[pb.Point3]) -> np.ndarray:
    return np.array([_xyz(p) for p in ps], dtype=np.float64).reshape(-1, 3)


def _matrix(rows: list[list[float]]) -> np.ndarray:
    """Rows of equal length as an (n, d) array; (0, 0) when there are none."""
    if not rows:
        return np.zeros((0, 0), dtype=np.float64)
    return np.array(rows, dtype=np.float64)


def _id_pairs(pairs: list[tuple[int, int]]) -> np.ndarray:
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


def _message_dict(msg: Any) -> dict[str, Any]:
    """Every field of a flat message (defaults included) as a dict of Python values."""
    return {f.name: getattr(msg, f.name) for f in msg.DESCRIPTOR.fields}


def _latency(m: pb.LatencySummary) -> Latency:
    return Latency(count=m.count, p50_us=m.p50_us, p99_us=m.p99_us, max_us=m.max_us)



def _check_heuristic_lengths(r: Any, asked: int) -> None:
    """Every list of a QueryHeuristic answer holds one entry per pair asked; else the answers
    would be misaligned with the pairs. Raises :class:`ReachError` (``INTERNAL``) naming the list."""
    for name in ("costs", "reasons", "from_library", "points_reachable"):
        got = len(getattr(r, name))
        if got != asked:
            raise ReachError(
                "INTERNAL", f"QueryHeuristic answer: {name} has {got} entries for {asked} pairs"
            )

class ReachClient:
    """A connection to a ``reach-server``.

    ``address`` is ``host:port`` (``http://host:port`` is accepted too; ``https://host:port``
    connects with TLS, trusting the CA in the PEM file ``tls_ca`` or, without one, the system's
    roots). ``token`` is sent as ``authorization: Bearer <token>`` with every call, for a
    server started with tokens. Both default to the environment: ``RLGP_TLS_CA`` (a PEM file)
    and ``RLGP_TOKEN``, as ``lgp`` reads them. ``timeout`` is the
    deadline of every call in seconds (``None``: no deadline); each method takes its own
    ``timeout=`` as well. ``signature``, when given, is sent with every request that carries a
    workspace signature, so a server serving another workspace refuses it
    (:class:`FailedPrecondition`); each method's ``signature=`` overrides it (``""`` skips the
    check).

    Use it as a context manager, or call :meth:`close`::

        with ReachClient("127.0.0.1:50051") as client:
            ws = client.workspace()
            path = client.path((1.6, 0.3, 0.75), (0.0, 1.9, 0.8))

    Failed calls raise :class:`ReachError` subclasses; the channel connects lazily, so an
    unreachable server shows up as :class:`Unavailable` at the first call.
    """

    def __init__(
        self,
        address: str,
        timeout: float | None = 30.0,
        *,
        signature: str | None = None,
        options: list[tuple[str, Any]] | None = None,
        tls_ca: str | os.PathLike[str] | None = None,
        token: str | None = None,
    ) -> None:
        secure = address.startswith("https://")
        for prefix in ("http://", "https://", "grpc://"):
            if address.startswith(prefix):
                address = address[len(prefix) :]
        self.address = address.rstrip("/")
        self.timeout = timeout
        self.signature = signature
        if tls_ca is None:
            tls_ca = os.environ.get("RLGP_TLS_CA") or None
        if token is None:
            token = os.environ.get("RLGP_TOKEN") or None
        if tls_ca is not None and not secure:
            raise InvalidArgument(
                "INVALID_ARGUMENT",
                f"a TLS CA is given but {address!r} is not https://: write https://HOST:PORT",
            )
        self._metadata = (("authorization", f"Bearer {token}"),) if token else None
        opts = [
            ("grpc.max_send_message_length", _MAX_SEND),
            ("grpc.max_receive_message_length", _MAX_RECEIVE),
        ]
        opts.extend(options or [])
        if secure:
            roots = None
            if tls_ca is not None:
                try:
                    roots = pathlib.Path(tls_ca).read_bytes()
                except OSError as e:
                    raise InvalidArgument(
                        "INVALID_ARGUMENT", f"cannot read the TLS CA {tls_ca}: {e}"
                    ) from None
            creds = grpc.ssl_channel_credentials(root_certificates=roots)
            self._channel = grpc.secure_channel(self.address, creds, options=opts)
        else:
            self._channel = grpc.insecure_channel(self.address, options=opts)
        self._stub = pb_grpc.ReachabilityStub(self._channel)
        self._health = health_pb2_grpc.HealthStub(self._channel)

    # Lifecycle -------------------------------------------------------------------------------

    def close(self) -> None:
        """Close the channel (calls in flight are cancelled)."""
        self._channel.close()

    def __enter__(self) -> ReachClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"ReachClient({self.address!r}, timeout={self.timeout!r})"

    # Helpers ---------------------------------------------------------------------------------

    def _deadline(self, timeout: Timeout) -> float | None:
        return self.timeout if timeout is ... else timeout

    def _sig(self, signature: str | None) -> str:
        if signature is not None:
            return signature
        return self.signature or ""

    def _call(self, fn: Callable[..., T], request: Any, timeout: Timeout) -> T:
        try:
            return fn(request, timeout=self._deadline(timeout), metadata=self._metadata)
        except grpc.RpcError as e:
            raise from_rpc_error(e) from None

    # Calls -----------------------------------------------------------------------------------

    def workspace(self, *, timeout: Timeout = ...) -> Workspace:
        """The workspace served: robot, joints, sampling box, graph parameters and state."""
        w = self._call(self._stub.GetWorkspace, pb.GetWorkspaceRequest(), timeout)
        return Workspace(
            signature=w.signature,
            robot=w.robot,
            scene=w.scene,
            joint_names=list(w.joint_names),
            bounds_min=np.array(_xyz(w.bounds_min), dtype=np.float64),
            bounds_max=np.array(_xyz(w.bounds_max), dtype=np.float64),
            node_count=int(w.node_count),
            edge_count=int(w.edge_count),
            built=bool(w.built),
            params=_message_dict(w.params),
        )

    def build(
        self,
        progress: Callable[[BuildProgress], Any] | None = None,
        *,
        signature: str | None = None,
        timeout: Timeout = ...,
    ) -> BuildProgress:
        """Build the graph (if it is not built) and return the last progress message
        (``done = True``, with the node and edge counts). ``progress`` is called with every
        message, the last one included. When the graph is already built one ``done`` message
        comes at once."""
        request = pb.BuildGraphRequest(workspace_signature=self._sig(signature))
        last: BuildProgress | None = None
        try:
            for m in self._stub.BuildGraph(
                request, timeout=self._deadline(timeout), metadata=self._metadata
            ):
                last = BuildProgress(
                    validated=int(m.validated),
                    rejected=int(m.rejected),
                    target=int(m.target),
                    elapsed_s=float(m.elapsed_s),
                    done=bool(m.done),
                    node_count=int(m.node_count),
                    edge_count=int(m.edge_count),
                )
                if progress is not None:
                    progress(last)
        except grpc.RpcError as e:
            raise from_rpc_error(e) from None
        if last is None or not last.done:
            raise ReachError("UNKNOWN", "BuildGraph stream ended without a done message")
        return last

    def path(
        self,
        start: PointLike,
        goal: PointLike,
        signature: str | None = None,
        *,
        start_configuration: Sequence[float] | None = None,
        goal_configuration: Sequence[float] | None = None,
        timeout: Timeout = ...,
    ) -> Path:
        """The cheapest collision-free path from ``start`` to ``goal`` (end-effector positions).

        ``start_configuration`` / ``goal_configuration`` (joint values in the workspace's
        ``joint_names`` order) anchor the path's ends at given configurations, e.g. a planner's
        keyframes; the server checks that each puts the end effector within 1 cm of its point,
        respects the limits and is collision-free (else :class:`InvalidArgument`). Anchored
        questions bypass the solution library.
        Raises :class:`NotFound` when a point is unreachable or no path exists."""
        request = pb.QueryPathRequest(
            workspace_signature=self._sig(signature),
            start=_point(start, "start"),
            goal=_point(goal, "goal"),
        )
        if start_configuration is not None:
            request.start_configuration.q.extend(
                _configuration(start_configuration, "start_configuration")
            )
        if goal_configuration is not None:
            request.goal_configuration.q.extend(
                _configuration(goal_configuration, "goal_configuration")
            )
        r = self._call(self._stub.QueryPath, request, timeout)
        return Path(
            configurations=_matrix([list(c.q) for c in r.path]),
            positions=_points(r.positions),
            cost=float(r.cost),
            from_library=bool(r.from_library),
            repairs=Repairs(
                edges_checked=r.repairs.edges_checked,
                edges_removed=r.repairs.edges_removed,
                nodes_enhanced=r.repairs.nodes_enhanced,
                replans=r.repairs.replans,
            ),
        )

    def heuristic(
        self,
        pairs: Iterable[tuple[PointLike, PointLike]] | np.ndarray,
        signature: str | None = None,
        *,
        timeout: Timeout = ...,
    ) -> Heuristic:
        """Heuristic path costs of many (start, goal) pairs, in order: ``inf`` (and a reason)
        for a pair without a path. ``pairs`` is an iterable of (start, goal) or an (n, 2, 3)
        array; up to :data:`MAX_HEURISTIC_PAIRS` go in one request (bigger batches are split,
        the timeout applying to each request)."""
        messages = list(self._pair_messages(pairs))
        sig = self._sig(signature)
        costs: list[float] = []
        reasons: list[str] = []
        from_library: list[bool] = []
        points_reachable: list[bool] = []
        chunks = range(0, max(len(messages), 1), MAX_HEURISTIC_PAIRS)
        for lo in chunks:
            chunk = messages[lo : lo + MAX_HEURISTIC_PAIRS]
            request = pb.QueryHeuristicRequest(workspace_signature=sig, pairs=chunk)
            try:
                r = self._call(self._stub.QueryHeuristic, request, timeout)
            except InvalidArgument as e:
                if lo:
                    e = InvalidArgument(e.code, _shift_pair_index(e.message, lo))
                raise e from None
            _check_heuristic_lengths(r, len(chunk))
            costs.extend(r.costs)
            reasons.extend(r.reasons)
            from_library.extend(r.from_library)
            points_reachable.extend(r.points_reachable)
        return Heuristic(
            costs=np.array(costs, dtype=np.float64),
            reasons=reasons,
            from_library=np.array(from_library, dtype=bool),
            points_reachable=np.array(points_reachable, dtype=bool),
        )

    @staticmethod
    def _pair_messages(
        pairs: Iterable[tuple[PointLike, PointLike]] | np.ndarray,
    ) -> Iterator[pb.PointPair]:
        if isinstance(pairs, np.ndarray):
            a = np.asarray(pairs, dtype=np.float64)
            if a.ndim != 3 or a.shape[1:] != (2, 3):
                raise InvalidArgument(
                    "INVALID_ARGUMENT", f"pairs must have shape (n, 2, 3), got {a.shape}"
                )
            for s, g in a.tolist():
                yield pb.PointPair(
                    start=pb.Point3(x=s[0], y=s[1], z=s[2]),
                    goal=pb.Point3(x=g[0], y=g[1], z=g[2]),
                )
            return
        for i, pair in enumerate(pairs):
            try:
                start, goal = pair
            except (TypeError, ValueError):
                raise InvalidArgument(
                    "INVALID_ARGUMENT", f"pairs[{i}] must be a (start, goal) pair"
                ) from None
            yield pb.PointPair(
                start=_point(start, f"pairs[{i}].start"), goal=_point(goal, f"pairs[{i}].goal")
            )

    def graph(
        self, signature: str | None = None, *, timeout: Timeout = ..., page_size: int = 2000
    ) -> Graph:
        """A copy of the whole graph: nodes, edges and removed (colliding) edges.

        Read in pages of ``page_size`` nodes (each with its edges), so that no reply nears a
        client's message limit; ``timeout`` applies to each page.
        """
        if page_size < 1:
            raise InvalidArgument(
                "INVALID_ARGUMENT", f"page_size must be at least 1, got {page_size}"
            )
        sig = self._sig(signature)
        token = ""
        pages = []
        while True:
            request = pb.GetGraphRequest(
                workspace_signature=sig, page_size=page_size, page_token=token
            )
            pages.append(self._call(self._stub.GetGraph, request, timeout))
            token = pages[-1].next_page_token
            if not token:
                break
        g = pb.Graph(
            nodes=[n for p in pages for n in p.nodes],
            edges=[e for p in pages for e in p.edges],
            removed_edges=[e for p in pages for e in p.removed_edges],
            workspace_signature=pages[-1].workspace_signature,
            built=pages[-1].built,
        )
        nodes = sorted(g.nodes, key=lambda n: n.id)
        return Graph(
            nodes=Nodes(
                ids=np.array([n.id for n in nodes], dtype=np.int64),
                positions=_points(n.position for n in nodes),
                q=_matrix([list(n.q) for n in nodes]),
                ik_cost=np.array([n.ik_cost for n in nodes], dtype=np.float64),
                origin=[_ORIGINS.get(n.origin, "unspecified") for n in nodes],
            ),
            edges=Edges(
                ids=_id_pairs([(e.from_id, e.to_id) for e in g.edges]),
                costs=np.array([e.cost for e in g.edges], dtype=np.float64),
                checked=np.array([e.checked for e in g.edges], dtype=bool),
            ),
            removed_edges=RemovedEdges(
                ids=_id_pairs([(e.from_id, e.to_id) for e in g.removed_edges]),
                reasons=[e.reason for e in g.removed_edges],
            ),
            workspace_signature=g.workspace_signature,
            built=bool(g.built),
        )

    def stats(self, *, timeout: Timeout = ...) -> Stats:
        """Counters and latency summaries since the server started."""
        s = self._call(self._stub.GetStats, pb.GetStatsRequest(), timeout)
        return Stats(
            queries=int(s.queries),
            library_hits=int(s.library_hits),
            failures=int(s.failures),
            edges_checked=int(s.edges_checked),
            edges_removed=int(s.edges_removed),
            nodes_enhanced=int(s.nodes_enhanced),
            nodes_replaced=int(s.nodes_replaced),
            nodes_removed=int(s.nodes_removed),
            graph_queries=int(s.graph_queries),
            build_time_s=float(s.build_time_s),
            node_count=int(s.node_count),
            edge_count=int(s.edge_count),
            library_latency=_latency(s.library_latency),
            graph_latency=_latency(s.graph_latency),
            nodes_evicted=int(s.nodes_evicted),
            library_paths_evicted=int(s.library_paths_evicted),
        )

    def health(self, service: str = "", *, timeout: Timeout = ...) -> str:
        """The serving status from ``grpc.health.v1.Health``: ``"SERVING"`` (the graph is built
        and queries are answered), ``"NOT_SERVING"`` (building, or shutting down), ...
        ``service`` is ``""`` (the server) or :data:`SERVICE_NAME`; an unknown name raises
        :class:`NotFound`."""
        request = health_pb2.HealthCheckRequest(service=service)
        r = self._call(self._health.Check, request, timeout)
        return health_pb2.HealthCheckResponse.ServingStatus.Name(r.status)


def _shift_pair_index(message: str, offset: int) -> str:
    """``pairs[i]`` in a chunk's error message -> ``pairs[offset + i]`` of the whole batch."""
    return re.sub(r"pairs\[(\d+)\]", lambda m: f"pairs[{int(m.group(1)) + offset}]", message)
