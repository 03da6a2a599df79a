//! The R-LGP reachability graph (paper Section IV) and what shares it: plain synchronous Rust,
//! no transport and no storage backend (no tokio, tonic or sled).
//!
//! - [`workspace`]: a robot in a static world with the graph parameters, and its signature.
//! - [`params`]: the graph parameters (`[graph]` of a scenario), validated and signed.
//! - [`graph`]: `constructRG` (sampling validated by IK, k-nearest-neighbour edges by Eq. 3) and
//!   path queries with lazy repair (edge checks, removal and replanning, Gaussian enhancement).
//! - [`recency`]: least-recently-used order, what the graph's and the library's caps evict.
//! - [`stop`]: deadlines and cancellation passed into the engine and the graph.
//! - [`store`]: the storage trait of the solution library and graph store, its record layout,
//!   and an in-memory store (the sled one is the `reach-store` crate).
//! - [`engine`]: graph + library + statistics, shared by many callers; used in-process by the
//!   planner and behind the gRPC service (the `reach-server` crate).

pub mod commit;
pub mod engine;
pub mod graph;
pub mod params;
pub mod recency;
pub mod stop;
pub mod store;
pub mod workspace;

pub use engine::Engine;
pub use graph::ReachGraph;
pub use params::GraphParams;
pub use workspace::Workspace;
