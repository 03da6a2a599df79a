//! The collision queries with their AABB broad phase agree with a brute-force reference that
//! culls nothing: on random configurations of the PR2 in worlds of a few random, rotated
//! bodies, `in_collision` and `first_collision` give the same verdict as testing every link
//! shape against every world shape (and every self-collision pair) with parry directly, the
//! world part and the self part separately; `proximities`, `CollisionWorld::shape_proximities`
//! and `shape_link_proximities` report the same pairs at the same distances as the brute-force
//! `contact` of every pair. The reference is built from the declared shapes
//! (`RobotModel::link_shapes`, `WorldBody::shape`) with `Shape::to_parry`, not from the
//! model's cached parry shapes. Two deliberately wrong broad phases (rotation ignored, margin
//! ignored) are shown to be caught by the same comparison on the same kind of cases.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::cell::Cell;
use std::f64::consts::PI;
use std::path::Path;

use nalgebra::{Isometry3, Vector3};
use parry3d_f64::math::Pose;
use parry3d_f64::query;
use parry3d_f64::shape::SharedShape;
use proptest::prelude::*;
use proptest::test_runner::{RngAlgorithm, TestError, TestRng, TestRunner};
use robots::collision::{first_collision, in_collision, proximities, shape_link_proximities};
use robots::geometry::to_pose;
use robots::{
    CollisionWorld, FkState, FreeShape, LoadOptions, Proximity, ProximityOther, RobotModel, Shape,
};

/// Distance queries are asked for pairs closer than this, metres.
const MARGIN: f64 = 0.05;
/// Two distances of the same pair agree to this, metres: the reference places the shapes by
/// another product order, and parry's iterative distance (GJK) amplifies the rounding to about
/// 1e-9 m.
const TOL: f64 = 1e-6;

fn pr2() -> RobotModel {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("pr2");
    RobotModel::load(&dir, &LoadOptions::default()).unwrap()
}

/// A random case: the configuration as fractions of each joint's range, a few world bodies,
/// and a free shape (a carried object).
#[derive(Debug, Clone)]
struct Case {
    fractions: Vec<f64>,
    bodies: Vec<(Shape, Isometry3<f64>)>,
    free: (Shape, Isometry3<f64>),
}

fn shape() -> impl Strategy<Value = Shape> {
    prop_oneof![
        4 => (0.01..0.4f64, 0.01..0.4f64, 0.01..0.4f64).prop_map(|(x, y, z)| Shape::Box {
            half_extents: Vector3::new(x, y, z),
        }),
        1 => (0.01..0.2f64, 0.01..0.4f64).prop_map(|(radius, half_length)| Shape::Cylinder {
            radius,
            half_length,
        }),
        1 => (0.01..0.25f64).prop_map(|radius| Shape::Sphere { radius }),
        1 => (0.01..0.2f64, 0.0..0.4f64).prop_map(|(radius, half_length)| Shape::Capsule {
            radius,
            half_length,
        }),
    ]
}

/// A pose round the robot (which stands within half a metre of the origin), any orientation.
fn pose() -> impl Strategy<Value = Isometry3<f64>> {
    (
        (-1.3..1.3f64, -1.3..1.3f64, 0.0..1.7f64),
        (-PI..PI, -PI..PI, -PI..PI),
    )
        .prop_map(|((x, y, z), (a, b, c))| {
            // An axis-angle vector of length below pi.
            Isometry3::new(Vector3::new(x, y, z), Vector3::new(a, b, c) / 3f64.sqrt())
        })
}

fn case(dof: usize) -> impl Strategy<Value = Case> {
    (
        proptest::collection::vec(0.0..1.0f64, dof),
        proptest::collection::vec((shape(), pose()), 1..6),
        (shape(), pose()),
    )
        .prop_map(|(fractions, bodies, free)| Case {
            fractions,
            bodies,
            free,
        })
}

