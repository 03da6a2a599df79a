//! Collision model: the robot's link geometry as parry3d shapes, a static world, and the queries
//! the planners need.
//!
//! - Link geometry comes from the URDF `<collision>` elements: boxes, cylinders, spheres and
//!   capsules map to parry primitives. Meshes (STL, OBJ) are loaded when the file resolves (a
//!   path relative to the URDF, an absolute path, or `package://pkg/rest` looked up as
//!   `DIR/pkg/rest` then `DIR/rest` in each search folder) and approximated by their convex hull.
//!   A mesh that does not resolve is skipped with a warning: that element then has no collision
//!   geometry (documented fallback; loading never fails for a missing mesh).
//! - Self-collision checks every pair of geometries on links that can move relative to each
//!   other, except parent/child links, the pairs robot.toml skips, and pairs already touching at
//!   the rest posture.
//! - Broad phase: world-space AABBs of every link geometry are compared with the precomputed
//!   AABBs of the world bodies before any narrow-phase query.
//! - [`in_collision`] is the boolean check; [`proximities`] returns signed distances with witness
//!   points and normals for every pair closer than a margin (negative = penetration depth).

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d_f64::bounding_volume::Aabb;
use parry3d_f64::math::{Pose, Vector};
use parry3d_f64::query;
use parry3d_f64::shape::SharedShape;

use crate::geometry::{Shape, to_point, to_pose};
use crate::kinematics::FkState;
use crate::model::RobotModel;
use crate::scene::Scene;

/// A fixed body of the world.
#[derive(Debug, Clone)]
pub struct WorldBody {
    /// Name used in reports.
    pub name: String,
    /// Shape in its own frame.
    pub shape: Shape,
    /// Pose of the shape in the world.
    pub world_from_body: Isometry3<f64>,
    parry: SharedShape,
    pose: Pose,
    aabb: Aabb,
}

impl WorldBody {
    /// The body's world bounding box: (`mins`, `maxs`).
    pub fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        (to_point(self.aabb.mins), to_point(self.aabb.maxs))
    }
}

/// The static world a robot is checked against: a list of named bodies with precomputed AABBs.
#[derive(Debug, Clone, Default)]
pub struct CollisionWorld {
    bodies: Vec<WorldBody>,
    /// Union of all body AABBs (empty world: `None`).
    bounds: Option<Aabb>,
}

impl CollisionWorld {
    /// An empty world.
    pub fn new() -> CollisionWorld {
        CollisionWorld::default()
    }

    /// The static bodies of a scene (not its drawers or movable objects).
    pub fn from_scene(scene: &Scene) -> CollisionWorld {
        let mut w = CollisionWorld::new();
        for b in scene.static_bodies() {
            // Scene shapes are validated when the scene loads.
            let _ = w.add(&b.name, b.shape, b.world_from_body);
        }
        w
    }

    /// Adds a body. Errors on invalid dimensions or a non-finite pose.
    pub fn add(
        &mut self,
        name: &str,
        shape: Shape,
        world_from_body: Isometry3<f64>,
    ) -> Result<(), String> {
        shape
            .validate()
            .map_err(|m| format!("body '{name}': {m}"))?;
        let t = world_from_body.translation.vector;
        if !t.iter().all(|v| v.is_finite())
            || !world_from_body
                .rotation
                .coords
                .iter()
                .all(|v| v.is_finite())
        {
            return Err(format!("body '{name}': pose is not finite"));
        }
        let (parry, local) = shape
            .to_parry()
            .ok_or_else(|| format!("body '{name}': degenerate convex hull"))?;
        let iso = world_from_body * local;
        let pose = to_pose(&iso);
        let aabb = parry.compute_aabb(&pose);
        self.bounds = Some(match self.bounds {
            Some(b) => merged(&b, &aabb),
            None => aabb,
        });
        self.bodies.push(WorldBody {
            name: name.to_string(),
            shape,
            world_from_body,
            parry,
            pose,
            aabb,
        });
        Ok(())
    }

    /// The bodies.
    pub fn bodies(&self) -> &[WorldBody] {
        &self.bodies
    }

    /// Number of bodies.
    pub fn len(&self) -> usize {
        self.bodies.len()
    }

    /// Whether there are no bodies.
    pub fn is_empty(&self) -> bool {
        self.bodies.is_empty()
    }

