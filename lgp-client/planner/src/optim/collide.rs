//! Collision constraints for the optimisers: the world of a phase (static world plus placed
//! bodies), signed-distance rows with analytic Jacobians, the carried object as its own shape,
//! and the dense segment check.

use nalgebra::{Isometry3, Matrix3xX};
use robots::collision::{
    self, CollisionWorld, FreeShape, Proximity, ProximityOther, ShapeProximity,
};
use robots::{FkState, JointKind, RobotModel};

use super::sqp::Rows;
use crate::trajectory::{PhaseGeometry, TouchAt};

/// The carried object: its shape rigidly attached to the end effector.
#[derive(Debug, Clone)]
pub(crate) struct Carried {
    /// Object name.
    pub(crate) name: String,
    /// Object pose in the frame the end-effector link is attached to.
    frame_from_object: Isometry3<f64>,
    /// The object's shape, for signed distances to the phase world's bodies.
    shape: FreeShape,
}

/// The geometry one configuration is checked against.
#[derive(Debug, Clone)]
pub(crate) struct PhaseScene {
    /// Static world plus the placed bodies.
    pub(crate) world: CollisionWorld,
    /// The carried object, if any.
    pub(crate) carried: Option<Carried>,
    /// Hand-link pairs with a placed body they may touch ([`PhaseGeometry::touch`]): the pair
    /// (its requirement [`TOUCHING`]), near which end, over how much end-effector travel.
    touch: Vec<(Relaxed, TouchAt, f64)>,
}

/// The requirement of a pair that may touch: far below any penetration, so it never binds.
pub(crate) const TOUCHING: f64 = -1.0;

impl PhaseScene {
    /// Builds the scene of a phase; `Err` names an invalid placed body or attachment.
    pub(crate) fn new(
        world: &CollisionWorld,
        geometry: &PhaseGeometry,
        model: &RobotModel,
    ) -> Result<PhaseScene, String> {
        let mut w = world.clone();
        for p in &geometry.placed {
            w.add(&p.name, p.shape.clone(), p.world_from_body)?;
        }
        let carried = match &geometry.attached {
            None => None,
            Some(a) => {
                // The verifier checks a convex hull as its bounding box: so does the optimiser.
                let (shape, offset) = match &a.shape {
                    robots::Shape::Convex { .. } => {
                        let (c, h) = a.shape.local_aabb();
                        let bounding = robots::Shape::Box { half_extents: h };
                        (bounding, Isometry3::translation(c.x, c.y, c.z))
                    }
                    other => (other.clone(), Isometry3::identity()),
                };
                let shape = FreeShape::new(&shape)
                    .map_err(|m| format!("attached object '{}': {m}", a.object))?;
                let frame_from_ee = model
                    .link_index(model.ee_link_name())
                    .map(|l| model.links()[l].frame_from_link)
                    .unwrap_or_else(nalgebra::Isometry3::identity);
                Some(Carried {
                    name: a.object.clone(),
                    frame_from_object: frame_from_ee * a.ee_from_object * offset,
                    shape,
                })
            }
        };
        let static_bodies = world.len();
        let mut touch = Vec::new();
        for t in &geometry.touch {
            let Some(i) = geometry.placed.iter().position(|p| p.name == t.body) else {
                return Err(format!(
                    "touch names '{}', which is not a placed body",
                    t.body
                ));
            };
            for &link in model.hand_links() {
                touch.push((
                    Relaxed {
                        link,
                        other: ProximityOther::World(static_bodies + i),
                        required: TOUCHING,
                    },
                    t.at,
                    t.travel,
                ));
            }
        }
        Ok(PhaseScene {
            world: w,
            carried,
            touch,
        })
    }

    /// Whether the pair may touch somewhere along the phase ([`PhaseScene::touching`] says
    /// where).
    pub(crate) fn may_touch(&self, link: usize, other: ProximityOther) -> bool {
        self.touch
            .iter()
            .any(|(r, ..)| r.link == link && r.other == other)
    }

    /// The pairs that may touch `from_start` metres of end-effector travel after the phase's
    /// start and `to_end` before its end.
    pub(crate) fn touching(&self, from_start: f64, to_end: f64) -> Vec<Relaxed> {
        self.touch
            .iter()
            .filter(|(_, at, travel)| match at {
                TouchAt::End => to_end <= *travel,
                TouchAt::Start => from_start <= *travel,
            })
            .map(|(r, ..)| *r)
            .collect()
    }
}

