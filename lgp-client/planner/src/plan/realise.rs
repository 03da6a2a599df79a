//! One candidate, realised: attempts with restarts (a fresh stance for the keyframe that
//! failed), and against a graph detour, fresh-stance trials with straight lines only.

use std::time::Instant;

use nalgebra::Point3;
use robots::FkState;

use super::{Failure, FailureLevel, PlanOptions, attempt};
use crate::actions::{self, Step};
use crate::oracle::ReachOracle;
use crate::search::Candidate;
use crate::task::Task;
use crate::trajectory::Trajectory;
use crate::verify::VerifyReport;

/// What every step of realising one candidate reads.
#[derive(Clone)]
pub(crate) struct Ctx<'a> {
    pub(crate) task: &'a Task,
    pub(crate) candidate: &'a Candidate,
    /// The candidate's actions with their meanings.
    pub(crate) steps: Vec<Step<'a>>,
    /// The start configuration.
    pub(crate) q0: &'a [f64],
    /// The start's end-effector position.
    pub(crate) ee0: Point3<f64>,
    /// The graph, when the phases may ask it for detours.
    pub(crate) oracle: Option<&'a dyn ReachOracle>,
    pub(crate) options: &'a PlanOptions,
    /// The scene's drawer, when it has one.
    pub(crate) drawer: Option<&'a robots::scene::Drawer>,
    /// Past it, the candidate stops with a [`FailureLevel::Timeout`].
    pub(crate) deadline: Option<Instant>,
}

impl std::fmt::Debug for Ctx<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ctx")
            .field("task", &self.task.name)
            .field("actions", &self.candidate.actions.len())
            .field("oracle", &self.oracle.is_some())
            .finish_non_exhaustive()
    }
}

impl<'a> Ctx<'a> {
    /// The context of `candidate`.
    ///
    /// # Errors
    /// When an action of the candidate has no geometric meaning.
    pub(crate) fn new(
        task: &'a Task,
        candidate: &'a Candidate,
        q0: &'a [f64],
        oracle: Option<&'a dyn ReachOracle>,
        options: &'a PlanOptions,
        deadline: Option<Instant>,
    ) -> Result<Ctx<'a>, Box<Rejected>> {
        let steps = actions::steps(&candidate.actions)
            .map_err(|e| Rejected::boxed(Failure::new(FailureLevel::Input, None, e)))?;
        let model = task.workspace.model();
        let mut state = FkState::new(model);
        state.update(model, q0);
        Ok(Ctx {
            task,
            candidate,
            steps,
            q0,
            ee0: state.ee_position(model),
            oracle,
            options,
            drawer: crate::drawer::scene_drawer(&task.scene),
            deadline,
        })
    }

    /// The same candidate without the graph (straight lines only).
    pub(crate) fn without_graph(&self) -> Ctx<'a> {
        Ctx {
            oracle: None,
            ..self.clone()
        }
    }

    /// The same candidate with `options` (for the finer-checked retry of [`candidate`]).
    fn with_options<'b>(&'b self, options: &'b PlanOptions) -> Ctx<'b> {
        Ctx {
            options,
            ..self.clone()
        }
    }

    /// `Err` with a timeout failure once the deadline has passed.
    pub(crate) fn check_deadline(&self) -> Result<(), Box<Rejected>> {
        if self.deadline.is_some_and(|d| Instant::now() >= d) {
            return Err(Rejected::boxed(Failure::new(
                FailureLevel::Timeout,
                None,
                "the time bound ran out while realising a candidate".to_string(),
            )));
        }
        Ok(())
    }
}

/// A rejected attempt: why, and what it had got to (a trajectory the verifier rejected, with
/// its report).
#[derive(Debug, Clone)]
pub(crate) struct Rejected {
    pub(crate) failure: Failure,
    pub(crate) trajectory: Option<Trajectory>,
    pub(crate) report: Option<VerifyReport>,
}

impl Rejected {
    /// A failure with nothing to show.
    pub(crate) fn boxed(failure: Failure) -> Box<Rejected> {
        Box::new(Rejected {
            failure,
            trajectory: None,
            report: None,
        })
    }

