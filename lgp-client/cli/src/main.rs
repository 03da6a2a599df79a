//! `lgp`: the R-LGP command-line tool.
//!
//! Output is stable for scripts: `--json` prints one JSON object on stdout; human summaries go to
//! stdout, logs and warnings to stderr. Exit codes: 0 when the command answered (an IK failure is
//! an answer); 1 on bad input (unreadable or malformed files, unknown names, invalid numbers, a
//! command-line usage error), with one `error: ...` line; 3 when `lgp plan` found no verified
//! plan (plan.json says why) or `lgp verify` found the plan not verified.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use clap::{Args, Parser, Subcommand};
use lgp::oracle::{Grpc, InProcess, OracleError, ReachOracle};
use nalgebra::Point3;
use reach_core::store::{MemoryStore, Store};
use reach_core::{Engine, Workspace};
use reach_store::SledStore;
use robots::{CollisionWorld, IkOptions, IkSolver, LoadOptions, RobotModel, Scene};
use serde_json::json;

/// `-q`: no progress lines on stderr.
static QUIET: AtomicBool = AtomicBool::new(false);

/// A progress line on stderr (what is being done, how big), unless `-q`.
macro_rules! progress {
    ($($arg:tt)*) => {
        if !QUIET.load(Ordering::Relaxed) {
            eprintln!($($arg)*);
        }
    };
}

#[derive(Debug, Parser)]
#[command(
    name = "lgp",
    version,
    about = "R-LGP: reachability-guided task and motion planning"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// More log lines on stderr: -v progress (info), -vv details (debug). Without -v or -q,
    /// RUST_LOG decides, and errors only when it is unset.
    #[arg(short, long, global = true, action = clap::ArgAction::Count, conflicts_with = "quiet")]
    verbose: u8,
    /// No log or progress lines on stderr (warnings and the one-line error of a failed
    /// command still print).
    #[arg(short, long, global = true)]
    quiet: bool,
}

impl Cli {
    /// The log filter: the flags, else RUST_LOG, else errors only.
    fn log_filter(&self) -> tracing_subscriber::EnvFilter {
        let given = match (self.quiet, self.verbose) {
            (true, _) => Some("off"),
            (false, 0) => None,
            (false, 1) => Some("info"),
            (false, _) => Some("debug"),
        };
        match given {
            Some(level) => tracing_subscriber::EnvFilter::new(level),
            None => tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "error".into()),
        }
    }
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Robot models: inspect a description, solve inverse kinematics.
    #[command(subcommand)]
    Robot(RobotCommand),
    /// Scenario files: check one without planning it.
    #[command(subcommand)]
    Scenario(ScenarioCommand),
    /// Plan a scenario end to end and write plan.json and plan.svg.
    Plan(PlanArgs),
    /// Check a plan.json again with the independent verifier (the scenario rebuilt for the
    /// plan's seed): exit 0 when it is verified and reaches the goal, 1 when not.
    Verify(VerifyArgs),
    /// Plan a scenario for many seeds in each mode; write runs.csv, runs.json, summary.md and
    /// bench.svg.
    Bench(BenchArgs),
    /// Draw a scenario's reachability graph top-down before and after a set of path queries
    /// (the paper's Fig. 7) as one SVG.
    Graph(GraphArgs),
    /// Convert a rai `.g` scene into a scenario file (scene, robot, [graph], optional [task]).
    ImportRai(ImportRaiArgs),
}

#[derive(Debug, Args)]
struct ImportRaiArgs {
    /// The rai scene file (`.g`).
    file: PathBuf,
    /// The scenario file to write (its folder is created if missing); `-` prints it on stdout.
    #[arg(long)]
    out: PathBuf,
    /// Robot folder or URDF, written as `robot` and read relative to the written file.
    #[arg(long, default_value = lgp_rai::DEFAULT_ROBOT)]
    robot: String,
    /// Scene name (default: the file's stem).
    #[arg(long)]
    name: Option<String>,
    /// PDDL domain for [task], relative to the written file (needs at least one --goal).
    #[arg(long, requires = "goal")]
    domain: Option<String>,
    /// A goal atom for [task], e.g. "(on obj0 tray)"; repeat for more (needs --domain).
    #[arg(long, requires = "domain")]
    goal: Vec<String>,
}

#[derive(Debug, Args)]
struct GraphArgs {
    /// Scenario file (as for `lgp plan`).
    scenario: PathBuf,
    /// Path queries between the two pictures: object centres to tray centres (or table tops).
    #[arg(long, default_value_t = 20)]
    queries: usize,
    /// Seed of the scenario's randomisation and of the query targets.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The SVG file to write (its folder is created if missing).
    #[arg(long, default_value = "graph.svg")]
    out: PathBuf,
    /// Draw a running reach-server's graph (HOST:PORT or http://HOST:PORT) instead of building
    /// one in-process; the queries go to the server and repair its graph.
    #[arg(long)]
    server: Option<String>,
}

