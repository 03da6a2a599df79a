//! A PDDL subset for the symbolic level of the planner.
//!
//! Supported: `(define (domain ...))` with `:requirements`, `:types` (hierarchies via
//! `a b - parent`), `:constants`, `:predicates` and `:action`s whose preconditions are
//! conjunctions of atoms, negated atoms and (in)equalities `(= ?a ?b)` / `(not (= ?a ?b))`, and
//! whose effects add and delete atoms; `(define (problem ...))` with `:domain`, `:objects`,
//! `:init` (ground atoms) and a `:goal` that is a conjunction of ground atoms and negated atoms.
//! Names are case-insensitive and normalised to lower case; `;` starts a comment.
//!
//! Anything outside the subset (`or`, `forall`, `exists`, `when`, numeric fluents,
//! `:durative-action`, `(either ...)` types, ...) is rejected with an error naming the construct.
//! Every error carries the origin (usually the file name), line and column:
//! `domain.pddl:14:5: unsupported: conditional effect (when ...)`.
//!
//! [`ground`] turns a domain and problem into [`GroundAction`]s (type-consistent argument
//! tuples, pruned by static predicates and equalities); [`applicable`], [`apply`] and
//! [`satisfies`] are all a forward search needs over [`State`]s.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::Path;

mod ground;
mod parse;
mod sexpr;
#[cfg(test)]
mod tests;

/// A position in a PDDL text: 1-based line and column (columns count characters).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Pos {
    /// Line, starting at 1.
    pub line: usize,
    /// Column, starting at 1, in characters.
    pub column: usize,
}

impl fmt::Display for Pos {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.line, self.column)
    }
}

/// An error reading, parsing, validating or grounding PDDL.
#[derive(Debug, thiserror::Error)]
pub enum PddlError {
    /// A problem at a place in a PDDL text (syntax, validation, unsupported construct, grounding).
    #[error("{origin}:{line}:{column}: {message}")]
    At {
        /// Where the text came from (a file name, or whatever the caller passed as `origin`).
        origin: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What is wrong, and what was expected.
        message: String,
    },
    /// The file could not be read.
    #[error("{origin}: cannot read: {source}")]
    Io {
        /// The path that could not be read.
        origin: String,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
}

impl PddlError {
    /// Where the text came from.
    pub fn origin(&self) -> &str {
        match self {
            PddlError::At { origin, .. } | PddlError::Io { origin, .. } => origin,
        }
    }

    /// The position of the error, if it has one (I/O errors do not).
    pub fn pos(&self) -> Option<Pos> {
        match self {
            PddlError::At { line, column, .. } => Some(Pos {
                line: *line,
                column: *column,
            }),
            PddlError::Io { .. } => None,
        }
    }
}

/// A term in an action schema: a parameter (`?x`, stored with its `?`) or a domain constant.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Term {
    /// A parameter of the action, e.g. `?o`.
    Var(String),
    /// A constant declared in the domain's `:constants`.
    Const(String),
}

impl fmt::Display for Term {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Term::Var(s) | Term::Const(s) => f.write_str(s),
        }
    }
}

/// A (possibly non-ground) atom: a predicate applied to terms.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Atom {
    /// Predicate name (lower case).
    pub predicate: String,
    /// Arguments, one per predicate parameter.
    pub args: Vec<Term>,
}

impl fmt::Display for Atom {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "({}", self.predicate)?;
        for a in &self.args {
            write!(f, " {a}")?;
        }
        f.write_str(")")
    }
}

/// A precondition literal.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Literal {
    /// The atom must hold.
    Pos(Atom),
    /// The atom must not hold.
    Neg(Atom),
    /// `(= a b)`: both terms denote the same object.
    Eq(Term, Term),
    /// `(not (= a b))`: the terms denote different objects.
    NotEq(Term, Term),
}

impl fmt::Display for Literal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Literal::Pos(a) => write!(f, "{a}"),
            Literal::Neg(a) => write!(f, "(not {a})"),
            Literal::Eq(a, b) => write!(f, "(= {a} {b})"),
            Literal::NotEq(a, b) => write!(f, "(not (= {a} {b}))"),
        }
    }
}

/// A predicate declaration.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Predicate {
    /// Name (lower case).
    pub name: String,
    /// Parameters `(?var, type)`; untyped parameters have type `object`.
    pub parameters: Vec<(String, String)>,
}

/// An action schema.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Action {
    /// Name (lower case).
    pub name: String,
    /// Parameters `(?var, type)`; untyped parameters have type `object`.
    pub parameters: Vec<(String, String)>,
    /// Conjunction of literals that must hold for the action to apply.
    pub precondition: Vec<Literal>,
    /// Atoms made true.
    pub effect_add: Vec<Atom>,
    /// Atoms made false (applied before the additions).
    pub effect_del: Vec<Atom>,
    /// Where the `(:action ...)` form starts in the domain text.
    pub pos: Pos,
}