    /// The failing keyframe, else `or`.
    fn keyframe_or(&self, or: usize) -> usize {
        self.failure.action_index.unwrap_or(or)
    }
}

/// A verified attempt of [`attempt::run`].
#[derive(Debug, Clone)]
pub(crate) struct Solved {
    /// The executable trajectory.
    pub(crate) trajectory: Trajectory,
    /// The optimiser's cost of its path ([`optim::path_cost`]), by which candidates compare.
    pub(crate) cost: f64,
    pub(crate) report: VerifyReport,
    /// Phases solved from the graph's waypoints because their straight lines failed.
    pub(crate) detours: Vec<usize>,
    /// When a fresh stance was tried before the detours and failed: the keyframe it failed at.
    pub(crate) stance_tried: Option<usize>,
}

/// A verified candidate.
#[derive(Debug, Clone)]
pub(crate) struct Done {
    pub(crate) trajectory: Trajectory,
    /// As [`Solved::cost`].
    pub(crate) cost: f64,
    pub(crate) report: VerifyReport,
    /// Whether it drives a graph detour ([`shorter_stance`] found no fresh stance cheaper).
    pub(crate) detour: bool,
}

/// A fresh stance for one keyframe ([`attempt::run`]).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Restart {
    /// The keyframe whose IK guess starts from a random heading instead of the previous guess.
    pub(crate) keyframe: usize,
    /// Attempt number (seeds the heading).
    pub(crate) attempt: u64,
    /// Headings to try, in turn, until IK finds a stance (1 for a plain restart).
    pub(crate) headings: u64,
}

/// Counters and timings of the geometric levels (plan.json `metrics`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct GeometricStats {
    pub(crate) restarts: usize,
    pub(crate) waypoint_queries: usize,
    pub(crate) path_optimisations: usize,
    pub(crate) straight_phases: usize,
    pub(crate) keyframes_s: f64,
    pub(crate) path_s: f64,
    pub(crate) verify_s: f64,
}

/// [`shorter_stance`] may try this many times [`PlanOptions::keyframe_restarts`] fresh stances
/// (drawer_two, 100 seeds: with one times, the trials ran out on 11 seeds whose detour was 5-6 m
/// longer than the baseline's plan).
const STANCE_TRIALS: usize = 2;

/// Headings [`shorter_stance`] tries for IK at the keyframe it moves: at a block deep on a
/// table, IK from a random heading often ends with the base in the table.
const STANCE_HEADINGS: u64 = 8;

/// Levels 2 and 3 for one candidate, then verification and the goal check. When the keyframes
/// or the path fail at action `f`, or the verifier rejects phase `f`, the candidate is retried
/// up to [`PlanOptions::keyframe_restarts`] times with a fresh stance for keyframe `f`: its IK
/// guess starts from a random heading round the target instead of from the previous keyframe (a
/// local optimiser that starts beside the wrong table edge stays there).
///
/// The first time the verifier rejects a path for a graze (a collision at most
/// [`GRAZE_DEPTH`] deep), the same attempt is first solved again with the optimiser's dense
/// checks at [`FINER_CHECKS`] times its spacing, finer than the verifier's, each checked state
/// [`FINER_CLEARANCE`] clear: the optimiser's 1 cm / 1 degree misses what lies between its
/// checked states, and a fresh stance for a graze drives the base further than needed.
pub(crate) fn candidate(ctx: &Ctx<'_>, stats: &mut GeometricStats) -> Result<Done, Box<Rejected>> {
    let mut restart = None;
    let mut attempt = 0;
    let mut refined = false;
    let finer = finer_checks(ctx.options);
    loop {
        ctx.check_deadline()?;
        let first_trial = Some(attempt as u64 + 1);
        let mut failure = match attempt::run(ctx, stats, restart, first_trial) {
            Ok(done) => return Ok(shorter_stance(ctx, stats, done, attempt)),
            Err(f) => f,
        };
        if !refined && is_graze(&failure) {
            refined = true;
            tracing::info!(
                "{} ({}); solving the path again with finer checks",
                failure.failure.level,
                failure.failure.reason
            );
            ctx.check_deadline()?;
            failure = match attempt::run(&ctx.with_options(&finer), stats, restart, first_trial) {
                Ok(done) => return Ok(shorter_stance(ctx, stats, done, attempt)),
                Err(f) => f,
            };
        }
        let level = failure.failure.level;
        if !(level.retried() && attempt < ctx.options.keyframe_restarts) {
            return Err(failure);
        }
        attempt += 1;
        stats.restarts += 1;
        let at = failure.keyframe_or(0);
        tracing::info!(
            attempt,
            keyframe = at,
            "{} failed ({}); retrying with a fresh stance for keyframe {at}",
            level,
            failure.failure.reason
        );
        restart = Some(Restart {
            keyframe: at,
            attempt: attempt as u64,
            headings: 1,
        });
    }
}

