//! Where things are as the planner walks through a candidate: every object's pose, what the
//! hand carries, the drawer's opening and what lies in it. This is the planner's own
//! bookkeeping, from which it builds each phase's world for the optimisers; the verifier
//! rebuilds the worlds itself from the actions and the trajectory.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};

use crate::actions::{Holding, Step, Target};
use crate::drawer;
use crate::task::Task;
use crate::trajectory::{Attachment, PhaseGeometry, PlacedBody, Touch};

/// Where things are between two keyframes.
#[derive(Debug, Clone)]
pub(crate) struct Walk {
    /// Every object's pose.
    pub(crate) objects: Vec<(String, Isometry3<f64>)>,
    /// The object in the hand.
    pub(crate) carried: Option<Attachment>,
    /// The drawer's opening.
    pub(crate) opening: f64,
    /// Objects lying in the drawer.
    pub(crate) in_drawer: Vec<String>,
}

impl Walk {
    /// Everything where the task starts.
    pub(crate) fn start(task: &Task, drawer: Option<&robots::scene::Drawer>) -> Walk {
        Walk {
            objects: task
                .scene
                .objects
                .iter()
                .map(|o| (o.name.clone(), o.world_from_object))
                .collect(),
            carried: None,
            opening: drawer.map_or(0.0, |d| d.clamp_opening(d.opening)),
            in_drawer: Vec::new(),
        }
    }

    /// The drawer moved to `to`, with whatever lies in it.
    pub(crate) fn move_drawer(&mut self, d: &robots::scene::Drawer, to: f64) {
        let moved = drawer::shift(d, self.opening, to);
        for (n, pose) in &mut self.objects {
            if self.in_drawer.contains(n) {
                pose.translation.vector += moved;
            }
        }
        self.opening = to;
    }

    /// What the robot must avoid in the next phase: the objects (not the carried one) and the
    /// drawer at its opening, of which the hand may touch those in `touch` where they say.
    /// During a `rail` phase the drawer is in the hand (the caller attaches it) and the objects
    /// inside it ride along, so neither is placed.
    pub(crate) fn geometry(
        &self,
        task: &Task,
        drawer: Option<&robots::scene::Drawer>,
        touch: Vec<Touch>,
        rail: bool,
    ) -> PhaseGeometry {
        let carried = self.carried.as_ref().map(|a| a.object.as_str());
        let mut placed: Vec<PlacedBody> = self
            .objects
            .iter()
            .filter(|(n, _)| Some(n.as_str()) != carried)
            .filter(|(n, _)| !(rail && self.in_drawer.contains(n)))
            .filter_map(|(n, pose)| {
                task.scene
                    .objects
                    .iter()
                    .find(|o| &o.name == n)
                    .map(|o| PlacedBody {
                        name: n.clone(),
                        shape: o.shape(),
                        world_from_body: *pose,
                    })
            })
            .collect();
        if let Some(d) = drawer
            && !rail
        {
            placed.extend(drawer::parts(d, self.opening, true));
        }
        let touch = touch
            .into_iter()
            .filter(|t| placed.iter().any(|p| p.name == t.body))
            .collect();
        PhaseGeometry {
            placed,
            attached: if rail { None } else { self.carried.clone() },
            touch,
        }
    }

    /// Applies `step`'s switch, done with the hand at `hand`.
    pub(crate) fn step(
        &mut self,
        task: &Task,
        drawer: Option<&robots::scene::Drawer>,
        step: &Step<'_>,
        hand: &Isometry3<f64>,
    ) {
        if let Some(Holding::Object(object)) = step.grasps() {
            let pose = self
                .objects
                .iter()
                .find(|(n, _)| n == object)
                .map(|(_, p)| *p);
            self.carried = pose
                .zip(task.scene.objects.iter().find(|o| o.name == object))
                .map(|(pose, o)| Attachment {
                    object: object.to_string(),
                    shape: o.shape(),
                    ee_from_object: hand.inverse() * pose,
                });
        }
        match step.releases() {
            Some(Holding::Object(object)) => self.release(task, drawer, step, object, hand),
            Some(Holding::Drawer) => {
                if let (Some(d), Some(end)) = (drawer, step.rail()) {
                    self.move_drawer(d, end.opening(d.travel));
                }
            }
            None => {}
        }
    }

    /// The carried `object` let go of at `hand`: on a support it settles level on the
    /// support's top, keeping its yaw; into the drawer it falls onto the drawer's bottom.
    fn release(
        &mut self,
        task: &Task,
        drawer: Option<&robots::scene::Drawer>,
        step: &Step<'_>,
        object: &str,
        hand: &Isometry3<f64>,
    ) {
        let into_drawer = matches!(step.meaning.target, Target::DrawerDrop { .. });
        if into_drawer && drawer.is_none() {
            return;
        }
        let Some(att) = self.carried.take() else {
            return;
        };
        let released = hand * att.ee_from_object;
        let (_, _, yaw) = released.rotation.euler_angles();
        let half_z = task
            .scene
            .objects
            .iter()
            .find(|o| o.name == object)
            .map_or(0.0, |o| 0.5 * o.size.z);
        let rest = match drawer.filter(|_| into_drawer) {
            Some(d) => {
                let at = Point3::from(released.translation.vector);
                drawer::rest_point(d, self.opening, &at, half_z).coords
            }
            None => {
                // Released a little over its slot.
                let v = released.translation.vector;
                let z = step
                    .support()
                    .and_then(|s| task.scene.support_top(s))
                    .map_or(v.z, |top| top + half_z + crate::task::REST_GAP);
                nalgebra::Vector3::new(v.x, v.y, z)
            }
        };
        let placed = Isometry3::from_parts(
            Translation3::from(rest),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        );
        for (n, pose) in &mut self.objects {
            if n == object {
                *pose = placed;
            }
        }
        if into_drawer {
            self.in_drawer.push(object.to_string());
        }
    }
}
