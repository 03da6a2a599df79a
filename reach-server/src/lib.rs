//! The R-LGP reachability graph (paper Section IV), its solution library, and the gRPC service
//! that serves them.
//!
//! - [`workspace`]: a robot in a static world with the graph parameters, and its signature.
//! - [`graph`]: `constructRG` (sampling validated by IK, k-nearest-neighbour edges by Eq. 3) and
//!   path queries with lazy repair (edge checks, removal and replanning, Gaussian enhancement).
//! - [`stop`]: deadlines and cancellation passed into the engine and the graph.
//! - [`store`]: the solution library and graph store behind a storage trait (sled on disk).
//! - [`connections`]: the cap on open connections.
//! - [`engine`]: graph + library + statistics, shared by many callers; used in-process by the
//!   planner and behind the gRPC service.
//! - [`proto`]: the wire contract (`proto/reach/v1/reach.proto`): generated messages, server and
//!   client, and the descriptor set for reflection.
//! - [`codec`]: prost's gRPC codec, with undecodable requests INVALID_ARGUMENT.
//! - [`echo`]: the bound on request text echoed into statuses and logs.
//! - [`guard`]: the tower layer round every RPC (size limits are RESOURCE_EXHAUSTED).
//! - [`service`]: the tonic service over an [`Engine`], with health, optional reflection and
//!   connection limits ([`serve`], [`serve_with`]).

pub mod codec;
pub mod connections;
pub mod echo;
pub mod engine;
pub mod graph;
pub mod guard;
pub mod params;
pub mod proto;
pub mod service;
pub mod stop;
pub mod store;
pub mod workspace;

pub use engine::Engine;
pub use graph::ReachGraph;
pub use params::GraphParams;
pub use service::{MAX_HEURISTIC_PAIRS, ReachService, ServeOptions, serve, serve_with};
pub use workspace::Workspace;
