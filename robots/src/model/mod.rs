//! The immutable robot model: URDF + `robot.toml` folded into a compact kinematic tree.
//!
//! Loading does the following, once:
//! - reads the URDF with urdf-rs and refuses a file with zero links (an unexpanded xacro);
//! - finds the chain from the root link to the end-effector link; its movable joints that are
//!   not listed in `[fixed]` become the planning joints, after the three virtual base joints;
//! - holds every other movable joint at a constant: its `[fixed]` value, or 0 clamped into its
//!   limits. Zero-range revolute joints (`lower == upper`) are fixed at that value. Floating,
//!   planar and spherical joints are held at identity (the virtual base replaces them);
//! - mimic joints follow their leader (`value = multiplier * leader + offset`); a mimic joint
//!   whose leader is a planning joint moves with it (the HSR torso follows `arm_lift_joint`);
//! - collapses every constant joint into fixed link offsets, so FK only multiplies through the
//!   joints that actually move;
//! - builds the collision geometry of each link (see [`crate::collision`]).
//!
//! Joint limits are the URDF's hard `<limit>` values. Continuous chain joints get the bound
//! `[joints] continuous_limits` from robot.toml (default `[-pi, pi]`). The base yaw is not
//! bounded: it wraps, and [`RobotModel::difference`] takes it on the circle.
//!
//! Ignored URDF fields: inertials, visuals, transmissions, gazebo tags, calibration, dynamics,
//! safety-controller soft limits and effort limits. Velocity limits feed the motion limits
//! ([`crate::limits`]), not the geometry.

use std::collections::HashMap;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use serde::Deserialize;

use crate::geometry::{Shape, hash_isometry};
use crate::limits::{LimitsToml, MotionLimits};
use crate::links::LinkGeometry;

pub use crate::{BASE_DOF, BASE_JOINT_NAMES};

mod build;

/// How a configuration variable behaves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// A translation (metres).
    Linear,
    /// A bounded rotation (radians).
    Angular,
    /// An unbounded rotation that wraps (radians); differences are taken on the circle.
    Wrapping,
}

/// Bounds of one configuration variable.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimit {
    /// Lower bound (`-inf` for a wrapping joint).
    pub lower: f64,
    /// Upper bound (`+inf` for a wrapping joint).
    pub upper: f64,
    /// Linear, angular or wrapping.
    pub kind: JointKind,
}

impl JointLimit {
    /// Whether `v` lies within the bounds (with a small tolerance).
    pub fn contains(&self, v: f64) -> bool {
        v >= self.lower - 1e-9 && v <= self.upper + 1e-9
    }
    /// `v` clamped into the bounds.
    pub fn clamp(&self, v: f64) -> f64 {
        v.clamp(self.lower, self.upper)
    }
}

/// Motion of a moving joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Motion {
    Revolute,
    Prismatic,
}

/// A joint whose value depends on `q`; it defines one moving frame.
#[derive(Debug, Clone)]
pub(crate) struct MovingJoint {
    /// URDF joint name.
    pub(crate) name: String,
    /// Index of the parent frame (0 = the base frame).
    pub(crate) parent: usize,
    /// Pose of the joint frame at value 0 in the parent frame.
    pub(crate) parent_from_joint: Isometry3<f64>,
    /// Unit axis in the joint frame.
    pub(crate) axis: Unit<Vector3<f64>>,
    pub(crate) motion: Motion,
    /// Index into `q` of the variable driving this joint.
    pub(crate) var: usize,
    /// value = scale * q[var] + offset (mimic joints; 1 and 0 otherwise).
    pub(crate) scale: f64,
    pub(crate) offset: f64,
    /// Moving joints from the base up to and including this one (indices into `joints`).
    pub(crate) ancestors: Vec<usize>,
}

/// A URDF link placed on a frame of the folded tree.
#[derive(Debug, Clone)]
pub struct LinkInfo {
    /// URDF link name.
    pub name: String,
    /// Frame the link is rigidly attached to (0 = base frame, k = moving joint k - 1).
    pub frame: usize,
    /// Pose of the link in its frame.
    pub frame_from_link: Isometry3<f64>,
    /// Parent link in the URDF tree.
    pub parent: Option<usize>,
}

