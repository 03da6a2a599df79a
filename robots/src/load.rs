//! Loading a robot: `robot.toml` and the URDF read into a [`RobotModel`], then the
//! self-collision pairs that already touch at the rest posture dropped. This is the one place
//! where the model meets its kinematics and collision queries, so that those depend on the
//! model and the model on neither.

use std::path::{Path, PathBuf};

use crate::collision;
use crate::error::RobotError;
use crate::kinematics::FkState;
use crate::model::{LoadOptions, RobotModel, RobotToml, describe_toml_error};

impl RobotModel {
    /// Loads a robot from a robot directory (holding `robot.toml`), a `robot.toml` file, or a bare
    /// URDF file (then `options.ee_link` names the end effector).
    ///
    /// # Errors
    /// [`RobotError`] naming the file, the element and the problem.
    pub fn load(path: &Path, options: &LoadOptions) -> Result<RobotModel, RobotError> {
        let toml_path = if path.is_dir() {
            Some(path.join("robot.toml"))
        } else if path.extension().is_some_and(|e| e == "toml") {
            Some(path.to_path_buf())
        } else {
            None
        };
        match toml_path {
            Some(toml_path) => {
                let text =
                    std::fs::read_to_string(&toml_path).map_err(|source| RobotError::Io {
                        path: toml_path.clone(),
                        source,
                    })?;
                let config: RobotToml = toml::from_str(&text).map_err(|e| RobotError::Config {
                    path: toml_path.clone(),
                    message: describe_toml_error(&text, &e),
                })?;
                let dir = toml_path.parent().unwrap_or(Path::new("."));
                let urdf_path = dir.join(&config.urdf);
                Self::build(&urdf_path, Some(&toml_path), config, options)
            }
            None => {
                let config = RobotToml::for_urdf(path.to_path_buf(), None);
                Self::build(path, None, config, options)
            }
        }
    }

    /// Builds a model from URDF text (for tests and embedded descriptions); `ee_link` is required.
    pub fn from_urdf_str(urdf: &str, ee_link: &str) -> Result<RobotModel, RobotError> {
        let path = PathBuf::from("<string>");
        let robot = urdf_rs::read_from_string(urdf).map_err(|e| RobotError::Urdf {
            path: path.clone(),
            message: e.to_string(),
        })?;
        let config = RobotToml::for_urdf(path.clone(), Some(ee_link.to_string()));
        let mut model = Self::from_parsed(&path, None, robot, config, &LoadOptions::default())?;
        drop_pairs_colliding_at_rest(&mut model);
        Ok(model)
    }

    fn build(
        urdf_path: &Path,
        toml_path: Option<&Path>,
        config: RobotToml,
        options: &LoadOptions,
    ) -> Result<RobotModel, RobotError> {
        let text = std::fs::read_to_string(urdf_path).map_err(|source| RobotError::Io {
            path: urdf_path.to_path_buf(),
            source,
        })?;
        let robot = urdf_rs::read_from_string(&text).map_err(|e| RobotError::Urdf {
            path: urdf_path.to_path_buf(),
            message: e.to_string(),
        })?;
        let mut model = Self::from_parsed(urdf_path, toml_path, robot, config, options)?;
        drop_pairs_colliding_at_rest(&mut model);
        Ok(model)
    }
}

/// Removes self-collision pairs that already touch at the rest posture: with primitive
/// approximations such pairs overlap by construction (the SRDF "default" rule), and checking
/// them would make every configuration invalid.
fn drop_pairs_colliding_at_rest(model: &mut RobotModel) {
    let mut state = FkState::new(model);
    let rest = model.rest.clone();
    state.update(model, &rest);
    let colliding: Vec<(usize, usize)> = model
        .self_pairs
        .iter()
        .copied()
        .filter(|&(a, b)| collision::geometries_intersect(model, &state, a, b))
        .collect();
    for &(a, b) in &colliding {
        let (la, lb) = (
            &model.links[model.geometries[a].link].name,
            &model.links[model.geometries[b].link].name,
        );
        tracing::debug!(
            "self-collision pair {la} / {lb} overlaps at the rest posture: not checked"
        );
    }
    model.self_pairs.retain(|p| !colliding.contains(p));
}