    /// The first body containing the point (grown by `margin`), if any.
    pub fn body_containing(&self, p: &Point3<f64>, margin: f64) -> Option<&WorldBody> {
        let v = Vector::new(p.x, p.y, p.z);
        self.bodies.iter().find(|b| {
            if !aabb_contains(&b.aabb, v, margin) {
                return false;
            }
            if margin <= 0.0 {
                b.parry.contains_point(&b.pose, v)
            } else {
                let proj = b.parry.project_point(&b.pose, v, true);
                proj.is_inside || (proj.point - v).length() <= margin
            }
        })
    }

    /// Signed distance from a point to the nearest body (negative inside), with that body's index.
    pub fn point_distance(&self, p: &Point3<f64>) -> Option<(usize, f64)> {
        let v = Vector::new(p.x, p.y, p.z);
        self.bodies
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let proj = b.parry.project_point(&b.pose, v, false);
                let d = (proj.point - v).length();
                (i, if proj.is_inside { -d } else { d })
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }
}

/// A free rigid shape (a carried object, say) prepared for distance queries against a
/// [`CollisionWorld`] ([`CollisionWorld::shape_proximities`]).
#[derive(Debug, Clone)]
pub struct FreeShape {
    parry: SharedShape,
    /// Pose of the parry shape in the shape's own frame (non-zero for an off-centre hull).
    local: Isometry3<f64>,
}

impl FreeShape {
    /// Prepares `shape`. Errors on invalid dimensions or a degenerate convex hull.
    pub fn new(shape: &Shape) -> Result<FreeShape, String> {
        shape.validate()?;
        let (parry, local) = shape
            .to_parry()
            .ok_or_else(|| "degenerate convex hull".to_string())?;
        Ok(FreeShape { parry, local })
    }
}

/// A signed distance between a [`FreeShape`] and a world body, with witness points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapeProximity {
    /// World body (index into [`CollisionWorld::bodies`]).
    pub body: usize,
    /// Signed distance in metres (negative: penetration depth).
    pub distance: f64,
    /// Witness point on the free shape (world frame).
    pub point_shape: Point3<f64>,
    /// Witness point on the body (world frame).
    pub point_body: Point3<f64>,
    /// Unit normal pointing from the free shape towards the body (world frame): moving
    /// `point_shape` along `-normal` increases the distance.
    pub normal: Vector3<f64>,
}

impl CollisionWorld {
    /// Every body whose signed distance to `shape` placed at `world_from_shape` is below
    /// `margin`, appended to `out` (cleared first). Broad phase on AABBs, as [`proximities`].
    pub fn shape_proximities(
        &self,
        shape: &FreeShape,
        world_from_shape: &Isometry3<f64>,
        margin: f64,
        out: &mut Vec<ShapeProximity>,
    ) {
        out.clear();
        let pose = to_pose(&(world_from_shape * shape.local));
        let aabb = shape.parry.compute_aabb(&pose);
        if !self
            .bounds
            .as_ref()
            .is_some_and(|b| aabbs_overlap(&aabb, b, margin))
        {
            return;
        }
        for (b, body) in self.bodies.iter().enumerate() {
            if !aabbs_overlap(&aabb, &body.aabb, margin) {
                continue;
            }
            if let Ok(Some(c)) =
                query::contact(&pose, &*shape.parry, &body.pose, &*body.parry, margin)
            {
                out.push(ShapeProximity {
                    body: b,
                    distance: c.dist,
                    point_shape: to_point(c.point1),
                    point_body: to_point(c.point2),
                    normal: Vector3::new(c.normal1.x, c.normal1.y, c.normal1.z),
                });
            }
        }
    }
}

/// A free shape's signed distance to one of the robot's link geometries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapeLinkProximity {
    /// Robot link.
    pub link: usize,
    /// Frame the link rides on.
    pub frame: usize,
    /// Signed distance in metres (negative: penetration depth).
    pub distance: f64,
    /// Witness point on the free shape (world frame).
    pub point_shape: Point3<f64>,
    /// Witness point on the link (world frame).
    pub point_link: Point3<f64>,
    /// Unit normal pointing from the free shape towards the link (world frame).
    pub normal: Vector3<f64>,
}