/// One collision geometry of a link ([`RobotModel::link_shapes`]).
#[derive(Debug, Clone, Copy)]
pub struct LinkShape<'a> {
    /// Link index ([`RobotModel::links`]).
    pub link: usize,
    /// Frame the link rides on.
    pub frame: usize,
    /// Pose of the shape in that frame.
    pub frame_from_geometry: Isometry3<f64>,
    /// The shape.
    pub shape: &'a Shape,
}

/// Options that override robot.toml when loading.
#[derive(Debug, Clone, Default)]
pub struct LoadOptions {
    /// End-effector link, overriding robot.toml's `ee_link`.
    pub ee_link: Option<String>,
}

/// The immutable model of one robot. Share it as `Arc<RobotModel>`; every query takes caller-owned
/// scratch ([`crate::FkState`]).
#[derive(Debug, Clone)]
pub struct RobotModel {
    pub(crate) name: String,
    pub(crate) source: PathBuf,
    pub(crate) joint_names: Vec<String>,
    pub(crate) limits: Vec<JointLimit>,
    pub(crate) joints: Vec<MovingJoint>,
    pub(crate) links: Vec<LinkInfo>,
    pub(crate) ee_link: usize,
    pub(crate) rest: Vec<f64>,
    pub(crate) geometries: Vec<LinkGeometry>,
    pub(crate) self_pairs: Vec<(usize, usize)>,
    pub(crate) fixed_values: Vec<(String, f64)>,
    pub(crate) warnings: Vec<String>,
    pub(crate) motion: MotionLimits,
    pub(crate) hand_links: Vec<usize>,
}

#[derive(Debug, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub(crate) struct RobotToml {
    name: Option<String>,
    pub(crate) urdf: PathBuf,
    ee_link: Option<String>,
    #[serde(default)]
    base: BaseToml,
    #[serde(default)]
    joints: JointsToml,
    #[serde(default)]
    fixed: HashMap<String, f64>,
    #[serde(default)]
    collision: CollisionToml,
    #[serde(default)]
    ik: IkToml,
    #[serde(default)]
    limits: LimitsToml,
    #[serde(default)]
    grasp: GraspToml,
}

/// robot.toml `[grasp]`.
#[derive(Debug, Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct GraspToml {
    /// The links that may touch what the hand grasps (fingers, palm). Default: the links rigidly
    /// attached to the end-effector link's frame.
    hand_links: Option<Vec<String>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct BaseToml {
    #[serde(default = "default_base_range")]
    x: [f64; 2],
    #[serde(default = "default_base_range")]
    y: [f64; 2],
}

fn default_base_range() -> [f64; 2] {
    [-10.0, 10.0]
}

impl Default for BaseToml {
    fn default() -> Self {
        BaseToml {
            x: default_base_range(),
            y: default_base_range(),
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct JointsToml {
    #[serde(default = "default_continuous")]
    continuous_limits: [f64; 2],
}

fn default_continuous() -> [f64; 2] {
    [-PI, PI]
}

impl Default for JointsToml {
    fn default() -> Self {
        JointsToml {
            continuous_limits: default_continuous(),
        }
    }
}

#[derive(Debug, Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct CollisionToml {
    #[serde(default)]
    skip_pairs: Vec<[String; 2]>,
    #[serde(default)]
    mesh_search_path: Vec<PathBuf>,
}

#[derive(Debug, Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct IkToml {
    #[serde(default)]
    rest: HashMap<String, f64>,
}

/// Value of a joint: constant, or affine in one configuration variable.
#[derive(Debug, Clone, Copy)]
enum JointValue {
    Constant(f64),
    Var { var: usize, scale: f64, offset: f64 },
}

fn iso_from_pose(pose: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = *pose.xyz;
    let [r, p, yw] = *pose.rpy;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, p, yw),
    )
}

