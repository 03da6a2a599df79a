//! The wire contract of the reach-server, `proto/reach/v1/reach.proto` (package
//! `rlgp.reach.v1`): the generated messages, the tonic server trait and client, the descriptor
//! set for reflection, and conversions between the wire's types and `reach_core`'s.
//!
//! - [`proto`]: generated code and conversions.
//! - [`codec`]: prost's gRPC codec, with undecodable requests INVALID_ARGUMENT.
//!
//! A planner talks to a server through [`proto::reachability_client::ReachabilityClient`]; the
//! server side (limits, health, the binary) is the `reach-server` crate.

pub mod codec;
pub mod proto;