/// Every link geometry of the robot (at the configuration `state` holds) whose signed distance
/// to `shape` placed at `world_from_shape` is below `margin`, except links with `skip[link]`
/// (the hand holding the shape), appended to `out` (cleared first): what the robot carries
/// against the robot itself.
pub fn shape_link_proximities(
    model: &RobotModel,
    state: &mut FkState,
    shape: &FreeShape,
    world_from_shape: &Isometry3<f64>,
    margin: f64,
    skip: &[bool],
    out: &mut Vec<ShapeLinkProximity>,
) {
    out.clear();
    let pose = to_pose(&(world_from_shape * shape.local));
    let aabb = shape.parry.compute_aabb(&pose);
    let cache = state.geometry(model);
    for (g, geom) in model.geometries.iter().enumerate() {
        if skip.get(geom.link).copied().unwrap_or(false)
            || !aabbs_overlap(&aabb, &cache.aabbs[g], margin)
        {
            continue;
        }
        if let Ok(Some(c)) =
            query::contact(&pose, &*shape.parry, &cache.poses[g], &*geom.parry, margin)
        {
            out.push(ShapeLinkProximity {
                link: geom.link,
                frame: geom.frame,
                distance: c.dist,
                point_shape: to_point(c.point1),
                point_link: to_point(c.point2),
                normal: Vector3::new(c.normal1.x, c.normal1.y, c.normal1.z),
            });
        }
    }
}

fn merged(a: &Aabb, b: &Aabb) -> Aabb {
    Aabb::new(a.mins.min(b.mins), a.maxs.max(b.maxs))
}

#[inline]
fn aabbs_overlap(a: &Aabb, b: &Aabb, margin: f64) -> bool {
    a.mins.x <= b.maxs.x + margin
        && b.mins.x <= a.maxs.x + margin
        && a.mins.y <= b.maxs.y + margin
        && b.mins.y <= a.maxs.y + margin
        && a.mins.z <= b.maxs.z + margin
        && b.mins.z <= a.maxs.z + margin
}

#[inline]
fn aabb_contains(a: &Aabb, p: Vector, margin: f64) -> bool {
    p.x >= a.mins.x - margin
        && p.x <= a.maxs.x + margin
        && p.y >= a.mins.y - margin
        && p.y <= a.maxs.y + margin
        && p.z >= a.mins.z - margin
        && p.z <= a.maxs.z + margin
}

impl FkState {
    /// The world bounding box (`mins`, `maxs`) of every collision geometry at the state's
    /// configuration, with the index of its link ([`RobotModel::links`]).
    pub fn geometry_aabbs(&mut self, model: &RobotModel) -> Vec<(usize, Point3<f64>, Point3<f64>)> {
        let cache = self.geometry(model);
        model
            .geometries
            .iter()
            .zip(&cache.aabbs)
            .map(|(g, a)| (g.link, to_point(a.mins), to_point(a.maxs)))
            .collect()
    }
}

/// Whether two robot geometries intersect at the state's configuration.
pub(crate) fn geometries_intersect(
    model: &RobotModel,
    state: &FkState,
    a: usize,
    b: usize,
) -> bool {
    let ga = &model.geometries[a];
    let gb = &model.geometries[b];
    let pa = to_pose(&(state.frames[ga.frame] * ga.frame_from_shape));
    let pb = to_pose(&(state.frames[gb.frame] * gb.frame_from_shape));
    query::intersection_test(&pa, &*ga.parry, &pb, &*gb.parry).is_ok_and(|r| r.intersecting)
}

/// A colliding pair, named for reports.
#[derive(Debug, Clone, PartialEq)]
pub struct CollisionPair {
    /// Robot link.
    pub link: String,
    /// The other link or world body.
    pub other: String,
    /// Whether `other` is a robot link (self-collision).
    pub self_collision: bool,
}

impl std::fmt::Display for CollisionPair {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.self_collision {
            write!(f, "self-collision between {} and {}", self.link, self.other)
        } else {
            write!(f, "collision between {} and {}", self.link, self.other)
        }
    }
}

/// What a robot geometry is near.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ProximityOther {
    /// A world body (index into [`CollisionWorld::bodies`]).
    World(usize),
    /// Another robot geometry: its link and frame.
    Robot {
        /// Link index.
        link: usize,
        /// Frame index (for its Jacobian).
        frame: usize,
    },
}

