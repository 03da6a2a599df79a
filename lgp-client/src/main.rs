//! `lgp`: the R-LGP command-line tool.
//!
//! Output is stable for scripts: `--json` prints one JSON object on stdout; human summaries go to
//! stdout, logs and warnings to stderr. Exit codes: 0 when the command answered (an IK failure is
//! an answer), 1 on bad input (unreadable or malformed files, unknown names, invalid numbers),
//! 2 on a command-line usage error.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use nalgebra::Point3;
use robots::{CollisionWorld, IkOptions, IkSolver, LoadOptions, RobotModel, Scene};
use serde_json::json;

#[derive(Debug, Parser)]
#[command(
    name = "lgp",
    version,
    about = "R-LGP: reachability-guided task and motion planning"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Robot models: inspect a description, solve inverse kinematics.
    #[command(subcommand)]
    Robot(RobotCommand),
    /// Plan a scenario end to end and write plan.json and plan.svg.
    Plan(PlanArgs),
}

#[derive(Debug, Args)]
struct PlanArgs {
    /// Scenario file (a scene with `robot`, `[task]`, optional `[randomise]` and `[graph]`).
    scenario: PathBuf,
    /// Seed of the scenario's randomisation.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Heuristic: `rlgp` (reachability graph) or `baseline` (straight-line distance).
    #[arg(long, default_value = "rlgp", value_parser = ["rlgp", "baseline"])]
    mode: String,
    /// A running reach-server (e.g. http://127.0.0.1:50051); default: the graph in-process.
    #[arg(long)]
    server: Option<String>,
    /// Solution-library directory for the in-process graph (default: in memory).
    #[arg(long)]
    db: Option<PathBuf>,
    /// Output folder for plan.json and plan.svg (created if missing).
    #[arg(long, default_value = "plan-out")]
    out: PathBuf,
}

#[derive(Debug, Subcommand)]
enum RobotCommand {
    /// Print the joint layout, limits and the end-effector position at q = 0.
    Inspect(InspectArgs),
    /// Solve inverse kinematics for an end-effector position (the paper's Eq. 2).
    Ik(IkArgs),
}

#[derive(Debug, Args)]
struct RobotArgs {
    /// A robot directory (with robot.toml), a robot.toml, or a URDF file.
    robot: PathBuf,
    /// End-effector link (required for a bare URDF; overrides robot.toml).
    #[arg(long)]
    ee: Option<String>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
struct InspectArgs {
    #[command(flatten)]
    robot: RobotArgs,
}

#[derive(Debug, Args)]
struct IkArgs {
    #[command(flatten)]
    robot: RobotArgs,
    /// Target end-effector position in the world frame, metres: X,Y,Z.
    #[arg(long, value_parser = parse_point, allow_hyphen_values = true)]
    target: Point3<f64>,
    /// Scene file (TOML) whose static bodies the solution must avoid.
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Random seed for the restarts.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

fn parse_point(s: &str) -> Result<Point3<f64>, String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        return Err(format!(
            "expected X,Y,Z (three comma-separated numbers), got '{s}'"
        ));
    }
    let mut v = [0.0; 3];
    for (i, p) in parts.iter().enumerate() {
        let x: f64 = p.parse().map_err(|_| format!("'{p}' is not a number"))?;
        if !x.is_finite() {
            return Err(format!("'{p}' is not a finite number"));
        }
        v[i] = x;
    }
    Ok(Point3::from(v))
}

fn load_robot(args: &RobotArgs) -> anyhow::Result<RobotModel> {
    let model = RobotModel::load(
        &args.robot,
        &LoadOptions {
            ee_link: args.ee.clone(),
        },
    )?;
    Ok(model)
}