/// A parsed and validated domain.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Domain {
    /// Domain name (lower case).
    pub name: String,
    /// Where the text came from (used in error messages).
    pub origin: String,
    /// Requirement flags as written, e.g. `:strips`, `:typing`.
    pub requirements: Vec<String>,
    /// Declared types, each mapped to its parent; the root type `object` is implicit.
    pub types: BTreeMap<String, String>,
    /// Domain constants `(name, type)`.
    pub constants: Vec<(String, String)>,
    /// Predicate declarations in order.
    pub predicates: Vec<Predicate>,
    /// Action schemas in order.
    pub actions: Vec<Action>,
}

impl Domain {
    /// The predicate called `name`, if declared.
    pub fn predicate(&self, name: &str) -> Option<&Predicate> {
        self.predicates.iter().find(|p| p.name == name)
    }

    /// The action called `name`, if declared.
    pub fn action(&self, name: &str) -> Option<&Action> {
        self.actions.iter().find(|a| a.name == name)
    }

    /// Whether `ty` is `object` or a declared type.
    pub fn has_type(&self, ty: &str) -> bool {
        ty == OBJECT || self.types.contains_key(ty)
    }

    /// Whether `sub` is `sup` or a (transitive) subtype of it. Unknown types are subtypes only
    /// of themselves.
    pub fn is_subtype(&self, sub: &str, sup: &str) -> bool {
        if sub == sup {
            return true;
        }
        let mut t = sub;
        // The parser rejects cycles; the bound keeps hand-built domains from looping.
        for _ in 0..=self.types.len() {
            match self.types.get(t) {
                Some(parent) if parent == sup => return true,
                Some(parent) => t = parent,
                None => return false,
            }
        }
        false
    }

    /// Predicates that no action adds or deletes: their truth is fixed by the problem's `:init`.
    pub fn static_predicates(&self) -> BTreeSet<String> {
        let fluent: BTreeSet<&str> = self
            .actions
            .iter()
            .flat_map(|a| a.effect_add.iter().chain(&a.effect_del))
            .map(|a| a.predicate.as_str())
            .collect();
        self.predicates
            .iter()
            .filter(|p| !fluent.contains(p.name.as_str()))
            .map(|p| p.name.clone())
            .collect()
    }
}

/// The root type of every PDDL type hierarchy.
pub const OBJECT: &str = "object";

/// A ground atom: a predicate applied to object names.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Fact {
    /// Predicate name (lower case).
    pub predicate: String,
    /// Object names (lower case).
    pub args: Vec<String>,
}

impl Fact {
    /// A fact from a predicate and its arguments, e.g. `Fact::new("on", ["cup", "table"])`.
    pub fn new<P, I, S>(predicate: P, args: I) -> Self
    where
        P: Into<String>,
        I: IntoIterator<Item = S>,
        S: Into<String>,
    {
        Fact {
            predicate: predicate.into(),
            args: args.into_iter().map(Into::into).collect(),
        }
    }
}

impl fmt::Display for Fact {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "({}", self.predicate)?;
        for a in &self.args {
            write!(f, " {a}")?;
        }
        f.write_str(")")
    }
}

/// A symbolic state: the set of true facts (closed world), kept sorted so that equal states
/// compare and hash equal.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct State {
    facts: BTreeSet<Fact>,
}

impl State {
    /// The empty state.
    pub fn new() -> Self {
        State::default()
    }

    /// Whether `fact` holds.
    pub fn contains(&self, fact: &Fact) -> bool {
        self.facts.contains(fact)
    }

    /// Makes `fact` true; returns whether it was false before.
    pub fn insert(&mut self, fact: Fact) -> bool {
        self.facts.insert(fact)
    }

    /// Makes `fact` false; returns whether it was true before.
    pub fn remove(&mut self, fact: &Fact) -> bool {
        self.facts.remove(fact)
    }

    /// The true facts in sorted order.
    pub fn iter(&self) -> impl Iterator<Item = &Fact> {
        self.facts.iter()
    }

    /// Number of true facts.
    pub fn len(&self) -> usize {
        self.facts.len()
    }

    /// Whether no fact is true.
    pub fn is_empty(&self) -> bool {
        self.facts.is_empty()
    }
}

impl FromIterator<Fact> for State {
    fn from_iter<I: IntoIterator<Item = Fact>>(iter: I) -> Self {
        State {
            facts: iter.into_iter().collect(),
        }
    }
}

impl<'a> IntoIterator for &'a State {
    type Item = &'a Fact;
    type IntoIter = std::collections::btree_set::Iter<'a, Fact>;

    fn into_iter(self) -> Self::IntoIter {
        self.facts.iter()
    }
}

impl fmt::Display for State {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("{")?;
        for (i, fact) in self.facts.iter().enumerate() {
            if i > 0 {
                f.write_str(" ")?;
            }
            write!(f, "{fact}")?;
        }
        f.write_str("}")
    }
}

/// A problem goal: a conjunction of ground literals.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Goal {
    /// Facts that must hold.
    pub positive: Vec<Fact>,
    /// Facts that must not hold.
    pub negative: Vec<Fact>,
}

