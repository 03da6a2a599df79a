//! The goal, read off the verifier's final world: an object is `on` a support only when it
//! rests on it (what it fell onto is that support) with its centre over the support's top; it
//! is `in-drawer` only when it rests in the drawer, inside the drawer's box; the drawer is open
//! or closed by where it stands on its rail; the hand's facts by what it holds. A fact the
//! verifier has no geometric reading of does not hold.

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use super::world::{Held, World};
use crate::pddl::{Fact, Goal};
use crate::task::Task;

/// A drawer this far open or more is open, metres; less than [`CLOSED`] is closed.
const OPEN: f64 = 0.01;
/// A drawer less than this far open is closed, metres.
const CLOSED: f64 = 0.005;

/// Where an object rests (plan.json `initial_objects` and `final_objects`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FinalObject {
    /// The object.
    pub name: String,
    /// Its centre, metres.
    pub position: [f64; 3],
    /// Its heading about the vertical, radians.
    pub yaw: f64,
    /// What it rests on (a table, tray, drawer part, another object or `floor`); `None` while
    /// the hand holds it.
    pub support: Option<String>,
    /// Whether it lies in the drawer.
    pub in_drawer: bool,
}

/// Where every object of `world` is.
pub(super) fn final_objects(world: &World) -> Vec<FinalObject> {
    world
        .objects
        .iter()
        .map(|o| {
            let p = o.solid.pose.translation.vector;
            let x = o.solid.pose.rotation * nalgebra::Vector3::x();
            FinalObject {
                name: o.solid.name.clone(),
                position: [p.x, p.y, p.z],
                yaw: x.y.atan2(x.x),
                support: o.support.clone(),
                in_drawer: o.in_drawer,
            }
        })
        .collect()
}

/// Whether one of the task's goals holds in `world`; `Err` gives why the first does not.
pub(super) fn check(task: &Task, world: &World) -> Result<(), String> {
    let mut first = None;
    for goal in &task.goals {
        match one(goal, world) {
            Ok(()) => return Ok(()),
            Err(e) => {
                first.get_or_insert(e);
            }
        }
    }
    first.map_or(Ok(()), Err)
}

fn one(goal: &Goal, world: &World) -> Result<(), String> {
    for f in &goal.positive {
        holds(f, world).map_err(|why| format!("goal {f} does not hold: {why}"))?;
    }
    for f in &goal.negative {
        if let Some(positive) = negated(f) {
            holds(&positive, world)
                .map_err(|why| format!("goal (not {f}) does not hold: {why}"))?;
            continue;
        }
        match holds(f, world) {
            Ok(()) => return Err(format!("goal (not {f}) does not hold: {f} does")),
            Err(why) if why.starts_with(NO_READING) => {
                return Err(format!("goal (not {f}) cannot be checked: {why}"));
            }
            Err(_) => {}
        }
    }
    Ok(())
}

const NO_READING: &str = "the verifier has no geometric reading of";

/// Whether fact `f` holds in `world`; `Err` says why not.
fn holds(f: &Fact, world: &World) -> Result<(), String> {
    let arg = |i: usize| {
        f.args
            .get(i)
            .map(String::as_str)
            .ok_or_else(|| format!("{f} lacks argument {}", i + 1))
    };
    let object = |name: &str| {
        world
            .object(name)
            .ok_or_else(|| format!("the scene has no object '{name}'"))
    };
    match f.predicate.as_str() {
        "on" => {
            let (o, s) = (arg(0)?, arg(1)?);
            let i = object(o)?;
            let item = &world.objects[i];
            let p = item.solid.pose.translation.vector;
            match item.support.as_deref() {
                None => Err(format!("the hand still holds '{o}'")),
                Some(on) if on != s => Err(format!(
                    "'{o}' rests on '{on}' at ({:.3}, {:.3}, {:.3})",
                    p.x, p.y, p.z
                )),
                Some(_) => match world.overhang(&p, s) {
                    Some(edge) => Err(format!(
                        "'{o}' rests on '{s}' with its centre {:.1} mm past its edge",
                        1e3 * edge
                    )),
                    None => Ok(()),
                },
            }
        }
        "in-drawer" => {
            let o = arg(0)?;
            let i = object(o)?;
            let d = world
                .drawer
                .as_ref()
                .ok_or_else(|| "the scene has no drawer".to_string())?;
            let item = &world.objects[i];
            let c = Point3::from(item.solid.pose.translation.vector);
            let local = d.pose.inverse() * c;
            let h = 0.5 * d.drawer.size;
            let inside = local.x.abs() <= h.x && local.y.abs() <= h.y && local.z.abs() <= h.z;
            if !item.in_drawer {
                Err(format!(
                    "'{o}' rests on '{}', not in drawer '{}'",
                    item.support.as_deref().unwrap_or("the hand"),
                    d.drawer.name
                ))
            } else if !inside {
                Err(format!(
                    "'{o}' ends at ({:.3}, {:.3}, {:.3}), outside drawer '{}'",
                    c.x, c.y, c.z, d.drawer.name
                ))
            } else {
                Ok(())
            }
        }
        "drawer-open" => {
            let d = world
                .drawer
                .as_ref()
                .ok_or_else(|| "the scene has no drawer".to_string())?;
            if d.opening >= OPEN {
                Ok(())
            } else {
                Err(format!(
                    "drawer '{}' ends {:.3} m open (closed)",
                    d.drawer.name, d.opening
                ))
            }
        }
        "drawer-closed" => {
            let d = world
                .drawer
                .as_ref()
                .ok_or_else(|| "the scene has no drawer".to_string())?;
            if d.opening < CLOSED {
                Ok(())
            } else {
                Err(format!(
                    "drawer '{}' ends {:.3} m open",
                    d.drawer.name, d.opening
                ))
            }
        }
        "handempty" => match &world.held {
            Held::Nothing => Ok(()),
            _ => Err("the hand holds something".to_string()),
        },
        "holding" => {
            let o = arg(0)?;
            let i = object(o)?;
            if world.holds_object(i) {
                Ok(())
            } else {
                Err(format!("the hand does not hold '{o}'"))
            }
        }
        "holding-knob" => match &world.held {
            Held::Drawer { .. } => Ok(()),
            _ => Err("the hand does not hold the drawer's knob".to_string()),
        },
        _ => Err(format!("{NO_READING} '{}'", f.predicate)),
    }
}

/// `(not (drawer-open))` reads as the drawer closed (less than [`CLOSED`] open), not merely
/// "not open": a drawer left 7 mm open is neither.
fn negated(f: &Fact) -> Option<Fact> {
    (f.predicate == "drawer-open").then(|| Fact {
        predicate: "drawer-closed".to_string(),
        args: Vec::new(),
    })
}
