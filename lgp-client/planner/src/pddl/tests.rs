//! Tests for the PDDL subset: parsing, validation errors, grounding, search semantics.

use std::collections::{HashMap, HashSet, VecDeque};
use std::path::PathBuf;

use super::*;

fn domains_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/domains")
}

fn load(domain: &str, problem: &str) -> (Domain, Problem) {
    let d = load_domain(domains_dir().join(domain)).unwrap();
    let p = load_problem(domains_dir().join(problem), &d).unwrap();
    (d, p)
}

fn pick_place() -> (Domain, Problem) {
    load("pick_place.pddl", "pick_place_example.pddl")
}

fn drawer() -> (Domain, Problem) {
    load("drawer.pddl", "drawer_example.pddl")
}

/// `line:col` of the first occurrence of `needle` in `text` (1-based, in characters).
fn at(text: &str, needle: &str) -> String {
    let i = text
        .find(needle)
        .unwrap_or_else(|| panic!("{needle:?} not in text"));
    let before = &text[..i];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().unwrap().chars().count() + 1;
    format!("{line}:{col}")
}

/// Asserts that `r` failed with a message starting `origin:<position of needle>: ` and
/// containing `complaint`.
#[track_caller]
fn assert_err<T: std::fmt::Debug>(
    r: Result<T, PddlError>,
    origin: &str,
    text: &str,
    needle: &str,
    complaint: &str,
) {
    let msg = r.unwrap_err().to_string();
    let prefix = format!("{origin}:{}: ", at(text, needle));
    assert!(
        msg.starts_with(&prefix),
        "expected prefix {prefix:?} in {msg:?}"
    );
    assert!(msg.contains(complaint), "expected {complaint:?} in {msg:?}");
}

fn find<'a>(actions: &'a [GroundAction], name: &str, args: &[&str]) -> &'a GroundAction {
    actions
        .iter()
        .find(|a| a.name == name && a.args == args)
        .unwrap_or_else(|| panic!("no ground action ({name} {})", args.join(" ")))
}

/// Runs `plan` from the initial state, asserting each step is applicable; returns the final
/// state.
fn run(actions: &[GroundAction], problem: &Problem, plan: &[(&str, &[&str])]) -> State {
    let mut s = problem.init.clone();
    for (name, args) in plan {
        let a = find(actions, name, args);
        assert!(applicable(a, &s), "{a} not applicable in {s}");
        s = apply(a, &s);
    }
    s
}

/// Breadth-first search over states; returns a shortest plan as indices into `actions`.
fn bfs(actions: &[GroundAction], init: &State, goal: &Goal) -> Option<Vec<usize>> {
    let mut parent: HashMap<State, Option<(State, usize)>> = HashMap::new();
    let mut queue = VecDeque::new();
    parent.insert(init.clone(), None);
    queue.push_back(init.clone());
    while let Some(s) = queue.pop_front() {
        if satisfies(&s, goal) {
            let mut plan = Vec::new();
            let mut cur = s;
            while let Some(Some((prev, a))) = parent.get(&cur).cloned() {
                plan.push(a);
                cur = prev;
            }
            plan.reverse();
            return Some(plan);
        }
        for (i, a) in actions.iter().enumerate() {
            if applicable(a, &s) {
                let next = apply(a, &s);
                if !parent.contains_key(&next) {
                    parent.insert(next.clone(), Some((s.clone(), i)));
                    queue.push_back(next);
                }
            }
        }
    }
    None
}

// ---------------------------------------------------------------------------------------------
// Parsing the shipped files

#[test]
fn parses_pick_place() {
    let (d, p) = pick_place();
    assert_eq!(d.name, "pick_place");
    assert_eq!(d.requirements, [":strips", ":typing"]);
    assert!(d.is_subtype("tray", "surface"));
    assert!(d.is_subtype("table", "object"));
    assert!(!d.is_subtype("movable", "surface"));
    assert_eq!(d.predicates.len(), 3);
    assert_eq!(d.predicate("handempty").unwrap().parameters, []);
    let pick = d.action("pick").unwrap();
    assert_eq!(
        pick.parameters,
        [
            ("?o".to_string(), "movable".to_string()),
            ("?s".to_string(), "surface".to_string())
        ]
    );
    let on = |a: &str, b: &str| Atom {
        predicate: "on".into(),
        args: vec![Term::Var(a.into()), Term::Var(b.into())],
    };
    assert_eq!(
        pick.precondition,
        [
            Literal::Pos(Atom {
                predicate: "handempty".into(),
                args: vec![]
            }),
            Literal::Pos(on("?o", "?s"))
        ]
    );
    assert_eq!(pick.effect_del.len(), 2);
    assert_eq!(pick.effect_add.len(), 1);
    assert_eq!(pick.to_owned().pos.line, 27);

    assert_eq!(p.name, "sort_two_blocks");
    assert_eq!(p.domain, "pick_place");
    assert_eq!(p.objects.len(), 5);
    assert_eq!(p.init.len(), 3);
    assert!(
        p.init
            .contains(&Fact::new("on", ["block_red", "table_middle"]))
    );
    assert_eq!(p.goal.positive.len(), 2);
    assert!(p.goal.negative.is_empty());
    assert_eq!(
        p.objects_of_type(&d, "surface"),
        ["table_middle", "tray_red", "tray_green"]
    );
    assert!(d.static_predicates().is_empty());
}

