//! A planning task: a scenario file's workspace (robot + static world + graph parameters), its
//! movable objects placed by a seeded randomisation, and the symbolic problem (PDDL domain from
//! a file beside the scenario, objects, initial facts and goal generated from the scene).
//!
//! Scenario keys read here (besides the scene and `[graph]`, see `reach_core::workspace`):
//!
//! ```toml
//! [task]
//! domain = "domains/pick_place.pddl"          # relative to the scenario file
//! goal = ["(on block_red tray_red)", "(on block_green tray_green)"]
//! grasp_axis = [1.0, 0.0, 0.0]                # optional: end-effector axis pointing down at
//! grasp_tolerance_deg = 20                    # picks and places (top-down grasps)
//! approach = [0.0, 0.0, -1.0]                 # optional: where that axis points instead
//!                                             # (e.g. [1, 0, 0]: side grasps from -x)
//! touch_travel = 0.05                         # optional: end-effector travel (m) over which
//!                                             # the hand may touch what it grasps or lets go
//!                                             # of (default: the verifier's, 0.05)
//! grasp_depth = 0.05                          # optional, top-down grasps: the hand's point
//!                                             # closes this far below an object's top, or at
//!                                             # its centre when that is higher (default: the
//!                                             # centre)
//! # goal_any = [["(on a tray)"], ["(on b tray)"]]  # instead of `goal`: any one alternative
//!
//! [randomise]                                 # optional
//! objects = ["block_red", "block_green"]      # each placed uniformly in `region` (seeded)
//! region = "blocks_area"                      # a [[region]] of the scene with `on`
//! min_gap = 0.05                              # metres between object footprints (default 0.05)
//!
//! [start]                                     # optional: where the robot starts
//! base = [-1.0, 0.0, 0.0]                     # x, y, yaw (default: the origin, facing +x)
//! joints = { torso_lift_joint = 0.2 }         # joint values replacing the rest posture's
//!
//! [[instance]]                                # optional: fixed instances for given seeds
//! seed = 1                                    # this seed places the objects here instead of
//! poses = { block_red = [0.11, -0.55, -0.52] }  # sampling them: x, y, yaw on their support
//! ```
//!
//! Footprints are rectangles (the object's x-y size, turned by its yaw): a sample is rejected
//! when its footprint comes within `min_gap` of another object's or of a tray on the same
//! support (`min_gap = 0` rejects overlap only).
//!
//! Types in the problem: every scene object is `movable`, every table is `table`, every tray is
//! `tray`. Initial facts: `(on O S)` for each object resting on S, and `(handempty)` when the
//! domain declares it.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};
use reach_core::Workspace;
use robots::scene::BodyKind;
use robots::{IkOptions, IkSolver, Scene};
use serde::Deserialize;

use crate::pddl::{self, Domain, Problem};

/// Height of a placed object's bottom above its support, metres: it rests without touching, so
/// collision checks (where touching counts) do not flag the support.
pub const REST_GAP: f64 = 0.002;

/// Tries per object before the randomisation gives up.
const PLACEMENT_TRIES: usize = 200;

/// Why a task could not be set up.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TaskError {
    /// The scenario file could not be read or parsed.
    #[error("{0}")]
    Scenario(String),
    /// The domain or the generated problem is not valid PDDL.
    #[error(transparent)]
    Pddl(#[from] pddl::PddlError),
    /// The randomisation could not place an object feasibly.
    #[error(
        "seed {seed}: could not place '{object}' in region '{region}' after {tries} tries \
         (each try must be collision-free, {gap} m from other objects, and reachable by IK)"
    )]
    Placement {
        /// Seed.
        seed: u64,
        /// Object.
        object: String,
        /// Region.
        region: String,
        /// Tries made.
        tries: usize,
        /// Required gap.
        gap: f64,
    },
}

