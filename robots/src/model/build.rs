//! [`RobotModel::from_parsed`]: a parsed URDF and robot.toml become a model, in named steps:
//! the tree indexed and checked, the end effector and the chain to it, robot.toml checked, the
//! planning variables, the constant and mimic joints resolved, the tree folded onto moving
//! frames, the rest posture, the collision geometry and the self-collision pairs, the motion
//! limits and the hand.

use std::collections::{HashMap, HashSet, VecDeque};
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Unit, Vector3};

use super::{
    JointKind, JointLimit, JointValue, LinkInfo, LoadOptions, Motion, MovingJoint, RobotModel,
    RobotToml, all_finite, ee_candidates, hand_links, iso_from_pose, motion_iso,
};
use crate::error::RobotError;
use crate::geometry::Shape;
use crate::links::{self, LinkGeometry};
use crate::{BASE_DOF, BASE_JOINT_NAMES};

/// The two files a problem can be in, for errors that name where.
struct Files<'a> {
    /// The URDF.
    urdf: &'a Path,
    /// robot.toml, or the URDF when there is none.
    config: &'a Path,
}

impl Files<'_> {
    fn in_urdf(&self, element: impl Into<String>, message: impl Into<String>) -> RobotError {
        invalid(self.urdf, element.into(), message.into())
    }
    fn in_config(&self, element: impl Into<String>, message: impl Into<String>) -> RobotError {
        invalid(self.config, element.into(), message.into())
    }
}

fn invalid(path: &Path, element: String, message: String) -> RobotError {
    RobotError::Invalid {
        path: path.to_path_buf(),
        element,
        message,
    }
}

/// The URDF's links and joints by name, each link's parent joint, and the root link.
struct Tree<'r> {
    link_index: HashMap<&'r str, usize>,
    joint_index: HashMap<&'r str, usize>,
    parent_joint: Vec<Option<usize>>,
    root: usize,
}

/// Whether a URDF joint type moves with a limit (revolute, prismatic).
fn limited(joint: &urdf_rs::Joint) -> bool {
    matches!(
        joint.joint_type,
        urdf_rs::JointType::Revolute | urdf_rs::JointType::Prismatic
    )
}

/// Whether a URDF joint type moves at all (revolute, continuous, prismatic).
fn moving(joint: &urdf_rs::Joint) -> bool {
    limited(joint) || joint.joint_type == urdf_rs::JointType::Continuous
}

impl RobotModel {
    /// The model of `robot` (parsed from `urdf_path`) with `config` (read from `toml_path`):
    /// links, joints, limits and link geometry, before [`crate::load`] drops the self-collision
    /// pairs that touch at rest.
    pub(crate) fn from_parsed(
        urdf_path: &Path,
        toml_path: Option<&Path>,
        robot: urdf_rs::Robot,
        config: RobotToml,
        options: &LoadOptions,
    ) -> Result<RobotModel, RobotError> {
        let files = Files {
            urdf: urdf_path,
            config: toml_path.unwrap_or(urdf_path),
        };
        if robot.links.is_empty() {
            return Err(RobotError::EmptyUrdf {
                path: urdf_path.to_path_buf(),
            });
        }
        let tree = index_tree(&files, &robot)?;
        let ee = end_effector(&files, &robot, &tree, &config, options)?;
        let chain = chain_to(&files, &robot, &tree, ee)?;
        check_config(&files, &tree, &config)?;
        let mut warnings = Vec::new();
        let (joint_names, limits, mut values) = planning_variables(&robot, &chain, &config);
        resolve_constants(&files, &robot, &tree, &config, &mut values, &mut warnings)?;
        let (links, joints) = fold_tree(&files, &robot, &tree, &values)?;
        let rest = rest_posture(&files, &config, &joint_names, &limits)?;
        let mut fixed_values: Vec<(String, f64)> =
            config.fixed.iter().map(|(k, v)| (k.clone(), *v)).collect();
        fixed_values.sort_by(|a, b| a.0.cmp(&b.0));
        let geometries =
            link_geometries(&files, toml_path, &robot, &links, &config, &mut warnings)?;
        let self_pairs = self_collision_pairs(&files, &tree, &config, &geometries, &links)?;
        let motion = motion_limits(
            &files,
            &robot,
            &joints,
            &joint_names,
            &config,
            &mut warnings,
        )?;
        let hand_links = hand_links(&config.grasp, &links, ee)
            .map_err(|m| files.in_config("[grasp] hand_links", m))?;
        let name = config.name.clone().unwrap_or_else(|| robot.name.clone());
        let model = RobotModel {
            name,
            source: files.config.to_path_buf(),
            joint_names,
            limits,
            joints,
            links,
            ee_link: ee,
            rest,
            geometries,
            self_pairs,
            fixed_values,
            warnings,
            motion,
            hand_links,
        };
        for w in &model.warnings {
            tracing::warn!("{}: {w}", urdf_path.display());
        }
        Ok(model)
    }
}