#[derive(Debug, Args)]
struct VerifyArgs {
    /// The plan to check (a plan.json written by `lgp plan`, or one of the same form).
    plan: PathBuf,
    /// The scenario it was planned for (plan.json names the scenario but not its file).
    #[arg(long)]
    scenario: PathBuf,
    /// The scenario's seed (default: the plan's `seed`).
    #[arg(long)]
    seed: Option<u64>,
    /// Print the verifier's report as JSON on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
struct BenchArgs {
    #[command(subcommand)]
    command: Option<BenchCommand>,
    #[command(flatten)]
    run: BenchRunArgs,
}

#[derive(Debug, Subcommand)]
enum BenchCommand {
    /// Put the folders of a sharded bench (`--shard K/N`, every K once) together into the
    /// folder the one-process bench writes: runs.csv, runs.json, summary.md, bench.svg.
    Merge(BenchMergeArgs),
}

#[derive(Debug, Args)]
struct BenchMergeArgs {
    /// The shards' output folders, in any order.
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// Output folder of the merged bench (created if missing).
    #[arg(long)]
    out: PathBuf,
}

#[derive(Debug, Args)]
struct BenchRunArgs {
    /// Scenario file (as for `lgp plan`).
    #[arg(long, required = true)]
    scenario: Option<PathBuf>,
    /// Runs per mode: seeds first-seed .. first-seed + runs - 1.
    #[arg(long, default_value_t = 100)]
    runs: u64,
    /// First seed of the scenario's randomisation.
    #[arg(long, default_value_t = 1)]
    first_seed: u64,
    /// Modes to run, comma-separated, in this order: `rlgp`, `baseline`.
    #[arg(long, default_value = "rlgp,baseline")]
    modes: String,
    /// A running reach-server: HOST:PORT as it prints it, http://HOST:PORT, or
    /// https://HOST:PORT (TLS; RLGP_TLS_CA names the CA's PEM file); RLGP_TOKEN is sent as its
    /// bearer token. Default: the graph in-process.
    #[arg(long)]
    server: Option<String>,
    /// Solution-library directory for the in-process graph (default: in memory).
    #[arg(long, conflicts_with = "server")]
    db: Option<PathBuf>,
    /// Threads per mode, sharing the one graph. With more than one (and no --fresh-graph),
    /// rlgp results can depend on the order in which the threads repaired the graph.
    #[arg(long, default_value_t = 1)]
    jobs: usize,
    /// Start every rlgp run from the graph as built, with an empty library, so that no run
    /// depends on another: jobs and shards then give the runs of the one-process bench.
    #[arg(long, conflicts_with_all = ["server", "db"])]
    fresh_graph: bool,
    /// Run only shard K of N (0-based, e.g. `$(JOB_COMPLETION_INDEX)/4`): the seeds at
    /// positions K, K+N, K+2N, ...; `lgp bench merge` puts the N folders together. Without
    /// --server it needs --fresh-graph (else each shard would repair a graph of its own).
    #[arg(long, value_name = "K/N")]
    shard: Option<String>,
    /// Continue the bench in --out: run only the seeds it has not finished (runs.jsonl
    /// holds each run as it finishes).
    #[arg(long)]
    resume: bool,
    /// Output folder (created if missing).
    #[arg(long, required = true)]
    out: Option<PathBuf>,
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
    /// A running reach-server: HOST:PORT as it prints it, http://HOST:PORT, or
    /// https://HOST:PORT (TLS; RLGP_TLS_CA names the CA's PEM file); RLGP_TOKEN is sent as its
    /// bearer token. Default: the graph in-process.
    #[arg(long)]
    server: Option<String>,
    /// Solution-library directory for the in-process graph (default: in memory).
    #[arg(long, conflicts_with = "server")]
    db: Option<PathBuf>,
    /// Output folder for plan.json and plan.svg (created if missing).
    #[arg(long, default_value = "plan-out")]
    out: PathBuf,
    /// Keep trying further action sequences for this many seconds and return the verified plan
    /// of least path cost (default: the first verified plan).
    #[arg(long, value_name = "SECONDS")]
    anytime: Option<f64>,
    /// Bound the whole plan to this many seconds; past it the planner stops and plan.json says
    /// `"status": "timeout"` (or returns the best verified plan found by then)
    #[arg(long, value_name = "SECONDS")]
    timeout: Option<f64>,
}

#[derive(Debug, Subcommand)]
enum ScenarioCommand {
    /// Validate a scenario file for some seeds without planning: everything `lgp plan` would
    /// refuse, and a start posture or an object outside the graph's box. Exit 0 when it is
    /// fine, 1 with one line per problem.
    Check(ScenarioCheckArgs),
}

#[derive(Debug, Args)]
struct ScenarioCheckArgs {
    /// The scenario file.
    scenario: PathBuf,
    /// Seeds to check, e.g. `1-10` or `1,3,7` (each places the objects anew).
    #[arg(long, default_value = "1-10")]
    seeds: String,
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

/// Where the planner's reachability answers come from, opened once per command: the graph
/// in-process (one engine shared by every thread) or a running server (one connection per
/// thread, since a [`Grpc`] oracle holds its own runtime).
#[derive(Debug)]
enum ReachSource {
    /// The engine, and what opening it did (e.g. `400 nodes, 3627 edges, built in 35 ms`).
    InProcess(Arc<Engine>, String),
    /// The graph as built, encoded: each oracle gets an engine of its own over a copy of it
    /// and an empty library.
    Fresh {
        ws: Arc<Workspace>,
        graph: Vec<u8>,
        opened: String,
    },
    Server {
        url: String,
        signature: String,
        /// The connection that checked the server, handed to the first taker.
        first: Mutex<Option<Box<Grpc>>>,
    },
}

impl ReachSource {
    /// Connects to `server` (checking that it serves `ws`), or opens the in-process engine
    /// over `db` (default: in memory) and builds its graph unless the store already holds it.
    /// With `fresh`, the graph is built in memory once and every oracle starts from a copy.
    fn open(
        ws: &Arc<Workspace>,
        server: Option<&str>,
        db: Option<&Path>,
        fresh: bool,
    ) -> anyhow::Result<ReachSource> {
        if let Some(url) = server {
            let grpc = Grpc::connect(url, Some(ws.signature()))?;
            return Ok(ReachSource::Server {
                url: url.to_string(),
                signature: ws.signature().to_string(),
                first: Mutex::new(Some(Box::new(grpc))),
            });
        }
        let store: Arc<dyn Store> = match db {
            Some(dir) => Arc::new(SledStore::open(dir)?),
            None => Arc::new(MemoryStore::new()),
        };
        let engine = Engine::open(Arc::clone(ws), store)?;
        let built = std::time::Instant::now();
        let report = engine.build(&mut |_| {})?;
        let opened = if report.samples > 0 {
            let what = format!(
                "{} nodes, {} edges, built in {:.0} ms",
                report.nodes,
                report.edges,
                built.elapsed().as_secs_f64() * 1e3
            );
            progress!("reachability graph: {what}");
            what
        } else {
            format!(
                "{} nodes, {} edges, loaded from the library",
                report.nodes, report.edges
            )
        };
        if fresh {
            let graph = engine
                .store()
                .load_graph(ws.signature())?
                .ok_or_else(|| anyhow::anyhow!("the graph just built was not stored"))?;
            return Ok(ReachSource::Fresh {
                ws: Arc::clone(ws),
                graph,
                opened,
            });
        }
        Ok(ReachSource::InProcess(Arc::new(engine), opened))
    }