#[test]
fn parses_drawer() {
    let (d, p) = drawer();
    assert_eq!(d.name, "drawer");
    let names: Vec<&str> = d.actions.iter().map(|a| a.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "take_knob",
            "open_drawer",
            "close_drawer",
            "pick",
            "place",
            "drop"
        ]
    );
    let open = d.action("open_drawer").unwrap();
    assert!(open.parameters.is_empty());
    assert!(open.precondition.contains(&Literal::Neg(Atom {
        predicate: "drawer-open".into(),
        args: vec![]
    })));
    assert_eq!(
        p.goal,
        Goal {
            positive: vec![Fact::new("in-drawer", ["cup"])],
            negative: vec![Fact::new("drawer-open", Vec::<String>::new())],
        }
    );
}

#[test]
fn names_are_case_insensitive_and_comments_ignored() {
    let text = "; leading comment\n(DEFINE (Domain Blocks) ; trailing comment\n\
        (:REQUIREMENTS :STRIPS :Typing)\n(:Types Block)\n\
        (:Predicates (On ?X - BLOCK ?Y) (Clear ?x))\n\
        (:Action Move :Parameters (?A - block ?B) :Precondition (CLEAR ?a) \
         :Effect (and (ON ?a ?b) (Not (clear ?B)))))";
    let d = parse_domain(text, "blocks.pddl").unwrap();
    assert_eq!(d.name, "blocks");
    assert_eq!(d.requirements, [":strips", ":typing"]);
    assert!(d.has_type("block"));
    let mv = d.action("move").unwrap();
    assert_eq!(
        mv.parameters,
        [
            ("?a".to_string(), "block".to_string()),
            ("?b".to_string(), "object".to_string())
        ]
    );
    assert_eq!(mv.effect_add[0].to_string(), "(on ?a ?b)");
    assert_eq!(d.predicate("clear").unwrap().parameters[0].1, "object");

    let p = parse_problem(
        "(define (problem P1) (:domain BLOCKS) (:objects A B - Block)\n\
         (:init (CLEAR a)) (:goal (On A b)))",
        "p1.pddl",
        &d,
    )
    .unwrap();
    assert_eq!(
        p.objects,
        [("a".into(), "block".into()), ("b".into(), "block".into())]
    );
    assert_eq!(p.goal.positive, [Fact::new("on", ["a", "b"])]);
}

#[test]
fn type_hierarchy_and_constants() {
    let text = "(define (domain h)
      (:types cup mug - container container - movable tool)
      (:constants gripper - tool)
      (:predicates (holds ?t - tool ?m - movable) (free ?t - tool))
      (:action grab :parameters (?m - movable)
        :precondition (free gripper)
        :effect (and (holds gripper ?m) (not (free gripper)))))";
    let d = parse_domain(text, "h.pddl").unwrap();
    assert!(d.is_subtype("cup", "movable"));
    assert!(d.is_subtype("mug", "object"));
    assert_eq!(d.types.get("movable").map(String::as_str), Some("object"));
    assert_eq!(d.types.get("tool").map(String::as_str), Some("object"));
    assert!(!d.is_subtype("tool", "movable"));
    assert_eq!(d.constants, [("gripper".into(), "tool".into())]);
    let grab = d.action("grab").unwrap();
    assert_eq!(
        grab.effect_add[0].args,
        [Term::Const("gripper".into()), Term::Var("?m".into())]
    );

    let p = parse_problem(
        "(define (problem q) (:domain h) (:objects c1 - cup m1 - mug box - container)
          (:init (free gripper)) (:goal (holds gripper c1)))",
        "q.pddl",
        &d,
    )
    .unwrap();
    // Subtypes of `movable`, in declaration order.
    assert_eq!(p.objects_of_type(&d, "movable"), ["c1", "m1", "box"]);
    assert_eq!(p.objects_of_type(&d, "tool"), ["gripper"]);
    let g = ground(&d, &p).unwrap();
    assert_eq!(g.len(), 3);
    assert_eq!(g[0].to_string(), "(grab c1)");
    assert_eq!(g[0].add, [Fact::new("holds", ["gripper", "c1"])]);
}