/// Indexes links and joints by name and checks each joint (declared once, both links declared,
/// one parent per link, finite origin, limits and axis), then finds the one root link.
fn index_tree<'r>(files: &Files<'_>, robot: &'r urdf_rs::Robot) -> Result<Tree<'r>, RobotError> {
    let mut link_index: HashMap<&str, usize> = HashMap::new();
    for (i, l) in robot.links.iter().enumerate() {
        if link_index.insert(l.name.as_str(), i).is_some() {
            return Err(files.in_urdf(format!("link '{}'", l.name), "declared twice"));
        }
    }
    let mut joint_index: HashMap<&str, usize> = HashMap::new();
    let mut parent_joint: Vec<Option<usize>> = vec![None; robot.links.len()];
    for (j, joint) in robot.joints.iter().enumerate() {
        let element = format!("joint '{}'", joint.name);
        if joint_index.insert(joint.name.as_str(), j).is_some() {
            return Err(files.in_urdf(element, "declared twice"));
        }
        let Some(&child) = link_index.get(joint.child.link.as_str()) else {
            return Err(files.in_urdf(
                element,
                format!("child link '{}' is not declared", joint.child.link),
            ));
        };
        if !link_index.contains_key(joint.parent.link.as_str()) {
            return Err(files.in_urdf(
                element,
                format!("parent link '{}' is not declared", joint.parent.link),
            ));
        }
        if let Some(other) = parent_joint[child] {
            return Err(files.in_urdf(
                element,
                format!(
                    "link '{}' already has parent joint '{}'",
                    joint.child.link, robot.joints[other].name
                ),
            ));
        }
        parent_joint[child] = Some(j);
        check_joint(files, joint, element)?;
    }
    let roots: Vec<usize> = (0..robot.links.len())
        .filter(|&i| parent_joint[i].is_none())
        .collect();
    let root = match roots.as_slice() {
        [r] => *r,
        [] => return Err(files.in_urdf("robot", "the joints form a cycle")),
        many => {
            let names: Vec<&str> = many.iter().map(|&i| robot.links[i].name.as_str()).collect();
            return Err(files.in_urdf(
                "robot",
                format!("more than one root link: {}", names.join(", ")),
            ));
        }
    };
    Ok(Tree {
        link_index,
        joint_index,
        parent_joint,
        root,
    })
}

/// One joint's numbers: a finite origin, limits that are numbers and not inverted, a finite
/// non-zero axis.
fn check_joint(
    files: &Files<'_>,
    joint: &urdf_rs::Joint,
    element: String,
) -> Result<(), RobotError> {
    if !all_finite(&*joint.origin.xyz) || !all_finite(&*joint.origin.rpy) {
        return Err(files.in_urdf(element, "origin has a non-finite number"));
    }
    if limited(joint) && (joint.limit.lower.is_nan() || joint.limit.upper.is_nan()) {
        return Err(files.in_urdf(element, "limit is NaN"));
    }
    if limited(joint) && joint.limit.lower > joint.limit.upper {
        return Err(files.in_urdf(
            element,
            format!(
                "inverted limits: lower {} > upper {}",
                joint.limit.lower, joint.limit.upper
            ),
        ));
    }
    if moving(joint) {
        let a = Vector3::from(*joint.axis.xyz);
        if !all_finite(a.as_slice()) || a.norm() < 1e-9 {
            return Err(files.in_urdf(element, format!("axis {a:?} is zero or not finite")));
        }
    }
    Ok(())
}

