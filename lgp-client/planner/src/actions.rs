//! What each action of a domain means geometrically: the kinematic switches of LGP, declared
//! once as data. The symbolic search reads where an action sends the end effector
//! ([`Target`]); the planner and the independent verifier read what the hand closes round or
//! lets go of at the action's keyframe ([`Switch`]) and whether the motion that ends there is
//! guided along the drawer's rail ([`Meaning::rail`]). Nothing else in the crate decides an
//! action's meaning by its name.
//!
//! A plan's phase `k` is the motion that ends at action `k`'s keyframe; the switch of action
//! `k` happens there, so during phase `k` the hand holds what the switches of actions
//! `0 .. k` left in it.
//!
//! Contacts follow from the switches, as an allowed-collision rule: the robot's hand links
//! (robot.toml `[grasp] hand_links`) may touch what action `k` grasps during the last part of
//! phase `k` (the final approach) and what it releases during the first part of phase `k + 1`
//! (the retreat), and the hand always touches what it holds. Every other contact is a
//! collision.

use serde::{Deserialize, Serialize};

use crate::pddl::{Domain, GroundAction};

/// Where an action sends the end effector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// The centre of the object named by argument `object`, where it rests.
    ObjectCentre {
        /// Argument index of the object.
        object: usize,
    },
    /// A free slot on the support named by argument `support`, the object (argument
    /// `object`) released a little over it.
    FreeSlot {
        /// Argument index of the object.
        object: usize,
        /// Argument index of the support (a table or tray).
        support: usize,
    },
    /// The drawer's knob, with the drawer where the symbolic state has it (`Current`) or at
    /// one end of its rail.
    Knob {
        /// Where the drawer is when the hand reaches the knob.
        at: KnobAt,
    },
    /// A point over the open drawer's interior, where the object (argument `object`) is let
    /// go of.
    DrawerDrop {
        /// Argument index of the object.
        object: usize,
    },
}

/// Where the drawer is for a [`Target::Knob`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KnobAt {
    /// Where the symbolic state has it (open or closed).
    Current,
    /// At an end of its rail.
    End(RailEnd),
}

/// An end of the drawer's rail.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RailEnd {
    /// Pulled out by its full travel.
    Open,
    /// Pushed shut.
    Closed,
}

impl RailEnd {
    /// The opening at this end for a drawer of travel `travel`, metres.
    pub fn opening(self, travel: f64) -> f64 {
        match self {
            RailEnd::Open => travel,
            RailEnd::Closed => 0.0,
        }
    }
}

/// What the hand holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Held {
    /// The object named by this argument.
    Object(usize),
    /// The drawer, by its knob (whatever lies in the drawer moves with it).
    Drawer,
}

/// What happens at an action's keyframe.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Switch {
    /// The hand closes round it: from the keyframe on it moves with the hand.
    Grasp(Held),
    /// The hand opens: an object falls onto whatever is under it and comes to rest there; the
    /// drawer stays at the opening it was brought to.
    Release(Held),
}

/// One action of a plan, as plan.json lists it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PlanAction {
    /// Action name.
    pub name: String,
    /// Its arguments.
    pub args: Vec<String>,
}

/// The geometric meaning of one action schema.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Meaning {
    /// The PDDL action name.
    pub name: &'static str,
    /// What its parameters are, in order (for messages and the arity check).
    pub parameters: &'static [&'static str],
    /// Where the end effector goes.
    pub target: Target,
    /// What happens at the keyframe.
    pub switch: Switch,
    /// The motion that ends at this keyframe moves the drawer (held by its knob) along its
    /// rail to this end; it is computed along the rail, not optimised.
    pub rail: Option<RailEnd>,
}

/// Every action the planner knows. A domain may use any subset; an action it declares that is
/// not here is refused when the task is loaded ([`check_domain`]).
pub const ACTIONS: &[Meaning] = &[
    Meaning {
        name: "pick",
        parameters: &["object", "support"],
        target: Target::ObjectCentre { object: 0 },
        switch: Switch::Grasp(Held::Object(0)),
        rail: None,
    },
    Meaning {
        name: "place",
        parameters: &["object", "support"],
        target: Target::FreeSlot {
            object: 0,
            support: 1,
        },
        switch: Switch::Release(Held::Object(0)),
        rail: None,
    },
    Meaning {
        name: "drop",
        parameters: &["object"],
        target: Target::DrawerDrop { object: 0 },
        switch: Switch::Release(Held::Object(0)),
        rail: None,
    },
    Meaning {
        name: "take_knob",
        parameters: &[],
        target: Target::Knob {
            at: KnobAt::Current,
        },
        switch: Switch::Grasp(Held::Drawer),
        rail: None,
    },
    Meaning {
        name: "open_drawer",
        parameters: &[],
        target: Target::Knob {
            at: KnobAt::End(RailEnd::Open),
        },
        switch: Switch::Release(Held::Drawer),
        rail: Some(RailEnd::Open),
    },
    Meaning {
        name: "close_drawer",
        parameters: &[],
        target: Target::Knob {
            at: KnobAt::End(RailEnd::Closed),
        },
        switch: Switch::Release(Held::Drawer),
        rail: Some(RailEnd::Closed),
    },
];