/// The configuration of a case: the base within half a metre of the origin, any yaw, every
/// chain joint anywhere in its limits.
fn configuration(model: &RobotModel, fractions: &[f64]) -> Vec<f64> {
    fractions
        .iter()
        .zip(model.limits())
        .enumerate()
        .map(|(i, (f, l))| match i {
            0 | 1 => -0.5 + f,
            2 => -PI + 2.0 * PI * f,
            _ => l.lower + f * (l.upper - l.lower),
        })
        .collect()
}

fn world_of(case: &Case) -> CollisionWorld {
    let mut world = CollisionWorld::new();
    for (i, (shape, pose)) in case.bodies.iter().enumerate() {
        world
            .add(&format!("body{i}"), shape.clone(), *pose)
            .unwrap();
    }
    world
}

/// How the reference culls before the narrow phase: not at all (right), or deliberately wrong.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Culling {
    /// Every pair goes to the narrow phase.
    None,
    /// Bug: bounding boxes of the shapes in their own frames, moved but not rotated.
    UnrotatedBoxes,
    /// Bug: distance pairs culled with touching boxes (the margin forgotten).
    NoMargin,
}

/// A shape placed in the world, for the reference.
struct Placed {
    /// The robot link (or world body index).
    owner: usize,
    /// The frame it rides on (0 for world bodies).
    frame: usize,
    shape: SharedShape,
    pose: Pose,
    /// The world box that `Culling::UnrotatedBoxes` wrongly uses: (mins, maxs).
    unrotated: ([f64; 3], [f64; 3]),
}

fn place(owner: usize, frame: usize, shape: &Shape, world_from_shape: &Isometry3<f64>) -> Placed {
    let (parry, local) = shape.to_parry().unwrap();
    let (centre, half) = shape.local_aabb();
    let c = world_from_shape.translation.vector + centre.coords;
    Placed {
        owner,
        frame,
        shape: parry,
        pose: to_pose(&(world_from_shape * local)),
        unrotated: (
            [c.x - half.x, c.y - half.y, c.z - half.z],
            [c.x + half.x, c.y + half.y, c.z + half.z],
        ),
    }
}

/// Every link shape of the robot at the state's configuration, from the declared shapes.
fn robot_shapes(model: &RobotModel, state: &FkState) -> Vec<Placed> {
    model
        .link_shapes()
        .map(|ls| {
            let world_from_shape = state.frame(ls.frame) * ls.frame_from_geometry;
            place(ls.link, ls.frame, ls.shape, &world_from_shape)
        })
        .collect()
}

fn world_shapes(world: &CollisionWorld) -> Vec<Placed> {
    world
        .bodies()
        .iter()
        .enumerate()
        .map(|(b, body)| place(b, 0, &body.shape, &body.world_from_body))
        .collect()
}

/// Whether the reference's culling lets the pair through to the narrow phase.
fn kept(culling: Culling, a: &Placed, b: &Placed, margin: f64) -> bool {
    match culling {
        Culling::None => true,
        Culling::NoMargin => {
            let (ab, bb) = (a.shape.compute_aabb(&a.pose), b.shape.compute_aabb(&b.pose));
            ab.mins.x <= bb.maxs.x
                && bb.mins.x <= ab.maxs.x
                && ab.mins.y <= bb.maxs.y
                && bb.mins.y <= ab.maxs.y
                && ab.mins.z <= bb.maxs.z
                && bb.mins.z <= ab.maxs.z
        }
        Culling::UnrotatedBoxes => (0..3).all(|i| {
            a.unrotated.0[i] <= b.unrotated.1[i] + margin
                && b.unrotated.0[i] <= a.unrotated.1[i] + margin
        }),
    }
}

/// Whether two placed shapes overlap (every shape here is a primitive parry supports).
fn intersects(culling: Culling, a: &Placed, b: &Placed) -> bool {
    kept(culling, a, b, 0.0)
        && query::intersection_test(&a.pose, &*a.shape, &b.pose, &*b.shape)
            .unwrap()
            .intersecting
}