    /// An oracle for one thread.
    fn oracle(&self) -> Result<Box<dyn ReachOracle + Send>, OracleError> {
        match self {
            ReachSource::InProcess(engine, _) => Ok(Box::new(InProcess::new(Arc::clone(engine)))),
            ReachSource::Fresh { ws, graph, .. } => {
                let store = MemoryStore::new();
                store
                    .save_graph(ws.signature(), graph)
                    .map_err(|e| OracleError::Service(e.to_string()))?;
                let engine = Engine::open(Arc::clone(ws), Arc::new(store))
                    .map_err(|e| OracleError::Service(e.to_string()))?;
                Ok(Box::new(InProcess::new(Arc::new(engine))))
            }
            ReachSource::Server {
                url,
                signature,
                first,
            } => Ok(server_connection(url, signature, first)?),
        }
    }
}

/// The connection that checked the server, if nobody has taken it yet, or a new one.
fn server_connection(
    url: &str,
    signature: &str,
    first: &Mutex<Option<Box<Grpc>>>,
) -> Result<Box<Grpc>, OracleError> {
    let taken = first
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
        .take();
    match taken {
        Some(grpc) => Ok(grpc),
        None => Ok(Box::new(Grpc::connect(url, Some(signature))?)),
    }
}

/// Seeds from `1-10`, `1,3,7` or a mix; at most 100,000.
fn parse_seeds(text: &str) -> anyhow::Result<Vec<u64>> {
    let bad = || anyhow::anyhow!("--seeds {}: expected e.g. 1-10 or 1,3,7", short(text));
    let mut out = Vec::new();
    for part in text.split(',') {
        let (lo, hi) = match part.split_once('-') {
            Some((a, b)) => (a.trim().parse::<u64>(), b.trim().parse::<u64>()),
            None => (part.trim().parse::<u64>(), part.trim().parse::<u64>()),
        };
        let (lo, hi) = (lo.map_err(|_| bad())?, hi.map_err(|_| bad())?);
        if lo > hi || hi - lo >= 100_000 || out.len() as u64 + (hi - lo) >= 100_000 {
            return Err(bad());
        }
        out.extend(lo..=hi);
    }
    Ok(out)
}

fn scenario_check(a: &ScenarioCheckArgs) -> anyhow::Result<()> {
    let seeds = parse_seeds(&a.seeds)?;
    let report = lgp::check::check_scenario(&a.scenario, &seeds)?;
    let [lo, hi] = report.bounds;
    if report.problems.is_empty() {
        println!(
            "{}: scenario '{}' is fine for seeds {}: {} objects, the start and every object inside the graph's box [{:.2}, {:.2}, {:.2}] .. [{:.2}, {:.2}, {:.2}]",
            a.scenario.display(),
            report.name,
            a.seeds,
            report.objects,
            lo[0],
            lo[1],
            lo[2],
            hi[0],
            hi[1],
            hi[2]
        );
        return Ok(());
    }
    for p in &report.problems {
        eprintln!("{}: {p}", a.scenario.display());
    }
    anyhow::bail!(
        "{}: {} problem(s); `lgp plan` would fail on them",
        a.scenario.display(),
        report.problems.len()
    )
}

/// The parts of a plan.json the verifier reads.
#[derive(Debug, serde::Deserialize)]
struct PlanFile {
    #[serde(default)]
    seed: Option<u64>,
    #[serde(default)]
    scenario: Option<String>,
    actions: Vec<lgp::actions::PlanAction>,
    trajectory: Option<lgp::trajectory::Trajectory>,
}

fn verify_command(a: &VerifyArgs) -> anyhow::Result<()> {
    use anyhow::Context;
    use lgp::task::Task;
    use lgp::verify::{VerifyOptions, verify_plan};

    let text = std::fs::read_to_string(&a.plan)
        .with_context(|| format!("cannot read {}", a.plan.display()))?;
    let file: PlanFile = serde_json::from_str(&text).map_err(|e| {
        anyhow::anyhow!(
            "{}:{}:{}: not a plan: {e}",
            a.plan.display(),
            e.line(),
            e.column()
        )
    })?;
    let Some(traj) = file.trajectory else {
        anyhow::bail!(
            "{} has no trajectory: there is nothing to verify (a plan that failed before its path level)",
            a.plan.display()
        );
    };
    let seed = match (a.seed, file.seed) {
        (Some(s), _) | (None, Some(s)) => s,
        (None, None) => anyhow::bail!("{} gives no seed: pass --seed", a.plan.display()),
    };
    let task = Task::load(&a.scenario, seed)?;
    if let Some(name) = &file.scenario
        && *name != task.name
    {
        anyhow::bail!(
            "{} was planned for scenario '{}', but {} is '{}'",
            a.plan.display(),
            short(name),
            a.scenario.display(),
            task.name
        );
    }
    let report = verify_plan(&task, &file.actions, &traj, &VerifyOptions::default());
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        for issue in &report.issues {
            println!("{issue}");
        }
        if let Some(reason) = report.goal_reason.as_deref().filter(|_| !report.goal_holds) {
            println!("goal: {reason}");
        }
    }
    let verdict = format!(
        "{}: {} actions, {} points, {} states checked, {} issues, goal {}",
        a.plan.display(),
        file.actions.len(),
        traj.points.len(),
        report.checked_states,
        report.issues.len(),
        if report.goal_holds {
            "holds"
        } else {
            "does not hold"
        }
    );
    if report.verified() {
        eprintln!("verified: {verdict}");
        Ok(())
    } else {
        Err(Negative(format!("not verified: {verdict}")).into())
    }
}

/// At most 64 characters of `s` (input echoed in a message).
fn short(s: &str) -> String {
    if s.chars().count() <= 64 {
        s.to_string()
    } else {
        let head: String = s.chars().take(61).collect();
        format!("{head}... ({} characters)", s.chars().count())
    }
}

fn plan_command(a: &PlanArgs) -> anyhow::Result<()> {
    use lgp::plan::plan;
    use lgp::search::Mode;
    use lgp::task::Task;

    let t0 = std::time::Instant::now();
    let mode = if a.mode == "baseline" {
        Mode::Baseline
    } else {
        Mode::Rlgp
    };
    let task = match Task::load(&a.scenario, a.seed) {
        Ok(t) => t,
        Err(e) => {
            // A script reads the outcome from plan.json as for any other plan; the error line
            // and the exit code say it too.
            write_invalid_input(a, mode, &e.to_string());
            return Err(e.into());
        }
    };
    progress!(
        "scenario {} (seed {}): {} objects, goal {}",
        task.name,
        a.seed,
        task.scene.objects.len(),
        task.problem.goal.positive.len()
    );
    let oracle = ReachSource::open(&task.workspace, a.server.as_deref(), a.db.as_deref(), false)?
        .oracle()?;
    let options = plan_options(a, mode)?;
    let result = plan(&task, Some(oracle.as_ref() as &dyn ReachOracle), &options);
    let json_path = write_plan_files(a, &task, &result, mode)?;
    print_outcome(a, &result, t0);
    if result.success {
        Ok(())
    } else {
        Err(Negative(format!(
            "no verified plan ({}): {} says why",
            result.status.as_str(),
            json_path.display()
        ))
        .into())
    }
}

/// The planner's options from `lgp plan`'s flags.
fn plan_options(a: &PlanArgs, mode: lgp::search::Mode) -> anyhow::Result<lgp::plan::PlanOptions> {
    let anytime = match a.anytime {
        None => None,
        Some(s) if s.is_finite() && s > 0.0 => Some(std::time::Duration::from_secs_f64(s)),
        Some(s) => anyhow::bail!("--anytime must be a positive number of seconds, got {s}"),
    };
    let timeout = match a.timeout {
        None => None,
        Some(s) if s.is_finite() && s > 0.0 => Some(std::time::Duration::from_secs_f64(s)),
        Some(s) => anyhow::bail!("--timeout must be a positive number of seconds, got {s}"),
    };
    Ok(lgp::plan::PlanOptions {
        mode,
        anytime,
        timeout,
        ..lgp::plan::PlanOptions::default()
    })
}

/// Writes plan.json, plan.svg and (for a plan with a trajectory) trajectory.csv into `--out`,
/// and says so. Returns plan.json's path.
fn write_plan_files(
    a: &PlanArgs,
    task: &lgp::task::Task,
    result: &lgp::plan::Plan,
    mode: lgp::search::Mode,
) -> anyhow::Result<std::path::PathBuf> {
    use anyhow::Context;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create the output folder {}", a.out.display()))?;
    let json_path = a.out.join("plan.json");
    let mut doc = serde_json::to_value(result)?;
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
        points: vec![lgp::plan::start_configuration(task)],
        phase_starts: vec![0],
        ..Default::default()
    };
    let traj = result.trajectory.as_ref().unwrap_or(&empty);
    let title = format!(
        "{} seed {} ({}): {}",
        task.name,
        a.seed,
        mode.as_str(),
        if result.success { "verified" } else { "failed" }
    );
    lgp_tools::svg::write_plan_svg(&svg_path, &task.scene, traj, result.report.as_ref(), &title)
        .with_context(|| format!("cannot write {}", svg_path.display()))?;
    // The executable trajectory for simulators and scripts (time, then one column per joint).
    let csv_path = a.out.join("trajectory.csv");
    let wrote_csv = match result.trajectory.as_ref().map(lgp::timing::to_csv) {
        Some(Ok(text)) => {
            std::fs::write(&csv_path, text)
                .with_context(|| format!("cannot write {}", csv_path.display()))?;
            true
        }
        _ => {
            // No stale trajectory from an earlier plan in the same folder.
            if csv_path.exists() {
                std::fs::remove_file(&csv_path)
                    .with_context(|| format!("cannot remove {}", csv_path.display()))?;
            }
            false
        }
    };
    if wrote_csv {
        println!(
            "wrote {}, {} and {}",
            json_path.display(),
            svg_path.display(),
            csv_path.display()
        );
    } else {
        println!("wrote {} and {}", json_path.display(), svg_path.display());
    }
    Ok(json_path)
}

