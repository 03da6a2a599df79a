//! Every shipped scenario (each `scenarios/*.toml`, found by listing the folder, so a new one
//! is covered without editing this file) plans seed 1 in both modes over one in-process graph
//! per scenario: in rlgp mode a verified plan (its report says so, and the independent verifier
//! run again on the returned actions and trajectory agrees); in baseline mode a verified plan
//! or an honest typed failure (`success == false`, a status that is not `solved`, a failure
//! with a reason, and no report claiming a verified plan). The acceptance checks are shown to
//! reject a plan whose base is moved half a metre and plans whose outcome fields disagree.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use lgp::oracle::{InProcess, ReachOracle};
use lgp::plan::{Plan, PlanOptions, PlanStatus, plan};
use lgp::search::Mode;
use lgp::task::Task;
use lgp::verify::{VerifyOptions, verify_plan};
use reach_core::Engine;
use reach_core::store::MemoryStore;

/// Every `*.toml` in the shipped scenarios folder, sorted.
fn shipped_scenarios() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios");
    let mut out: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file() && p.extension().is_some_and(|x| x == "toml"))
        .collect();
    out.sort();
    out
}

/// A freshly built in-process graph of `task`'s workspace (in memory).
fn fresh_graph(task: &Task) -> InProcess {
    let engine = Engine::open(Arc::clone(&task.workspace), Arc::new(MemoryStore::new())).unwrap();
    engine.build(&mut |_| {}).unwrap();
    InProcess::new(Arc::new(engine))
}

/// The plan is solved, its report says verified, and the verifier run again on what it
/// returned agrees.
fn verified(task: &Task, p: &Plan) -> Result<(), String> {
    if !p.success || p.status != PlanStatus::Solved {
        return Err(format!(
            "not solved: {:?} {:?}",
            p.status,
            p.failure.as_ref().map(|f| (f.level, &f.reason))
        ));
    }
    if p.failure.is_some() {
        return Err(format!("solved with a failure: {:?}", p.failure));
    }
    let report = p.report.as_ref().ok_or("solved without a report")?;
    if !report.verified() || report.checked_states < 100 {
        return Err(format!("the report does not verify it: {report:?}"));
    }
    let traj = p.trajectory.as_ref().ok_or("solved without a trajectory")?;
    let again = verify_plan(task, &p.actions, traj, &VerifyOptions::default());
    if !again.verified() {
        return Err(format!(
            "verified again, it fails: {:?}; goal: {:?}",
            again.issues.first(),
            again.goal_reason
        ));
    }
    Ok(())
}

/// Either verified, or an honest typed failure.
fn verified_or_honest(task: &Task, p: &Plan) -> Result<(), String> {
    if p.success {
        return verified(task, p);
    }
    if p.status == PlanStatus::Solved {
        return Err("success is false but the status is solved".to_owned());
    }
    let failure = p.failure.as_ref().ok_or("failed without a failure")?;
    if failure.reason.trim().is_empty() {
        return Err(format!("a failure without a reason: {failure:?}"));
    }
    if p.report.as_ref().is_some_and(|r| r.verified()) {
        return Err("failed, but the report says the plan is verified".to_owned());
    }
    Ok(())
}

/// The acceptance checks reject what they must, on the scenario's own rlgp plan.
fn checks_reject_wrong_plans(task: &Task, good: &Plan) -> Result<(), String> {
    // The base half a metre off all the way: the verifier must not accept it.
    let mut moved = good.clone();
    if let Some(t) = moved.trajectory.as_mut() {
        for q in &mut t.points {
            q[0] += 0.5;
        }
    }
    if verified(task, &moved).is_ok() {
        return Err("a plan with its base moved 0.5 m was accepted".to_owned());
    }
    // Outcome fields that disagree.
    let mut claims_failure = good.clone();
    claims_failure.success = false;
    if verified_or_honest(task, &claims_failure).is_ok() {
        return Err("success = false with status solved was accepted".to_owned());
    }
    claims_failure.status = PlanStatus::BudgetExhausted;
    if verified_or_honest(task, &claims_failure).is_ok() {
        return Err("a failure without a failure, and a verified report, was accepted".to_owned());
    }
    Ok(())
}

#[test]
fn every_shipped_scenario_plans_in_both_modes() {
    let scenarios = shipped_scenarios();
    assert!(scenarios.len() >= 10, "{scenarios:?}");
    let mut problems = Vec::new();
    let mut summary = Vec::new();
    for path in &scenarios {
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        let t0 = Instant::now();
        let task = Task::load(path, 1).unwrap_or_else(|e| panic!("{name}: {e}"));
        // One graph for the scenario, shared by both modes (the baseline does not ask it).
        let oracle = fresh_graph(&task);
        let rlgp = plan(
            &task,
            Some(&oracle as &dyn ReachOracle),
            &PlanOptions::default(),
        );
        let baseline = plan(
            &task,
            Some(&oracle as &dyn ReachOracle),
            &PlanOptions {
                mode: Mode::Baseline,
                ..PlanOptions::default()
            },
        );
        if let Err(e) = verified(&task, &rlgp) {
            problems.push(format!("{name} rlgp: {e}"));
        } else if let Err(e) = checks_reject_wrong_plans(&task, &rlgp) {
            problems.push(format!("{name} checks: {e}"));
        }
        if rlgp.metrics.heuristic_queries == 0 {
            problems.push(format!("{name} rlgp: the graph was never asked"));
        }
        if baseline.mode != Mode::Baseline || baseline.metrics.heuristic_queries != 0 {
            problems.push(format!(
                "{name} baseline: mode {:?}, {} graph questions",
                baseline.mode, baseline.metrics.heuristic_queries
            ));
        }
        if let Err(e) = verified_or_honest(&task, &baseline) {
            problems.push(format!("{name} baseline: {e}"));
        }
        summary.push(format!(
            "{name}: rlgp {:?} ({:.1} s), baseline {:?}{} ({:.1} s), {:.1} s in all",
            rlgp.status,
            rlgp.metrics.planning_time_s,
            baseline.status,
            baseline
                .failure
                .as_ref()
                .map_or_else(String::new, |f| format!(" at {}", f.level)),
            baseline.metrics.planning_time_s,
            t0.elapsed().as_secs_f64()
        ));
    }
    eprintln!("{}", summary.join("\n"));
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}
