//! The verifier's own collision geometry: shapes at world poses with their bounding boxes, the
//! robot's link geometries placed by forward kinematics, and the queries on them (parry's
//! intersection test, then its contact query for the depth). Nothing here is shared with the
//! planner's collision model.

use nalgebra::{Isometry3, Point3};
use parry3d_f64::bounding_volume::Aabb;
use parry3d_f64::math::Pose;
use parry3d_f64::query;
use parry3d_f64::shape::SharedShape;
use robots::geometry::to_pose;
use robots::{FkState, RobotModel, Shape};

/// A shape at a world pose.
#[derive(Clone)]
pub(super) struct Solid {
    /// What it is (a body, an object, a drawer part).
    pub(super) name: String,
    /// The declared shape.
    pub(super) shape: Shape,
    parry: SharedShape,
    /// Pose of the parry shape in the declared shape's frame.
    local: Isometry3<f64>,
    /// World pose of the declared shape.
    pub(super) pose: Isometry3<f64>,
    placed: Pose,
    aabb: Aabb,
}

impl std::fmt::Debug for Solid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Solid")
            .field("name", &self.name)
            .field("pose", &self.pose)
            .finish_non_exhaustive()
    }
}

impl Solid {
    /// `shape` named `name` at `pose`.
    ///
    /// # Errors
    /// An invalid shape (non-positive sizes, a degenerate hull) or a non-finite pose.
    pub(super) fn new(name: &str, shape: &Shape, pose: Isometry3<f64>) -> Result<Solid, String> {
        shape.validate().map_err(|e| format!("'{name}': {e}"))?;
        let (parry, local) = shape
            .to_parry()
            .ok_or_else(|| format!("'{name}': degenerate shape"))?;
        let mut s = Solid {
            name: name.to_string(),
            shape: shape.clone(),
            parry,
            local,
            pose,
            placed: Pose::IDENTITY,
            aabb: Aabb::new_invalid(),
        };
        s.set_pose(pose)?;
        Ok(s)
    }

    /// Moves the solid to `pose`.
    ///
    /// # Errors
    /// A non-finite pose.
    pub(super) fn set_pose(&mut self, pose: Isometry3<f64>) -> Result<(), String> {
        let t = pose.translation.vector;
        let r = pose.rotation.coords;
        if !t.iter().chain(r.iter()).all(|v| v.is_finite()) {
            return Err(format!("'{}': pose is not finite", self.name));
        }
        self.pose = pose;
        self.placed = to_pose(&(pose * self.local));
        self.aabb = self.parry.compute_aabb(&self.placed);
        Ok(())
    }

    /// The parry shape and its world pose, for casts.
    pub(super) fn parry(&self) -> (&SharedShape, &Pose) {
        (&self.parry, &self.placed)
    }

    /// Lowest and highest z of its bounding box.
    pub(super) fn z_range(&self) -> (f64, f64) {
        (self.aabb.mins.z, self.aabb.maxs.z)
    }
}

/// Whether two boxes overlap.
fn boxes_overlap(a: &Aabb, b: &Aabb) -> bool {
    a.mins.x <= b.maxs.x
        && b.mins.x <= a.maxs.x
        && a.mins.y <= b.maxs.y
        && b.mins.y <= a.maxs.y
        && a.mins.z <= b.maxs.z
        && b.mins.z <= a.maxs.z
}

/// The way a point takes between two checked states against its chord: at most this much
/// longer (consecutive states differ by a few millimetres and a fraction of a degree, where
/// the excess is of the order of the square of the angle).
const ARC: f64 = 1.05;

/// [`RobotSolids::may_pass_into`] answers no once nothing could be deeper than this in
/// between, metres: a link that runs a few tenths of a millimetre beside a table would
/// otherwise have every interval halved to the last level.
pub(super) const CERTIFY_DEPTH: f64 = 1e-4;

/// Where the robot's geometries are at one state ([`RobotSolids::place`]), with the hand's
/// pose and the distances [`RobotSolids::may_pass_into`] has measured from them.
#[derive(Debug, Clone)]
pub(super) struct Placement {
    isos: Vec<Isometry3<f64>>,
    placed: Vec<Pose>,
    aabbs: Vec<Aabb>,
    /// The end effector's world pose.
    pub(super) hand: Isometry3<f64>,
    /// Distance of geometry `i` to the `j`-th stationary body at `i * bodies + j`, NaN until
    /// measured: a state between two intervals is measured once, not once per interval.
    distances: Vec<f64>,
}