// ---------------------------------------------------------------------------------------------
// Grounding

#[test]
fn grounding_counts_for_the_examples() {
    let (d, p) = pick_place();
    let g = ground(&d, &p).unwrap();
    // pick and place: 2 movables x 3 surfaces each.
    assert_eq!(g.iter().filter(|a| a.name == "pick").count(), 6);
    assert_eq!(g.iter().filter(|a| a.name == "place").count(), 6);
    assert_eq!(g.len(), 12);
    let pick = find(&g, "pick", &["block_red", "tray_green"]);
    assert_eq!(
        pick.pre_pos,
        [
            Fact::new("handempty", Vec::<String>::new()),
            Fact::new("on", ["block_red", "tray_green"])
        ]
    );
    assert_eq!(pick.add, [Fact::new("holding", ["block_red"])]);
    assert_eq!(pick.del.len(), 2);

    let (d, p) = drawer();
    let g = ground(&d, &p).unwrap();
    let shown: Vec<String> = g.iter().map(ToString::to_string).collect();
    assert_eq!(
        shown,
        [
            "(take_knob)",
            "(open_drawer)",
            "(close_drawer)",
            "(pick cup table1)",
            "(place cup table1)",
            "(drop cup)"
        ]
    );
    let open = find(&g, "open_drawer", &[]);
    assert_eq!(
        open.pre_neg,
        [Fact::new("drawer-open", Vec::<String>::new())]
    );
}

const GRID: &str = "(define (domain grid)
  (:requirements :strips :typing :negative-preconditions :equality)
  (:types cell)
  (:predicates (adjacent ?a ?b - cell) (blocked ?c - cell) (at ?c - cell) (visited ?c - cell))
  (:action move
    :parameters (?from ?to - cell)
    :precondition (and (at ?from) (adjacent ?from ?to) (not (blocked ?to)) (not (= ?from ?to)))
    :effect (and (at ?to) (visited ?to) (not (at ?from))))
  (:action stay
    :parameters (?a ?b - cell)
    :precondition (and (at ?a) (= ?a ?b))
    :effect (visited ?b)))";

const GRID_PROBLEM: &str = "(define (problem line) (:domain grid)
  (:objects c1 c2 c3 c4 - cell)
  (:init (at c1)
    (adjacent c1 c2) (adjacent c2 c1) (adjacent c2 c3) (adjacent c3 c2)
    (adjacent c3 c4) (adjacent c4 c3) (adjacent c4 c4)
    (blocked c3))
  (:goal (and (visited c2) (not (at c1)))))";

#[test]
fn grounding_prunes_static_predicates_and_equalities() {
    let d = parse_domain(GRID, "grid.pddl").unwrap();
    let p = parse_problem(GRID_PROBLEM, "line.pddl", &d).unwrap();
    assert_eq!(
        d.static_predicates().into_iter().collect::<Vec<_>>(),
        ["adjacent", "blocked"]
    );
    let g = ground(&d, &p).unwrap();
    let moves: Vec<String> = g
        .iter()
        .filter(|a| a.name == "move")
        .map(ToString::to_string)
        .collect();
    // 16 tuples; 7 adjacent pairs; minus the two into the blocked c3, and (c4, c4) by `not =`.
    assert_eq!(
        moves,
        [
            "(move c1 c2)",
            "(move c2 c1)",
            "(move c3 c2)",
            "(move c3 c4)"
        ]
    );
    // `stay` keeps only ?a = ?b.
    let stays: Vec<String> = g
        .iter()
        .filter(|a| a.name == "stay")
        .map(ToString::to_string)
        .collect();
    assert_eq!(
        stays,
        [
            "(stay c1 c1)",
            "(stay c2 c2)",
            "(stay c3 c3)",
            "(stay c4 c4)"
        ]
    );
    assert_eq!(g.len(), 8);

    let plan = bfs(&g, &p.init, &p.goal).unwrap();
    assert_eq!(plan.len(), 1);
    assert_eq!(g[plan[0]].to_string(), "(move c1 c2)");
}