fn motion_iso(motion: Motion, axis: &Unit<Vector3<f64>>, value: f64) -> Isometry3<f64> {
    match motion {
        Motion::Revolute => Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(axis, value),
        ),
        Motion::Prismatic => Isometry3::from_parts(
            Translation3::from(axis.into_inner() * value),
            UnitQuaternion::identity(),
        ),
    }
}

fn all_finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl RobotModel {
    /// Robot name.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// The file the model was loaded from (robot.toml or URDF).
    pub fn source(&self) -> &Path {
        &self.source
    }
    /// Number of configuration variables (3 base + chain joints).
    pub fn dof(&self) -> usize {
        self.joint_names.len()
    }
    /// Names of the configuration variables, base first.
    pub fn joint_names(&self) -> &[String] {
        &self.joint_names
    }
    /// Bounds of the configuration variables.
    pub fn limits(&self) -> &[JointLimit] {
        &self.limits
    }
    /// The rest posture (base at the origin).
    pub fn rest(&self) -> &[f64] {
        &self.rest
    }
    /// Name of the end-effector link.
    pub fn ee_link_name(&self) -> &str {
        &self.links[self.ee_link].name
    }
    /// All URDF links, in file order.
    pub fn links(&self) -> &[LinkInfo] {
        &self.links
    }
    /// Index of a link by name.
    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l.name == name)
    }
    /// Joints held fixed by robot.toml, with their values.
    pub fn fixed_values(&self) -> &[(String, f64)] {
        &self.fixed_values
    }
    /// Warnings raised while loading (unresolved meshes, replaced floating joints).
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }
    /// Number of collision geometries.
    pub fn geometry_count(&self) -> usize {
        self.geometries.len()
    }
    /// How fast the planning joints and the base may move ([`crate::limits`]).
    pub fn motion_limits(&self) -> &MotionLimits {
        &self.motion
    }

    /// The links that may touch what the hand grasps (robot.toml `[grasp] hand_links`; by
    /// default the links rigidly attached to the end-effector link's frame), as link indices.
    pub fn hand_links(&self) -> &[usize] {
        &self.hand_links
    }

    /// Every collision geometry as declared: its link, the frame it rides on (see
    /// [`crate::FkState::frame`]), its pose in that frame and its shape. For checkers that
    /// build their own collision queries.
    pub fn link_shapes(&self) -> impl Iterator<Item = LinkShape<'_>> + '_ {
        self.geometries.iter().map(|g| LinkShape {
            link: g.link,
            frame: g.frame,
            frame_from_geometry: g.frame_from_geometry,
            shape: &g.shape,
        })
    }

    /// The geometry pairs checked for self-collision, as indices into
    /// [`RobotModel::link_shapes`]: geometries on links that can move relative to each other,
    /// minus parent and child links, robot.toml's `skip_pairs` and the pairs touching at the
    /// rest posture.
    pub fn self_collision_geometry_pairs(&self) -> &[(usize, usize)] {
        &self.self_pairs
    }

    /// Self-collision pairs that are checked, as link-name pairs.
    pub fn self_collision_pairs(&self) -> Vec<(&str, &str)> {
        self.self_pairs
            .iter()
            .map(|&(a, b)| {
                (
                    self.links[self.geometries[a].link].name.as_str(),
                    self.links[self.geometries[b].link].name.as_str(),
                )
            })
            .collect()
    }

    /// Checks a configuration's length and finiteness; `Err` says which entry is wrong.
    pub fn check_configuration(&self, q: &[f64]) -> Result<(), String> {
        if q.len() != self.dof() {
            return Err(format!(
                "configuration has {} values, the robot has {} joints",
                q.len(),
                self.dof()
            ));
        }
        if let Some(i) = q.iter().position(|v| !v.is_finite()) {
            return Err(format!("{} = {} is not finite", self.joint_names[i], q[i]));
        }
        Ok(())
    }

    /// Joints (by name) whose value lies outside its limits, with the value.
    pub fn limit_violations(&self, q: &[f64]) -> Vec<(String, f64, JointLimit)> {
        q.iter()
            .zip(&self.limits)
            .zip(&self.joint_names)
            .filter(|((v, l), _)| !l.contains(**v))
            .map(|((v, l), n)| (n.clone(), *v, *l))
            .collect()
    }

    /// `b - a`, with wrapping joints taken on the circle (result in `(-pi, pi]`).
    pub fn difference(&self, a: &[f64], b: &[f64], out: &mut [f64]) {
        for i in 0..out.len() {
            let d = b[i] - a[i];
            out[i] = if self.limits[i].kind == JointKind::Wrapping {
                wrap_angle(d)
            } else {
                d
            };
        }
    }

    /// Euclidean distance between configurations, wrapping joints on the circle.
    pub fn distance(&self, a: &[f64], b: &[f64]) -> f64 {
        let mut s = 0.0;
        for i in 0..a.len() {
            let d = b[i] - a[i];
            let d = if self.limits[i].kind == JointKind::Wrapping {
                wrap_angle(d)
            } else {
                d
            };
            s += d * d;
        }
        s.sqrt()
    }

    /// Hashes everything that defines the robot's geometry and joint layout (for signatures).
    pub fn hash_into(&self, hasher: &mut blake3::Hasher) {
        hasher.update(b"robot-model-v1");
        hasher.update(self.name.as_bytes());
        for (n, l) in self.joint_names.iter().zip(&self.limits) {
            hasher.update(n.as_bytes());
            hasher.update(&l.lower.to_le_bytes());
            hasher.update(&l.upper.to_le_bytes());
        }
        for j in &self.joints {
            hasher.update(j.name.as_bytes());
            hasher.update(&(j.parent as u64).to_le_bytes());
            hash_isometry(hasher, &j.parent_from_joint);
            for v in j.axis.iter().chain([&j.scale, &j.offset]) {
                hasher.update(&v.to_le_bytes());
            }
            hasher.update(&[j.motion as u8, j.var as u8]);
        }
        hasher.update(self.links[self.ee_link].name.as_bytes());
        hash_isometry(hasher, &self.links[self.ee_link].frame_from_link);
        for g in &self.geometries {
            hasher.update(&(g.frame as u64).to_le_bytes());
            hash_isometry(hasher, &g.frame_from_shape);
            g.shape.hash_into(hasher);
        }
        for (a, b) in &self.self_pairs {
            hasher.update(&(*a as u64).to_le_bytes());
            hasher.update(&(*b as u64).to_le_bytes());
        }
    }

    /// A point in the end-effector frame, for convenience.
    pub fn ee_point(&self) -> Point3<f64> {
        Point3::origin()
    }
}

