//! A workspace: one robot in one static world, with the graph parameters built for it, and the
//! signature that scopes everything stored about it.
//!
//! A scenario file is a scene file (see `robots/SCENES.md`) with a few more top-level keys:
//!
//! ```toml
//! robot = "../robots/pr2"     # robot folder or URDF, relative to this file
//! name = "sorting"        # the scene's name
//! # ... [[box]], [[tray]], [[object]], ... as in a scene file
//! [graph]                     # optional; see GraphParams for every key and its default
//! bounds_min = [0.5, -2.0, 0.55]
//! bounds_max = [3.5, 2.0, 1.2]
//! ```
//!
//! Tables the planner reads (`[task]`, `[goal]`, `[planner]`, `[randomise]`, `[start]`,
//! `[[instance]]`) and a top-level
//! `description` are allowed and ignored here.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use robots::{CollisionWorld, LoadOptions, RobotModel, Scene};

use crate::params::GraphParams;

/// Top-level keys of a scenario file that are not part of the scene.
const PLANNER_KEYS: [&str; 7] = [
    "task",
    "goal",
    "planner",
    "randomise",
    "description",
    "start",
    "instance",
];

/// Version of the signature recipe; bump when what goes into it changes.
const SIGNATURE_VERSION: &[u8] = b"rlgp-workspace-v1";

/// Why a workspace could not be set up. Every message names the file and the element.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WorkspaceError {
    /// The scenario file could not be read.
    #[error("cannot read scenario {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The scenario is not valid TOML or a key has the wrong type.
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The scene part of the scenario is not acceptable.
    #[error(transparent)]
    Scene(#[from] robots::scene::SceneError),
    /// The robot could not be loaded.
    #[error("robot '{path}': {source}")]
    Robot {
        /// The robot path as resolved.
        path: PathBuf,
        /// The cause.
        source: robots::RobotError,
    },
    /// A graph parameter is not acceptable.
    #[error("{origin}: {message}")]
    Params {
        /// The file (or "parameters").
        origin: String,
        /// Which parameter and why.
        message: String,
    },
}

/// One robot in one static world, with graph parameters. Immutable and shared.
#[derive(Debug)]
pub struct Workspace {
    model: Arc<RobotModel>,
    scene: Scene,
    world: CollisionWorld,
    params: GraphParams,
    signature: String,
}

impl Workspace {
    /// A workspace from parts. When `params` has empty bounds (all zero), they are derived from
    /// the scene with [`default_bounds`].
    ///
    /// # Errors
    /// [`WorkspaceError::Params`] when a parameter is out of range.
    pub fn new(
        model: Arc<RobotModel>,
        scene: Scene,
        mut params: GraphParams,
    ) -> Result<Workspace, WorkspaceError> {
        if params.bounds_min == [0.0; 3] && params.bounds_max == [0.0; 3] {
            let (lo, hi) = default_bounds(&scene);
            params.bounds_min = lo;
            params.bounds_max = hi;
        }
        params
            .validate()
            .map_err(|message| WorkspaceError::Params {
                origin: format!("scene '{}'", scene.name),
                message,
            })?;
        let world = CollisionWorld::from_scene(&scene);
        let mut hasher = blake3::Hasher::new();
        hasher.update(SIGNATURE_VERSION);
        model.hash_into(&mut hasher);
        scene.hash_static_into(&mut hasher);
        params.hash_into(&mut hasher);
        let signature = hasher.finalize().to_hex().to_string();
        Ok(Workspace {
            model,
            scene,
            world,
            params,
            signature,
        })
    }