/// A pair closer than the margin: (robot link, the other side, signed distance).
type Near = (usize, ProximityOther, f64);

fn contact(culling: Culling, a: &Placed, b: &Placed, margin: f64) -> Option<f64> {
    if !kept(culling, a, b, margin) {
        return None;
    }
    query::contact(&a.pose, &*a.shape, &b.pose, &*b.shape, margin)
        .unwrap()
        .map(|c| c.dist)
}

/// The reference's answers for one configuration and world.
struct Reference {
    /// (link name, body name) of every intersecting robot-world pair.
    world_hits: Vec<(String, String)>,
    /// (link name, link name) of every intersecting self-collision pair.
    self_hits: Vec<(String, String)>,
    /// Every robot-world and self pair closer than the margin.
    near: Vec<Near>,
    /// (body, distance) of the free shape against the world.
    free_near: Vec<(usize, f64)>,
    /// (link, distance) of the free shape against the links not in the hand.
    free_links: Vec<(usize, f64)>,
}

fn reference(
    model: &RobotModel,
    state: &FkState,
    world: &CollisionWorld,
    free: &(Shape, Isometry3<f64>),
    culling: Culling,
) -> Reference {
    let links = robot_shapes(model, state);
    let bodies = world_shapes(world);
    let name = |link: usize| model.links()[link].name.clone();
    let mut r = Reference {
        world_hits: Vec::new(),
        self_hits: Vec::new(),
        near: Vec::new(),
        free_near: Vec::new(),
        free_links: Vec::new(),
    };
    for g in &links {
        for b in &bodies {
            if intersects(culling, g, b) {
                r.world_hits
                    .push((name(g.owner), world.bodies()[b.owner].name.clone()));
            }
            if let Some(d) = contact(culling, g, b, MARGIN) {
                r.near.push((g.owner, ProximityOther::World(b.owner), d));
            }
        }
    }
    // The wrong broad phases are wrong against the world only: what is caught is caught there.
    for &(a, b) in model.self_collision_geometry_pairs() {
        let (ga, gb) = (&links[a], &links[b]);
        if intersects(Culling::None, ga, gb) {
            r.self_hits.push((name(ga.owner), name(gb.owner)));
        }
        if let Some(d) = contact(Culling::None, ga, gb, MARGIN) {
            let other = ProximityOther::Robot {
                link: gb.owner,
                frame: gb.frame,
            };
            r.near.push((ga.owner, other, d));
        }
    }
    let f = place(usize::MAX, 0, &free.0, &free.1);
    for b in &bodies {
        if let Some(d) = contact(culling, &f, b, MARGIN) {
            r.free_near.push((b.owner, d));
        }
    }
    for g in &links {
        if model.hand_links().contains(&g.owner) {
            continue;
        }
        if let Some(d) = contact(culling, &f, g, MARGIN) {
            r.free_links.push((g.owner, d));
        }
    }
    r
}

/// Whether two lists of (key, distance) are the same multiset, distances within [`TOL`]; a
/// pair at the margin itself may be in one list and not the other.
fn same_pairs<K: PartialEq + std::fmt::Debug>(
    what: &str,
    got: &[(K, f64)],
    want: &[(K, f64)],
) -> Result<(), String> {
    let mut left: Vec<Option<&(K, f64)>> = want.iter().map(Some).collect();
    for g in got {
        let found = left
            .iter_mut()
            .find(|w| w.is_some_and(|(k, d)| *k == g.0 && (d - g.1).abs() <= TOL));
        match found {
            Some(slot) => *slot = None,
            None if (g.1 - MARGIN).abs() <= TOL => {}
            None => return Err(format!("{what}: {g:?} is not in the reference {want:?}")),
        }
    }
    if let Some(missed) = left
        .into_iter()
        .flatten()
        .find(|(_, d)| (d - MARGIN).abs() > TOL)
    {
        return Err(format!(
            "{what}: the reference's {missed:?} is missing from {got:?}"
        ));
    }
    Ok(())
}