fn inspect(args: &InspectArgs) -> anyhow::Result<()> {
    let m = load_robot(&args.robot)?;
    let ee = m.ee_position(&vec![0.0; m.dof()]);
    let limit = |v: f64| if v.is_finite() { json!(v) } else { json!(null) };
    if args.robot.json {
        let joints: Vec<_> = m
            .joint_names()
            .iter()
            .zip(m.limits())
            .map(|(n, l)| json!({"name": n, "lower": limit(l.lower), "upper": limit(l.upper)}))
            .collect();
        let out = json!({
            "robot": m.name(),
            "dof": m.dof(),
            "joints": joints,
            "ee_link": m.ee_link_name(),
            "ee_at_zero": [ee.x, ee.y, ee.z],
            "collision_geometries": m.geometry_count(),
            "self_collision_pairs": m.self_collision_pairs().len(),
            "warnings": m.warnings(),
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!("robot {} ({})", m.name(), m.source().display());
        println!("dof {}  end effector {}", m.dof(), m.ee_link_name());
        for (n, l) in m.joint_names().iter().zip(m.limits()) {
            if l.lower.is_finite() {
                println!("  {n:<28} [{:>8.4}, {:>8.4}]", l.lower, l.upper);
            } else {
                println!("  {n:<28} wraps");
            }
        }
        println!(
            "end effector at q = 0: ({:.4}, {:.4}, {:.4})",
            ee.x, ee.y, ee.z
        );
        println!(
            "collision: {} geometries, {} self-collision pairs checked",
            m.geometry_count(),
            m.self_collision_pairs().len()
        );
        for w in m.warnings() {
            eprintln!("warning: {w}");
        }
    }
    Ok(())
}

fn ik(args: &IkArgs) -> anyhow::Result<()> {
    let m = load_robot(&args.robot)?;
    let world = match &args.scene {
        Some(path) => CollisionWorld::from_scene(&Scene::load(path)?),
        None => CollisionWorld::new(),
    };
    let mut solver = IkSolver::new(&m, &world);
    let started = std::time::Instant::now();
    let result = solver.solve(&args.target, &IkOptions::default(), args.seed);
    let elapsed_us = started.elapsed().as_secs_f64() * 1e6;
    let t = args.target;
    if args.robot.json {
        let out = match &result {
            Ok(s) => json!({
                "success": true,
                "q": s.q,
                "joint_names": m.joint_names(),
                "reached": [s.reached.x, s.reached.y, s.reached.z],
                "error_m": s.error,
                "cost": s.cost,
                "attempts": s.attempts,
            }),
            Err(e) => json!({
                "success": false,
                "q": serde_json::Value::Null,
                "reached": serde_json::Value::Null,
                "cost": serde_json::Value::Null,
                "reason": e.to_string(),
            }),
        };
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        match &result {
            Ok(s) => {
                println!(
                    "reached ({:.4}, {:.4}, {:.4}) for target ({:.4}, {:.4}, {:.4}): error {:.2} mm, cost {:.5}, {} attempt(s), {:.0} us",
                    s.reached.x,
                    s.reached.y,
                    s.reached.z,
                    t.x,
                    t.y,
                    t.z,
                    s.error * 1e3,
                    s.cost,
                    s.attempts,
                    elapsed_us
                );
                for (n, v) in m.joint_names().iter().zip(&s.q) {
                    println!("  {n:<28} {v:>9.5}");
                }
            }
            Err(e) => println!(
                "no IK solution for ({:.4}, {:.4}, {:.4}): {e}",
                t.x, t.y, t.z
            ),
        }
    }
    Ok(())
}

fn plan_command(a: &PlanArgs) -> anyhow::Result<()> {
    use std::sync::Arc;

    use anyhow::Context;
    use lgp::oracle::{Grpc, InProcess, ReachOracle};
    use lgp::plan::{PlanOptions, plan};
    use lgp::search::Mode;
    use lgp::task::Task;
    use reach_server::Engine;
    use reach_server::store::{MemoryStore, SledStore, Store};

    let t0 = std::time::Instant::now();
    let task = Task::load(&a.scenario, a.seed)?;
    let mode = if a.mode == "baseline" {
        Mode::Baseline
    } else {
        Mode::Rlgp
    };
    eprintln!(
        "scenario {} (seed {}): {} objects, goal {}",
        task.name,
        a.seed,
        task.scene.objects.len(),
        task.problem.goal.positive.len()
    );
    let oracle: Box<dyn ReachOracle> = match &a.server {
        Some(url) => Box::new(Grpc::connect(url, Some(task.workspace.signature()))?),
        None => {
            let store: Arc<dyn Store> = match &a.db {
                Some(dir) => Arc::new(SledStore::open(dir)?),
                None => Arc::new(MemoryStore::new()),
            };
            let engine = Engine::open(Arc::clone(&task.workspace), store)?;
            let built = std::time::Instant::now();
            let report = engine.build(&mut |_| {})?;
            if report.samples > 0 {
                eprintln!(
                    "reachability graph: {} nodes, {} edges, built in {:.0} ms",
                    report.nodes,
                    report.edges,
                    built.elapsed().as_secs_f64() * 1e3
                );
            }
            Box::new(InProcess::new(Arc::new(engine)))
        }
    };
    let options = PlanOptions {
        mode,
        ..PlanOptions::default()
    };
    let result = plan(&task, Some(oracle.as_ref()), &options);
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create the output folder {}", a.out.display()))?;
    let json_path = a.out.join("plan.json");
    let mut doc = serde_json::to_value(&result)?;
    if let Some(traj) = &result.trajectory
        && let Some(obj) = doc.as_object_mut()
    {
        obj.insert("trajectory".to_string(), serde_json::to_value(traj)?);
    }
    std::fs::write(&json_path, serde_json::to_string_pretty(&doc)?)
        .with_context(|| format!("cannot write {}", json_path.display()))?;
    let svg_path = a.out.join("plan.svg");
    let empty = lgp::trajectory::Trajectory {
        joint_names: task.workspace.model().joint_names().to_vec(),
        points: vec![lgp::plan::start_configuration(&task)],
        phase_starts: vec![0],
    };
    let traj = result.trajectory.as_ref().unwrap_or(&empty);
    let title = format!(
        "{} seed {} ({}): {}",
        task.name,
        a.seed,
        mode.as_str(),
        if result.success { "verified" } else { "failed" }
    );
    lgp::svg::write_plan_svg(&svg_path, &task.scene, traj, result.report.as_ref(), &title)
        .with_context(|| format!("cannot write {}", svg_path.display()))?;
    let actions: Vec<String> = result
        .actions
        .iter()
        .map(|x| format!("{}({})", x.name, x.args.join(", ")))
        .collect();
    if result.success {
        println!(
            "plan verified: {} actions: {}",
            actions.len(),
            actions.join(", ")
        );
    } else if let Some(f) = &result.failure {
        println!(
            "no verified plan: {} level{}: {}",
            f.level,
            f.action_index
                .map_or_else(String::new, |i| format!(", action {i}")),
            f.reason
        );
    }
    println!(
        "planning time {:.3} s (total {:.3} s), base path {:.2} m, {} steps, {} heuristic queries ({} from the library)",
        result.metrics.planning_time_s,
        t0.elapsed().as_secs_f64(),
        result.metrics.path_length_m,
        result.metrics.steps,
        result.metrics.heuristic_queries,
        result.metrics.library_hits
    );
    println!("wrote {} and {}", json_path.display(), svg_path.display());
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "error".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let result = match &cli.command {
        Command::Robot(RobotCommand::Inspect(a)) => inspect(a),
        Command::Robot(RobotCommand::Ik(a)) => ik(a),
        Command::Plan(a) => plan_command(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}