/// What the plan is, or why there is none, and its figures, on stdout.
fn print_outcome(a: &PlanArgs, result: &lgp::plan::Plan, t0: std::time::Instant) {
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
        if a.anytime.is_some() {
            let m = &result.metrics;
            println!(
                "anytime: the cheapest of {} verified of {} candidates realised; stopped: {}",
                m.verified_candidates,
                m.candidates_tried,
                match m.stopped {
                    lgp::plan::Stopped::AnytimeBudget => "the time budget was spent".to_string(),
                    lgp::plan::Stopped::MaxCandidates =>
                        format!("all {} candidates allowed were tried", m.candidates_tried),
                    lgp::plan::Stopped::NoMoreSequences =>
                        "the search has no further action sequence".to_string(),
                    other => other.as_str().replace('_', " "),
                }
            );
        }
    } else if let Some(f) = &result.failure {
        println!(
            "no verified plan ({}): {} level{}: {}",
            result.status.as_str(),
            f.level,
            f.action_index
                .map_or_else(String::new, |i| format!(", action {i}")),
            f.reason
        );
    }
    // An in-memory library starts empty: its hits are this run's own questions asked again.
    let library = if a.server.is_some() || a.db.is_some() {
        "from the solution library"
    } else {
        "asked before in this run"
    };
    println!(
        "planning time {:.3} s (total {:.3} s), base path {:.2} m, {} steps, {} heuristic queries ({} {library})",
        result.metrics.planning_time_s,
        t0.elapsed().as_secs_f64(),
        result.metrics.path_length_m,
        result.metrics.steps,
        result.metrics.heuristic_queries,
        result.metrics.library_hits
    );
}