/// What a case exercised, counted over a run.
#[derive(Debug, Default)]
struct Seen {
    world_hits: Cell<usize>,
    self_hits: Cell<usize>,
    free: Cell<usize>,
    /// Cases with a robot-world pair apart but within the margin.
    near: Cell<usize>,
}

fn bump(c: &Cell<usize>, yes: bool) {
    c.set(c.get() + usize::from(yes));
}

/// Which of the queries [`compare`] checks.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Checks {
    /// Every query.
    All,
    /// `in_collision` and `first_collision`.
    Verdicts,
    /// `proximities`, `shape_proximities`, `shape_link_proximities`.
    Distances,
}

/// Compares the robot crate's queries with the reference on one case.
fn compare(
    model: &RobotModel,
    case: &Case,
    culling: Culling,
    checks: Checks,
    seen: &Seen,
) -> Result<(), String> {
    let q = configuration(model, &case.fractions);
    let world = world_of(case);
    let mut state = FkState::new(model);
    state.update(model, &q);
    let r = reference(model, &state, &world, &case.free, culling);
    bump(&seen.world_hits, !r.world_hits.is_empty());
    bump(&seen.self_hits, !r.self_hits.is_empty());
    bump(
        &seen.free,
        r.world_hits.is_empty() && r.self_hits.is_empty(),
    );
    bump(
        &seen.near,
        r.near
            .iter()
            .any(|(_, o, d)| matches!(o, ProximityOther::World(_)) && *d > 0.0),
    );
    let why = |what: &str| format!("{what} at q = {q:?}");
    if checks != Checks::Distances {
        verdicts(model, &mut state, &world, &r).map_err(|e| why(&e))?;
    }
    if checks != Checks::Verdicts {
        distances(model, &mut state, &world, &case.free, &r).map_err(|e| why(&e))?;
    }
    Ok(())
}

/// `in_collision` (the self part alone, then with the world) and `first_collision` against the
/// reference.
fn verdicts(
    model: &RobotModel,
    state: &mut FkState,
    world: &CollisionWorld,
    r: &Reference,
) -> Result<(), String> {
    // The self part alone (an empty world), then both together.
    let self_colliding = !r.self_hits.is_empty();
    if in_collision(model, state, &CollisionWorld::new()) != self_colliding {
        return Err(format!(
            "self-collision verdict differs: reference hits {:?}",
            r.self_hits
        ));
    }
    let expect = !r.world_hits.is_empty() || !r.self_hits.is_empty();
    if in_collision(model, state, world) != expect {
        return Err(format!(
            "collision verdict differs: reference world hits {:?}, self hits {:?}",
            r.world_hits, r.self_hits
        ));
    }
    // The first colliding pair is a real one, the world's first.
    match first_collision(model, state, world) {
        None if expect => Err("first_collision found nothing".to_owned()),
        None => Ok(()),
        Some(pair) => {
            let named = (pair.link.clone(), pair.other.clone());
            let ok = if r.world_hits.is_empty() {
                pair.self_collision
                    && (r.self_hits.contains(&named)
                        || r.self_hits.contains(&(named.1.clone(), named.0.clone())))
            } else {
                !pair.self_collision && r.world_hits.contains(&named)
            };
            if ok {
                Ok(())
            } else {
                Err(format!(
                    "first_collision says {pair}; reference world hits {:?}, self hits {:?}",
                    r.world_hits, r.self_hits
                ))
            }
        }
    }
}