/// A parsed problem, validated against its domain.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    /// Problem name (lower case).
    pub name: String,
    /// Where the text came from (used in error messages).
    pub origin: String,
    /// Where the `(:domain ...)` section is (or the `define` form, for hand-built problems).
    pub pos: Pos,
    /// Name of the domain this problem is for.
    pub domain: String,
    /// Objects `(name, type)`; untyped objects have type `object`. Domain constants are not
    /// repeated here.
    pub objects: Vec<(String, String)>,
    /// The initial state.
    pub init: State,
    /// The goal.
    pub goal: Goal,
}

impl Problem {
    /// Domain constants and problem objects whose type is `ty` or a subtype of it, constants
    /// first, each in declaration order.
    pub fn objects_of_type(&self, domain: &Domain, ty: &str) -> Vec<String> {
        domain
            .constants
            .iter()
            .chain(&self.objects)
            .filter(|(_, t)| domain.is_subtype(t, ty))
            .map(|(o, _)| o.clone())
            .collect()
    }
}

/// A ground action: an action schema with every parameter bound to an object.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct GroundAction {
    /// Action name.
    pub name: String,
    /// The objects bound to the parameters, in parameter order.
    pub args: Vec<String>,
    /// Facts that must hold (static ones included; they are true in `:init` by construction).
    pub pre_pos: Vec<Fact>,
    /// Facts that must not hold.
    pub pre_neg: Vec<Fact>,
    /// Facts made true.
    pub add: Vec<Fact>,
    /// Facts made false (before the additions).
    pub del: Vec<Fact>,
}

impl fmt::Display for GroundAction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "({}", self.name)?;
        for a in &self.args {
            write!(f, " {a}")?;
        }
        f.write_str(")")
    }
}

/// Parses and validates a domain. `origin` names the text in error messages (e.g. the file).
pub fn parse_domain(text: &str, origin: &str) -> Result<Domain, PddlError> {
    parse::domain(text, origin)
}

/// Parses a problem and validates it against `domain` (domain name, object types, predicates
/// and arities, objects used in `:init` and `:goal`).
pub fn parse_problem(text: &str, origin: &str, domain: &Domain) -> Result<Problem, PddlError> {
    parse::problem(text, origin, domain)
}

/// Reads and parses a domain file; errors name the path as given.
pub fn load_domain(path: impl AsRef<Path>) -> Result<Domain, PddlError> {
    let (text, origin) = read(path.as_ref())?;
    parse_domain(&text, &origin)
}

/// Reads and parses a problem file for `domain`; errors name the path as given.
pub fn load_problem(path: impl AsRef<Path>, domain: &Domain) -> Result<Problem, PddlError> {
    let (text, origin) = read(path.as_ref())?;
    parse_problem(&text, &origin, domain)
}

fn read(path: &Path) -> Result<(String, String), PddlError> {
    let origin = path.display().to_string();
    match std::fs::read_to_string(path) {
        Ok(text) => Ok((text, origin)),
        Err(source) => Err(PddlError::Io { origin, source }),
    }
}

/// Grounds every action of `domain` over the objects of `problem` (constants included).
///
/// Parameters range over the objects of their type and its subtypes. Ground actions whose
/// (in)equalities fail, whose positive static preconditions are false in `:init`, whose negative
/// static preconditions are true in `:init`, or that require a fact both to hold and not to hold
/// are dropped. The result lists actions in domain order, each in lexicographic order of its
/// argument tuple by declaration order of the objects.
///
/// Fails if the problem is for another domain, a parameter has an unknown type, an action uses
/// an undeclared parameter (possible only for hand-built domains), or grounding would produce
/// more than [`MAX_GROUND_ACTIONS`] actions.
pub fn ground(domain: &Domain, problem: &Problem) -> Result<Vec<GroundAction>, PddlError> {
    ground::ground(domain, problem)
}

/// The most ground actions [`ground`] will produce before giving up.
pub const MAX_GROUND_ACTIONS: usize = 1_000_000;

/// Whether `action` can be applied in `state`: every `pre_pos` fact holds and no `pre_neg` fact
/// does.
pub fn applicable(action: &GroundAction, state: &State) -> bool {
    action.pre_pos.iter().all(|f| state.contains(f))
        && !action.pre_neg.iter().any(|f| state.contains(f))
}

/// The state after applying `action` in `state`: the deletions, then the additions (so a fact
/// both deleted and added ends up true). Does not check [`applicable`].
pub fn apply(action: &GroundAction, state: &State) -> State {
    let mut next = state.clone();
    for f in &action.del {
        next.remove(f);
    }
    for f in &action.add {
        next.insert(f.clone());
    }
    next
}

/// Whether `state` satisfies `goal`: every positive fact holds and no negative fact does.
pub fn satisfies(state: &State, goal: &Goal) -> bool {
    goal.positive.iter().all(|f| state.contains(f))
        && !goal.negative.iter().any(|f| state.contains(f))
}