/// plan.json for a request that could not be planned as given (`"status": "invalid_input"`),
/// when the output folder can be written; otherwise nothing (the error line says it all).
fn write_invalid_input(a: &PlanArgs, mode: lgp::search::Mode, reason: &str) {
    let doc = serde_json::json!({
        "status": lgp::plan::PlanStatus::InvalidInput,
        "success": false,
        "mode": mode,
        "scenario": a.scenario.display().to_string(),
        "seed": a.seed,
        "actions": [],
        "trajectory": null,
        "failure": lgp::plan::Failure::new(lgp::plan::FailureLevel::Input, None, reason.to_string()),
    });
    if std::fs::create_dir_all(&a.out).is_ok()
        && let Ok(text) = serde_json::to_string_pretty(&doc)
    {
        let _ = std::fs::write(a.out.join("plan.json"), text);
    }
}

fn bench_command(a: &BenchArgs) -> anyhow::Result<()> {
    match &a.command {
        Some(BenchCommand::Merge(m)) => bench_merge(m),
        None => bench_run(&a.run),
    }
}

fn bench_run(a: &BenchRunArgs) -> anyhow::Result<()> {
    use lgp::plan::PlanOptions;
    use lgp::search::Mode;
    use lgp_tools::bench::{self, BenchConfig, Progress};
    use lgp_tools::shard::{self, FORMAT, JournalWriter, Manifest, Shard};

    // Options first: a typo costs no graph build.
    let (Some(scenario), Some(out)) = (&a.scenario, &a.out) else {
        anyhow::bail!("lgp bench needs --scenario and --out");
    };
    let modes = bench::parse_modes(&a.modes)?;
    let seeds = bench::seeds(a.first_seed, a.runs)?;
    if a.jobs == 0 {
        anyhow::bail!("--jobs must be at least 1 (got 0)");
    }
    let shard = match &a.shard {
        Some(text) => Shard::parse(text)?,
        None => Shard::WHOLE,
    };
    if shard != Shard::WHOLE && a.server.is_none() && !a.fresh_graph {
        anyhow::bail!(
            "--shard {shard} without --server needs --fresh-graph: each shard would otherwise \
             repair a graph of its own, and the merged bench would not be the one-process bench"
        );
    }
    let ws = bench::prepare(scenario, a.first_seed)?;
    // The output folder before the runs, so a bad --out does not waste a bench.
    std::fs::create_dir_all(out)
        .map_err(|e| anyhow::anyhow!("cannot create the output folder {}: {e}", out.display()))?;
    let name = ws.scene().name.clone();
    let mut manifest = Manifest {
        format: FORMAT,
        scenario_file: scenario.display().to_string(),
        scenario: name.clone(),
        signature: ws.signature().to_string(),
        modes: modes.iter().map(|m| m.as_str().to_string()).collect(),
        first_seed: a.first_seed,
        runs: a.runs,
        shard,
        fresh_graph: a.fresh_graph,
        jobs: a.jobs,
        reachability: String::new(),
    };
    let resumed = shard::start(out, &manifest, a.resume)?;
    if resumed.torn {
        tracing::warn!(
            "{}: the last run was cut short when the bench stopped; it runs again",
            out.join(shard::JOURNAL).display()
        );
    }
    let share = shard.share(a.runs);
    progress!(
        "{}",
        bench_start_line(&name, a, share, &seeds, shard, resumed.rows.len())
    );
    // Baseline runs ask the graph nothing: it is opened only for rlgp.
    let source = if modes.contains(&Mode::Rlgp) {
        Some(ReachSource::open(
            &ws,
            a.server.as_deref(),
            a.db.as_deref(),
            a.fresh_graph,
        )?)
    } else {
        None
    };
    manifest.reachability = reachability_text(source.as_ref(), a.db.as_deref());
    shard::write_manifest(out, &manifest)?;
    let journal = Mutex::new(JournalWriter::open(out, resumed.keep)?);
    let config = BenchConfig {
        scenario: scenario.clone(),
        modes: modes.clone(),
        seeds: seeds.clone(),
        jobs: a.jobs,
        plan: PlanOptions::default(),
        shard,
        fresh_graph: a.fresh_graph,
    };

    let bars = ModeBars::new(&modes, share);
    let progress = |p: &Progress| bars.update(p);
    let make = || -> Result<Box<dyn ReachOracle + Send>, String> {
        match &source {
            Some(s) => s.oracle().map_err(|e| e.to_string()),
            None => Err("no reachability graph was opened".to_string()),
        }
    };
    let record = |row: &bench::Row| {
        journal
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .append(row)
    };
    let factory: &bench::OracleFactory<'_> = &make;
    let new_rows = bench::run(
        &config,
        &name,
        source.as_ref().map(|_| factory),
        &resumed.rows,
        &record,
        &progress,
    )?;
    bars.finish();
    if let Some(ReachSource::InProcess(engine, _)) = &source {
        // Keep the repairs of this bench with its library when there is a --db.
        engine.flush()?;
    }
    let mut rows = resumed.rows;
    rows.extend(new_rows);
    shard::sort_rows(&mut rows, &manifest.modes);
    write_bench(out, &manifest, &rows)
}