    /// Loads a scenario file (robot path resolved relative to the file).
    ///
    /// # Errors
    /// A [`WorkspaceError`] naming the file and what is wrong.
    pub fn load(path: &Path) -> Result<Workspace, WorkspaceError> {
        let text = std::fs::read_to_string(path).map_err(|source| WorkspaceError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let base = path.parent().unwrap_or(Path::new("."));
        Workspace::from_toml_str(&text, base, &path.display().to_string())
    }

    /// Parses a scenario from text; `base` resolves the relative robot path, `origin` names the
    /// text in errors.
    ///
    /// # Errors
    /// A [`WorkspaceError`] naming `origin` and what is wrong.
    pub fn from_toml_str(
        text: &str,
        base: &Path,
        origin: &str,
    ) -> Result<Workspace, WorkspaceError> {
        let parse_err = |message: String| WorkspaceError::Parse {
            path: PathBuf::from(origin),
            message,
        };
        let mut table: toml::Table =
            toml::from_str(text).map_err(|e| parse_err(e.to_string().trim().to_string()))?;
        let robot = match table.remove("robot") {
            Some(toml::Value::String(s)) => s,
            Some(other) => {
                return Err(parse_err(format!(
                    "key 'robot' must be a string (a robot folder or URDF path), found {}",
                    other.type_str()
                )));
            }
            None => {
                return Err(parse_err(
                    "missing key 'robot': the robot folder or URDF, e.g. robot = \"../robots/pr2\""
                        .to_string(),
                ));
            }
        };
        let params = match table.remove("graph") {
            Some(v @ toml::Value::Table(_)) => v
                .try_into::<GraphParams>()
                .map_err(|e| parse_err(format!("[graph]: {}", e.to_string().trim())))?,
            Some(other) => {
                return Err(parse_err(format!(
                    "'graph' must be a table, found {}",
                    other.type_str()
                )));
            }
            None => GraphParams::default(),
        };
        for key in PLANNER_KEYS {
            table.remove(key);
        }
        let scene_text = toml::to_string(&table).map_err(|e| parse_err(e.to_string()))?;
        let scene = Scene::from_toml_str(&scene_text, origin)?;
        let robot_path = base.join(&robot);
        let model = RobotModel::load(&robot_path, &LoadOptions::default()).map_err(|source| {
            WorkspaceError::Robot {
                path: robot_path.clone(),
                source,
            }
        })?;
        Workspace::new(Arc::new(model), scene, params).map_err(|e| match e {
            WorkspaceError::Params { message, .. } => WorkspaceError::Params {
                origin: origin.to_string(),
                message,
            },
            other => other,
        })
    }

    /// The robot.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// The robot, shared.
    pub fn model_arc(&self) -> Arc<RobotModel> {
        Arc::clone(&self.model)
    }

    /// The scene (static world plus the movable objects and regions the planner uses).
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The static world as collision bodies.
    pub fn world(&self) -> &CollisionWorld {
        &self.world
    }

    /// The graph parameters (bounds filled in).
    pub fn params(&self) -> &GraphParams {
        &self.params
    }

    /// Hex blake3 of robot model, joint layout, static world and graph parameters.
    pub fn signature(&self) -> &str {
        &self.signature
    }
}

/// The sampling box used when a scenario gives none: the static bodies' bounding box grown by
/// 0.5 m in x and y (room to drive round a table), and heights 0.3 m to 1.3 m (what a mobile
/// manipulator reaches above a floor). With no bodies at all: x and y in [-1, 1].
pub fn default_bounds(scene: &Scene) -> ([f64; 3], [f64; 3]) {
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for body in scene.static_bodies() {
        let (centre, half) = body.shape.local_aabb();
        let rot = body.world_from_body.rotation.to_rotation_matrix();
        let abs = rot.matrix().abs();
        let extent = abs * half;
        let c = body.world_from_body * centre;
        for i in 0..2 {
            lo[i] = lo[i].min(c[i] - extent[i]);
            hi[i] = hi[i].max(c[i] + extent[i]);
        }
    }
    if !lo[0].is_finite() {
        return ([-1.0, -1.0, 0.3], [1.0, 1.0, 1.3]);
    }
    (
        [lo[0] - 0.5, lo[1] - 0.5, 0.3],
        [hi[0] + 0.5, hi[1] + 0.5, 1.3],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robots_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots")
    }

    const SCENARIO: &str = r#"
robot = "pr2"
name = "one_table"
description = "a table"
[[box]]
name = "table"
kind = "table"
size = [0.8, 1.2, 0.05]
position = [1.5, 0.0, 0.7]
[graph]
n_nodes = 20
[goal]
anything = "the planner's"
"#;

    #[test]
    fn scenario_loads_and_derives_bounds() {
        let ws = Workspace::from_toml_str(SCENARIO, &robots_dir(), "test.toml").unwrap();
        assert_eq!(ws.params().n_nodes, 20);
        assert_eq!(ws.model().dof(), 11);
        let p = ws.params();
        assert!((p.bounds_min[0] - 0.6).abs() < 1e-9, "{:?}", p.bounds_min);
        assert!((p.bounds_max[1] - 1.1).abs() < 1e-9, "{:?}", p.bounds_max);
        assert_eq!(ws.signature().len(), 64);
        assert_eq!(ws.world().len(), 1);
    }

    #[test]
    fn signature_tracks_world_and_params_not_objects() {
        let a = Workspace::from_toml_str(SCENARIO, &robots_dir(), "a").unwrap();
        let moved = SCENARIO.replace("[1.5, 0.0, 0.7]", "[1.6, 0.0, 0.7]");
        let b = Workspace::from_toml_str(&moved, &robots_dir(), "b").unwrap();
        assert_ne!(a.signature(), b.signature());
        let seeded = SCENARIO.replace("n_nodes = 20", "n_nodes = 20\nseed = 9");
        let c = Workspace::from_toml_str(&seeded, &robots_dir(), "c").unwrap();
        assert_ne!(a.signature(), c.signature());
        let with_object = format!(
            "{SCENARIO}\n[[object]]\nname = \"cube\"\nsize = [0.04, 0.04, 0.04]\nposition = [1.5, 0.0, 0.745]\n"
        );
        let d = Workspace::from_toml_str(&with_object, &robots_dir(), "d").unwrap();
        assert_eq!(a.signature(), d.signature());
    }

    #[test]
    fn errors_name_the_problem() {
        let no_robot = SCENARIO.replace("robot = \"pr2\"", "");
        let e = Workspace::from_toml_str(&no_robot, &robots_dir(), "s.toml").unwrap_err();
        assert!(e.to_string().contains("missing key 'robot'"), "{e}");
        let bad_param = SCENARIO.replace("n_nodes = 20", "n_nodes = -3");
        let e = Workspace::from_toml_str(&bad_param, &robots_dir(), "s.toml").unwrap_err();
        assert!(e.to_string().contains("[graph]"), "{e}");
        let bad_robot = SCENARIO.replace("\"pr2\"", "\"nope\"");
        let e = Workspace::from_toml_str(&bad_robot, &robots_dir(), "s.toml").unwrap_err();
        assert!(e.to_string().contains("nope"), "{e}");
        let flipped = SCENARIO.replace(
            "n_nodes = 20",
            "bounds_min = [1.0, 0.0, 0.5]\nbounds_max = [0.0, 1.0, 1.0]",
        );
        let e = Workspace::from_toml_str(&flipped, &robots_dir(), "s.toml").unwrap_err();
        assert!(e.to_string().contains("bounds_min[0]"), "{e}");
    }
}
