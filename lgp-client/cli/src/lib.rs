//! The tools round the planner that the `lgp` command runs: the bench harness and the pictures
//! (a plan's top-down SVG, the reachability graph's). The planner itself is the `lgp` library
//! (package `lgp-planner`).

pub mod bench;
pub mod graph_svg;
pub mod shard;
pub mod svg;