/// A robot pair whose required distance is lowered: it already touches at a fixed end of the
/// phase (fingers round an object just released, or on the support of one about to be picked).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Relaxed {
    /// Robot link.
    pub(crate) link: usize,
    /// The other side.
    pub(crate) other: ProximityOther,
    /// Required signed distance.
    pub(crate) required: f64,
}

/// What distance rows require: `margin` (lower for the pairs in `relax`); pairs closer than
/// `margin + band` become rows.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Need<'r> {
    /// Required signed distance, metres.
    pub(crate) margin: f64,
    /// Rows are made for pairs closer than `margin + band`.
    pub(crate) band: f64,
    /// Pairs with a lowered requirement.
    pub(crate) relax: &'r [Relaxed],
}

/// The required distance of a pair: `margin`, or the lowest relaxed value listed for it.
fn required_for(p: &Proximity, margin: f64, relax: &[Relaxed]) -> f64 {
    relax
        .iter()
        .filter(|r| r.link == p.link && r.other == p.other)
        .map(|r| r.required)
        .fold(margin, f64::min)
}

/// The worst contact found at one configuration.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Contact {
    /// Signed distance (negative: penetration), metres.
    pub(crate) distance: f64,
    /// Required distance the contact falls short of.
    pub(crate) required: f64,
    /// "collision between a and b" or "self-collision between a and b".
    pub(crate) pair: String,
}

impl Contact {
    /// How far the contact falls short of its requirement (positive = violated).
    pub(crate) fn deficit(&self) -> f64 {
        self.required - self.distance
    }
}

/// Scratch for collision queries and their Jacobians.
#[derive(Debug, Clone)]
pub(crate) struct Collider<'m> {
    model: &'m RobotModel,
    ee_frame: usize,
    state: FkState,
    pj: Matrix3xX<f64>,
    pj2: Matrix3xX<f64>,
    prox: Vec<Proximity>,
    object_prox: Vec<ShapeProximity>,
    link_prox: Vec<collision::ShapeLinkProximity>,
    /// The hand links (they hold the carried object).
    hand: Vec<bool>,
    grad: Vec<f64>,
}

impl<'m> Collider<'m> {
    /// Scratch for `model`.
    pub(crate) fn new(model: &'m RobotModel) -> Collider<'m> {
        let n = model.dof();
        let ee = model
            .link_index(model.ee_link_name())
            .map_or(0, |l| model.link_frame(l));
        Collider {
            model,
            ee_frame: ee,
            state: FkState::new(model),
            pj: Matrix3xX::zeros(n),
            pj2: Matrix3xX::zeros(n),
            prox: Vec::new(),
            object_prox: Vec::new(),
            link_prox: Vec::new(),
            hand: {
                let mut hand = vec![false; model.links().len()];
                for &l in model.hand_links() {
                    hand[l] = true;
                }
                hand
            },
            grad: vec![0.0; n],
        }
    }

    /// The model.
    pub(crate) fn model(&self) -> &'m RobotModel {
        self.model
    }

    /// FK scratch, updated to `q`.
    pub(crate) fn state_at(&mut self, q: &[f64]) -> &mut FkState {
        self.state.update(self.model, q);
        &mut self.state
    }

    /// Appends one row `dist + grad . dq >= required` for every robot pair (world and self)
    /// closer than `margin + band` at `q` (`required` is `margin`, or lower for pairs in
    /// `relax`). The step of `q` is `dq = sum_b w_b d[col0_b..col0_b + dof]`
    /// over `blocks = [(col0_b, w_b)]` (one block for a variable point; two for a state
    /// interpolated between two variable points).
    pub(crate) fn robot_rows(
        &mut self,
        scene: &PhaseScene,
        q: &[f64],
        blocks: &[(usize, f64)],
        need: Need<'_>,
        rows: &mut Rows,
    ) {
        let Need {
            margin,
            band,
            relax,
        } = need;
        let model = self.model;
        let n = model.dof();
        self.state.update(model, q);
        collision::proximities(
            model,
            &mut self.state,
            &scene.world,
            margin + band,
            &mut self.prox,
        );
        for p in &self.prox {
            // d(distance)/dq = -n^T J_robot (+ n^T J_other for self pairs).
            self.state
                .point_jacobian(model, p.frame, &p.point_robot, &mut self.pj);
            let other = match p.other {
                ProximityOther::Robot { frame, .. } => {
                    self.state
                        .point_jacobian(model, frame, &p.point_other, &mut self.pj2);
                    true
                }
                ProximityOther::World(_) => false,
            };
            for c in 0..n {
                let mut g = -(p.normal.x * self.pj[(0, c)]
                    + p.normal.y * self.pj[(1, c)]
                    + p.normal.z * self.pj[(2, c)]);
                if other {
                    g += p.normal.x * self.pj2[(0, c)]
                        + p.normal.y * self.pj2[(1, c)]
                        + p.normal.z * self.pj2[(2, c)];
                }
                self.grad[c] = g;
            }
            // -g . dq <= dist - required
            let required = required_for(p, margin, relax);
            push_blocks(rows, &self.grad, blocks, p.distance - required);
        }
    }