#[test]
fn grounding_drops_contradictory_and_empty_types() {
    let text = "(define (domain c) (:types a b)
      (:predicates (p ?x - a) (q ?y - b))
      (:action weird :parameters (?x - a) :precondition (and (p ?x) (not (p ?x))) :effect (not (p ?x)))
      (:action none :parameters (?y - b) :precondition (q ?y) :effect (not (q ?y))))";
    let d = parse_domain(text, "c.pddl").unwrap();
    let p = parse_problem(
        "(define (problem c1) (:domain c) (:objects x1 - a) (:init (p x1)) (:goal (not (p x1))))",
        "c1.pddl",
        &d,
    )
    .unwrap();
    assert!(ground(&d, &p).unwrap().is_empty());
}

#[test]
fn ground_rejects_a_problem_for_another_domain() {
    let (d, _) = drawer();
    let (_, p) = pick_place();
    let msg = ground(&d, &p).unwrap_err().to_string();
    assert!(msg.contains("pick_place_example.pddl:7:3: "), "{msg}");
    assert!(msg.contains("problem is for domain `pick_place`"), "{msg}");
}

// ---------------------------------------------------------------------------------------------
// Plans and search

#[test]
fn apply_deletes_then_adds() {
    let a = GroundAction {
        name: "toggle".into(),
        args: vec![],
        pre_pos: vec![],
        pre_neg: vec![],
        add: vec![Fact::new("p", ["x"])],
        del: vec![Fact::new("p", ["x"]), Fact::new("q", ["x"])],
    };
    let s: State = [Fact::new("p", ["x"]), Fact::new("q", ["x"])]
        .into_iter()
        .collect();
    let t = apply(&a, &s);
    assert!(t.contains(&Fact::new("p", ["x"])));
    assert!(!t.contains(&Fact::new("q", ["x"])));
    assert_eq!(t.to_string(), "{(p x)}");
    // Equal states hash and compare equal regardless of insertion order.
    let u: State = [Fact::new("q", ["x"]), Fact::new("p", ["x"])]
        .into_iter()
        .collect();
    assert_eq!(s, u);
    assert_eq!(HashSet::from([s, u]).len(), 1);
}

#[test]
fn hand_written_pick_place_plan_reaches_the_goal() {
    let (d, p) = pick_place();
    let g = ground(&d, &p).unwrap();
    assert!(!satisfies(&p.init, &p.goal));
    let end = run(
        &g,
        &p,
        &[
            ("pick", &["block_red", "table_middle"]),
            ("place", &["block_red", "tray_red"]),
            ("pick", &["block_green", "table_middle"]),
            ("place", &["block_green", "tray_green"]),
        ],
    );
    assert!(satisfies(&end, &p.goal));
    // Two objects cannot be held at once.
    let s = apply(find(&g, "pick", &["block_red", "table_middle"]), &p.init);
    assert!(!applicable(
        find(&g, "pick", &["block_green", "table_middle"]),
        &s
    ));
    assert!(!applicable(
        find(&g, "place", &["block_green", "tray_red"]),
        &s
    ));
}

#[test]
fn papers_drawer_plan_reaches_the_goal() {
    let (d, p) = drawer();
    let g = ground(&d, &p).unwrap();
    let end = run(
        &g,
        &p,
        &[
            ("take_knob", &[]),
            ("open_drawer", &[]),
            ("pick", &["cup", "table1"]),
            ("drop", &["cup"]),
            ("take_knob", &[]),
            ("close_drawer", &[]),
        ],
    );
    assert!(satisfies(&end, &p.goal));
    assert_eq!(
        end.iter().map(ToString::to_string).collect::<Vec<_>>(),
        ["(handempty)", "(in-drawer cup)"]
    );
    // Dropping into the closed drawer is not possible.
    let s = apply(find(&g, "pick", &["cup", "table1"]), &p.init);
    assert!(!applicable(find(&g, "drop", &["cup"]), &s));
}

#[test]
fn bfs_finds_the_shortest_plans() {
    let (d, p) = pick_place();
    let g = ground(&d, &p).unwrap();
    let plan = bfs(&g, &p.init, &p.goal).unwrap();
    assert_eq!(plan.len(), 4);

    let (d, p) = drawer();
    let g = ground(&d, &p).unwrap();
    let plan = bfs(&g, &p.init, &p.goal).unwrap();
    let shown: Vec<String> = plan.iter().map(|&i| g[i].to_string()).collect();
    assert_eq!(
        shown,
        [
            "(take_knob)",
            "(open_drawer)",
            "(pick cup table1)",
            "(drop cup)",
            "(take_knob)",
            "(close_drawer)"
        ]
    );
}