/// `proximities`, `shape_proximities` and `shape_link_proximities` against the reference.
fn distances(
    model: &RobotModel,
    state: &mut FkState,
    world: &CollisionWorld,
    free_shape: &(Shape, Isometry3<f64>),
    r: &Reference,
) -> Result<(), String> {
    // Distances below the margin, robot against world and itself.
    let mut out: Vec<Proximity> = Vec::new();
    proximities(model, state, world, MARGIN, &mut out);
    let got: Vec<((usize, ProximityOther), f64)> = out
        .iter()
        .map(|p| ((p.link, p.other), p.distance))
        .collect();
    let want: Vec<((usize, ProximityOther), f64)> =
        r.near.iter().map(|&(l, o, d)| ((l, o), d)).collect();
    same_pairs("proximities", &got, &want)?;

    // A free shape against the world, and against the links outside the hand.
    let (shape, world_from_shape) = free_shape;
    let free = FreeShape::new(shape).unwrap();
    let mut out = Vec::new();
    world.shape_proximities(&free, world_from_shape, MARGIN, &mut out);
    let got: Vec<(usize, f64)> = out.iter().map(|p| (p.body, p.distance)).collect();
    same_pairs("shape_proximities", &got, &r.free_near)?;
    let skip: Vec<bool> = (0..model.links().len())
        .map(|l| model.hand_links().contains(&l))
        .collect();
    let mut out = Vec::new();
    shape_link_proximities(
        model,
        state,
        &free,
        world_from_shape,
        MARGIN,
        &skip,
        &mut out,
    );
    let got: Vec<(usize, f64)> = out.iter().map(|p| (p.link, p.distance)).collect();
    same_pairs("shape_link_proximities", &got, &r.free_links)
}

fn runner(cases: u32, deterministic: bool) -> TestRunner {
    let config = ProptestConfig {
        cases,
        failure_persistence: None,
        max_shrink_iters: 64,
        ..ProptestConfig::default()
    };
    if deterministic {
        TestRunner::new_with_rng(config, TestRng::deterministic_rng(RngAlgorithm::ChaCha))
    } else {
        TestRunner::new(config)
    }
}

#[test]
fn the_broad_phase_agrees_with_brute_force() {
    let model = pr2();
    assert!(model.geometry_count() > 20, "{}", model.geometry_count());
    assert!(!model.self_collision_geometry_pairs().is_empty());
    let seen = Seen::default();
    let cases = 1000;
    let result = runner(cases, false).run(&case(model.dof()), |c| {
        compare(&model, &c, Culling::None, Checks::All, &seen).map_err(TestCaseError::fail)
    });
    if let Err(e) = result {
        panic!("{e}");
    }
    // The cases were not all alike: world collisions, self-collisions, free configurations and
    // near pairs all came up (counts over the cases run, shrinking aside).
    eprintln!("{seen:?} over {cases} cases");
    for (what, n) in [
        ("world collisions", seen.world_hits.get()),
        ("self-collisions", seen.self_hits.get()),
        ("free configurations", seen.free.get()),
        ("robot-world pairs within the margin", seen.near.get()),
    ] {
        assert!(n >= 10, "only {n} cases with {what}: {seen:?}");
    }
}

#[test]
fn the_comparison_catches_a_wrong_broad_phase() {
    let model = pr2();
    // Rotation ignored: caught by the collision verdicts; the margin forgotten: caught by the
    // distances (the verdicts, which use no margin, cannot see it). Both wrong against the
    // world only.
    for (culling, checks, expect) in [
        (Culling::UnrotatedBoxes, Checks::Verdicts, "collision"),
        (Culling::NoMargin, Checks::Distances, "proximities"),
    ] {
        let seen = Seen::default();
        let result = runner(300, true).run(&case(model.dof()), |c| {
            compare(&model, &c, culling, checks, &seen).map_err(TestCaseError::fail)
        });
        match result {
            Err(TestError::Fail(why, _)) => {
                eprintln!("{culling:?} caught: {why}");
                assert!(why.message().contains(expect), "{why}");
                assert!(!why.message().contains("self-collision verdict"), "{why}");
            }
            other => panic!("a reference with {culling:?} culling was not caught: {other:?}"),
        }
    }
}