    /// Signed distances of the carried object to the phase world's bodies closer than
    /// `within` at the state's configuration (call after `update`), into `object_prox`.
    fn object_proximities(&mut self, scene: &PhaseScene, carried: &Carried, within: f64) {
        let pose = self.state.frame(self.ee_frame) * carried.frame_from_object;
        scene
            .world
            .shape_proximities(&carried.shape, &pose, within, &mut self.object_prox);
    }

    /// Signed clearance of the carried object to every body of the phase world at `q`, one
    /// value per body, then one per robot link (the hand holding it excepted: its entries stay
    /// `INFINITY`); bodies and links `within` or further away get `INFINITY`. Index
    /// `world.len() + link` is link `link`.
    pub(crate) fn object_clearances(
        &mut self,
        scene: &PhaseScene,
        q: &[f64],
        within: f64,
        out: &mut Vec<f64>,
    ) {
        out.clear();
        let Some(carried) = &scene.carried else {
            return;
        };
        let bodies = scene.world.len();
        out.resize(bodies + self.model.links().len(), f64::INFINITY);
        self.state.update(self.model, q);
        self.object_proximities(scene, carried, within);
        for p in &self.object_prox {
            out[p.body] = p.distance;
        }
        self.link_proximities(carried, within);
        for p in &self.link_prox {
            let slot = &mut out[bodies + p.link];
            *slot = slot.min(p.distance);
        }
    }

    /// Signed distances of the carried object to the robot's links but the hand's, closer than
    /// `within` at the state's configuration (call after `update`), into `link_prox`.
    fn link_proximities(&mut self, carried: &Carried, within: f64) {
        let pose = self.state.frame(self.ee_frame) * carried.frame_from_object;
        collision::shape_link_proximities(
            self.model,
            &mut self.state,
            &carried.shape,
            &pose,
            within,
            &self.hand,
            &mut self.link_prox,
        );
    }

    /// Appends rows `clearance_j + grad . dq >= bound_j` for the carried object against every
    /// body `j` (and robot link, at `world.len() + link`) whose clearance is below
    /// `bound_j + band` (`blocks` as for [`Collider::robot_rows`]).
    pub(crate) fn object_rows(
        &mut self,
        scene: &PhaseScene,
        q: &[f64],
        blocks: &[(usize, f64)],
        bounds: &[f64],
        band: f64,
        rows: &mut Rows,
    ) {
        let Some(carried) = &scene.carried else {
            return;
        };
        let Some(within) = bounds
            .iter()
            .copied()
            .filter(|b| b.is_finite())
            .reduce(f64::max)
        else {
            return;
        };
        let model = self.model;
        let n = model.dof();
        let bodies = scene.world.len();
        self.state.update(model, q);
        self.object_proximities(scene, carried, (within + band).max(1e-6));
        for i in 0..self.object_prox.len() {
            let p = self.object_prox[i];
            let bound = bounds[p.body];
            if !bound.is_finite() || p.distance >= bound + band {
                continue;
            }
            // d(distance)/dq = -n^T J at the object's witness point (rigid with the hand).
            self.state
                .point_jacobian(model, self.ee_frame, &p.point_shape, &mut self.pj);
            for col in 0..n {
                self.grad[col] = -(p.normal.x * self.pj[(0, col)]
                    + p.normal.y * self.pj[(1, col)]
                    + p.normal.z * self.pj[(2, col)]);
            }
            push_blocks(rows, &self.grad, blocks, p.distance - bound);
        }
        self.link_proximities(carried, (within + band).max(1e-6));
        for i in 0..self.link_prox.len() {
            let p = self.link_prox[i];
            let Some(&bound) = bounds.get(bodies + p.link) else {
                continue;
            };
            if !bound.is_finite() || p.distance >= bound + band {
                continue;
            }
            // Both move: d(distance)/dq = -n^T J_hand(p_object) + n^T J_link(p_link).
            self.state
                .point_jacobian(model, self.ee_frame, &p.point_shape, &mut self.pj);
            self.state
                .point_jacobian(model, p.frame, &p.point_link, &mut self.pj2);
            for col in 0..n {
                self.grad[col] = -(p.normal.x * (self.pj[(0, col)] - self.pj2[(0, col)])
                    + p.normal.y * (self.pj[(1, col)] - self.pj2[(1, col)])
                    + p.normal.z * (self.pj[(2, col)] - self.pj2[(2, col)]));
            }
            push_blocks(rows, &self.grad, blocks, p.distance - bound);
        }
    }