#[test]
fn bfs_on_drawer_with_two_objects() {
    let (d, _) = drawer();
    let p = parse_problem(
        "(define (problem two) (:domain drawer) (:objects cup box - movable t1 t2 - table)
          (:init (on cup t1) (on box t2) (handempty))
          (:goal (and (in-drawer cup) (in-drawer box) (not (drawer-open)) (handempty))))",
        "two.pddl",
        &d,
    )
    .unwrap();
    let g = ground(&d, &p).unwrap();
    assert_eq!(g.len(), 3 + 4 + 4 + 2);
    // take_knob, open, (pick, drop) x 2, take_knob, close.
    assert_eq!(bfs(&g, &p.init, &p.goal).unwrap().len(), 8);
}

// ---------------------------------------------------------------------------------------------
// Errors

const SMALL: &str = "(define (domain small)
  (:types block - object)
  (:predicates (on ?a - block ?b - block) (clear ?a - block))
  (:action stack
    :parameters (?a - block ?b - block)
    :precondition (and (clear ?b))
    :effect (and (on ?a ?b) (not (clear ?b)))))";

#[test]
fn the_small_domain_is_valid() {
    let d = parse_domain(SMALL, "small.pddl").unwrap();
    assert_eq!(d.actions.len(), 1);
}

#[test]
fn error_unbalanced_parentheses() {
    // One `)` missing at the very end: the `(define` is the one left open.
    let text = &SMALL[..SMALL.len() - 1];
    let msg = parse_domain(text, "small.pddl").unwrap_err().to_string();
    assert!(
        msg.starts_with("small.pddl:1:1: unbalanced parentheses"),
        "{msg}"
    );
    assert!(msg.contains("never closed (1 `)` missing"), "{msg}");

    // One `)` missing mid-file: the indentation points at the `(and` on line 6 column 19,
    // since line 7 starts left of it while it is open.
    let text = SMALL.replace("(and (clear ?b))\n", "(and (clear ?b)\n");
    let msg = parse_domain(&text, "small.pddl").unwrap_err().to_string();
    assert!(
        msg.starts_with("small.pddl:6:19: unbalanced parentheses"),
        "{msg}"
    );
    assert!(
        msg.contains("probably this `(` is not closed: line 7"),
        "{msg}"
    );

    // One `)` too many at the end.
    let text = format!("{SMALL})");
    let msg = parse_domain(&text, "small.pddl").unwrap_err().to_string();
    assert!(
        msg.starts_with("small.pddl:7:48: unbalanced parentheses: unexpected `)`"),
        "{msg}"
    );
    // One `)` too many mid-file closes the action early; the reader finds the unmatched `)`
    // at the end of the text.
    let text = SMALL.replace("(clear ?b))\n", "(clear ?b)))\n");
    let msg = parse_domain(&text, "small.pddl").unwrap_err().to_string();
    assert!(
        msg.starts_with("small.pddl:7:47: unbalanced parentheses: unexpected `)`"),
        "{msg}"
    );
    // A stray `)` before anything else.
    assert_err(
        parse_domain(") (define (domain d))", "s.pddl"),
        "s.pddl",
        ")",
        ")",
        "unexpected `)` with no matching `(`",
    );
}

#[test]
fn error_unknown_predicate() {
    let text = SMALL.replace("(and (clear ?b))", "(and (clean ?b))");
    assert_err(
        parse_domain(&text, "small.pddl"),
        "small.pddl",
        &text,
        "clean ?b",
        "unknown predicate `clean` in action `stack`",
    );
}

#[test]
fn error_wrong_arity() {
    let text = SMALL.replace("(and (on ?a ?b)", "(and (on ?a)");
    assert_err(
        parse_domain(&text, "small.pddl"),
        "small.pddl",
        &text,
        "(on ?a)",
        "wrong arity: `on` takes 2 arguments",
    );
    // In a problem too.
    let d = parse_domain(SMALL, "small.pddl").unwrap();
    let p = "(define (problem p) (:domain small) (:objects a b - block)\n  (:init (clear a b)) (:goal (on a b)))";
    assert_err(
        parse_problem(p, "p.pddl", &d),
        "p.pddl",
        p,
        "(clear a b)",
        "wrong arity: `clear` takes 1 argument",
    );
}

#[test]
fn error_unknown_type() {
    let text = SMALL.replace("?b - block)\n", "?b - blok)\n");
    assert_err(
        parse_domain(&text, "small.pddl"),
        "small.pddl",
        &text,
        "?b - blok",
        "unknown type `blok`",
    );
    let d = parse_domain(SMALL, "small.pddl").unwrap();
    let p = "(define (problem p) (:domain small)\n (:objects a - brick) (:init) (:goal (and)))";
    assert_err(
        parse_problem(p, "p.pddl", &d),
        "p.pddl",
        p,
        "a - brick",
        "unknown type `brick`",
    );
}