impl Placement {
    /// The distance of geometry `i` to `solid`, the `j`-th of `bodies` stationary ones,
    /// measured once. A pair parry cannot measure counts as touching.
    fn distance(
        &mut self,
        (i, parry): (usize, &SharedShape),
        (j, bodies): (usize, usize),
        solid: &Solid,
    ) -> f64 {
        if self.distances.len() != self.isos.len() * bodies {
            self.distances = vec![f64::NAN; self.isos.len() * bodies];
        }
        let slot = &mut self.distances[i * bodies + j];
        if slot.is_nan() {
            *slot = query::distance(&self.placed[i], &**parry, &solid.placed, &*solid.parry)
                .map_or(0.0, |r| r.distance);
        }
        *slot
    }
}

/// The distance between two boxes (0 when they overlap): at most that of what they hold.
fn box_gap(a: &Aabb, b: &Aabb) -> f64 {
    let axis = |lo_a: f64, hi_a: f64, lo_b: f64, hi_b: f64| (lo_a - hi_b).max(lo_b - hi_a).max(0.0);
    let x = axis(a.mins.x, a.maxs.x, b.mins.x, b.maxs.x);
    let y = axis(a.mins.y, a.maxs.y, b.mins.y, b.maxs.y);
    let z = axis(a.mins.z, a.maxs.z, b.mins.z, b.maxs.z);
    (x * x + y * y + z * z).sqrt()
}

/// How deep two shapes interpenetrate (metres, `>= 0`) when they intersect, `None` when they do
/// not. A query parry cannot answer counts as intersecting at depth 0, never as free.
fn depth(pa: &Pose, ga: &SharedShape, pb: &Pose, gb: &SharedShape) -> Option<f64> {
    match query::intersection_test(pa, &**ga, pb, &**gb) {
        Ok(r) if !r.intersecting => None,
        Ok(_) | Err(_) => Some(match query::contact(pa, &**ga, pb, &**gb, 0.0) {
            Ok(Some(c)) => (-c.dist).max(0.0),
            _ => 0.0,
        }),
    }
}

/// [`depth`] of two solids, after their bounding boxes.
pub(super) fn penetration(a: &Solid, b: &Solid) -> Option<f64> {
    if !boxes_overlap(&a.aabb, &b.aabb) {
        return None;
    }
    depth(&a.placed, &a.parry, &b.placed, &b.parry)
}

/// The robot's link geometries, placed by forward kinematics.
pub(super) struct RobotSolids {
    /// Per geometry: its link, frame, pose in the frame (parry shape's), parry shape.
    geoms: Vec<(usize, usize, Isometry3<f64>, SharedShape)>,
    /// Per geometry: the corners of its bounding box in its own frame.
    corners: Vec<[Point3<f64>; 8]>,
    /// Where the geometries are now.
    now: Placement,
    /// Geometry pairs checked for self-collision.
    self_pairs: Vec<(usize, usize)>,
}

impl std::fmt::Debug for RobotSolids {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobotSolids")
            .field("geometries", &self.geoms.len())
            .finish_non_exhaustive()
    }
}