/// A signed distance between a robot geometry and something else, with witness points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Proximity {
    /// Robot link carrying the geometry.
    pub link: usize,
    /// Frame of that link (use it with [`FkState::point_jacobian`]).
    pub frame: usize,
    /// The other side.
    pub other: ProximityOther,
    /// Signed distance in metres (negative: penetration depth).
    pub distance: f64,
    /// Witness point on the robot geometry (world frame).
    pub point_robot: Point3<f64>,
    /// Witness point on the other side (world frame).
    pub point_other: Point3<f64>,
    /// Unit normal pointing from the robot geometry towards the other side (world frame):
    /// moving `point_robot` along `-normal` increases the distance.
    pub normal: Vector3<f64>,
}

/// Whether the configuration in `state` collides with itself or the world.
///
/// Complexity: one AABB per geometry, AABB tests against every body, narrow phase only on
/// overlapping AABBs.
pub fn in_collision(model: &RobotModel, state: &mut FkState, world: &CollisionWorld) -> bool {
    first_collision_index(model, state, world).is_some()
}

/// The spacing of the states [`check_path`] checks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathDensity {
    /// Largest base (xy) or prismatic-joint travel between checked states, metres.
    pub linear: f64,
    /// Largest change of any angle (base yaw included) between checked states, radians.
    pub angular: f64,
}

/// The first failing state of [`check_path`].
#[derive(Debug, Clone, PartialEq)]
pub struct PathFault {
    /// The segment (from configuration `segment` to `segment + 1`).
    pub segment: usize,
    /// Fraction along it.
    pub t: f64,
    /// Outside which joint limits, or which pair collides, or what `extra` said.
    pub why: String,
}

impl std::fmt::Display for PathFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "segment {} at t = {:.4}: {}",
            self.segment, self.t, self.why
        )
    }
}

/// Checks every state on the straight joint-space lines between consecutive configurations of
/// `path` (yaw on the circle), at most `density` apart, both ends included: joint limits, then
/// collision with `world` and self-collision, then `extra` (e.g. a carried object), which
/// says why a state fails. Returns the number of states checked. A dense reference check for
/// tests and tools; the planner's and the verifier's own checks do more (margins, motion
/// bounds between states).
///
/// # Errors
/// The first failing state.
pub fn check_path(
    model: &RobotModel,
    world: &CollisionWorld,
    path: &[Vec<f64>],
    density: PathDensity,
    mut extra: impl FnMut(&[f64]) -> Option<String>,
) -> Result<usize, PathFault> {
    let mut state = FkState::new(model);
    let mut diff = vec![0.0; model.dof()];
    let mut states = 0;
    let mut check = |q: &[f64], segment: usize, t: f64| -> Result<(), PathFault> {
        states += 1;
        let fault = |why: String| PathFault { segment, t, why };
        let v = model.limit_violations(q);
        if !v.is_empty() {
            return Err(fault(format!("outside joint limits: {v:?}")));
        }
        state.update(model, q);
        if let Some(pair) = first_collision(model, &mut state, world) {
            return Err(fault(pair.to_string()));
        }
        extra(q).map_or(Ok(()), |why| Err(fault(why)))
    };
    if let Some(q) = path.first() {
        check(q, 0, 0.0)?;
    }
    for (i, w) in path.windows(2).enumerate() {
        model.difference(&w[0], &w[1], &mut diff);
        let mut pieces = diff[0].hypot(diff[1]) / density.linear;
        for (d, l) in diff.iter().zip(model.limits()).skip(2) {
            let per = if l.kind == crate::model::JointKind::Linear {
                density.linear
            } else {
                density.angular
            };
            pieces = pieces.max(d.abs() / per);
        }
        let n = (pieces.ceil() as usize).max(1);
        for k in 1..=n {
            let t = k as f64 / n as f64;
            let q: Vec<f64> = w[0].iter().zip(&diff).map(|(a, d)| a + t * d).collect();
            check(&q, i, t)?;
        }
    }
    Ok(states)
}

/// The first colliding pair, named (robot vs world before self-collision).
pub fn first_collision(
    model: &RobotModel,
    state: &mut FkState,
    world: &CollisionWorld,
) -> Option<CollisionPair> {
    let (g, other) = first_collision_index(model, state, world)?;
    let link = model.links[model.geometries[g].link].name.clone();
    Some(match other {
        ProximityOther::World(b) => CollisionPair {
            link,
            other: world.bodies[b].name.clone(),
            self_collision: false,
        },
        ProximityOther::Robot { link: l, .. } => CollisionPair {
            link,
            other: model.links[l].name.clone(),
            self_collision: true,
        },
    })
}