/// A verifier's collision at most this deep (metres) is a graze that finer checks of the
/// optimiser may remove ([`candidate`]).
const GRAZE_DEPTH: f64 = 0.003;
/// The finer-checked retry divides the optimiser's dense-check spacing by this: 2.5 mm and
/// 0.25 degree by default, finer than the verifier's 5 mm and 0.5 degree.
const FINER_CHECKS: f64 = 4.0;

/// The clearance the finer-checked retry asks of every densely checked state, metres: more
/// than half of what a link moves between two of them at its spacing.
const FINER_CLEARANCE: f64 = 0.002;

/// `options` with the optimiser's dense checks [`FINER_CHECKS`] times finer, each state
/// [`FINER_CLEARANCE`] clear.
fn finer_checks(options: &PlanOptions) -> PlanOptions {
    let mut fine = options.clone();
    fine.optim.check_linear /= FINER_CHECKS;
    fine.optim.check_angular /= FINER_CHECKS;
    fine.optim.dense_clearance = fine.optim.dense_clearance.max(FINER_CLEARANCE);
    fine
}

/// Whether the verifier rejected the attempt only for collisions no deeper than
/// [`GRAZE_DEPTH`].
fn is_graze(r: &Rejected) -> bool {
    r.failure.level == FailureLevel::Verify
        && r.report.as_ref().is_some_and(|report| {
            !report.issues.is_empty()
                && report.issues.iter().all(|i| {
                    i.kind == crate::verify::IssueKind::Collision && i.depth <= GRAZE_DEPTH
                })
        })
}

/// A verified solution whose phase `p` needed the graph's detour (its straight line ran into
/// an obstacle) may have a shorter alternative: standing elsewhere at keyframe `p`, e.g. on the
/// near side of the table instead of driving round it to where the first guess stood. Tries
/// fresh stances with straight lines only, for keyframe `p` and then for whichever keyframe
/// the last trial failed at, up to the restarts left after `attempts`, and keeps the cheaper
/// of the first verified one and `done`, with whether that is `done` (a detour is driven). The
/// first trial was made before the detour ([`attempt::run`]) when `done.stance_tried` says so;
/// these continue from where it failed. (Sorting, 100 seeds: without trials rlgp's base paths
/// were 12 % longer than the straight-line baseline's on the seeds both solved; with them,
/// 0.4 %. The fresh stance was the cheaper in 31 of the 33 comparisons that verified one.)
fn shorter_stance(
    ctx: &Ctx<'_>,
    stats: &mut GeometricStats,
    done: Solved,
    attempts: usize,
) -> Done {
    let Some(&p) = done.detours.first() else {
        return Done {
            trajectory: done.trajectory,
            cost: done.cost,
            report: done.report,
            detour: false,
        };
    };
    // As in `candidate`, a failed trial moves the next one to the keyframe that failed; the
    // trial made before the detour counts as the first.
    let (mut keyframe, first) = match done.stance_tried {
        Some(k) => (k, attempts + 2),
        None => (p, attempts + 1),
    };
    for n in first..=STANCE_TRIALS * ctx.options.keyframe_restarts {
        if ctx.check_deadline().is_err() {
            break;
        }
        let alt = match fresh_stance(ctx, stats, keyframe, n as u64) {
            Ok(alt) => alt,
            Err(f) => {
                tracing::info!(
                    keyframe,
                    "a fresh stance failed: {} ({})",
                    f.failure.reason,
                    f.failure.level
                );
                keyframe = f.keyframe_or(keyframe);
                continue;
            }
        };
        let (cost, alt_cost) = (done.cost, alt.cost);
        tracing::info!(
            phase = p,
            won = alt_cost < cost,
            detour = cost,
            fresh_stance = alt_cost,
            "compared the graph's detour with a fresh stance"
        );
        if alt_cost < cost {
            return Done {
                trajectory: alt.trajectory,
                cost: alt.cost,
                report: alt.report,
                detour: false,
            };
        }
        break;
    }
    Done {
        trajectory: done.trajectory,
        cost: done.cost,
        report: done.report,
        detour: true,
    }
}