/// The end-effector link: `--ee` over robot.toml's `ee_link`; an error lists candidates.
fn end_effector(
    files: &Files<'_>,
    robot: &urdf_rs::Robot,
    tree: &Tree<'_>,
    config: &RobotToml,
    options: &LoadOptions,
) -> Result<usize, RobotError> {
    let ee_name = options
        .ee_link
        .clone()
        .or(config.ee_link.clone())
        .ok_or_else(|| {
            files.in_config(
                "ee_link",
                format!(
                    "no end-effector link given (pass --ee LINK or set ee_link in robot.toml); candidates: {}",
                    ee_candidates(robot).join(", ")
                ),
            )
        })?;
    tree.link_index
        .get(ee_name.as_str())
        .copied()
        .ok_or_else(|| {
            files.in_config(
                "ee_link",
                format!(
                    "link '{ee_name}' is not in the URDF; candidates: {}",
                    ee_candidates(robot).join(", ")
                ),
            )
        })
}

/// The joints from the root to `ee`, root first.
fn chain_to(
    files: &Files<'_>,
    robot: &urdf_rs::Robot,
    tree: &Tree<'_>,
    ee: usize,
) -> Result<Vec<usize>, RobotError> {
    let mut chain = Vec::new();
    let mut l = ee;
    while let Some(j) = tree.parent_joint[l] {
        chain.push(j);
        l = tree.link_index[robot.joints[j].parent.link.as_str()];
        if chain.len() > robot.joints.len() {
            return Err(files.in_urdf("robot", "the joints form a cycle"));
        }
    }
    chain.reverse();
    Ok(chain)
}

/// robot.toml's own numbers: `[fixed]` names URDF joints with finite values; the continuous
/// limits and the base's box are finite and ordered.
fn check_config(files: &Files<'_>, tree: &Tree<'_>, config: &RobotToml) -> Result<(), RobotError> {
    for name in config.fixed.keys() {
        if !tree.joint_index.contains_key(name.as_str()) {
            return Err(files.in_config(format!("fixed.{name}"), "no such joint in the URDF"));
        }
    }
    for (name, v) in &config.fixed {
        if !v.is_finite() {
            return Err(
                files.in_config(format!("fixed.{name}"), format!("value {v} is not finite"))
            );
        }
    }
    let [cl, cu] = config.joints.continuous_limits;
    if !(cl.is_finite() && cu.is_finite() && cl < cu) {
        return Err(files.in_config(
            "joints.continuous_limits",
            format!("must be finite with lower < upper, got [{cl}, {cu}]"),
        ));
    }
    for (axis, [lo, hi]) in [("base.x", config.base.x), ("base.y", config.base.y)] {
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(files.in_config(
                axis,
                format!("must be finite with lower < upper, got [{lo}, {hi}]"),
            ));
        }
    }
    Ok(())
}

/// The planning variables: the virtual base, then each movable chain joint that is not a
/// mimic, not of zero range and not held by `[fixed]`; their names, limits, and each such
/// joint's value as a variable (the other joints are `None` until resolved).
fn planning_variables(
    robot: &urdf_rs::Robot,
    chain: &[usize],
    config: &RobotToml,
) -> (Vec<String>, Vec<JointLimit>, Vec<Option<JointValue>>) {
    let [cl, cu] = config.joints.continuous_limits;
    let mut joint_names: Vec<String> = BASE_JOINT_NAMES.iter().map(|s| s.to_string()).collect();
    let mut limits = vec![
        JointLimit {
            lower: config.base.x[0],
            upper: config.base.x[1],
            kind: JointKind::Linear,
        },
        JointLimit {
            lower: config.base.y[0],
            upper: config.base.y[1],
            kind: JointKind::Linear,
        },
        JointLimit {
            lower: f64::NEG_INFINITY,
            upper: f64::INFINITY,
            kind: JointKind::Wrapping,
        },
    ];
    let mut values: Vec<Option<JointValue>> = vec![None; robot.joints.len()];
    let is_zero_range = |j: &urdf_rs::Joint| {
        j.joint_type == urdf_rs::JointType::Revolute && j.limit.lower == j.limit.upper
    };
    for &j in chain {
        let joint = &robot.joints[j];
        if !moving(joint) || joint.mimic.is_some() || is_zero_range(joint) {
            continue;
        }
        if config.fixed.contains_key(&joint.name) {
            continue;
        }
        let limit = match joint.joint_type {
            urdf_rs::JointType::Continuous => JointLimit {
                lower: cl,
                upper: cu,
                kind: JointKind::Angular,
            },
            urdf_rs::JointType::Prismatic => JointLimit {
                lower: joint.limit.lower,
                upper: joint.limit.upper,
                kind: JointKind::Linear,
            },
            _ => JointLimit {
                lower: joint.limit.lower,
                upper: joint.limit.upper,
                kind: JointKind::Angular,
            },
        };
        values[j] = Some(JointValue::Var {
            var: joint_names.len(),
            scale: 1.0,
            offset: 0.0,
        });
        joint_names.push(joint.name.clone());
        limits.push(limit);
    }
    (joint_names, limits, values)
}