impl RobotSolids {
    /// The geometries of `model` (a degenerate one is left out, as the robot model does).
    pub(super) fn new(model: &RobotModel) -> RobotSolids {
        let mut geoms = Vec::new();
        let mut index = Vec::new();
        for g in model.link_shapes() {
            if let Some((parry, local)) = g.shape.to_parry() {
                index.push(Some(geoms.len()));
                geoms.push((g.link, g.frame, g.frame_from_geometry * local, parry));
            } else {
                index.push(None);
            }
        }
        let self_pairs = model
            .self_collision_geometry_pairs()
            .iter()
            .filter_map(|&(a, b)| Some((index.get(a).copied()??, index.get(b).copied()??)))
            .collect();
        let n = geoms.len();
        let corners = geoms
            .iter()
            .map(|(.., parry)| {
                let b = parry.compute_local_aabb();
                let (lo, hi) = (b.mins, b.maxs);
                let mut c = [Point3::origin(); 8];
                for (i, p) in c.iter_mut().enumerate() {
                    *p = Point3::new(
                        if i & 1 == 0 { lo.x } else { hi.x },
                        if i & 2 == 0 { lo.y } else { hi.y },
                        if i & 4 == 0 { lo.z } else { hi.z },
                    );
                }
                c
            })
            .collect();
        RobotSolids {
            geoms,
            corners,
            now: Placement {
                isos: vec![Isometry3::identity(); n],
                placed: vec![Pose::IDENTITY; n],
                aabbs: vec![Aabb::new_invalid(); n],
                hand: Isometry3::identity(),
                distances: Vec::new(),
            },
            self_pairs,
        }
    }

    /// Where every geometry is for the configuration `state` holds, `hand` the end
    /// effector's pose there ([`RobotSolids::may_pass_into`] compares two of these).
    pub(super) fn place(&self, state: &FkState, hand: Isometry3<f64>) -> Placement {
        let n = self.geoms.len();
        let mut p = Placement {
            isos: Vec::with_capacity(n),
            placed: Vec::with_capacity(n),
            aabbs: Vec::with_capacity(n),
            hand,
            distances: Vec::new(),
        };
        for (_, frame, frame_from_shape, parry) in &self.geoms {
            let iso = state.frame(*frame) * frame_from_shape;
            let pose = to_pose(&iso);
            p.aabbs.push(parry.compute_aabb(&pose));
            p.placed.push(pose);
            p.isos.push(iso);
        }
        p
    }

    /// Puts every geometry where `placement` says ([`RobotSolids::touching`] and
    /// [`RobotSolids::self_contacts`] ask about this placement).
    pub(super) fn set(&mut self, placement: Placement) {
        self.now = placement;
    }

    /// Whether a geometry of a link not in `skip` could pass more than [`CERTIFY_DEPTH`] into
    /// one of `still` on the way from placement `a` to placement `b` unseen by both: for each geometry, `moved` bounds how
    /// far any of its points travels (the largest corner displacement of its bounding box, which
    /// bounds every point's, since the displacement's norm is convex in the point; times
    /// [`ARC`] for the curve of the way against its chord), and a geometry `d_a` from a body at
    /// `a` and `d_b` at `b` can be at most `(moved - d_a - d_b) / 2` into it in between.
    pub(super) fn may_pass_into(
        &self,
        (a, b): (&mut Placement, &mut Placement),
        still: &[&Solid],
        skip: &[bool],
    ) -> bool {
        for (i, (link, _, _, parry)) in self.geoms.iter().enumerate() {
            if skip.get(*link).copied().unwrap_or(false) {
                continue;
            }
            let moved = ARC
                * self.corners[i]
                    .iter()
                    .map(|c| (a.isos[i] * c - b.isos[i] * c).norm())
                    .fold(0.0, f64::max)
                + 1e-9;
            for (j, solid) in still.iter().enumerate() {
                // The boxes' gaps bound the distances from below: most pairs end here.
                let gap = |p: &Placement| box_gap(&p.aabbs[i], &solid.aabb);
                if gap(a) + gap(b) >= moved {
                    continue;
                }
                let body = (j, still.len());
                let d = a.distance((i, parry), body, solid) + b.distance((i, parry), body, solid);
                // In between it can be at most (moved - d_a - d_b) / 2 deep.
                if moved - d > 2.0 * CERTIFY_DEPTH {
                    return true;
                }
            }
        }
        false
    }

    /// Every link touching `solid`, with the depth, deepest per link.
    pub(super) fn touching(&self, solid: &Solid, out: &mut Vec<(usize, f64)>) {
        out.clear();
        for (i, (link, _, _, parry)) in self.geoms.iter().enumerate() {
            if !boxes_overlap(&self.now.aabbs[i], &solid.aabb) {
                continue;
            }
            if let Some(d) = depth(&self.now.placed[i], parry, &solid.placed, &solid.parry) {
                match out.iter_mut().find(|(l, _)| l == link) {
                    Some(e) => e.1 = e.1.max(d),
                    None => out.push((*link, d)),
                }
            }
        }
    }