    /// The robot pair below `within` at `q` that falls shortest of its requirement (`margin`,
    /// or its relaxed value), named; `None` when no pair is that close.
    pub(crate) fn worst_robot(
        &mut self,
        scene: &PhaseScene,
        q: &[f64],
        within: f64,
        margin: f64,
        relax: &[Relaxed],
    ) -> Option<Contact> {
        let model = self.model;
        self.state.update(model, q);
        collision::proximities(model, &mut self.state, &scene.world, within, &mut self.prox);
        let (worst, required) = self
            .prox
            .iter()
            .map(|p| (p, required_for(p, margin, relax)))
            .max_by(|a, b| (a.1 - a.0.distance).total_cmp(&(b.1 - b.0.distance)))?;
        Some(Contact {
            distance: worst.distance,
            required,
            pair: name_pair(model, &scene.world, worst),
        })
    }

    /// Whether the robot collides (world or self) at `q`, named with its depth when it does.
    /// Pairs in `relax` that overlap at a fixed end (required below 0) may go `slack` deeper; the
    /// others may not intersect.
    pub(crate) fn robot_collision(
        &mut self,
        scene: &PhaseScene,
        q: &[f64],
        relax: &[Relaxed],
        slack: f64,
    ) -> Option<Contact> {
        let model = self.model;
        self.state.update(model, q);
        if !collision::in_collision(model, &mut self.state, &scene.world) {
            return None;
        }
        let bounds: Vec<Relaxed> = relax
            .iter()
            .map(|r| Relaxed {
                // Only a pair that overlaps at a fixed end may overlap (a little deeper) on
                // the way; one required to keep a distance must not intersect at all.
                required: if r.required < 0.0 {
                    r.required - slack
                } else {
                    0.0
                },
                ..*r
            })
            .collect();
        if let Some(c) = self.worst_robot(scene, q, 1e-9, 0.0, &bounds) {
            return (c.deficit() > 0.0).then_some(c);
        }
        self.state.update(model, q);
        let pair = collision::first_collision(model, &mut self.state, &scene.world)?;
        Some(Contact {
            distance: 0.0,
            required: 0.0,
            pair: pair.to_string(),
        })
    }

    /// Every robot pair closer than `margin` at `q`, with its smallest distance.
    pub(crate) fn contacts(
        &mut self,
        scene: &PhaseScene,
        q: &[f64],
        margin: f64,
    ) -> Vec<(usize, ProximityOther, f64)> {
        let model = self.model;
        self.state.update(model, q);
        collision::proximities(model, &mut self.state, &scene.world, margin, &mut self.prox);
        let mut out: Vec<(usize, ProximityOther, f64)> = Vec::new();
        for p in &self.prox {
            match out.iter_mut().find(|c| c.0 == p.link && c.1 == p.other) {
                Some(c) => c.2 = c.2.min(p.distance),
                None => out.push((p.link, p.other, p.distance)),
            }
        }
        out
    }

