//! The verifier's world, rebuilt from the task alone and advanced by the plan's switches: the
//! static bodies, every object where it rests and on what, the drawer at its opening, and what
//! the hand holds from which point on. A released object falls straight down onto whatever is
//! under it and comes to rest there, level, at its yaw; an object resting in the drawer moves
//! with it.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use robots::scene::{Drawer, Scene};

use super::solids::{Solid, fall_onto};

/// How far above what it lands on a released object comes to rest, metres: touching counts
/// as a collision, so resting things keep this hair apart, as the scene's objects rest
/// ([`crate::task::REST_GAP`]).
pub(super) const REST_CLEARANCE: f64 = crate::task::REST_GAP;

/// An object of the scene.
#[derive(Debug, Clone)]
pub(super) struct Item {
    pub(super) solid: Solid,
    /// What it rests on (a body, a tray, another object, a drawer part, `floor`), `None`
    /// while held; for an object where the scene put it, the scene's `on`.
    pub(super) support: Option<String>,
    /// Whether it rests in the drawer (on its bottom, or on something that does).
    pub(super) in_drawer: bool,
}

/// The drawer as the verifier sees it.
#[derive(Debug, Clone)]
pub(super) struct DrawerState {
    pub(super) drawer: Drawer,
    /// The cabinet it slides in (its parts are its rail).
    pub(super) cabinet_parts: Vec<String>,
    /// Opening, metres (where its pose projects onto the rail).
    pub(super) opening: f64,
    /// Its open box and its knob, at its current pose.
    pub(super) parts: Vec<Solid>,
    pub(super) knob: Solid,
    /// The pose of the drawer's frame now.
    pub(super) pose: Isometry3<f64>,
}

impl DrawerState {
    /// Moves the drawer's frame to `pose` (parts and knob with it).
    fn set_pose(&mut self, pose: Isometry3<f64>) -> Result<(), String> {
        let shape_pose = |closed_pose: &Isometry3<f64>| {
            pose * self.drawer.world_from_closed.inverse() * closed_pose
        };
        let closed: Vec<Isometry3<f64>> = self
            .drawer
            .parts(0.0)
            .iter()
            .map(|b| b.world_from_body)
            .collect();
        for (p, c) in self.parts.iter_mut().zip(&closed) {
            p.set_pose(shape_pose(c))?;
        }
        self.knob
            .set_pose(pose * self.drawer.knob.drawer_from_knob)?;
        self.pose = pose;
        Ok(())
    }

    /// How far the drawer's pose is off its rail (metres from the rail line, radians from its
    /// closed orientation), and where along the rail it is.
    pub(super) fn rail_error(&self) -> (f64, f64, f64) {
        let closed = self.drawer.world_from_closed;
        let d = self.pose.translation.vector - closed.translation.vector;
        let axis = self.drawer.axis.into_inner();
        let s = d.dot(&axis);
        let off = (d - s * axis).norm();
        let turn = self.pose.rotation.angle_to(&closed.rotation);
        (off, turn, s)
    }
}

/// What the hand holds.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Held {
    /// Nothing.
    Nothing,
    /// Object `index` at this pose in the end-effector frame.
    Object {
        index: usize,
        ee_from_object: Isometry3<f64>,
    },
    /// The drawer (by its knob), its frame at this pose in the end-effector frame.
    Drawer { ee_from_drawer: Isometry3<f64> },
}

/// Where the objects are, the drawer, and the hand.
#[derive(Debug, Clone)]
pub(super) struct World {
    /// Everything that never moves: bodies, trays, cabinet parts.
    pub(super) statics: Vec<Solid>,
    pub(super) objects: Vec<Item>,
    pub(super) drawer: Option<DrawerState>,
    pub(super) held: Held,
}

/// How a released object came to rest.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Settled {
    /// What it rests on.
    pub(super) support: String,
    /// How far it fell, metres.
    pub(super) fall: f64,
    /// How far from upright it was let go of, radians.
    pub(super) tilt: f64,
    /// Problems with where it rests (tipping over an edge, let go of inside something).
    pub(super) problems: Vec<String>,
}