/// The meaning of the action named `name`, if the planner knows it.
pub fn meaning(name: &str) -> Option<&'static Meaning> {
    ACTIONS.iter().find(|m| m.name == name)
}

/// The names of every known action, for messages.
pub fn known_names() -> String {
    ACTIONS
        .iter()
        .map(|m| m.name)
        .collect::<Vec<_>>()
        .join(", ")
}

/// One action of a plan (a ground action, or a plan.json action) with its meaning resolved:
/// the objects its arguments name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Step<'a> {
    /// The action's name.
    pub name: &'a str,
    /// Its arguments, in parameter order.
    pub args: &'a [String],
    /// What it means.
    pub meaning: &'static Meaning,
}

impl<'a> Step<'a> {
    /// Resolves a ground action.
    ///
    /// # Errors
    /// When the planner knows no action of that name, or it has too few arguments.
    pub fn of(action: &'a GroundAction) -> Result<Step<'a>, String> {
        Step::new(&action.name, &action.args)
    }

    /// Resolves action `name` with `args`.
    ///
    /// # Errors
    /// When the planner knows no action of that name, or it has too few arguments.
    pub fn new(name: &'a str, args: &'a [String]) -> Result<Step<'a>, String> {
        let meaning = meaning(name).ok_or_else(|| {
            format!(
                "no geometric meaning is defined for '{name}' (known: {})",
                known_names()
            )
        })?;
        if args.len() < meaning.parameters.len() {
            return Err(format!(
                "({name}{}{}) has {} arguments; '{}' takes ({})",
                if args.is_empty() { "" } else { " " },
                args.join(" "),
                args.len(),
                meaning.name,
                meaning.parameters.join(", ")
            ));
        }
        Ok(Step {
            name,
            args,
            meaning,
        })
    }

    /// Argument `i`.
    fn arg(&self, i: usize) -> Option<&'a str> {
        self.args.get(i).map(String::as_str)
    }

    /// What the hand closes round at the keyframe, if anything.
    pub fn grasps(&self) -> Option<Holding<'a>> {
        match self.meaning.switch {
            Switch::Grasp(h) => self.holding(h),
            Switch::Release(_) => None,
        }
    }

    /// What the hand lets go of at the keyframe, if anything.
    pub fn releases(&self) -> Option<Holding<'a>> {
        match self.meaning.switch {
            Switch::Release(h) => self.holding(h),
            Switch::Grasp(_) => None,
        }
    }

    fn holding(&self, h: Held) -> Option<Holding<'a>> {
        match h {
            Held::Object(i) => self.arg(i).map(Holding::Object),
            Held::Drawer => Some(Holding::Drawer),
        }
    }

    /// The object the action targets or handles, if any (its first object argument).
    pub fn object(&self) -> Option<&'a str> {
        match self.meaning.target {
            Target::ObjectCentre { object }
            | Target::FreeSlot { object, .. }
            | Target::DrawerDrop { object } => self.arg(object),
            Target::Knob { .. } => None,
        }
    }

    /// The support a place action names, if any.
    pub fn support(&self) -> Option<&'a str> {
        match self.meaning.target {
            Target::FreeSlot { support, .. } => self.arg(support),
            _ => None,
        }
    }

    /// Whether the end effector's target is the drawer's knob.
    pub fn at_knob(&self) -> bool {
        matches!(self.meaning.target, Target::Knob { .. })
    }

    /// The rail end the motion ending here moves the drawer to, if it is a rail motion.
    pub fn rail(&self) -> Option<RailEnd> {
        self.meaning.rail
    }
}

/// What a hand holds, by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Holding<'a> {
    /// An object of the scene.
    Object(&'a str),
    /// The scene's drawer (by its knob).
    Drawer,
}