/// The bench's first progress line: what runs, on which seeds and graph, what is done already.
fn bench_start_line(
    name: &str,
    a: &BenchRunArgs,
    share: u64,
    seeds: &std::ops::Range<u64>,
    shard: lgp_tools::shard::Shard,
    done: usize,
) -> String {
    let shard_text = if shard == lgp_tools::shard::Shard::WHOLE {
        String::new()
    } else {
        format!(", shard {shard}")
    };
    let graph = if a.fresh_graph {
        ", each rlgp run on the graph as built"
    } else {
        ""
    };
    let done = if done == 0 {
        String::new()
    } else {
        format!(", {done} run(s) already done")
    };
    format!(
        "scenario {name}: {share} runs per mode (seeds {}..={}{shard_text}), modes {}, {} job(s){graph}{done}",
        seeds.start,
        seeds.end - 1,
        a.modes,
        a.jobs,
    )
}

/// Where the bench's rlgp runs get their reachability answers, for bench.json and the summary.
fn reachability_text(source: Option<&ReachSource>, db: Option<&Path>) -> String {
    match (source, db) {
        (None, _) => "not used (baseline only)".to_string(),
        (Some(ReachSource::Server { url, .. }), _) => format!("reach-server at {url}"),
        (Some(ReachSource::Fresh { opened, .. }), _) => {
            format!("in-process, each run on a copy of the graph as built ({opened})")
        }
        (Some(ReachSource::InProcess(_, opened)), Some(db)) => {
            format!("in-process, library in {} ({opened})", db.display())
        }
        (Some(ReachSource::InProcess(_, opened)), None) => {
            format!("in-process, in memory ({opened})")
        }
    }
}

/// One progress bar per mode on stderr (hidden when stderr is not a terminal, or with -q).
struct ModeBars {
    bars: Vec<(lgp::search::Mode, indicatif::ProgressBar)>,
    // Draws the bars; kept for as long as they are.
    _multi: indicatif::MultiProgress,
}

impl ModeBars {
    fn new(modes: &[lgp::search::Mode], share: u64) -> ModeBars {
        use std::io::IsTerminal;

        use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
        let shown = std::io::stderr().is_terminal() && !QUIET.load(Ordering::Relaxed);
        let multi = MultiProgress::with_draw_target(if shown {
            ProgressDrawTarget::stderr()
        } else {
            ProgressDrawTarget::hidden()
        });
        let style = ProgressStyle::with_template("{msg:<24} [{bar:30}] {elapsed}")
            .map(|s| s.progress_chars("=> "))
            .unwrap_or_else(|_| ProgressStyle::default_bar());
        let bars = modes
            .iter()
            .map(|&m| {
                let bar = multi.add(ProgressBar::new(share).with_style(style.clone()));
                bar.set_message(format!("{} 0/{share} ok 0", m.as_str()));
                (m, bar)
            })
            .collect();
        ModeBars {
            bars,
            _multi: multi,
        }
    }