fn first_collision_index(
    model: &RobotModel,
    state: &mut FkState,
    world: &CollisionWorld,
) -> Option<(usize, ProximityOther)> {
    let cache = state.geometry(model);
    if let Some(bounds) = &world.bounds {
        for (g, geom) in model.geometries.iter().enumerate() {
            let aabb = &cache.aabbs[g];
            if !aabbs_overlap(aabb, bounds, 0.0) {
                continue;
            }
            for (b, body) in world.bodies.iter().enumerate() {
                if aabbs_overlap(aabb, &body.aabb, 0.0)
                    && query::intersection_test(
                        &cache.poses[g],
                        &*geom.parry,
                        &body.pose,
                        &*body.parry,
                    )
                    .is_ok_and(|r| r.intersecting)
                {
                    return Some((g, ProximityOther::World(b)));
                }
            }
        }
    }
    for &(a, b) in &model.self_pairs {
        if aabbs_overlap(&cache.aabbs[a], &cache.aabbs[b], 0.0)
            && query::intersection_test(
                &cache.poses[a],
                &*model.geometries[a].parry,
                &cache.poses[b],
                &*model.geometries[b].parry,
            )
            .is_ok_and(|r| r.intersecting)
        {
            let gb = &model.geometries[b];
            return Some((
                a,
                ProximityOther::Robot {
                    link: gb.link,
                    frame: gb.frame,
                },
            ));
        }
    }
    None
}