/// Resolves every action of a sequence.
///
/// # Errors
/// The first action the planner cannot give a meaning.
pub fn steps(actions: &[GroundAction]) -> Result<Vec<Step<'_>>, String> {
    actions.iter().map(Step::of).collect()
}

/// `(pick, place)` keyframe pairs between which the hand holds one object: a grasp of an object
/// and the next release of the same object.
pub fn carries(steps: &[Step<'_>]) -> Vec<(usize, usize)> {
    let mut held: Option<(usize, &str)> = None;
    let mut out = Vec::new();
    for (k, s) in steps.iter().enumerate() {
        if let Some(Holding::Object(o)) = s.grasps() {
            held = Some((k, o));
        } else if let Some(Holding::Object(o)) = s.releases()
            && let Some((j, h)) = held.take()
            && h == o
        {
            out.push((j, k));
        }
    }
    out
}

/// Checks that the planner knows every action of `domain`, with enough parameters.
///
/// # Errors
/// Names the first action it does not know, and the domain file.
pub fn check_domain(domain: &Domain) -> Result<(), String> {
    for a in &domain.actions {
        let Some(m) = meaning(&a.name) else {
            return Err(format!(
                "{}: action '{}' has no geometric meaning for the planner (it knows {})",
                domain.origin,
                a.name,
                known_names()
            ));
        };
        if a.parameters.len() < m.parameters.len() {
            return Err(format!(
                "{}: action '{}' has {} parameters; the planner's '{}' takes ({})",
                domain.origin,
                a.name,
                a.parameters.len(),
                m.name,
                m.parameters.join(", ")
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ground(name: &str, args: &[&str]) -> GroundAction {
        GroundAction {
            name: name.into(),
            args: args.iter().map(|s| s.to_string()).collect(),
            pre_pos: Vec::new(),
            pre_neg: Vec::new(),
            add: Vec::new(),
            del: Vec::new(),
        }
    }

    #[test]
    fn names_are_unique_and_argument_indices_in_range() {
        for (i, m) in ACTIONS.iter().enumerate() {
            assert!(ACTIONS[..i].iter().all(|o| o.name != m.name), "{}", m.name);
            let n = m.parameters.len();
            let indices: Vec<usize> = match m.target {
                Target::ObjectCentre { object } | Target::DrawerDrop { object } => vec![object],
                Target::FreeSlot { object, support } => vec![object, support],
                Target::Knob { .. } => vec![],
            };
            assert!(indices.iter().all(|&i| i < n), "{}", m.name);
            if let Switch::Grasp(Held::Object(i)) | Switch::Release(Held::Object(i)) = m.switch {
                assert!(i < n, "{}", m.name);
            }
        }
    }

    #[test]
    fn steps_resolve_what_the_hand_takes_and_leaves() {
        let pick = ground("pick", &["cup", "table"]);
        let place = ground("place", &["cup", "tray"]);
        let knob = ground("take_knob", &[]);
        let open = ground("open_drawer", &[]);
        let s = Step::of(&pick).unwrap();
        assert_eq!(s.grasps(), Some(Holding::Object("cup")));
        assert_eq!(s.releases(), None);
        let s = Step::of(&place).unwrap();
        assert_eq!(s.releases(), Some(Holding::Object("cup")));
        assert_eq!(s.support(), Some("tray"));
        assert_eq!(Step::of(&knob).unwrap().grasps(), Some(Holding::Drawer));
        let s = Step::of(&open).unwrap();
        assert_eq!(s.releases(), Some(Holding::Drawer));
        assert_eq!(s.rail(), Some(RailEnd::Open));
        assert!(s.at_knob());
    }

    #[test]
    fn unknown_actions_and_missing_arguments_are_refused() {
        let e = Step::of(&ground("stack", &["a", "b"])).unwrap_err();
        assert!(e.contains("'stack'") && e.contains("pick, place"), "{e}");
        let e = Step::of(&ground("place", &["a"])).unwrap_err();
        assert!(e.contains("(object, support)"), "{e}");
    }

    #[test]
    fn carries_pair_a_grasp_with_the_release_of_the_same_object() {
        let actions = [
            ground("pick", &["a", "t"]),
            ground("place", &["a", "tray"]),
            ground("take_knob", &[]),
            ground("open_drawer", &[]),
            ground("pick", &["b", "t"]),
            ground("drop", &["b"]),
        ];
        let steps = steps(&actions).unwrap();
        assert_eq!(carries(&steps), vec![(0, 1), (4, 5)]);
    }
}