#[test]
fn error_type_mismatch() {
    let text = "(define (domain m) (:types block table)
      (:predicates (on ?a - block ?t - table))
      (:action put :parameters (?a - block ?b - block) :effect (on ?a ?b)))";
    assert_err(
        parse_domain(text, "m.pddl"),
        "m.pddl",
        text,
        "?b))",
        "type mismatch: argument 2 of `on` (?t) must be a `table`",
    );
}

#[test]
fn error_unsupported_constructs() {
    let cases = [
        (
            "(not (clear ?b))",
            "(when (clear ?a) (not (clear ?b)))",
            "when (clear ?a)",
            "unsupported: conditional effect (when ...)",
        ),
        (
            "(not (clear ?b))",
            "(forall (?c - block) (clear ?c))",
            "forall",
            "unsupported: universal effect (forall ...)",
        ),
        (
            "(and (clear ?b))",
            "(or (clear ?b) (clear ?a))",
            "or (clear ?b)",
            "unsupported: disjunction (or ...)",
        ),
        (
            "(and (clear ?b))",
            "(exists (?c - block) (on ?c ?b))",
            "exists",
            "unsupported: existential quantifier (exists ...)",
        ),
        (
            "(and (clear ?b))",
            "(not (and (clear ?b) (clear ?a)))",
            "(and (clear ?b) (clear ?a))",
            "unsupported: negated compound formula (not (and ...))",
        ),
        (
            "(not (clear ?b))",
            "(increase (total-cost) 1)",
            "increase",
            "unsupported: numeric effect (increase ...)",
        ),
        (
            "(:types block - object)",
            "(:types block - (either a b))",
            "(either",
            "unsupported: union types (either ...)",
        ),
        (
            "(:types block - object)",
            "(:types block - object) (:functions (total-cost))",
            "(:functions",
            "unsupported: numeric fluents (:functions ...)",
        ),
        (
            "(:action stack",
            "(:durative-action stack",
            "(:durative-action",
            "unsupported: durative action (:durative-action ...)",
        ),
    ];
    for (from, to, needle, complaint) in cases {
        let text = SMALL.replacen(from, to, 1);
        let needle = if needle.starts_with('(') {
            needle.to_string()
        } else {
            format!("({needle}")
        };
        assert_err(
            parse_domain(&text, "domain.pddl"),
            "domain.pddl",
            &text,
            &needle,
            complaint,
        );
    }
}

#[test]
fn error_undeclared_parameter_and_unknown_constant() {
    let text = SMALL.replace("(not (clear ?b))", "(not (clear ?c))");
    assert_err(
        parse_domain(&text, "small.pddl"),
        "small.pddl",
        &text,
        "?c))",
        "undeclared parameter `?c` in action `stack`",
    );
    let text = SMALL.replace("(and (clear ?b))", "(and (clear table))");
    assert_err(
        parse_domain(&text, "small.pddl"),
        "small.pddl",
        &text,
        "table",
        "unknown constant `table`",
    );
}

#[test]
fn error_duplicates() {
    let action = &SMALL[SMALL.find("(:action").unwrap()..SMALL.len() - 1];
    let text = format!("{}\n  {action})", &SMALL[..SMALL.len() - 1]);
    let second = text.rfind("(:action").unwrap();
    let msg = parse_domain(&text, "dup.pddl").unwrap_err().to_string();
    assert!(
        msg.starts_with(&format!("dup.pddl:{}: ", at(&text[..], &text[second..]))),
        "{msg}"
    );
    assert!(
        msg.contains("duplicate action `stack` (first defined at 4:3)"),
        "{msg}"
    );

    let text = SMALL.replace("(clear ?a - block))", "(clear ?a - block) (on ?x ?y))");
    assert_err(
        parse_domain(&text, "small.pddl"),
        "small.pddl",
        &text,
        "(on ?x ?y)",
        "duplicate predicate `on`",
    );
    let text = SMALL.replace("(?a - block ?b - block)", "(?a - block ?a - block)");
    assert!(
        parse_domain(&text, "small.pddl")
            .unwrap_err()
            .to_string()
            .contains("duplicate parameter `?a` in action `stack`")
    );
    let d = parse_domain(SMALL, "small.pddl").unwrap();
    let p = "(define (problem p) (:domain small) (:objects a b a - block) (:init) (:goal (and)))";
    assert_err(
        parse_problem(p, "p.pddl", &d),
        "p.pddl",
        p,
        "a - block",
        "duplicate object `a`",
    );
}