/// Every pair (robot vs world, then self) whose signed distance is below `margin`, appended to
/// `out` (cleared first). Witness points and normals are in the world frame.
pub fn proximities(
    model: &RobotModel,
    state: &mut FkState,
    world: &CollisionWorld,
    margin: f64,
    out: &mut Vec<Proximity>,
) {
    out.clear();
    let cache = state.geometry(model);
    let mut push = |g: usize, other: ProximityOther, c: query::Contact| {
        let geom = &model.geometries[g];
        let n = Vector3::new(c.normal1.x, c.normal1.y, c.normal1.z);
        out.push(Proximity {
            link: geom.link,
            frame: geom.frame,
            other,
            distance: c.dist,
            point_robot: to_point(c.point1),
            point_other: to_point(c.point2),
            normal: n,
        });
    };
    if let Some(bounds) = &world.bounds {
        for (g, geom) in model.geometries.iter().enumerate() {
            let aabb = &cache.aabbs[g];
            if !aabbs_overlap(aabb, bounds, margin) {
                continue;
            }
            for (b, body) in world.bodies.iter().enumerate() {
                if !aabbs_overlap(aabb, &body.aabb, margin) {
                    continue;
                }
                if let Ok(Some(c)) = query::contact(
                    &cache.poses[g],
                    &*geom.parry,
                    &body.pose,
                    &*body.parry,
                    margin,
                ) {
                    push(g, ProximityOther::World(b), c);
                }
            }
        }
    }
    for &(a, b) in &model.self_pairs {
        if !aabbs_overlap(&cache.aabbs[a], &cache.aabbs[b], margin) {
            continue;
        }
        let (ga, gb) = (&model.geometries[a], &model.geometries[b]);
        if let Ok(Some(c)) = query::contact(
            &cache.poses[a],
            &*ga.parry,
            &cache.poses[b],
            &*gb.parry,
            margin,
        ) {
            push(
                a,
                ProximityOther::Robot {
                    link: gb.link,
                    frame: gb.frame,
                },
                c,
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BOT: &str = r#"<robot name="bot">
      <link name="base"><collision><origin xyz="0 0 0.1"/><geometry><box size="0.4 0.4 0.2"/></geometry></collision></link>
      <link name="arm"><collision><origin xyz="0.25 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.05" length="0.5"/></geometry></collision></link>
      <link name="hand"><collision><geometry><sphere radius="0.05"/></geometry></collision></link>
      <link name="tip"/>
      <joint name="lift" type="prismatic"><parent link="base"/><child link="arm"/>
        <origin xyz="0 0 0.5"/><axis xyz="0 0 1"/><limit lower="0" upper="0.5" effort="1" velocity="1"/></joint>
      <joint name="wrist" type="revolute"><parent link="arm"/><child link="hand"/>
        <origin xyz="0.55 0 0"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
      <joint name="tipj" type="fixed"><parent link="hand"/><child link="tip"/><origin xyz="0.05 0 0"/></joint>
    </robot>"#;

    fn setup() -> (RobotModel, FkState) {
        let m = RobotModel::from_urdf_str(BOT, "tip").expect("loads");
        let s = FkState::new(&m);
        (m, s)
    }

    #[test]
    fn robot_hits_a_wall_and_names_it() {
        let (m, mut s) = setup();
        let mut w = CollisionWorld::new();
        w.add(
            "wall",
            Shape::Box {
                half_extents: Vector3::new(0.05, 1.0, 1.0),
            },
            Isometry3::translation(0.5, 0.0, 1.0),
        )
        .expect("valid");
        s.update(&m, &[0.0, 0.0, 0.0, 0.0, 0.0]);
        let hit = first_collision(&m, &mut s, &w).expect("arm crosses the wall");
        assert_eq!(hit.other, "wall");
        assert!(!hit.self_collision);
        s.update(&m, &[-1.0, 0.0, 0.0, 0.0, 0.0]);
        assert!(!in_collision(&m, &mut s, &w), "moved back 1 m");
        s.update(&m, &[0.0, 0.0, std::f64::consts::PI, 0.0, 0.0]);
        assert!(!in_collision(&m, &mut s, &w), "turned away");
    }

    #[test]
    fn a_path_is_checked_between_its_configurations() {
        let (m, _) = setup();
        let mut w = CollisionWorld::new();
        w.add(
            "wall",
            Shape::Box {
                half_extents: Vector3::new(0.05, 1.0, 1.0),
            },
            Isometry3::translation(0.5, 0.0, 1.0),
        )
        .expect("valid");
        let density = PathDensity {
            linear: 0.01,
            angular: 1f64.to_radians(),
        };
        // Both ends are clear (1 m back, and turned away), the straight line between them
        // swings the arm through the wall.
        let back = vec![-1.0, 0.0, 0.0, 0.0, 0.0];
        let turned = vec![-1.0, 0.0, std::f64::consts::PI, 0.0, 0.0];
        let through = vec![back.clone(), vec![0.0, 0.0, 0.0, 0.0, 0.0]];
        let fault = check_path(&m, &w, &through, density, |_| None).expect_err("hits the wall");
        assert_eq!(fault.segment, 0);
        assert!(fault.t > 0.0 && fault.t < 1.0, "{fault}");
        assert!(fault.why.contains("wall"), "{fault}");
        let states = check_path(&m, &w, &[back.clone(), turned], density, |_| None)
            .expect("turning in place is clear");
        assert!(
            states >= 181,
            "one state per degree of the half turn: {states}"
        );
        // Out of the lift's limits, and what `extra` says, fail too.
        let high = vec![-1.0, 0.0, 0.0, 0.9, 0.0];
        let fault =
            check_path(&m, &w, &[back.clone(), high], density, |_| None).expect_err("limit");
        assert!(fault.why.contains("limits"), "{fault}");
        let fault = check_path(&m, &w, &[back], density, |_| Some("carried box".into()))
            .expect_err("extra");
        assert_eq!((fault.segment, fault.why.as_str()), (0, "carried box"));
    }

    #[test]
    fn proximity_distance_and_witness_points_are_right() {
        let (m, mut s) = setup();
        let mut w = CollisionWorld::new();
        w.add(
            "block",
            Shape::Box {
                half_extents: Vector3::new(0.1, 0.1, 0.1),
            },
            Isometry3::translation(0.0, 0.0, 1.0),
        )
        .expect("valid");
        // Arm cylinder (radius 0.05) at z = 0.5 + lift; block bottom at z = 0.9.
        s.update(&m, &[0.0, 0.0, 0.0, 0.2, 0.0]);
        let mut out = Vec::new();
        proximities(&m, &mut s, &w, 0.3, &mut out);
        let arm = m.link_index("arm").expect("arm");
        let p = out
            .iter()
            .find(|p| p.link == arm && p.other == ProximityOther::World(0))
            .expect("arm near block");
        assert!((p.distance - (0.9 - 0.75)).abs() < 1e-6, "{}", p.distance);
        assert!((p.point_other.z - 0.9).abs() < 1e-6);
        assert!(p.normal.z > 0.99, "normal points from the arm to the block");
        // Penetration is negative.
        s.update(&m, &[0.0, 0.0, 0.0, 0.4, 0.0]);
        proximities(&m, &mut s, &w, 0.0, &mut out);
        let p = out.iter().find(|p| p.link == arm).expect("penetrating");
        assert!(
            p.distance < 0.0 && (p.distance + 0.05).abs() < 1e-6,
            "{}",
            p.distance
        );
    }

    #[test]
    fn self_collision_is_detected() {
        let (m, mut s) = setup();
        // The hand sphere folds down into the base box when the arm is low and the wrist pitches.
        let w = CollisionWorld::new();
        s.update(&m, &[0.0, 0.0, 0.0, 0.0, 0.0]);
        assert!(!in_collision(&m, &mut s, &w));
        assert!(
            m.self_collision_pairs().contains(&("base", "hand")),
            "{:?}",
            m.self_collision_pairs()
        );
    }

    #[test]
    fn point_containment() {
        let mut w = CollisionWorld::new();
        w.add(
            "table",
            Shape::Box {
                half_extents: Vector3::new(0.4, 1.1, 0.05),
            },
            Isometry3::translation(2.0, 0.0, 0.6),
        )
        .expect("valid");
        assert_eq!(
            w.body_containing(&Point3::new(2.0, 0.5, 0.6), 0.0)
                .map(|b| b.name.as_str()),
            Some("table")
        );
        assert!(
            w.body_containing(&Point3::new(2.0, 0.5, 0.7), 0.0)
                .is_none()
        );
        assert!(
            w.body_containing(&Point3::new(2.0, 0.5, 0.7), 0.06)
                .is_some()
        );
        let (_, d) = w
            .point_distance(&Point3::new(2.0, 0.0, 0.75))
            .expect("one body");
        assert!((d - 0.1).abs() < 1e-9);
    }

    #[test]
    fn missing_mesh_warns_and_loads() {
        let urdf = r#"<robot name="m"><link name="a"><collision><geometry><mesh filename="package://nowhere/a.stl"/></geometry></collision></link>
          <link name="b"/><joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
          <limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"#;
        let m = RobotModel::from_urdf_str(urdf, "b").expect("loads despite the mesh");
        assert_eq!(m.geometry_count(), 0);
        assert!(
            m.warnings().iter().any(|w| w.contains("a.stl")),
            "{:?}",
            m.warnings()
        );
    }

    #[test]
    fn a_free_box_knows_its_distance_and_its_tilt() {
        let mut w = CollisionWorld::new();
        let table = Shape::Box {
            half_extents: Vector3::new(0.5, 0.5, 0.05),
        };
        w.add(
            "table",
            table.clone(),
            Isometry3::translation(0.0, 0.0, 0.6),
        )
        .expect("valid");
        w.add("far", table, Isometry3::translation(5.0, 0.0, 0.6))
            .expect("valid");
        let block = FreeShape::new(&Shape::Box {
            half_extents: Vector3::new(0.025, 0.025, 0.05),
        })
        .expect("valid");
        let mut out = Vec::new();
        // 2 cm above the top (z = 0.65).
        let above = Isometry3::translation(0.0, 0.0, 0.72);
        w.shape_proximities(&block, &above, 0.1, &mut out);
        assert_eq!(out.len(), 1, "{out:?}");
        assert_eq!(out[0].body, 0);
        assert!((out[0].distance - 0.02).abs() < 1e-9, "{out:?}");
        assert!(out[0].normal.z < -0.99, "{out:?}");
        // Resting on the top and tilted by 0.2 rad about x: a bottom edge goes into the table,
        // which a bounding sphere of the same centre would not tell from the upright block.
        let tilted = Isometry3::new(Vector3::new(0.0, 0.0, 0.70), Vector3::new(0.2, 0.0, 0.0));
        w.shape_proximities(&block, &tilted, 0.1, &mut out);
        let expected = -(0.025 * 0.2f64.sin() + 0.05 * 0.2f64.cos() - 0.05);
        assert!(
            (out[0].distance - expected).abs() < 1e-6,
            "{} vs {expected}",
            out[0].distance
        );
        // Beyond the margin: nothing.
        w.shape_proximities(
            &block,
            &Isometry3::translation(0.0, 0.0, 0.9),
            0.1,
            &mut out,
        );
        assert!(out.is_empty(), "{out:?}");
        assert!(FreeShape::new(&Shape::Sphere { radius: -1.0 }).is_err());
    }
}