    fn update(&self, p: &lgp_tools::bench::Progress) {
        if let Some((_, bar)) = self.bars.iter().find(|(m, _)| *m == p.mode) {
            bar.set_position(p.done);
            bar.set_message(format!(
                "{} {}/{} ok {}",
                p.mode.as_str(),
                p.done,
                p.total,
                p.ok
            ));
            if p.done == p.total {
                bar.finish();
            }
        }
    }

    fn finish(&self) {
        for (_, bar) in &self.bars {
            bar.finish();
        }
    }
}

/// `lgp bench merge`: the shards' runs, checked to make one whole bench, written as it would.
fn bench_merge(a: &BenchMergeArgs) -> anyhow::Result<()> {
    use lgp_tools::shard::{self, JournalWriter};

    let merged = shard::merge(&a.dirs)?;
    std::fs::create_dir_all(&a.out)
        .map_err(|e| anyhow::anyhow!("cannot create the output folder {}: {e}", a.out.display()))?;
    let mut journal = JournalWriter::open(&a.out, 0)?;
    for row in &merged.rows {
        journal.append(row)?;
    }
    shard::write_manifest(&a.out, &merged.manifest)?;
    progress!(
        "merged {} folder(s): {} runs of {} ({})",
        a.dirs.len(),
        merged.rows.len(),
        merged.manifest.scenario,
        merged.manifest.modes.join(", ")
    );
    write_bench(&a.out, &merged.manifest, &merged.rows)
}

/// Writes a bench's runs.csv, runs.json, summary.md and bench.svg and prints its table.
fn write_bench(
    out: &Path,
    manifest: &lgp_tools::shard::Manifest,
    rows: &[lgp_tools::bench::Row],
) -> anyhow::Result<()> {
    use lgp_tools::bench;

    let modes = bench::parse_modes(&manifest.modes.join(","))?;
    let summaries = bench::summarise(rows, &modes);
    let paired = match modes[..] {
        [mode, against] => bench::paired(rows, mode, against),
        _ => None,
    };
    let args: Vec<String> = std::env::args().collect();
    let ctx = bench::SummaryContext {
        scenario_file: manifest.scenario_file.clone(),
        scenario: manifest.scenario.clone(),
        date: bench::utc_timestamp(
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs()),
        ),
        // What `nproc` prints: the processors this process may use.
        nproc: std::thread::available_parallelism().map_or(1, std::num::NonZero::get),
        cpu: cpu_model(),
        reachability: manifest.reachability.clone(),
        seeds: bench::seeds(manifest.first_seed, manifest.runs)?,
        jobs: manifest.jobs,
        shard: manifest.shard,
        fresh_graph: manifest.fresh_graph,
        command: bench::command_line(&args),
        cwd: std::env::current_dir()
            .map(|d| d.display().to_string())
            .unwrap_or_else(|_| ".".to_string()),
    };
    let written = bench::write_outputs(out, rows, &summaries, paired.as_ref(), &ctx)?;
    print!("{}", bench::summary_table(&summaries));
    println!(
        "planning time over all runs (failed ones included); path length and steps over \
         successful runs"
    );
    if let Some(p) = &paired {
        println!("{}", bench::paired_line(p));
    }
    println!(
        "wrote {}, {}, {} and {}",
        written.csv.display(),
        written.json.display(),
        written.summary.display(),
        written.svg.display()
    );
    Ok(())
}

fn graph_command(a: &GraphArgs) -> anyhow::Result<()> {
    use anyhow::Context;
    use lgp::task::Task;
    use lgp_tools::graph_svg::{GraphDiff, QueryTally, graph_svg, query_targets};

    if a.queries == 0 {
        anyhow::bail!("--queries must be at least 1 (got 0)");
    }
    let task = Task::load(&a.scenario, a.seed)?;
    let targets = query_targets(&task.scene, a.queries, a.seed);
    if targets.is_empty() {
        anyhow::bail!(
            "scenario {} has no object or no tray or table to query between",
            task.name
        );
    }
    let source = ReachSource::open(&task.workspace, a.server.as_deref(), None, false)?;
    let mut tally = QueryTally {
        asked: targets.len(),
        ..QueryTally::default()
    };
    let mut count = |answer: Result<(), String>,
                     from: &nalgebra::Point3<f64>,
                     to: &nalgebra::Point3<f64>| match answer {
        Ok(()) => tally.answered += 1,
        Err(e) => {
            tally.failed += 1;
            tracing::debug!("query {from} -> {to} failed: {e}");
        }
    };
    let (before, after) = match &source {
        ReachSource::InProcess(engine, _) => {
            let before = engine.snapshot();
            for (from, to) in &targets {
                count(
                    engine
                        .query_path(from, to)
                        .map(|_| ())
                        .map_err(|e| e.to_string()),
                    from,
                    to,
                );
            }
            (before, engine.snapshot())
        }
        ReachSource::Server {
            url,
            signature,
            first,
        } => {
            let grpc = server_connection(url, signature, first)?;
            let before = grpc.graph()?;
            for (from, to) in &targets {
                count(
                    grpc.waypoints(from, to)
                        .map(|_| ())
                        .map_err(|e| e.to_string()),
                    from,
                    to,
                );
            }
            (before, grpc.graph()?)
        }
        ReachSource::Fresh { .. } => {
            anyhow::bail!("lgp graph draws one graph repaired by its queries, not fresh copies")
        }
    };
    let diff = GraphDiff::between(&before, &after);
    let title = format!(
        "{} (seed {}): reachability graph before and after {} queries",
        task.name, a.seed, tally.asked
    );
    let svg = graph_svg(&task.scene, &before, &after, &tally, &title);
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the output folder {}", dir.display()))?;
    }
    std::fs::write(&a.out, svg).with_context(|| format!("cannot write {}", a.out.display()))?;
    println!(
        "graph {}: before {} nodes {} edges; after {} queries ({} answered, {} failed) {} nodes {} edges, {} nodes and {} edges added, {} edges and {} nodes removed; wrote {}",
        task.name,
        before.nodes.len(),
        before.edges.len(),
        tally.asked,
        tally.answered,
        tally.failed,
        after.nodes.len(),
        after.edges.len(),
        diff.added_nodes.len(),
        diff.added_edges.len(),
        diff.removed_edges.len(),
        diff.removed_nodes.len(),
        a.out.display()
    );
    Ok(())
}