impl World {
    /// The task's world at the start: the scene's static bodies, its objects where the instance
    /// put them, its drawer at its opening (the first cabinet's: the one the drawer actions
    /// mean).
    ///
    /// # Errors
    /// A body or object whose shape or pose is invalid.
    pub(super) fn of_scene(scene: &Scene) -> Result<World, String> {
        let mut statics = Vec::new();
        for b in scene.static_bodies() {
            statics.push(Solid::new(&b.name, &b.shape, b.world_from_body)?);
        }
        let mut objects = Vec::new();
        for o in &scene.objects {
            objects.push(Item {
                solid: Solid::new(&o.name, &o.shape(), o.world_from_object)?,
                support: o.on.clone(),
                in_drawer: false,
            });
        }
        let drawer = match scene.cabinets.first() {
            Some(c) => {
                let d = c.drawer.clone();
                let opening = d.clamp_opening(d.opening);
                let mut parts = Vec::new();
                for b in d.parts(opening) {
                    parts.push(Solid::new(&b.name, &b.shape, b.world_from_body)?);
                }
                let kb = d.knob_body(opening);
                let knob = Solid::new(&kb.name, &kb.shape, kb.world_from_body)?;
                let pose = d.world_from_drawer(opening);
                Some(DrawerState {
                    cabinet_parts: c.parts.iter().map(|p| p.name.clone()).collect(),
                    drawer: d,
                    opening,
                    parts,
                    knob,
                    pose,
                })
            }
            None => None,
        };
        Ok(World {
            statics,
            objects,
            drawer,
            held: Held::Nothing,
        })
    }

    /// The object called `name`.
    pub(super) fn object(&self, name: &str) -> Option<usize> {
        self.objects.iter().position(|o| o.solid.name == name)
    }

    /// Whether `index` is the object in the hand.
    pub(super) fn holds_object(&self, index: usize) -> bool {
        matches!(self.held, Held::Object { index: i, .. } if i == index)
    }

    /// Moves what the hand holds with the hand, now at `hand`.
    ///
    /// # Errors
    /// A non-finite hand pose.
    pub(super) fn follow(&mut self, hand: &Isometry3<f64>) -> Result<(), String> {
        match self.held.clone() {
            Held::Nothing => Ok(()),
            Held::Object {
                index,
                ee_from_object,
            } => self.objects[index].solid.set_pose(hand * ee_from_object),
            Held::Drawer { ee_from_drawer } => {
                let Some(d) = &mut self.drawer else {
                    return Ok(());
                };
                let before = d.pose;
                let after = hand * ee_from_drawer;
                d.set_pose(after)?;
                // What lies in the drawer rides along.
                let moved = after * before.inverse();
                for o in self.objects.iter_mut().filter(|o| o.in_drawer) {
                    let pose = moved * o.solid.pose;
                    o.solid.set_pose(pose)?;
                }
                Ok(())
            }
        }
    }

    /// The hand at `hand` closes round object `name`: its point must be within `reach` of the
    /// object's grasp point (its centre moved by `offset`, the task's grasp depth).
    ///
    /// # Errors
    /// When the hand already holds something, the object is unknown, or the hand is not at it.
    pub(super) fn grasp_object(
        &mut self,
        name: &str,
        hand: &Isometry3<f64>,
        offset: &Vector3<f64>,
        reach: f64,
    ) -> Result<(), String> {
        self.hand_empty()?;
        let i = self
            .object(name)
            .ok_or_else(|| format!("the scene has no object '{name}'"))?;
        let pose = self.objects[i].solid.pose;
        let gap = (pose.translation.vector + offset - hand.translation.vector).norm();
        if gap > reach {
            return Err(format!(
                "the hand is {gap:.3} m from where it grasps '{name}' (it must be within {reach:.3} \
                 m to grasp it)"
            ));
        }
        self.objects[i].support = None;
        self.objects[i].in_drawer = false;
        self.held = Held::Object {
            index: i,
            ee_from_object: hand.inverse() * pose,
        };
        Ok(())
    }

    /// The hand at `hand` closes round the drawer's knob, which must be within `reach`.
    ///
    /// # Errors
    /// When the hand already holds something, there is no drawer, or the hand is not at the knob.
    pub(super) fn grasp_drawer(&mut self, hand: &Isometry3<f64>, reach: f64) -> Result<(), String> {
        self.hand_empty()?;
        let d = self
            .drawer
            .as_ref()
            .ok_or_else(|| "the scene has no drawer".to_string())?;
        let gap = (d.knob.pose.translation.vector - hand.translation.vector).norm();
        if gap > reach {
            return Err(format!(
                "the hand is {gap:.3} m from knob '{}' (it must be within {reach:.3} m)",
                d.knob.name
            ));
        }
        self.held = Held::Drawer {
            ee_from_drawer: hand.inverse() * d.pose,
        };
        Ok(())
    }

    fn hand_empty(&self) -> Result<(), String> {
        match &self.held {
            Held::Nothing => Ok(()),
            Held::Object { index, .. } => Err(format!(
                "the hand already holds '{}'",
                self.objects[*index].solid.name
            )),
            Held::Drawer { .. } => Err("the hand already holds the drawer's knob".to_string()),
        }
    }