impl RobotToml {
    /// The settings of a bare URDF: every default, with the end effector when given.
    pub(crate) fn for_urdf(urdf: PathBuf, ee_link: Option<String>) -> RobotToml {
        RobotToml {
            urdf,
            ee_link,
            ..RobotToml::default()
        }
    }

    fn mesh_search(&self) -> &[PathBuf] {
        &self.collision.mesh_search_path
    }
}

/// The hand links of `grasp` as link indices: the named ones, or by default every link on the
/// end-effector link's frame (fixed to it after folding).
fn hand_links(grasp: &GraspToml, links: &[LinkInfo], ee: usize) -> Result<Vec<usize>, String> {
    match &grasp.hand_links {
        Some(names) => {
            if names.is_empty() {
                return Err("is empty: name the fingers and the palm".to_string());
            }
            names
                .iter()
                .map(|n| {
                    links
                        .iter()
                        .position(|l| &l.name == n)
                        .ok_or_else(|| format!("names '{n}', which is not a link of the URDF"))
                })
                .collect()
        }
        None => {
            let frame = links[ee].frame;
            Ok((0..links.len())
                .filter(|&l| links[l].frame == frame)
                .collect())
        }
    }
}

/// Wraps an angle into `(-pi, pi]`.
pub fn wrap_angle(a: f64) -> f64 {
    let mut r = a.rem_euclid(2.0 * PI);
    if r > PI {
        r -= 2.0 * PI;
    }
    r
}

