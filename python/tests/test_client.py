"""ReachClient against the real reach-server: every call, errors, and health."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import INSIDE_TABLE, N_NODES, RunningServer, free_port

import rlgp


def test_workspace_before_build(fresh_server: RunningServer) -> None:
    with fresh_server.client() as c:
        ws = c.workspace()
        assert len(ws.signature) == 64 and int(ws.signature, 16) >= 0
        assert ws.robot == "pr2"
        assert ws.scene == "pytest"
        assert ws.joint_names[:3] == ["base_x", "base_y", "base_yaw"]
        assert ws.dof == len(ws.joint_names) > 3
        assert isinstance(ws.bounds_min, np.ndarray) and ws.bounds_min.shape == (3,)
        assert isinstance(ws.bounds_max, np.ndarray) and ws.bounds_max.shape == (3,)
        assert (ws.bounds_min < ws.bounds_max).all()
        assert not ws.built and ws.node_count == 0 and ws.edge_count == 0
        assert ws.params["n_nodes"] == N_NODES
        assert {"k", "seed", "w_x", "max_replans"} <= set(ws.params)
        assert c.health() == "NOT_SERVING"
        assert c.health(rlgp.SERVICE_NAME) == "NOT_SERVING"
        with pytest.raises(rlgp.FailedPrecondition) as e:
            c.path(ws.bounds_min, ws.bounds_max)
        assert e.value.code == "FAILED_PRECONDITION"
        assert "BuildGraph" in e.value.message


def test_build_streams_progress_then_done_at_once(fresh_server: RunningServer) -> None:
    with fresh_server.client() as c:
        seen: list[rlgp.BuildProgress] = []
        last = c.build(progress=seen.append)
        assert len(seen) >= 2, seen
        assert seen[-1] is last
        assert last.done and last.node_count == N_NODES and last.edge_count > 0
        assert not any(m.done for m in seen[:-1])
        assert all(m.target == N_NODES for m in seen)
        assert seen[-2].validated >= seen[0].validated
        # Idempotent: one done message at once.
        again: list[rlgp.BuildProgress] = []
        second = c.build(progress=again.append)
        assert again == [second]
        assert second.done and second.node_count == N_NODES and second.elapsed_s == 0.0
        ws = c.workspace()
        assert ws.built and ws.node_count == N_NODES and ws.edge_count == last.edge_count
        assert c.health() == "SERVING"
        assert c.health(rlgp.SERVICE_NAME) == "SERVING"


def test_build_with_the_right_and_a_wrong_signature(fresh_server: RunningServer) -> None:
    with fresh_server.client() as c:
        sig = c.workspace().signature
        with pytest.raises(rlgp.FailedPrecondition) as e:
            c.build(signature="0" * 64)
        assert sig in e.value.message
        assert c.build(signature=sig).done


def test_sigterm_exits_zero(fresh_server: RunningServer) -> None:
    with fresh_server.client() as c:
        assert c.workspace().robot == "pr2"
    assert fresh_server.terminate() == 0


def test_path_forward_then_reverse_from_library(
    client: rlgp.ReachClient, connected_pair: tuple
) -> None:
    a, b, first = connected_pair
    dof = client.workspace().dof
    assert isinstance(first, rlgp.Path)
    assert not first.from_library
    assert first.configurations.ndim == 2 and first.configurations.shape[1] == dof
    assert len(first) >= 2 and first.positions.shape == (len(first), 3)
    assert math.isfinite(first.cost) and first.cost > 0
    assert np.allclose(first.positions[0], a, atol=1e-6)
    assert np.allclose(first.positions[-1], b, atol=1e-6)
    assert isinstance(first.repairs, rlgp.Repairs)
    # The reverse question is answered from the library, with the configurations reversed.
    back = client.path(np.array(b), list(a))
    assert back.from_library
    assert back.cost == pytest.approx(first.cost)
    assert np.allclose(back.configurations, first.configurations[::-1])
    assert np.allclose(back.positions, first.positions[::-1])
    assert back.repairs == rlgp.Repairs()
    again = client.path(a, b)
    assert again.from_library and again.cost == pytest.approx(first.cost)


def test_path_anchored_at_given_configurations(
    client: rlgp.ReachClient, connected_pair: tuple
) -> None:
    a, b, first = connected_pair
    qa, qb = first.configurations[0], first.configurations[-1]
    anchored = client.path(a, b, start_configuration=qa, goal_configuration=list(qb))
    assert not anchored.from_library
    assert np.allclose(anchored.configurations[0], qa)
    assert np.allclose(anchored.configurations[-1], qb)
    # A configuration that does not put the end effector at its point is refused, by name.
    far = np.array(qa)
    far[0] += 0.5
    with pytest.raises(rlgp.InvalidArgument) as e:
        client.path(a, b, start_configuration=far)
    assert "start_configuration" in e.value.message and "from the point" in e.value.message
    with pytest.raises(rlgp.InvalidArgument):
        client.path(a, b, goal_configuration=qb[:3])
    with pytest.raises(rlgp.InvalidArgument):
        client.path(a, b, goal_configuration=[[1.0, 2.0]])


def test_path_unreachable_is_not_found(client: rlgp.ReachClient, connected_pair: tuple) -> None:
    a, _, _ = connected_pair
    with pytest.raises(rlgp.NotFound) as e:
        client.path(a, INSIDE_TABLE)
    assert e.value.code == "NOT_FOUND"
    assert "table" in e.value.message
    assert isinstance(e.value, LookupError)


def test_heuristic_reachable_and_unreachable(
    client: rlgp.ReachClient, connected_pair: tuple
) -> None:
    a, b, first = connected_pair
    h = client.heuristic([(a, b), (a, INSIDE_TABLE), [list(b), np.array(a)]])
    assert isinstance(h.costs, np.ndarray) and h.costs.shape == (3,)
    assert len(h) == 3 and len(h.reasons) == 3 and h.from_library.shape == (3,)
    assert h.costs[0] == pytest.approx(first.cost) and h.reasons[0] == ""
    assert h.from_library[0]
    assert h.costs[1] == math.inf and "table" in h.reasons[1]
    assert h.costs[2] == pytest.approx(first.cost) and h.reasons[2] == ""
    assert h.reachable.tolist() == [True, False, True]
    # Inside the table no configuration reaches: the point itself is unreachable.
    assert h.points_reachable.tolist() == [True, False, True]
    # The same batch as an (n, 2, 3) array.
    arr = np.array([[a, b], [a, INSIDE_TABLE]])
    h2 = client.heuristic(arr)
    assert h2.costs[0] == pytest.approx(first.cost) and math.isinf(h2.costs[1])
    assert h2.reasons == h.reasons[:2]


def test_heuristic_answers_of_another_length_are_refused() -> None:
    from rlgp._proto.reach.v1 import reach_pb2 as pb
    from rlgp.client import _check_heuristic_lengths

    whole = pb.QueryHeuristicResponse(
        costs=[1.0, 2.0], reasons=["", ""], from_library=[False, True], points_reachable=[True, True]
    )
    _check_heuristic_lengths(whole, 2)
    for name in ("costs", "reasons", "from_library", "points_reachable"):
        short = pb.QueryHeuristicResponse()
        short.CopyFrom(whole)
        del getattr(short, name)[-1]
        with pytest.raises(rlgp.ReachError) as e:
            _check_heuristic_lengths(short, 2)
        assert e.value.code == "INTERNAL" and f"{name} has 1 entries for 2 pairs" in e.value.message


def test_heuristic_empty_batch(client: rlgp.ReachClient) -> None:
    h = client.heuristic([])
    assert h.costs.shape == (0,) and h.reasons == [] and h.from_library.shape == (0,)


def test_bad_points_name_the_field(client: rlgp.ReachClient, connected_pair: tuple) -> None:
    a, b, _ = connected_pair
    with pytest.raises(rlgp.InvalidArgument) as e:
        client.heuristic([(a, b), (a, (math.nan, 0.0, 1.0))])
    assert e.value.code == "INVALID_ARGUMENT"
    assert "pairs[1].goal" in e.value.message
    with pytest.raises(rlgp.InvalidArgument) as e:
        client.path((math.nan, 0.0, 1.0), b)
    assert e.value.message.startswith("start")
    ws = client.workspace()
    with pytest.raises(rlgp.InvalidArgument) as e:
        client.path(a, ws.bounds_max + 1.0)
    assert "goal" in e.value.message
    with pytest.raises(rlgp.InvalidArgument) as e:
        client.path(a, None)  # type: ignore[arg-type]
    assert e.value.message == "goal is required"
    # Client side: a point must have three coordinates (also a ValueError).
    with pytest.raises(rlgp.InvalidArgument) as e:
        client.heuristic([(a, b), (a, (1.0, 2.0))])
    assert "pairs[1].goal" in e.value.message
    with pytest.raises(ValueError):
        client.heuristic(np.zeros((2, 3)))


def test_wrong_signature_is_failed_precondition(
    client: rlgp.ReachClient, connected_pair: tuple
) -> None:
    a, b, _ = connected_pair
    sig = client.workspace().signature
    for call in (
        lambda s: client.path(a, b, signature=s),
        lambda s: client.heuristic([(a, b)], signature=s),
        lambda s: client.graph(signature=s),
    ):
        with pytest.raises(rlgp.FailedPrecondition) as e:
            call("0" * 64)
        assert e.value.code == "FAILED_PRECONDITION" and sig in e.value.message
        call(sig)  # the right one is accepted
    # A client-wide signature applies to every call; "" skips the check.
    with rlgp.ReachClient(client.address, timeout=10, signature="f" * 64) as other:
        with pytest.raises(rlgp.FailedPrecondition):
            other.path(a, b)
        assert other.path(a, b, signature="").from_library


def test_deadline_exceeded(client: rlgp.ReachClient, connected_pair: tuple) -> None:
    a, b, _ = connected_pair
    # Big enough that the answer cannot beat the deadline: gRPC's timers are coarse, so a tiny
    # request may complete before a 1 us deadline is noticed.
    many = np.array([[a, b]] * 20_000)
    with pytest.raises(rlgp.DeadlineExceeded) as e:
        client.heuristic(many, timeout=1e-6)
    assert e.value.code == "DEADLINE_EXCEEDED"


def test_graph(client: rlgp.ReachClient, connected_pair: tuple) -> None:
    ws = client.workspace()
    g = client.graph()
    assert g.built and g.workspace_signature == ws.signature
    n = len(g.nodes)
    assert n >= N_NODES  # queries add their endpoints
    assert g.nodes.ids.shape == (n,) and (np.diff(g.nodes.ids) > 0).all()
    assert g.nodes.positions.shape == (n, 3)
    assert g.nodes.q.shape == (n, ws.dof)
    assert g.nodes.ik_cost.shape == (n,) and np.isfinite(g.nodes.ik_cost).all()
    assert set(g.nodes.origin) <= {"sampled", "enhanced", "endpoint"}
    assert g.nodes.origin.count("sampled") >= 1
    m = len(g.edges)
    assert m > 0 and g.edges.ids.shape == (m, 2) and g.edges.ids.dtype == np.int64
    assert np.isin(g.edges.ids, g.nodes.ids).all()
    assert g.edges.costs.shape == (m,) and (g.edges.costs > 0).all()
    assert g.edges.checked.dtype == bool and g.edges.checked.any()
    k = len(g.removed_edges)
    assert g.removed_edges.ids.shape == (k, 2) and len(g.removed_edges.reasons) == k
    pos, known = g.positions_of(g.edges.ids)
    assert known.all() and pos.shape == (m, 2, 3)
    assert ws.node_count == n and ws.edge_count == m


def test_stats(client: rlgp.ReachClient, connected_pair: tuple) -> None:
    s = client.stats()
    assert isinstance(s, rlgp.Stats)
    assert s.queries >= 1 and s.graph_queries >= 1
    assert s.graph_latency.count >= 1 and s.graph_latency.p50_us > 0
    assert s.build_time_s > 0
    g = client.graph()
    assert s.node_count == len(g.nodes) and s.edge_count == len(g.edges)
    d = s.to_dict()
    assert d["library_latency"]["count"] == s.library_latency.count


def test_health_unknown_service_is_not_found(client: rlgp.ReachClient) -> None:
    assert client.health() == "SERVING"
    with pytest.raises(rlgp.NotFound):
        client.health("no.such.Service")


def test_keeps_serving_after_bad_input(client: rlgp.ReachClient, connected_pair: tuple) -> None:
    a, b, first = connected_pair
    many = np.array([[a, b]] * 20_000)
    bad = [
        lambda: client.path((math.inf, 0, 0), b),
        lambda: client.heuristic([(a, (math.nan,) * 3)] * 5),
        lambda: client.path(a, b, signature="nope"),
        lambda: client.path(a, INSIDE_TABLE),
        lambda: client.heuristic(many, timeout=1e-6),
    ]
    for call in bad:
        with pytest.raises(rlgp.ReachError):
            call()
    assert client.health() == "SERVING"
    assert client.path(a, b).cost == pytest.approx(first.cost)
    assert client.workspace().built


def test_unreachable_server_is_unavailable() -> None:
    with rlgp.ReachClient(f"127.0.0.1:{free_port()}", timeout=10) as c:
        with pytest.raises(rlgp.Unavailable) as e:
            c.workspace()
        assert e.value.code == "UNAVAILABLE"
        assert isinstance(e.value, ConnectionError)


def test_error_classes() -> None:
    e = rlgp.InvalidArgument("INVALID_ARGUMENT", "start is required")
    assert str(e) == "INVALID_ARGUMENT: start is required"
    assert isinstance(e, rlgp.ReachError) and isinstance(e, ValueError)
    assert issubclass(rlgp.DeadlineExceeded, TimeoutError)
    for cls in (rlgp.NotFound, rlgp.FailedPrecondition, rlgp.Unavailable):
        assert issubclass(cls, rlgp.ReachError)


def test_context_manager_closes_the_channel(server: RunningServer) -> None:
    with server.client() as c:
        assert c.health() == "SERVING"
    with pytest.raises((rlgp.ReachError, ValueError)):
        c.workspace()