/// One fresh-stance trial, before a graph detour ([`attempt::run`]) or against one
/// ([`shorter_stance`]): the candidate again with straight lines only, keyframe `keyframe`'s IK
/// guess from up to [`STANCE_HEADINGS`] random headings.
pub(crate) fn fresh_stance(
    ctx: &Ctx<'_>,
    stats: &mut GeometricStats,
    keyframe: usize,
    attempt: u64,
) -> Result<Solved, Box<Rejected>> {
    stats.restarts += 1;
    let fresh = Restart {
        keyframe,
        attempt,
        headings: STANCE_HEADINGS,
    };
    attempt::run(&ctx.without_graph(), stats, Some(fresh), None)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::verify::{Issue, IssueKind};

    fn rejected(level: FailureLevel, issues: &[(IssueKind, f64)]) -> Rejected {
        let issues = issues
            .iter()
            .map(|&(kind, depth)| Issue {
                kind,
                phase: 0,
                point_index: 0,
                t: 0.0,
                until_point: 0,
                until_t: 0.0,
                message: String::new(),
                base_xy: [0.0, 0.0],
                depth,
            })
            .collect();
        Rejected {
            failure: Failure::new(level, Some(0), "x".into()),
            trajectory: None,
            report: Some(VerifyReport {
                ok: false,
                checked_states: 1,
                issues,
                goal_holds: false,
                goal_reason: None,
                final_objects: Vec::new(),
            }),
        }
    }

    #[test]
    fn only_shallow_collisions_are_grazes() {
        use IssueKind::{Collision, Timing};
        assert!(is_graze(&rejected(
            FailureLevel::Verify,
            &[(Collision, 0.0004)]
        )));
        assert!(is_graze(&rejected(
            FailureLevel::Verify,
            &[(Collision, 0.001), (Collision, GRAZE_DEPTH)]
        )));
        // One deep collision, another kind of issue, no issue, or another level: not a graze.
        assert!(!is_graze(&rejected(
            FailureLevel::Verify,
            &[(Collision, 0.001), (Collision, 0.02)]
        )));
        assert!(!is_graze(&rejected(
            FailureLevel::Verify,
            &[(Collision, 0.001), (Timing, 0.0)]
        )));
        assert!(!is_graze(&rejected(FailureLevel::Verify, &[])));
        assert!(!is_graze(&rejected(
            FailureLevel::Path,
            &[(Collision, 0.001)]
        )));
    }

    #[test]
    fn the_finer_retry_checks_finer_than_the_verifier() {
        let options = PlanOptions::default();
        let fine = finer_checks(&options);
        assert!(fine.optim.check_linear < options.verify.max_step_m);
        assert!(fine.optim.check_angular < options.verify.max_step_rad);
        assert!(options.optim.check_linear > options.verify.max_step_m);
        assert!(fine.optim.dense_clearance > 0.0 && options.optim.dense_clearance == 0.0);
        assert_eq!(fine.verify, options.verify);
    }
}