    /// The carried-object body with the largest deficit against `bounds` at `q`.
    pub(crate) fn worst_object(
        &mut self,
        scene: &PhaseScene,
        q: &[f64],
        bounds: &[f64],
        scratch: &mut Vec<f64>,
    ) -> Option<Contact> {
        let carried = scene.carried.as_ref()?;
        // Only bodies closer than their bound can fall short of it.
        let within = bounds.iter().copied().fold(0.0, f64::max) + 1e-6;
        self.object_clearances(scene, q, within, scratch);
        let (j, d, b) = scratch
            .iter()
            .zip(bounds)
            .enumerate()
            .map(|(j, (d, b))| (j, *d, *b))
            .max_by(|x, y| (x.2 - x.1).total_cmp(&(y.2 - y.1)))?;
        let bodies = scene.world.len();
        let other = if j < bodies {
            scene.world.bodies()[j].name.clone()
        } else {
            self.model
                .links()
                .get(j - bodies)
                .map_or_else(|| "?".to_string(), |l| l.name.clone())
        };
        Some(Contact {
            distance: d,
            required: b,
            pair: format!("collision between carried {} and {other}", carried.name),
        })
    }
}

/// Pushes `-grad . dq <= rhs` with `dq` spread over weighted column blocks.
fn push_blocks(rows: &mut Rows, grad: &[f64], blocks: &[(usize, f64)], rhs: f64) {
    rows.push(
        blocks.iter().flat_map(|&(col0, w)| {
            grad.iter()
                .enumerate()
                .map(move |(c, g)| (col0 + c, -w * g))
        }),
        rhs,
    );
}

/// "collision between link and body" / "self-collision between link and link".
fn name_pair(model: &RobotModel, world: &CollisionWorld, p: &Proximity) -> String {
    let link = &model.links()[p.link].name;
    match p.other {
        ProximityOther::World(b) => format!(
            "collision between {link} and {}",
            world.bodies().get(b).map_or("?", |b| b.name.as_str())
        ),
        ProximityOther::Robot { link: l, .. } => {
            format!(
                "self-collision between {link} and {}",
                model.links()[l].name
            )
        }
    }
}