    /// Every pair of links in self-collision, with the depth (lower link index first).
    pub(super) fn self_contacts(&self, out: &mut Vec<(usize, usize, f64)>) {
        out.clear();
        for &(a, b) in &self.self_pairs {
            if !boxes_overlap(&self.now.aabbs[a], &self.now.aabbs[b]) {
                continue;
            }
            let (ga, gb) = (&self.geoms[a], &self.geoms[b]);
            if let Some(d) = depth(&self.now.placed[a], &ga.3, &self.now.placed[b], &gb.3) {
                let (la, lb) = (ga.0.min(gb.0), ga.0.max(gb.0));
                match out.iter_mut().find(|e| e.0 == la && e.1 == lb) {
                    Some(e) => e.2 = e.2.max(d),
                    None => out.push((la, lb, d)),
                }
            }
        }
    }
}

/// How far `solid` falls straight down before it touches `other`, metres (`Some(0)` when they
/// already touch), `None` when it would pass beside it.
pub(super) fn fall_onto(solid: &Solid, other: &Solid, max: f64) -> Option<f64> {
    let (g1, p1) = solid.parry();
    let (g2, p2) = other.parry();
    let options = query::ShapeCastOptions::with_max_time_of_impact(max);
    let down = parry3d_f64::math::Vector::new(0.0, 0.0, -1.0);
    let zero = parry3d_f64::math::Vector::new(0.0, 0.0, 0.0);
    match query::cast_shapes(p1, down, &**g1, p2, zero, &**g2, options) {
        Ok(Some(hit)) => Some(hit.time_of_impact.max(0.0)),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    /// A robot that is one 10 cm box on the virtual base.
    const CUBE: &str = r#"<robot name="cube">
      <link name="body"><collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link>
      <link name="tip"/>
      <joint name="fixed_tip" type="fixed"><parent link="body"/><child link="tip"/></joint>
    </robot>"#;

    fn at(model: &RobotModel, robot: &RobotSolids, x: f64) -> Placement {
        let mut state = FkState::new(model);
        let mut q = vec![0.0; model.dof()];
        q[0] = x;
        state.update(model, &q);
        robot.place(&state, state.ee_pose(model))
    }

    fn wall(y: f64) -> Solid {
        let shape = Shape::Box {
            half_extents: Vector3::new(0.05, 0.05, 0.05),
        };
        Solid::new("wall", &shape, Isometry3::translation(0.0, y, 0.0)).expect("valid")
    }

    #[test]
    fn a_pass_between_two_clear_states_is_seen() {
        let model = RobotModel::from_urdf_str(CUBE, "tip").expect("loads");
        let mut robot = RobotSolids::new(&model);
        let skip = vec![false; model.links().len()];
        // The cube's side runs 0.5 mm into the wall while x is within 0.1 m of 0; both ends
        // are 2 mm clear of it, so checking them alone sees nothing.
        let grazed = wall(0.0995);
        let (mut a, mut b) = (at(&model, &robot, -0.102), at(&model, &robot, 0.102));
        let mut touching = Vec::new();
        for p in [&a, &b] {
            robot.set(p.clone());
            robot.touching(&grazed, &mut touching);
            assert!(touching.is_empty());
        }
        assert!(robot.may_pass_into((&mut a, &mut b), &[&grazed], &skip));
        // Measured distances are kept, and asking again gives the same answer.
        assert!(a.distances.iter().any(|d| !d.is_nan()));
        assert!(robot.may_pass_into((&mut a, &mut b), &[&grazed], &skip));
        // Links the caller leaves to the sampling (the hand) are not asked about.
        let mut hand = skip.clone();
        hand[0] = true;
        assert!(!robot.may_pass_into((&mut a, &mut b), &[&grazed], &hand));
        // A step of 1 cm, 9 cm and more from the wall at both ends, cannot reach it.
        let (mut c, mut d) = (at(&model, &robot, -0.2), at(&model, &robot, -0.19));
        assert!(!robot.may_pass_into((&mut c, &mut d), &[&wall(0.0)], &skip));
    }
}
