//! Errors raised while loading robot descriptions.

use std::path::PathBuf;

/// A robot description could not be loaded. Every variant names the file and the element.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RobotError {
    /// The file could not be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// File that failed.
        path: PathBuf,
        /// Underlying I/O error.
        source: std::io::Error,
    },
    /// The URDF is not valid XML or not a valid URDF.
    #[error("{path}: malformed URDF: {message}")]
    Urdf {
        /// URDF file.
        path: PathBuf,
        /// What the parser said.
        message: String,
    },
    /// The URDF parsed to no links at all: usually an unexpanded xacro file.
    #[error(
        "{path}: the URDF has no links; is it an unexpanded .xacro file? Run `xacro` on it first and load the resulting .urdf"
    )]
    EmptyUrdf {
        /// URDF file.
        path: PathBuf,
    },
    /// The robot.toml is not valid TOML or has unknown or ill-typed fields.
    #[error("{path}: {message}")]
    Config {
        /// robot.toml file.
        path: PathBuf,
        /// What is wrong, with the line where known.
        message: String,
    },
    /// The URDF structure is inconsistent (element and problem named in `message`).
    #[error("{path}: {element}: {message}")]
    Invalid {
        /// File with the problem.
        path: PathBuf,
        /// The element, e.g. `joint 'r_elbow_flex_joint'`.
        element: String,
        /// What is wrong.
        message: String,
    },
}
