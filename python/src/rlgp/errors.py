"""Exceptions raised by :class:`rlgp.ReachClient`: one per gRPC status the service documents."""

from __future__ import annotations

import grpc

__all__ = [
    "ReachError",
    "InvalidArgument",
    "NotFound",
    "FailedPrecondition",
    "DeadlineExceeded",
    "Unavailable",
    "from_rpc_error",
]


class ReachError(Exception):
    """A call to the reachability server failed.

    ``code`` is the gRPC status code name (``"NOT_FOUND"``, ``"INTERNAL"``, ...) and ``message``
    the server's details (for example ``"pairs[3].goal: not finite"``). Statuses without a
    subclass below (``INTERNAL``, ``RESOURCE_EXHAUSTED``, ``CANCELLED``, ...) raise this class.
    """

    def __init__(self, code: str, message: str) -> None:
        super().__init__(code, message)
        self.code = code
        self.message = message

    def __str__(self) -> str:
        return f"{self.code}: {self.message}"

    def __repr__(self) -> str:
        return f"{type(self).__name__}(code={self.code!r}, message={self.message!r})"


class InvalidArgument(ReachError, ValueError):
    """A point is missing, not finite, outside the workspace box, or malformed; the message names
    the field (``start``, ``goal``, ``pairs[i].goal``). Also raised client-side, before any call,
    for a point that does not have three coordinates."""


class NotFound(ReachError, LookupError):
    """QueryPath: a point is unreachable or no collision-free path exists (the message says why).
    Health: the service name is unknown to the server."""


class FailedPrecondition(ReachError):
    """The graph is not built yet, the workspace signature does not match, or the graph cannot be
    built for this workspace."""


class DeadlineExceeded(ReachError, TimeoutError):
    """The call's timeout passed before the answer was complete."""


class Unavailable(ReachError, ConnectionError):
    """The server cannot be reached (not running, wrong address), or its solution library is
    locked by another process."""


_BY_CODE: dict[grpc.StatusCode, type[ReachError]] = {
    grpc.StatusCode.INVALID_ARGUMENT: InvalidArgument,
    grpc.StatusCode.NOT_FOUND: NotFound,
    grpc.StatusCode.FAILED_PRECONDITION: FailedPrecondition,
    grpc.StatusCode.DEADLINE_EXCEEDED: DeadlineExceeded,
    grpc.StatusCode.UNAVAILABLE: Unavailable,
}


def from_rpc_error(error: grpc.RpcError) -> ReachError:
    """The :class:`ReachError` (subclass) for a failed gRPC call."""
    code = error.code() if hasattr(error, "code") else None
    details = error.details() if hasattr(error, "details") else None
    if not isinstance(code, grpc.StatusCode):
        return ReachError("UNKNOWN", str(details or error))
    cls = _BY_CODE.get(code, ReachError)
    return cls(code.name, details or "")