#[test]
fn error_unknown_object_in_goal_and_init() {
    let d = parse_domain(SMALL, "small.pddl").unwrap();
    let p = "(define (problem p) (:domain small)\n  (:objects a b - block)\n  (:init (clear a))\n  (:goal (and (on a c))))";
    assert_err(
        parse_problem(p, "p.pddl", &d),
        "p.pddl",
        p,
        "c))))",
        "unknown object `c` in :goal",
    );
    let msg = parse_problem(p, "p.pddl", &d).unwrap_err().to_string();
    assert!(msg.starts_with("p.pddl:4:21: "), "{msg}");

    let p = "(define (problem p) (:domain small) (:objects a b - block) (:init (clear z)) (:goal (on a b)))";
    assert_err(
        parse_problem(p, "p.pddl", &d),
        "p.pddl",
        p,
        "z))",
        "unknown object `z` in :init",
    );
    let p = "(define (problem p) (:domain small) (:objects a b - block) (:init) (:goal (on ?x b)))";
    assert_err(
        parse_problem(p, "p.pddl", &d),
        "p.pddl",
        p,
        "?x",
        "variable `?x` in :goal",
    );
}

#[test]
fn error_problem_structure() {
    let d = parse_domain(SMALL, "small.pddl").unwrap();
    let cases = [
        (
            "(define (problem p) (:domain other) (:goal (and)))",
            "other",
            "problem is for domain `other`, but the domain given is `small`",
        ),
        (
            "(define (problem p) (:domain small) (:init (= (cost) 1)) (:goal (and)))",
            "(= (cost)",
            "unsupported: numeric fluents in :init",
        ),
        (
            "(define (problem p) (:domain small) (:objects a - block) (:init (not (clear a))) (:goal (and)))",
            "(not (clear a))",
            "closed world",
        ),
        (
            "(define (problem p) (:domain small) (:goal (and)) (:metric minimize (total-cost)))",
            "(:metric",
            "unsupported: plan metric (:metric ...)",
        ),
        (
            "(define (problem p) (:domain small) (:init))",
            "(problem",
            "missing `(:goal ...)` section",
        ),
        (
            "(define (domain p) (:domain small) (:init))",
            "(domain",
            "expected a problem definition, found a domain definition",
        ),
        (
            "(define (problem p) (:domain small) (:objects a b - block) (:init) (:goal (and (on a b) (= a b))))",
            "(and (on",
            "unsupported: equality in :goal",
        ),
        (
            "(define (problem p) (:domain small) (:goal (and))) (extra)",
            "(extra)",
            "after the `(define ...)` form",
        ),
    ];
    for (text, needle, complaint) in cases {
        assert_err(
            parse_problem(text, "p.pddl", &d),
            "p.pddl",
            text,
            needle,
            complaint,
        );
    }
}

#[test]
fn error_domain_structure() {
    let cases = [
        ("", "", "expected `(define ...)`, found no PDDL"),
        ("; only a comment\n", "", "found no PDDL"),
        (
            "define",
            "define",
            "expected `(define ...)`, found `define`",
        ),
        (
            "(defne (domain d))",
            "defne",
            "expected `define`, found `defne`",
        ),
        (
            "(define (domain d) (:requirements :strips :telepathy))",
            ":telepathy",
            "unknown requirement `:telepathy`",
        ),
        (
            "(define (domain d) (:types a) (:types b))",
            "(:types b)",
            "duplicate section `(:types ...)` (first at 1:20)",
        ),
        (
            "(define (domain d) (:frobnicate))",
            "(:frobnicate)",
            "unknown domain section `:frobnicate`",
        ),
        (
            "(define (domain d) (:types a - b b - a))",
            "a - b",
            "type hierarchy has a cycle",
        ),
        (
            "(define (domain d) (:predicates (p ?x -)))",
            "-)",
            "expected a type after `-`",
        ),
        (
            "(define (domain d) (:predicates (p x)))",
            "x)",
            "expected a variable `?name` or `- TYPE`, found `x`",
        ),
        (
            "(define (domain d) (:predicates (p)) (:action a :parameters () :precondition))",
            ":precondition",
            "expected a value after `:precondition`",
        ),
        (
            "(define (domain d) (:predicates (p)) (:action a :pre (p)))",
            ":pre ",
            "expected :parameters, :precondition or :effect",
        ),
        (
            "(define (domain d) (:predicates (p)) (:action a :effect (= ?x ?y)))",
            "(= ?x",
            "an equality cannot be an effect",
        ),
        (
            "(define (domain d) (:predicates (p)) (:action a :precondition (not (p) (p))))",
            "(not",
            "`not` takes exactly one argument, found 2",
        ),
        (
            "(define (domain d) (:predicates (p ?x)) (:action a :parameters (?x) :precondition (p (f ?x))))",
            "(f ?x)",
            "unsupported: function term",
        ),
        (
            "(define (domain d) (:predicates (and ?x)))",
            "(and",
            "`and` is a PDDL keyword",
        ),
        (
            "(define (domain d) (:predicates (p)) (:derived (p) (p)))",
            "(:derived",
            "unsupported: derived predicate (:derived ...)",
        ),
    ];
    for (text, needle, complaint) in cases {
        assert_err(
            parse_domain(text, "d.pddl"),
            "d.pddl",
            text,
            needle,
            complaint,
        );
    }
}