/// Every other joint's value: a constant (`[fixed]`, clamped into its limits, or 0), or a
/// mimic's affine function of its leader; floating and planar joints held at identity, with a
/// warning.
fn resolve_constants(
    files: &Files<'_>,
    robot: &urdf_rs::Robot,
    tree: &Tree<'_>,
    config: &RobotToml,
    values: &mut [Option<JointValue>],
    warnings: &mut Vec<String>,
) -> Result<(), RobotError> {
    for j in 0..robot.joints.len() {
        resolve(j, robot, &tree.joint_index, config, values, 0)
            .map_err(|m| files.in_urdf(format!("joint '{}'", robot.joints[j].name), m))?;
        if matches!(
            robot.joints[j].joint_type,
            urdf_rs::JointType::Floating
                | urdf_rs::JointType::Planar
                | urdf_rs::JointType::Spherical
        ) {
            warnings.push(format!(
                "joint '{}' ({:?}) is held at identity: the virtual base replaces floating and planar joints",
                robot.joints[j].name, robot.joints[j].joint_type
            ));
        }
    }
    Ok(())
}

/// Joint `j`'s value, resolving its mimic leader first (recursively; mimic chains are short).
fn resolve(
    j: usize,
    robot: &urdf_rs::Robot,
    joint_index: &HashMap<&str, usize>,
    config: &RobotToml,
    values: &mut [Option<JointValue>],
    depth: usize,
) -> Result<JointValue, String> {
    if let Some(v) = values[j] {
        return Ok(v);
    }
    let joint = &robot.joints[j];
    if depth > robot.joints.len() {
        return Err("mimic joints form a cycle".into());
    }
    let v = if let Some(m) = &joint.mimic {
        let Some(&leader) = joint_index.get(m.joint.as_str()) else {
            return Err(format!(
                "mimics '{}', which is not a joint of the URDF",
                m.joint
            ));
        };
        let mult = m.multiplier.unwrap_or(1.0);
        let off = m.offset.unwrap_or(0.0);
        if !mult.is_finite() || !off.is_finite() {
            return Err("mimic multiplier or offset is not finite".into());
        }
        match resolve(leader, robot, joint_index, config, values, depth + 1)? {
            JointValue::Constant(c) => JointValue::Constant(mult * c + off),
            JointValue::Var { var, scale, offset } => JointValue::Var {
                var,
                scale: mult * scale,
                offset: mult * offset + off,
            },
        }
    } else {
        match joint.joint_type {
            urdf_rs::JointType::Revolute | urdf_rs::JointType::Prismatic => {
                let c = config.fixed.get(&joint.name).copied().unwrap_or(0.0);
                JointValue::Constant(c.clamp(joint.limit.lower, joint.limit.upper))
            }
            urdf_rs::JointType::Continuous => {
                JointValue::Constant(config.fixed.get(&joint.name).copied().unwrap_or(0.0))
            }
            _ => JointValue::Constant(0.0),
        }
    };
    values[j] = Some(v);
    Ok(v)
}

