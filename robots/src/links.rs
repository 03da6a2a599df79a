//! What each link is made of for collisions: the URDF `<collision>` elements as parry3d shapes
//! in the link's moving frame, meshes read as convex hulls. The model holds these; the
//! kinematics places them and the collision queries use them (neither of which this module
//! knows of).

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d_f64::shape::SharedShape;

use crate::geometry::Shape;

/// One collision shape rigidly attached to a link.
#[derive(Debug, Clone)]
pub(crate) struct LinkGeometry {
    /// Link index.
    pub(crate) link: usize,
    /// Frame index of the link.
    pub(crate) frame: usize,
    /// Pose of the parry shape in the frame (includes the axis convention fix).
    pub(crate) frame_from_shape: Isometry3<f64>,
    /// Pose of the declared shape in the frame (the URDF `<collision>` origin, folded).
    pub(crate) frame_from_geometry: Isometry3<f64>,
    pub(crate) shape: Shape,
    pub(crate) parry: SharedShape,
}

impl LinkGeometry {
    pub(crate) fn new(
        link: usize,
        frame: usize,
        frame_from_geom: Isometry3<f64>,
        shape: Shape,
    ) -> Self {
        // `validate` was called before, so only a degenerate hull can fail; fall back to its AABB.
        let (parry, local) = shape.to_parry().unwrap_or_else(|| {
            let (c, h) = shape.local_aabb();
            (
                SharedShape::cuboid(h.x.max(1e-4), h.y.max(1e-4), h.z.max(1e-4)),
                Isometry3::translation(c.x, c.y, c.z),
            )
        });
        LinkGeometry {
            link,
            frame,
            frame_from_shape: frame_from_geom * local,
            frame_from_geometry: frame_from_geom,
            shape,
            parry,
        }
    }
}

/// Loads a mesh file and returns its vertices (scaled) for a convex hull.
pub(crate) fn load_mesh_hull(
    filename: &str,
    urdf_dir: &Path,
    search: &[PathBuf],
    scale: &Vector3<f64>,
) -> Result<Vec<Point3<f64>>, String> {
    let mut candidates: Vec<PathBuf> = Vec::new();
    if let Some(rest) = filename.strip_prefix("package://") {
        let after_pkg = rest.split_once('/').map(|(_, r)| r).unwrap_or(rest);
        for dir in search {
            candidates.push(dir.join(rest));
            candidates.push(dir.join(after_pkg));
        }
        if search.is_empty() {
            return Err("is a package:// path and no mesh_search_path is set".into());
        }
    } else if let Some(path) = filename.strip_prefix("file://") {
        candidates.push(PathBuf::from(path));
    } else {
        let p = Path::new(filename);
        candidates.push(if p.is_absolute() {
            p.to_path_buf()
        } else {
            urdf_dir.join(p)
        });
    }
    let Some(found) = candidates.iter().find(|c| c.is_file()) else {
        return Err(format!(
            "was not found (looked in {})",
            join_paths(&candidates)
        ));
    };
    let ext = found
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    if !matches!(ext.as_str(), "stl" | "obj") {
        return Err(format!(
            "has unsupported format '.{ext}' (STL and OBJ are supported)"
        ));
    }
    let loaded = mesh_loader::Loader::default()
        .load(found)
        .map_err(|e| format!("could not be read ({}): {e}", found.display()))?;
    let points: Vec<Point3<f64>> = loaded
        .meshes
        .iter()
        .flat_map(|m| m.vertices.iter())
        .map(|v| {
            Point3::new(
                v[0] as f64 * scale.x,
                v[1] as f64 * scale.y,
                v[2] as f64 * scale.z,
            )
        })
        .filter(|p| p.coords.iter().all(|c| c.is_finite()))
        .collect();
    if points.len() < 4 {
        return Err(format!("has fewer than 4 vertices ({})", found.display()));
    }
    Ok(points)
}

fn join_paths(paths: &[PathBuf]) -> String {
    paths
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}