#[test]
fn deep_nesting_is_an_error_not_a_stack_overflow() {
    let text = format!("(define (domain d) (:predicates {}", "(".repeat(100_000));
    let msg = parse_domain(&text, "deep.pddl").unwrap_err().to_string();
    assert!(msg.contains("nested deeper than"), "{msg}");
    // Within the bound, nesting is fine (an `and` tower).
    let ands = 100;
    let text = format!(
        "(define (domain d) (:predicates (p)) (:action a :precondition {}(p){} :effect (not (p))))",
        "(and ".repeat(ands),
        ")".repeat(ands)
    );
    let d = parse_domain(&text, "deep.pddl").unwrap();
    assert_eq!(d.actions[0].precondition.len(), 1);
}

#[test]
fn load_reports_unreadable_files() {
    let err = load_domain("/nonexistent/nowhere.pddl").unwrap_err();
    assert!(matches!(err, PddlError::Io { .. }));
    assert!(
        err.to_string()
            .starts_with("/nonexistent/nowhere.pddl: cannot read")
    );
    assert_eq!(err.origin(), "/nonexistent/nowhere.pddl");
    assert_eq!(err.pos(), None);
}

#[test]
fn errors_from_files_name_the_path() {
    let (d, _) = pick_place();
    assert_eq!(
        d.origin,
        domains_dir().join("pick_place.pddl").display().to_string()
    );
    let err = parse_domain("(define (domain x) (:types a - ))", "dir/x.pddl").unwrap_err();
    assert_eq!(err.origin(), "dir/x.pddl");
    assert_eq!(
        err.pos(),
        Some(Pos {
            line: 1,
            column: 30
        })
    );
}

// ---------------------------------------------------------------------------------------------
// Robustness

/// Every prefix and every one-character deletion of `text` parses to Ok or Err, never panics.
fn never_panics(text: &str, parse: impl Fn(&str) -> Result<(), PddlError>) -> (usize, usize) {
    let bounds: Vec<usize> = text
        .char_indices()
        .map(|(i, _)| i)
        .chain([text.len()])
        .collect();
    let (mut ok, mut err) = (0, 0);
    let mut tally = |r: Result<(), PddlError>| match r {
        Ok(()) => ok += 1,
        Err(e) => {
            let msg = e.to_string();
            assert!(msg.contains(".pddl:"), "error without a location: {msg}");
            err += 1;
        }
    };
    for &end in &bounds {
        tally(parse(&text[..end]));
    }
    for w in bounds.windows(2) {
        tally(parse(&format!("{}{}", &text[..w[0]], &text[w[1]..])));
    }
    (ok, err)
}

#[test]
fn truncated_and_mutilated_inputs_never_panic() {
    for (dom, prob) in [
        ("pick_place.pddl", "pick_place_example.pddl"),
        ("drawer.pddl", "drawer_example.pddl"),
    ] {
        let dtext = std::fs::read_to_string(domains_dir().join(dom)).unwrap();
        let ptext = std::fs::read_to_string(domains_dir().join(prob)).unwrap();
        let d = parse_domain(&dtext, dom).unwrap();
        let (ok, err) = never_panics(&dtext, |t| parse_domain(t, dom).map(drop));
        // The full text parses; the empty prefix does not.
        assert!(ok >= 1 && err >= 1, "{dom}: {ok} ok, {err} err");
        let (ok, err) = never_panics(&ptext, |t| {
            let p = parse_problem(t, prob, &d)?;
            // Whatever parses also grounds.
            ground(&d, &p).map(drop)
        });
        assert!(ok >= 1 && err >= 1, "{prob}: {ok} ok, {err} err");
    }
    never_panics(GRID, |t| parse_domain(t, "grid.pddl").map(drop));
}
