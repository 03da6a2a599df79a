//! The reach-server: the gRPC service over a `reach_core::Engine`, with health, optional
//! reflection, limits and cancellation, and the `reach-server` binary.
//!
//! The layers below it: `reach_core` (graph, engine, workspace, parameters, the storage trait),
//! `reach_store` (the sled store) and `reach_api` (the wire contract).
//!
//! - [`background`]: the service on 127.0.0.1 in a thread of its own (tests, embedding).
//! - [`config`]: settings from a TOML file, `RLGP_*` variables and flags.
//! - [`connections`]: the cap on open connections.
//! - [`echo`]: the bound on request text echoed into statuses and logs.
//! - [`guard`]: the tower layer round every RPC (size limits are RESOURCE_EXHAUSTED, deadlines).
//! - [`metrics`]: Prometheus metrics on a port of their own.
//! - [`service`]: the tonic service over an engine, with health, optional reflection and
//!   connection limits ([`serve`], [`serve_with`]).

pub mod auth;
pub mod background;
pub mod config;
pub mod connections;
pub mod echo;
pub mod guard;
pub mod metrics;
pub mod service;

pub use service::{MAX_HEURISTIC_PAIRS, ReachService, ServeOptions, serve, serve_with};
