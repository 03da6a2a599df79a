//! The R-LGP planner: logic-geometric programming in three levels (symbolic search guided by
//! reachability costs, keyframe optimisation, full-path optimisation), with an independent
//! verifier and timed, executable trajectories.
//!
//! By level, as ARCHITECTURE.md draws them:
//! - the task: [`task`] (a scenario read and validated), [`actions`] (what each action means
//!   geometrically, as data), [`drawer`], [`drive`];
//! - level 1, symbolic: [`pddl`] (parse, ground) and [`search`] (best-first search whose costs
//!   come from a [`oracle::ReachOracle`]), with the geometry it costs in [`targets`];
//! - levels 2 and 3, geometric: [`optim`] (keyframe and full-path problems and their solvers)
//!   and [`plan`] (Algorithm 1: candidates, realisation with restarts and stance trials, graph
//!   waypoints);
//! - the outcome: [`timing`] and [`trajectory`] (a timed trajectory), [`verify`] (the
//!   independent check of every plan and its goals), [`check`] (a scenario checked without
//!   planning).
//!
//! The planner asks for reachability through [`oracle`]: in-process over a `reach_core::Engine`
//! or over gRPC through `reach_api`'s client. It has no storage and no server of its own.

pub mod actions;
pub mod check;
pub mod drawer;
pub mod drive;
pub mod optim;
pub mod oracle;
pub mod pddl;
pub mod plan;
pub mod search;
pub mod targets;
pub mod task;
pub mod timing;
pub mod trajectory;
pub mod verify;