fn import_rai_command(a: &ImportRaiArgs) -> anyhow::Result<()> {
    use anyhow::Context;
    use lgp_rai::{ImportOptions, import_file};

    let name = match &a.name {
        Some(n) => n.clone(),
        None => a
            .file
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
    };
    let options = ImportOptions {
        name,
        robot: a.robot.clone(),
        domain: a.domain.clone(),
        goals: a.goal.clone(),
    };
    let imported = import_file(&a.file, &options)?;
    let to_stdout = a.out.as_os_str() == "-";
    let base = if to_stdout {
        Path::new(".")
    } else {
        a.out
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(Path::new("."))
    };
    if !base.join(&a.robot).exists() {
        eprintln!(
            "warning: robot '{}' does not exist relative to {}; the scenario will not load \
             until it does (see --robot)",
            a.robot,
            base.display()
        );
    }
    let source = a.file.display();
    if to_stdout {
        print!("{}", imported.scenario);
        progress!("imported {source}: {}", imported.summary);
    } else {
        if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create the output folder {}", dir.display()))?;
        }
        std::fs::write(&a.out, &imported.scenario)
            .with_context(|| format!("cannot write {}", a.out.display()))?;
        println!(
            "imported {source}: {}; wrote {}",
            imported.summary,
            a.out.display()
        );
    }
    Ok(())
}

/// The processor's model name from /proc/cpuinfo, when there is one.
fn cpu_model() -> Option<String> {
    let text = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    text.lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split_once(':'))
        .map(|(_, v)| v.trim().to_string())
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => return usage_error(&e),
    };
    QUIET.store(cli.quiet, Ordering::Relaxed);
    {
        use std::io::IsTerminal;
        tracing_subscriber::fmt()
            .with_env_filter(cli.log_filter())
            .with_writer(std::io::stderr)
            // Colour codes only for a terminal, never into a redirected file.
            .with_ansi(std::io::stderr().is_terminal())
            .init();
    }
    let result = match &cli.command {
        Command::Robot(RobotCommand::Inspect(a)) => inspect(a),
        Command::Robot(RobotCommand::Ik(a)) => ik(a),
        Command::Scenario(ScenarioCommand::Check(a)) => scenario_check(a),
        Command::Plan(a) => plan_command(a),
        Command::Verify(a) => verify_command(a),
        Command::Bench(a) => bench_command(a),
        Command::Graph(a) => graph_command(a),
        Command::ImportRai(a) => import_rai_command(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => match e.downcast_ref::<Negative>() {
            Some(n) => {
                eprintln!("{n}");
                ExitCode::from(NEGATIVE)
            }
            None => {
                eprintln!("error: {e:#}");
                ExitCode::from(1)
            }
        },
    }
}

/// Exit code of an answer that is no: no verified plan, a plan not verified.
const NEGATIVE: u8 = 3;

/// A command that ran as asked and whose answer is no (exit code [`NEGATIVE`]): the message is
/// its one line on stderr.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct Negative(String);

/// Help and the version on stdout with exit 0; any other command-line error as one
/// `error: ...` line with exit 1, like every other bad input.
fn usage_error(e: &clap::Error) -> ExitCode {
    use clap::error::ErrorKind;
    match e.kind() {
        ErrorKind::DisplayHelp | ErrorKind::DisplayVersion => {
            // Nothing useful is left to do when stdout is gone.
            let _ = e.print();
            ExitCode::SUCCESS
        }
        _ => {
            // The message is the first paragraph (a list of missing arguments continues it on
            // the next lines); the usage and the tip after it are what --help prints.
            let text = e.render().to_string();
            let first: Vec<&str> = text
                .lines()
                .map(str::trim)
                .skip_while(|l| l.is_empty())
                .take_while(|l| !l.is_empty())
                .collect();
            let first = first.join(" ");
            let first = first.strip_prefix("error: ").unwrap_or(&first);
            eprintln!("error: {first} (lgp --help for usage)");
            ExitCode::from(1)
        }
    }
}