/// Folds the tree breadth-first from the root (parents first): each link placed on the frame
/// of its nearest moving ancestor joint, constant joints multiplied into the link offsets, and
/// one [`MovingJoint`] per joint driven by a variable.
fn fold_tree(
    files: &Files<'_>,
    robot: &urdf_rs::Robot,
    tree: &Tree<'_>,
    values: &[Option<JointValue>],
) -> Result<(Vec<LinkInfo>, Vec<MovingJoint>), RobotError> {
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); robot.links.len()];
    for (j, joint) in robot.joints.iter().enumerate() {
        children[tree.link_index[joint.parent.link.as_str()]].push(j);
    }
    let root = tree.root;
    let mut links: Vec<Option<LinkInfo>> = vec![None; robot.links.len()];
    links[root] = Some(LinkInfo {
        name: robot.links[root].name.clone(),
        frame: 0,
        frame_from_link: Isometry3::identity(),
        parent: None,
    });
    let mut joints: Vec<MovingJoint> = Vec::new();
    let mut queue = VecDeque::from([root]);
    while let Some(l) = queue.pop_front() {
        let Some(parent_info) = links[l].clone() else {
            continue;
        };
        for &j in &children[l] {
            let joint = &robot.joints[j];
            let child = tree.link_index[joint.child.link.as_str()];
            let origin = parent_info.frame_from_link * iso_from_pose(&joint.origin);
            let motion = match joint.joint_type {
                urdf_rs::JointType::Prismatic => Some(Motion::Prismatic),
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                    Some(Motion::Revolute)
                }
                _ => None,
            };
            let axis = Unit::new_normalize(Vector3::from(*joint.axis.xyz));
            let info = match (motion, values[j]) {
                (Some(motion), Some(JointValue::Var { var, scale, offset })) => {
                    let mut ancestors = if parent_info.frame == 0 {
                        Vec::new()
                    } else {
                        joints[parent_info.frame - 1].ancestors.clone()
                    };
                    ancestors.push(joints.len());
                    joints.push(MovingJoint {
                        name: joint.name.clone(),
                        parent: parent_info.frame,
                        parent_from_joint: origin,
                        axis,
                        motion,
                        var,
                        scale,
                        offset,
                        ancestors,
                    });
                    LinkInfo {
                        name: joint.child.link.clone(),
                        frame: joints.len(),
                        frame_from_link: Isometry3::identity(),
                        parent: Some(l),
                    }
                }
                (Some(motion), Some(JointValue::Constant(c))) => LinkInfo {
                    name: joint.child.link.clone(),
                    frame: parent_info.frame,
                    frame_from_link: origin * motion_iso(motion, &axis, c),
                    parent: Some(l),
                },
                _ => LinkInfo {
                    name: joint.child.link.clone(),
                    frame: parent_info.frame,
                    frame_from_link: origin,
                    parent: Some(l),
                },
            };
            links[child] = Some(info);
            queue.push_back(child);
        }
    }
    let links = links
        .into_iter()
        .enumerate()
        .map(|(i, l)| {
            l.ok_or_else(|| {
                files.in_urdf(
                    format!("link '{}'", robot.links[i].name),
                    "not reachable from the root",
                )
            })
        })
        .collect::<Result<_, _>>()?;
    Ok((links, joints))
}

/// The rest posture: each variable at 0 clamped into its limits (the base at the origin), then
/// robot.toml's `[ik] rest`, which must name planning joints within their limits.
fn rest_posture(
    files: &Files<'_>,
    config: &RobotToml,
    joint_names: &[String],
    limits: &[JointLimit],
) -> Result<Vec<f64>, RobotError> {
    let mut rest: Vec<f64> = limits
        .iter()
        .map(|l| {
            if l.kind == JointKind::Wrapping {
                0.0
            } else {
                l.clamp(0.0)
            }
        })
        .collect();
    rest[0] = 0.0;
    rest[1] = 0.0;
    for (name, v) in &config.ik.rest {
        let Some(i) = joint_names.iter().position(|n| n == name) else {
            return Err(files.in_config(
                format!("ik.rest.{name}"),
                format!(
                    "not a planning joint; planning joints: {}",
                    joint_names[BASE_DOF..].join(", ")
                ),
            ));
        };
        if !limits[i].contains(*v) {
            return Err(files.in_config(
                format!("ik.rest.{name}"),
                format!(
                    "{v} is outside the joint limits [{}, {}]",
                    limits[i].lower, limits[i].upper
                ),
            ));
        }
        rest[i] = *v;
    }
    Ok(rest)
}

