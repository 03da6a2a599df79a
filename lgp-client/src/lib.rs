//! The R-LGP planner: logic-geometric programming in three levels (symbolic search guided by
//! reachability costs, keyframe optimisation, full-path optimisation), with an independent
//! verifier and plan output.

pub mod actions;
pub mod bench;
pub mod check;
pub mod drawer;
pub mod drive;
pub mod graph_svg;
pub mod optim;
pub mod oracle;
pub mod pddl;
pub mod plan;
pub mod rai;
pub mod search;
pub mod svg;
pub mod task;
pub mod timing;
pub mod trajectory;
pub mod verify;