fn ee_candidates(robot: &urdf_rs::Robot) -> Vec<String> {
    let keys = ["tool", "tcp", "ee", "palm", "hand", "gripper"];
    let mut c: Vec<String> = robot
        .links
        .iter()
        .filter(|l| keys.iter().any(|k| l.name.contains(k)))
        .map(|l| l.name.clone())
        .take(12)
        .collect();
    if c.is_empty() {
        c = robot
            .links
            .iter()
            .rev()
            .take(6)
            .map(|l| l.name.clone())
            .collect();
    }
    c
}

pub(crate) fn describe_toml_error(text: &str, e: &toml::de::Error) -> String {
    match e.span() {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let col = before.rsplit('\n').next().map_or(0, |s| s.chars().count()) + 1;
            format!("line {line}, column {col}: {}", e.message())
        }
        None => e.message().to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::RobotError;

    const TWO_LINK: &str = r#"<robot name="two">
      <link name="root"/>
      <link name="a"><collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link>
      <link name="b"/>
      <link name="tool"/>
      <joint name="j1" type="revolute"><parent link="root"/><child link="a"/>
        <origin xyz="0 0 1"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
      <joint name="j2" type="continuous"><parent link="a"/><child link="b"/>
        <origin xyz="1 0 0"/><axis xyz="0 1 0"/></joint>
      <joint name="jt" type="fixed"><parent link="b"/><child link="tool"/><origin xyz="0.5 0 0"/></joint>
    </robot>"#;

    #[test]
    fn base_joints_come_first() {
        let m = RobotModel::from_urdf_str(TWO_LINK, "tool").expect("loads");
        assert_eq!(
            m.joint_names(),
            &["base_x", "base_y", "base_yaw", "j1", "j2"]
        );
        assert_eq!(m.limits()[4].lower, -PI);
        assert_eq!(m.limits()[2].kind, JointKind::Wrapping);
    }

    #[test]
    fn empty_urdf_is_refused() {
        let err =
            RobotModel::from_urdf_str(r#"<robot name="x"></robot>"#, "tool").expect_err("empty");
        assert!(matches!(err, RobotError::EmptyUrdf { .. }), "{err}");
        assert!(err.to_string().contains("xacro"));
    }

    #[test]
    fn unknown_ee_names_candidates() {
        let err = RobotModel::from_urdf_str(TWO_LINK, "hand").expect_err("unknown");
        let msg = err.to_string();
        assert!(msg.contains("'hand'") && msg.contains("tool"), "{msg}");
    }

    #[test]
    fn inverted_limits_are_refused() {
        let bad = TWO_LINK.replace(r#"lower="-1" upper="1""#, r#"lower="1" upper="-1""#);
        let err = RobotModel::from_urdf_str(&bad, "tool").expect_err("inverted");
        let msg = err.to_string();
        assert!(msg.contains("j1") && msg.contains("inverted"), "{msg}");
    }

    #[test]
    fn malformed_xml_is_an_error() {
        let err =
            RobotModel::from_urdf_str("<robot name='x'><link name='a'>", "a").expect_err("bad");
        assert!(matches!(err, RobotError::Urdf { .. }), "{err}");
    }

    #[test]
    fn zero_range_revolute_is_fixed() {
        let z = TWO_LINK.replace(r#"lower="-1" upper="1""#, r#"lower="0.3" upper="0.3""#);
        let m = RobotModel::from_urdf_str(&z, "tool").expect("loads");
        assert_eq!(m.dof(), 4);
    }

    #[test]
    fn wrap_angle_is_in_range() {
        for a in [-10.0, -PI, 0.0, PI, 3.5, 100.0] {
            let w = wrap_angle(a);
            assert!(w > -PI - 1e-12 && w <= PI + 1e-12);
            assert!(
                ((a - w) / (2.0 * PI)).fract().abs() < 1e-9
                    || ((a - w) / (2.0 * PI)).fract().abs() > 1.0 - 1e-9
            );
        }
    }
}
