"""Python client of the R-LGP reachability server (``reach-server``, gRPC service
``rlgp.reach.v1.Reachability``).

    >>> from rlgp import ReachClient
    >>> with ReachClient("127.0.0.1:50051") as client:     # doctest: +SKIP
    ...     ws = client.workspace()
    ...     path = client.path((1.6, 0.3, 0.75), (0.0, 1.9, 0.8))

See ``python/README.md`` and the comments in ``proto/reach/v1/reach.proto`` for units, frames
and the errors each call can raise.
"""

from rlgp.client import MAX_HEURISTIC_PAIRS, SERVICE_NAME, PointLike, ReachClient
from rlgp.errors import (
    DeadlineExceeded,
    FailedPrecondition,
    InvalidArgument,
    NotFound,
    ReachError,
    Unavailable,
)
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

__version__ = "0.1.0"

__all__ = [
    "ReachClient",
    "SERVICE_NAME",
    "MAX_HEURISTIC_PAIRS",
    "PointLike",
    "ReachError",
    "InvalidArgument",
    "NotFound",
    "FailedPrecondition",
    "DeadlineExceeded",
    "Unavailable",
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
    "__version__",
]