/// Every link's collision elements as shapes on their frames; a mesh found nowhere (beside the
/// URDF or on robot.toml's mesh search path) is a warning and no geometry.
fn link_geometries(
    files: &Files<'_>,
    toml_path: Option<&Path>,
    robot: &urdf_rs::Robot,
    links: &[LinkInfo],
    config: &RobotToml,
    warnings: &mut Vec<String>,
) -> Result<Vec<LinkGeometry>, RobotError> {
    let search: Vec<PathBuf> = {
        let base = toml_path
            .and_then(Path::parent)
            .map(Path::to_path_buf)
            .unwrap_or_default();
        config.mesh_search().iter().map(|p| base.join(p)).collect()
    };
    let urdf_dir = files
        .urdf
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default();
    let mut geometries = Vec::new();
    for (li, link) in robot.links.iter().enumerate() {
        for (ci, coll) in link.collision.iter().enumerate() {
            let element = format!("link '{}' collision {}", link.name, ci);
            if !all_finite(&*coll.origin.xyz) || !all_finite(&*coll.origin.rpy) {
                return Err(files.in_urdf(element, "origin has a non-finite number"));
            }
            let shape = match &coll.geometry {
                urdf_rs::Geometry::Box { size } => Shape::Box {
                    half_extents: Vector3::from(**size) * 0.5,
                },
                urdf_rs::Geometry::Cylinder { radius, length } => Shape::Cylinder {
                    radius: *radius,
                    half_length: length * 0.5,
                },
                urdf_rs::Geometry::Capsule { radius, length } => Shape::Capsule {
                    radius: *radius,
                    half_length: length * 0.5,
                },
                urdf_rs::Geometry::Sphere { radius } => Shape::Sphere { radius: *radius },
                urdf_rs::Geometry::Mesh { filename, scale } => {
                    let scale = scale
                        .map(|s| Vector3::from(*s))
                        .unwrap_or(Vector3::repeat(1.0));
                    match links::load_mesh_hull(filename, &urdf_dir, &search, &scale) {
                        Ok(points) => Shape::Convex { points },
                        Err(why) => {
                            warnings.push(format!(
                                "{element}: mesh '{filename}' {why}; the element has no collision geometry"
                            ));
                            continue;
                        }
                    }
                }
            };
            shape
                .validate()
                .map_err(|m| files.in_urdf(element.clone(), m))?;
            let info = &links[li];
            geometries.push(LinkGeometry::new(
                li,
                info.frame,
                info.frame_from_link * iso_from_pose(&coll.origin),
                shape,
            ));
        }
    }
    Ok(geometries)
}

/// The geometry pairs that can collide: on links that move relative to each other, not
/// parent and child (they touch at their joint by construction), not in `skip_pairs`.
fn self_collision_pairs(
    files: &Files<'_>,
    tree: &Tree<'_>,
    config: &RobotToml,
    geometries: &[LinkGeometry],
    links: &[LinkInfo],
) -> Result<Vec<(usize, usize)>, RobotError> {
    let link = |name: &str| {
        tree.link_index.get(name).copied().ok_or_else(|| {
            files.in_config(
                "collision.skip_pairs",
                format!("no link '{name}' in the URDF"),
            )
        })
    };
    let mut skip: HashSet<(usize, usize)> = HashSet::new();
    for [a, b] in &config.collision.skip_pairs {
        let (ia, ib) = (link(a)?, link(b)?);
        skip.insert((ia.min(ib), ia.max(ib)));
    }
    let mut self_pairs = Vec::new();
    for (ga, a) in geometries.iter().enumerate() {
        for (gb, b) in geometries.iter().enumerate().skip(ga + 1) {
            let (la, lb) = (a.link, b.link);
            if la == lb || a.frame == b.frame {
                continue; // rigidly attached: can never move relative to each other
            }
            if links[la].parent == Some(lb) || links[lb].parent == Some(la) {
                continue; // adjacent links touch at their joint by construction
            }
            if skip.contains(&(la.min(lb), la.max(lb))) {
                continue;
            }
            self_pairs.push((ga, gb));
        }
    }
    Ok(self_pairs)
}

/// The motion limits of the planning variables: robot.toml's `[limits]` over the URDF's joint
/// velocities.
fn motion_limits(
    files: &Files<'_>,
    robot: &urdf_rs::Robot,
    joints: &[MovingJoint],
    joint_names: &[String],
    config: &RobotToml,
    warnings: &mut Vec<String>,
) -> Result<crate::limits::MotionLimits, RobotError> {
    let urdf_velocity: HashMap<&str, f64> = robot
        .joints
        .iter()
        .map(|j| (j.name.as_str(), j.limit.velocity))
        .collect();
    let driven: Vec<crate::limits::Driven<'_>> = joints
        .iter()
        .map(|j| crate::limits::Driven {
            name: j.name.as_str(),
            var: j.var,
            scale: j.scale,
            urdf_velocity: urdf_velocity.get(j.name.as_str()).copied().unwrap_or(0.0),
        })
        .collect();
    config
        .limits
        .resolve(joint_names, &driven, warnings)
        .map_err(|m| files.in_config("[limits]", m))
}