    /// The hand lets go of the drawer where it is; its opening is where its pose lies on the
    /// rail.
    ///
    /// # Errors
    /// When the hand does not hold the drawer.
    pub(super) fn release_drawer(&mut self) -> Result<(), String> {
        if !matches!(self.held, Held::Drawer { .. }) {
            return Err("the hand does not hold the drawer".to_string());
        }
        self.held = Held::Nothing;
        if let Some(d) = &mut self.drawer {
            let (_, _, s) = d.rail_error();
            d.opening = s;
        }
        Ok(())
    }

    /// The hand lets go of object `name`: it falls straight down (levelled, at its yaw) onto
    /// the first thing under it and rests [`REST_CLEARANCE`] above it.
    ///
    /// # Errors
    /// When the hand does not hold `name`.
    pub(super) fn release_object(&mut self, name: &str) -> Result<Settled, String> {
        let i = match &self.held {
            Held::Object { index, .. } if self.objects[*index].solid.name == name => *index,
            Held::Object { index, .. } => {
                return Err(format!(
                    "the hand holds '{}', not '{name}'",
                    self.objects[*index].solid.name
                ));
            }
            _ => return Err(format!("the hand does not hold '{name}'")),
        };
        self.held = Held::Nothing;
        let released = self.objects[i].solid.pose;
        let up = released.rotation * Vector3::z();
        let tilt = up.z.clamp(-1.0, 1.0).acos();
        let x = released.rotation * Vector3::x();
        let yaw = x.y.atan2(x.x);
        let level = Isometry3::from_parts(
            Translation3::from(released.translation.vector),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        );
        let mut falling = self.objects[i].solid.clone();
        falling.set_pose(level)?;
        let (bottom, _) = falling.z_range();
        // The floor, then everything else it may land on.
        let mut landing = (bottom.max(0.0), "floor".to_string(), false);
        let max = bottom.max(0.0) + 1e-6;
        let mut problems = Vec::new();
        let mut consider = |other: &Solid, drawer: bool| {
            if let Some(fall) = fall_onto(&falling, other, max)
                && fall < landing.0
            {
                landing = (fall, other.name.clone(), drawer);
            }
        };
        for s in &self.statics {
            consider(s, false);
        }
        if let Some(d) = &self.drawer {
            for p in d.parts.iter().chain(std::iter::once(&d.knob)) {
                consider(p, true);
            }
        }
        for (j, o) in self.objects.iter().enumerate() {
            if j != i {
                // On something that lies in the drawer, it lies in the drawer too.
                consider(&o.solid, o.in_drawer);
            }
        }
        let (fall, support, drawer) = landing;
        let drop = (fall - REST_CLEARANCE).max(0.0);
        let rest = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, -drop),
            UnitQuaternion::identity(),
        ) * level;
        self.objects[i].solid.set_pose(rest)?;
        if fall <= 0.0 && support != "floor" {
            problems.push(format!("'{name}' is let go of inside '{support}'"));
        }
        if let Some(edge) = self.overhang(&rest.translation.vector, &support) {
            problems.push(format!(
                "'{name}' would tip off '{support}': its centre lies {:.1} mm past the edge",
                1e3 * edge
            ));
        }
        self.objects[i].support = Some(support.clone());
        self.objects[i].in_drawer = drawer;
        Ok(Settled {
            support,
            fall: drop,
            tilt,
            problems,
        })
    }

    /// The solid called `name` (static, drawer part or object).
    pub(super) fn solid(&self, name: &str) -> Option<&Solid> {
        self.statics
            .iter()
            .chain(self.drawer.iter().flat_map(|d| d.parts.iter()))
            .chain(self.drawer.iter().map(|d| &d.knob))
            .chain(self.objects.iter().map(|o| &o.solid))
            .find(|s| s.name == name)
    }

    /// How far `centre` (xy) lies outside the top face of the box `support`, `None` when it
    /// lies over it (or `support` is the floor).
    pub(super) fn overhang(&self, centre: &Vector3<f64>, support: &str) -> Option<f64> {
        let s = self.solid(support)?;
        let local = s.pose.inverse() * Point3::from(*centre);
        let (c, h) = s.shape.local_aabb();
        let dx = (local.x - c.x).abs() - h.x;
        let dy = (local.y - c.y).abs() - h.y;
        let out = dx.max(0.0).hypot(dy.max(0.0));
        (out > 0.0).then_some(out)
    }
}