#[derive(Debug, Deserialize)]
struct RawTaskFile {
    task: Option<RawTask>,
    randomise: Option<RawRandomise>,
    start: Option<RawStart>,
    #[serde(default)]
    instance: Vec<RawInstance>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStart {
    base: Option<[f64; 3]>,
    #[serde(default)]
    joints: std::collections::BTreeMap<String, f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawInstance {
    seed: u64,
    poses: std::collections::BTreeMap<String, [f64; 3]>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTask {
    domain: String,
    #[serde(default)]
    goal: Vec<String>,
    goal_any: Option<Vec<Vec<String>>>,
    grasp_axis: Option<[f64; 3]>,
    grasp_tolerance_deg: Option<f64>,
    approach: Option<[f64; 3]>,
    touch_travel: Option<f64>,
    grasp_depth: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRandomise {
    objects: Vec<String>,
    region: String,
    min_gap: Option<f64>,
}

/// A task ready to plan.
#[derive(Debug)]
pub struct Task {
    /// Scenario file.
    pub path: PathBuf,
    /// Scenario name (the scene's).
    pub name: String,
    /// Seed of the randomisation.
    pub seed: u64,
    /// Robot + static world + graph parameters (what the reachability graph is built for).
    pub workspace: Arc<Workspace>,
    /// The scene with the objects where this seed put them.
    pub scene: Scene,
    /// `[task] touch_travel`: over how much end-effector travel the hand may touch what it
    /// grasps or lets go of, metres, when the scenario sets it (objects wider than the hand
    /// opens need more than the verifier's default).
    pub touch_travel: Option<f64>,
    /// `[task] grasp_depth`: with top-down grasps, how far below an object's top the hand's
    /// point closes (an object taller than twice this is grasped above its centre, so the palm
    /// stays out of it); `None`: at the centre.
    pub grasp_depth: Option<f64>,
    /// The domain.
    pub domain: Domain,
    /// The problem generated from the scene.
    pub problem: Problem,
    /// End-effector axis (in its own frame) that points straight down at picks and places, with
    /// its tolerance in radians (`[task] grasp_axis`, `grasp_tolerance_deg`, default 20).
    pub grasp: Option<(Vector3<f64>, f64)>,
    /// World direction the grasp axis points in at picks and places (`[task] approach`,
    /// default straight down: top grasps; e.g. `[1, 0, 0]` for side grasps from -x).
    pub approach: nalgebra::Unit<Vector3<f64>>,
    /// The goal's alternatives: any one reached is success (`[task] goal` gives one,
    /// `goal_any` several). `problem.goal` is the first.
    pub goals: Vec<pddl::Goal>,
    /// The robot's start configuration (`[start]`; default: the rest posture at the origin).
    pub start: Vec<f64>,
}

impl Task {
    /// Loads a scenario and instantiates it for `seed`.
    ///
    /// # Errors
    /// [`TaskError`] naming the file and what is wrong.
    pub fn load(path: &Path, seed: u64) -> Result<Task, TaskError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| TaskError::Scenario(format!("cannot read {}: {e}", path.display())))?;
        let origin = path.display().to_string();
        let base = path.parent().unwrap_or(Path::new("."));
        let workspace = Arc::new(
            Workspace::from_toml_str(&text, base, &origin)
                .map_err(|e| TaskError::Scenario(e.to_string()))?,
        );
        let raw: RawTaskFile = toml::from_str(&text)
            .map_err(|e| TaskError::Scenario(format!("{origin}: {}", e.message())))?;
        let Some(task) = raw.task else {
            return Err(TaskError::Scenario(format!(
                "{origin}: no [task] table: a planning scenario names its PDDL domain and goal, \
                 e.g. [task] domain = \"domains/pick_place.pddl\", goal = [\"(on a tray)\"]"
            )));
        };
        let domain = pddl::load_domain(base.join(&task.domain))?;
        crate::actions::check_domain(&domain).map_err(TaskError::Scenario)?;
        let approach = match task.approach {
            None => -Vector3::z_axis(),
            Some(a) => {
                let v = Vector3::from(a);
                if !(v.norm() > 1e-9 && v.iter().all(|x| x.is_finite())) {
                    return Err(TaskError::Scenario(format!(
                        "{origin}: [task].approach must be a non-zero vector, got {a:?}"
                    )));
                }
                nalgebra::Unit::new_normalize(v)
            }
        };
        let grasp = match task.grasp_axis {
            Some(a) => {
                let v = Vector3::from(a);
                if !(v.norm() > 1e-9 && v.iter().all(|x| x.is_finite())) {
                    return Err(TaskError::Scenario(format!(
                        "{origin}: [task].grasp_axis must be a non-zero vector, got {a:?}"
                    )));
                }
                Some((
                    v.normalize(),
                    task.grasp_tolerance_deg.unwrap_or(20.0).to_radians(),
                ))
            }
            None => None,
        };
        if let Some(t) = task.grasp_depth
            && !(t.is_finite() && t > 0.0)
        {
            return Err(TaskError::Scenario(format!(
                "{origin}: [task].grasp_depth must be a positive distance in metres, got {t}"
            )));
        }
        if let Some(t) = task.touch_travel
            && !(t.is_finite() && t >= 0.0)
        {
            return Err(TaskError::Scenario(format!(
                "{origin}: [task].touch_travel must be a distance in metres, 0 or more, got {t}"
            )));
        }
        let start = start_configuration(&workspace, raw.start.as_ref(), &origin)?;
        let mut scene = workspace.scene().clone();
        // Objects rest REST_GAP above their support (the file gives the touching height).
        for o in &mut scene.objects {
            if o.on.is_some() {
                o.world_from_object.translation.vector.z += REST_GAP;
            }
        }
        if let Some(instance) = raw.instance.iter().find(|i| i.seed == seed) {
            place_instance(&mut scene, instance, raw.randomise.as_ref(), &origin)?;
        } else if let Some(r) = &raw.randomise {
            let grasp_at = GraspAt {
                grasp,
                approach,
                depth: task.grasp_depth,
            };
            randomise(&workspace, &mut scene, r, seed, &grasp_at, &origin)?;
        }
        let alternatives = match (&task.goal_any, task.goal.is_empty()) {
            (None, false) => vec![task.goal.clone()],
            (Some(any), true) if !any.is_empty() && any.iter().all(|g| !g.is_empty()) => {
                any.clone()
            }
            (Some(_), false) => {
                return Err(TaskError::Scenario(format!(
                    "{origin}: [task] has both `goal` and `goal_any`: give one (goal_any lists \
                     alternatives, each a list of facts)"
                )));
            }
            _ => {
                return Err(TaskError::Scenario(format!(
                    "{origin}: [task] needs a goal: `goal = [\"(on a tray)\"]`, or alternatives \
                     `goal_any = [[\"(on a tray)\"], [\"(on b tray)\"]]`, none of them empty"
                )));
            }
        };
        let mut problems = Vec::with_capacity(alternatives.len());
        for goal in &alternatives {
            let text = problem_text(&scene, &domain, goal);
            problems.push(pddl::parse_problem(
                &text,
                &format!("{origin} (generated problem)"),
                &domain,
            )?);
        }
        let goals: Vec<pddl::Goal> = problems.iter().map(|p| p.goal.clone()).collect();
        let problem = problems.swap_remove(0);
        Ok(Task {
            touch_travel: task.touch_travel,
            grasp_depth: task.grasp_depth,
            grasp,
            approach,
            goals,
            start,
            path: path.to_path_buf(),
            name: scene.name.clone(),
            seed,
            workspace,
            scene,
            domain,
            problem,
        })
    }
}

/// The start configuration: the rest posture, with `[start]`'s base pose and joint values. It
/// must be within the joint limits and collision-free.
fn start_configuration(
    ws: &Workspace,
    raw: Option<&RawStart>,
    origin: &str,
) -> Result<Vec<f64>, TaskError> {
    let model = ws.model();
    let mut q = model.rest().to_vec();
    for v in q.iter_mut().take(3) {
        *v = 0.0;
    }
    let Some(raw) = raw else {
        return Ok(q);
    };
    if let Some(base) = raw.base {
        if base.iter().any(|v| !v.is_finite()) {
            return Err(TaskError::Scenario(format!(
                "{origin}: [start].base must be three finite numbers (x, y, yaw), got {base:?}"
            )));
        }
        q[..3].copy_from_slice(&base);
    }
    for (name, &value) in &raw.joints {
        let Some(i) = model.joint_names().iter().position(|n| n == name) else {
            return Err(TaskError::Scenario(format!(
                "{origin}: [start].joints names '{name}', which is not a joint of the robot \
                 (its joints: {})",
                model.joint_names().join(", ")
            )));
        };
        if i < 3 {
            return Err(TaskError::Scenario(format!(
                "{origin}: [start].joints: set the base with [start].base, not '{name}'"
            )));
        }
        let limit = model.limits()[i];
        if !value.is_finite() || !limit.contains(value) {
            return Err(TaskError::Scenario(format!(
                "{origin}: [start].joints.{name} = {value} is outside the joint's limits \
                 [{}, {}]",
                limit.lower, limit.upper
            )));
        }
        q[i] = value;
    }
    let mut state = robots::FkState::new(model);
    state.update(model, &q);
    if let Some(pair) = robots::collision::first_collision(model, &mut state, ws.world()) {
        return Err(TaskError::Scenario(format!(
            "{origin}: the robot's start configuration ([start]) collides: {} with {}",
            pair.link, pair.other
        )));
    }
    Ok(q)
}

/// Places the objects of a fixed instance: each at its `(x, y, yaw)`, resting on its support
/// (the object's `on`, else the randomised region's support).
fn place_instance(
    scene: &mut Scene,
    instance: &RawInstance,
    randomise: Option<&RawRandomise>,
    origin: &str,
) -> Result<(), TaskError> {
    let region_support = randomise
        .and_then(|r| scene.regions.iter().find(|g| g.name == r.region))
        .and_then(|g| g.on.clone());
    for (name, &[x, y, yaw]) in &instance.poses {
        if ![x, y, yaw].iter().all(|v| v.is_finite()) {
            return Err(TaskError::Scenario(format!(
                "{origin}: [[instance]] seed {}: the pose of '{name}' must be finite",
                instance.seed
            )));
        }
        let Some(idx) = scene.objects.iter().position(|o| &o.name == name) else {
            return Err(TaskError::Scenario(format!(
                "{origin}: [[instance]] seed {} names '{name}', which is not an [[object]]",
                instance.seed
            )));
        };
        let Some(support) = scene.objects[idx].on.clone().or(region_support.clone()) else {
            return Err(TaskError::Scenario(format!(
                "{origin}: [[instance]] seed {}: '{name}' has no support to rest on",
                instance.seed
            )));
        };
        let top = scene.support_top(&support).ok_or_else(|| {
            TaskError::Scenario(format!(
                "{origin}: '{name}' rests on '{support}', which is not a table or tray"
            ))
        })?;
        let o = &mut scene.objects[idx];
        o.world_from_object = Isometry3::from_parts(
            Translation3::new(x, y, top + 0.5 * o.size.z + REST_GAP),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        );
        o.on = Some(support);
    }
    Ok(())
}

/// An object's or tray's footprint: a rectangle in the x-y plane.
#[derive(Debug, Clone, Copy)]
struct Footprint {
    centre: nalgebra::Vector2<f64>,
    half: nalgebra::Vector2<f64>,
    yaw: f64,
}

impl Footprint {
    fn of(pose: &Isometry3<f64>, size: &Vector3<f64>) -> Footprint {
        let (_, _, yaw) = pose.rotation.euler_angles();
        Footprint {
            centre: pose.translation.vector.xy(),
            half: 0.5 * size.xy(),
            yaw,
        }
    }

    /// Whether the two rectangles, each grown by `gap / 2` on every side, overlap (separating
    /// axis test on the four edge normals).
    fn within(&self, other: &Footprint, gap: f64) -> bool {
        let axes = |yaw: f64| {
            let (s, c) = yaw.sin_cos();
            [nalgebra::Vector2::new(c, s), nalgebra::Vector2::new(-s, c)]
        };
        let (a, b) = (axes(self.yaw), axes(other.yaw));
        let d = other.centre - self.centre;
        let radius = |half: &nalgebra::Vector2<f64>,
                      own: &[nalgebra::Vector2<f64>; 2],
                      n: &nalgebra::Vector2<f64>| {
            half.x * own[0].dot(n).abs() + half.y * own[1].dot(n).abs() + 0.5 * gap
        };
        a.iter()
            .chain(b.iter())
            .all(|n| d.dot(n).abs() < radius(&self.half, &a, n) + radius(&other.half, &b, n))
    }
}

/// The PDDL problem text for a scene.
fn problem_text(scene: &Scene, domain: &Domain, goal: &[String]) -> String {
    let mut objects = String::new();
    let mut init = String::new();
    for o in &scene.objects {
        objects.push_str(&format!("    {} - movable\n", o.name));
        if let Some(s) = &o.on {
            init.push_str(&format!("    (on {} {})\n", o.name, s));
        }
    }
    for b in &scene.bodies {
        if b.kind == BodyKind::Table {
            objects.push_str(&format!("    {} - table\n", b.name));
        }
    }
    for c in &scene.cabinets {
        for p in &c.parts {
            if p.kind == BodyKind::Table {
                objects.push_str(&format!("    {} - table\n", p.name));
            }
        }
    }
    for t in &scene.trays {
        objects.push_str(&format!("    {} - tray\n", t.name));
    }
    if domain.predicate("handempty").is_some() {
        init.push_str("    (handempty)\n");
    }
    format!(
        "(define (problem {name})\n  (:domain {domain})\n  (:objects\n{objects}  )\n  (:init\n{init}  )\n  (:goal (and {goal})))\n",
        name = scene.name,
        domain = domain.name,
        goal = goal.join(" ")
    )
}

/// How the hand grasps: its axis and tolerance, where the axis points, how deep below the top.
struct GraspAt {
    grasp: Option<(Vector3<f64>, f64)>,
    approach: nalgebra::Unit<Vector3<f64>>,
    depth: Option<f64>,
}

/// From an object's centre to where the hand's point closes on it: with top-down grasps and a
/// `depth`, up to `depth` below its top (never below its centre); else nothing.
fn grasp_offset(
    approach: &nalgebra::Unit<Vector3<f64>>,
    depth: Option<f64>,
    half_height: f64,
) -> Vector3<f64> {
    match depth {
        Some(d) if approach.z < -0.9 => Vector3::new(0.0, 0.0, (half_height - d).max(0.0)),
        _ => Vector3::zeros(),
    }
}

impl Task {
    /// From the centre of object `name` to where the hand's point closes on it (`[task]
    /// grasp_depth`); zero for an unknown object.
    pub fn grasp_offset(&self, name: &str) -> Vector3<f64> {
        self.scene
            .objects
            .iter()
            .find(|o| o.name == name)
            .map_or_else(Vector3::zeros, |o| {
                grasp_offset(&self.approach, self.grasp_depth, 0.5 * o.size.z)
            })
    }
}

/// Places each listed object uniformly in the region (seeded), resting on the region's support,
/// apart from the others, collision-free with the static world, and with its grasp point
/// reachable by IK (with the task's grasp alignment, when it has one).
fn randomise(
    ws: &Workspace,
    scene: &mut Scene,
    r: &RawRandomise,
    seed: u64,
    grasp_at: &GraspAt,
    origin: &str,
) -> Result<(), TaskError> {
    let (grasp, approach) = (grasp_at.grasp, grasp_at.approach);
    // The grasp the planner will use (top-down within the tolerance, when the task asks for it).
    let ik_options = IkOptions {
        alignment: grasp.map(|(axis, tolerance)| robots::ik::AxisAlignment {
            ee_axis: nalgebra::Unit::new_normalize(axis),
            world_axis: approach,
            tolerance,
        }),
        ..IkOptions::default()
    };
    let Some(region) = scene.regions.iter().find(|g| g.name == r.region).cloned() else {
        return Err(TaskError::Scenario(format!(
            "{origin}: [randomise].region = '{}' names no [[region]]",
            r.region
        )));
    };
    let Some(support) = region.on.clone() else {
        return Err(TaskError::Scenario(format!(
            "{origin}: region '{}' has no `on`: objects need a support to rest on",
            region.name
        )));
    };
    let top = scene.support_top(&support).ok_or_else(|| {
        TaskError::Scenario(format!(
            "{origin}: region '{}' rests on '{support}', which is not a table or tray",
            region.name
        ))
    })?;
    let gap = r.min_gap.unwrap_or(0.05);
    let mut rng = SmallRng::seed_from_u64(seed);
    let mut solver = IkSolver::new(ws.model(), ws.world());
    // Footprints to keep clear of: the objects not sampled, and the trays on the same support.
    let mut placed: Vec<Footprint> = scene
        .objects
        .iter()
        .filter(|o| !r.objects.contains(&o.name))
        .map(|o| Footprint::of(&o.world_from_object, &o.size))
        .chain(
            scene
                .trays
                .iter()
                .filter(|t| t.on.as_deref() == Some(support.as_str()))
                .map(|t| Footprint::of(&t.world_from_tray, &t.size)),
        )
        .collect();
    for name in &r.objects {
        let Some(idx) = scene.objects.iter().position(|o| &o.name == name) else {
            return Err(TaskError::Scenario(format!(
                "{origin}: [randomise].objects names '{name}', which is not an [[object]]"
            )));
        };
        let size = scene.objects[idx].size;
        let mut done = false;
        for _ in 0..PLACEMENT_TRIES {
            let x = rng.random_range(region.min.x..=region.max.x);
            let y = rng.random_range(region.min.y..=region.max.y);
            let yaw = region.yaw.map_or(0.0, |[lo, hi]| {
                if hi > lo {
                    rng.random_range(lo..=hi)
                } else {
                    lo
                }
            });
            // 2 mm above the top: resting, but not touching (contact would count as collision).
            let centre = Point3::new(x, y, top + 0.5 * size.z + REST_GAP);
            let pose = Isometry3::from_parts(
                Translation3::from(centre.coords),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
            );
            let footprint = Footprint::of(&pose, &size);
            if placed.iter().any(|p| p.within(&footprint, gap)) {
                continue;
            }
            if ws.world().body_containing(&centre, 0.0).is_some() {
                continue;
            }
            let ik_seed = rng.random::<u64>();
            let grasp_point = centre + grasp_offset(&approach, grasp_at.depth, 0.5 * size.z);
            if solver.solve(&grasp_point, &ik_options, ik_seed).is_err() {
                continue;
            }
            let o = &mut scene.objects[idx];
            o.world_from_object = pose;
            o.on = Some(support.clone());
            placed.push(footprint);
            done = true;
            break;
        }
        if !done {
            return Err(TaskError::Placement {
                seed,
                object: name.clone(),
                region: region.name.clone(),
                tries: PLACEMENT_TRIES,
                gap,
            });
        }
    }
    Ok(())
}