/// Number of pieces a straight joint-space segment is cut into so that no piece moves the base
/// more than `linear` in xy, a prismatic joint more than `linear`, or an angle more than
/// `angular` (yaw on the circle, which `diff` already holds).
pub(crate) fn pieces(model: &RobotModel, diff: &[f64], linear: f64, angular: f64) -> usize {
    let mut worst: f64 = diff[0].hypot(diff[1]) / linear;
    for (d, l) in diff.iter().zip(model.limits()).skip(2) {
        let res = if l.kind == JointKind::Linear {
            linear
        } else {
            angular
        };
        worst = worst.max(d.abs() / res);
    }
    (worst.ceil() as usize).max(1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::{Attachment, PlacedBody};
    use nalgebra::Vector3;
    use robots::{LoadOptions, Shape};

    fn pr2() -> RobotModel {
        RobotModel::load(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots/pr2"),
            &LoadOptions::default(),
        )
        .expect("PR2 loads")
    }

    fn table_world() -> CollisionWorld {
        let mut w = CollisionWorld::new();
        w.add(
            "table",
            Shape::Box {
                half_extents: Vector3::new(0.4, 0.4, 0.05),
            },
            Isometry3::translation(1.5, 0.0, 0.6),
        )
        .expect("valid");
        w
    }

    /// A configuration with the arm reaching down over the table edge.
    fn reaching(m: &RobotModel) -> Vec<f64> {
        let mut q = m.rest().to_vec();
        q[0] = 0.75;
        q[1] = 0.1;
        q[2] = 0.2;
        q[3] = 0.05;
        q[5] = 0.7;
        q
    }

    /// Robot distance rows: the analytic gradient matches central differences of the distance.
    #[test]
    fn distance_jacobian_matches_finite_differences() {
        let m = pr2();
        let scene = PhaseScene::new(
            &table_world(),
            &PhaseGeometry {
                placed: vec![PlacedBody {
                    name: "block".into(),
                    shape: Shape::Box {
                        half_extents: Vector3::new(0.025, 0.025, 0.05),
                    },
                    world_from_body: Isometry3::translation(1.2, -0.2, 0.7),
                }],
                attached: None,
                touch: Vec::new(),
            },
            &m,
        )
        .expect("valid");
        let q = reaching(&m);
        let n = m.dof();
        let mut c = Collider::new(&m);
        let mut rows = Rows::default();
        let need = Need {
            margin: 0.0,
            band: 0.3,
            relax: &[],
        };
        c.robot_rows(&scene, &q, &[(0, 1.0)], need, &mut rows);
        let pairs: Vec<(usize, ProximityOther, f64)> = c
            .prox
            .iter()
            .map(|p| (p.link, p.other, p.distance))
            .collect();
        assert!(rows.len() >= 3, "some pairs within 0.3 m: {}", rows.len());
        // Larger than machine precision needs: GJK distances carry ~1e-9 of noise.
        let h = 1e-4;
        let mut checked = 0;
        for (r, &(link, other, d0)) in pairs.iter().enumerate() {
            // Only pairs that are unique for their link (one geometry per link and body).
            if pairs.iter().filter(|p| p.0 == link && p.1 == other).count() != 1 {
                continue;
            }
            let (idx, val) = rows.row(r);
            assert!((rows.rhs(r) - d0).abs() < 1e-12);
            for j in 0..n {
                let mut qp = q.clone();
                let mut qm = q.clone();
                qp[j] += h;
                qm[j] -= h;
                let find = |c: &mut Collider<'_>, q: &[f64]| {
                    c.contacts(&scene, q, 0.5)
                        .into_iter()
                        .find(|p| p.0 == link && p.1 == other)
                        .map(|p| p.2)
                        .expect("pair still near")
                };
                let fd = (find(&mut c, &qp) - find(&mut c, &qm)) / (2.0 * h);
                let analytic = idx
                    .iter()
                    .zip(val)
                    .find(|(i, _)| **i == j)
                    .map_or(0.0, |(_, v)| -v);
                // GJK witness points and normals on curved shapes (cylinders) are exact to a
                // tolerance only, which moves the gradient a little; robot-robot pairs (curved
                // shapes close together) get a looser bound than robot-box pairs.
                let tol = match other {
                    ProximityOther::World(_) => 2e-3 + 2e-2 * fd.abs(),
                    ProximityOther::Robot { .. } => 5e-3 + 5e-2 * fd.abs(),
                };
                assert!(
                    (fd - analytic).abs() < tol,
                    "pair {} / {other:?}, joint {j}: fd {fd} analytic {analytic}",
                    m.links()[link].name
                );
            }
            checked += 1;
        }
        assert!(checked >= 3, "checked {checked} pairs");
    }

    /// Carried object rows: the gradient matches central differences of the clearance.
    #[test]
    fn carried_object_jacobian_matches_finite_differences() {
        let m = pr2();
        let scene = PhaseScene::new(
            &table_world(),
            &PhaseGeometry {
                placed: Vec::new(),
                attached: Some(Attachment {
                    object: "block".into(),
                    shape: Shape::Box {
                        half_extents: Vector3::new(0.025, 0.025, 0.05),
                    },
                    ee_from_object: Isometry3::translation(0.02, 0.0, -0.01),
                }),
                touch: Vec::new(),
            },
            &m,
        )
        .expect("valid");
        let q = reaching(&m);
        let mut c = Collider::new(&m);
        let mut rows = Rows::default();
        c.object_rows(&scene, &q, &[(0, 1.0)], &[0.0], 10.0, &mut rows);
        assert_eq!(rows.len(), 1);
        let mut base = Vec::new();
        c.object_clearances(&scene, &q, 10.0, &mut base);
        assert!((rows.rhs(0) - base[0]).abs() < 1e-12);
        let (idx, val) = rows.row(0);
        let h = 1e-6;
        let mut out = Vec::new();
        for j in 0..m.dof() {
            let mut qp = q.clone();
            let mut qm = q.clone();
            qp[j] += h;
            qm[j] -= h;
            c.object_clearances(&scene, &qp, 10.0, &mut out);
            let dp = out[0];
            c.object_clearances(&scene, &qm, 10.0, &mut out);
            let fd = (dp - out[0]) / (2.0 * h);
            let analytic = idx
                .iter()
                .zip(val)
                .find(|(i, _)| **i == j)
                .map_or(0.0, |(_, v)| -v);
            assert!(
                (fd - analytic).abs() < 1e-4,
                "joint {j}: fd {fd} analytic {analytic}"
            );
        }
    }

    /// A convex-hull attachment is kept clear as its bounding box, as the verifier checks it.
    #[test]
    fn carried_object_to_link_jacobian_matches_finite_differences() {
        let m = pr2();
        // A long box held past the palm, reaching back along the forearm: close to the arm's
        // links but the hand's.
        let scene = PhaseScene::new(
            &CollisionWorld::new(),
            &PhaseGeometry {
                placed: Vec::new(),
                attached: Some(Attachment {
                    object: "pole".into(),
                    shape: Shape::Box {
                        half_extents: Vector3::new(0.2, 0.02, 0.02),
                    },
                    // Turned off the arm's axes, so no face lies parallel to a link's (where the
                    // distance has a kink that a central difference averages away).
                    ee_from_object: Isometry3::from_parts(
                        nalgebra::Translation3::new(-0.3, 0.0, 0.09),
                        nalgebra::UnitQuaternion::from_euler_angles(0.3, -0.2, 0.4),
                    ),
                }),
                touch: Vec::new(),
            },
            &m,
        )
        .expect("valid");
        let q = reaching(&m);
        let mut c = Collider::new(&m);
        let links = m.links().len();
        let mut base = Vec::new();
        c.object_clearances(&scene, &q, 10.0, &mut base);
        assert_eq!(base.len(), links);
        let near: Vec<usize> = (0..links)
            .filter(|&l| base[l] < 0.3 && !m.hand_links().contains(&l))
            .collect();
        assert!(!near.is_empty(), "{base:?}");
        for &hand in m.hand_links() {
            assert!(base[hand].is_infinite(), "the hand holds it");
        }
        for &l in &near {
            let mut bounds = vec![f64::INFINITY; links];
            bounds[l] = 0.0;
            let mut rows = Rows::default();
            c.object_rows(&scene, &q, &[(0, 1.0)], &bounds, 1.0, &mut rows);
            // One row per geometry of the link; its clearance is the closest one's.
            let closest = (0..rows.len())
                .find(|&i| (rows.rhs(i) - base[l]).abs() < 1e-12)
                .unwrap_or_else(|| panic!("link {}: no row at its clearance", m.links()[l].name));
            let (idx, val) = rows.row(closest);
            let h = 1e-6;
            let mut out = Vec::new();
            for j in 0..m.dof() {
                let mut qp = q.clone();
                let mut qm = q.clone();
                qp[j] += h;
                qm[j] -= h;
                c.object_clearances(&scene, &qp, 10.0, &mut out);
                let dp = out[l];
                c.object_clearances(&scene, &qm, 10.0, &mut out);
                let fd = (dp - out[l]) / (2.0 * h);
                let analytic = idx
                    .iter()
                    .zip(val)
                    .find(|(i, _)| **i == j)
                    .map_or(0.0, |(_, v)| -v);
                assert!(
                    (fd - analytic).abs() < 1e-4,
                    "link {} joint {j}: fd {fd} analytic {analytic}",
                    m.links()[l].name
                );
            }
        }
    }

    #[test]
    fn a_carried_hull_counts_as_its_bounding_box() {
        let m = pr2();
        let grasp = Isometry3::translation(0.02, 0.0, -0.01);
        // A pyramid standing on its apex, off its frame's origin: bounding box centre
        // (0.05, 0, 0), half 0.05; its lower box corners are not on the hull.
        let hull = Shape::Convex {
            points: vec![
                nalgebra::Point3::new(0.0, -0.05, 0.05),
                nalgebra::Point3::new(0.1, -0.05, 0.05),
                nalgebra::Point3::new(0.0, 0.05, 0.05),
                nalgebra::Point3::new(0.1, 0.05, 0.05),
                nalgebra::Point3::new(0.05, 0.0, -0.05),
            ],
        };
        let boxed = Shape::Box {
            half_extents: Vector3::new(0.05, 0.05, 0.05),
        };
        let scene = |shape: Shape, ee_from_object: Isometry3<f64>| {
            PhaseScene::new(
                &table_world(),
                &PhaseGeometry {
                    placed: Vec::new(),
                    attached: Some(Attachment {
                        object: "thing".into(),
                        shape,
                        ee_from_object,
                    }),
                    touch: Vec::new(),
                },
                &m,
            )
            .expect("valid")
        };
        let q = reaching(&m);
        let mut c = Collider::new(&m);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        c.object_clearances(&scene(hull, grasp), &q, 10.0, &mut a);
        let centred = grasp * Isometry3::translation(0.05, 0.0, 0.0);
        c.object_clearances(&scene(boxed, centred), &q, 10.0, &mut b);
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(&b) {
            assert!(x == y || (x - y).abs() < 1e-9, "{a:?} vs {b:?}");
        }
        assert!(a.iter().any(|d| d.is_finite()), "{a:?}");
    }
}
