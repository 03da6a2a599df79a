//! Domain and problem parsing and validation on top of the s-expression reader.

use std::collections::{BTreeMap, HashMap};

use super::sexpr::{self, SExpr};
use super::{Action, Atom, Domain, Fact, Goal, Literal, OBJECT, PddlError, Pos, Predicate};
use super::{Problem, State, Term};

/// Requirement flags we recognise. Declaring one is fine; using a construct outside the
/// subset is reported where it is used.
const KNOWN_REQUIREMENTS: &[&str] = &[
    ":strips",
    ":typing",
    ":negative-preconditions",
    ":disjunctive-preconditions",
    ":equality",
    ":existential-preconditions",
    ":universal-preconditions",
    ":quantified-preconditions",
    ":conditional-effects",
    ":fluents",
    ":numeric-fluents",
    ":object-fluents",
    ":adl",
    ":durative-actions",
    ":duration-inequalities",
    ":continuous-effects",
    ":derived-predicates",
    ":timed-initial-literals",
    ":preferences",
    ":constraints",
    ":action-costs",
    ":goal-utilities",
    ":time",
];

/// Error context: the origin string.
#[derive(Clone, Copy)]
struct Cx<'a> {
    origin: &'a str,
}

impl Cx<'_> {
    fn err(self, pos: Pos, message: impl Into<String>) -> PddlError {
        PddlError::At {
            origin: self.origin.to_string(),
            line: pos.line,
            column: pos.column,
            message: message.into(),
        }
    }

    fn unsupported(self, e: &SExpr, what: &str) -> PddlError {
        self.err(e.pos(), format!("unsupported: {what}"))
    }

    /// The items of a list, or an error saying `what` was expected.
    fn list<'e>(self, e: &'e SExpr, what: &str) -> Result<&'e [SExpr], PddlError> {
        match e {
            SExpr::List(items, _) => Ok(items),
            SExpr::Sym(..) => {
                Err(self.err(e.pos(), format!("expected {what}, found {}", e.describe())))
            }
        }
    }

    /// A plain name (not a variable, keyword or `-`), or an error saying `what` was expected.
    fn name<'e>(self, e: Option<&'e SExpr>, after: Pos, what: &str) -> Result<&'e str, PddlError> {
        let Some(e) = e else {
            return Err(self.err(after, format!("expected {what}, found `)`")));
        };
        match e.sym() {
            Some(s) if is_name(s) => Ok(s),
            _ => Err(self.err(e.pos(), format!("expected {what}, found {}", e.describe()))),
        }
    }
}

fn is_name(s: &str) -> bool {
    !s.is_empty() && s != "-" && !s.starts_with('?') && !s.starts_with(':')
}

fn is_var(s: &str) -> bool {
    s.len() > 1 && s.starts_with('?')
}

/// Splits `(define (KIND NAME) sections...)` into the name, its position and the sections.
fn header<'e>(
    cx: Cx<'_>,
    top: &'e SExpr,
    kind: &str,
) -> Result<(&'e str, Pos, &'e [SExpr]), PddlError> {
    let items = cx.list(top, "`(define ...)`")?;
    match items.first() {
        Some(SExpr::Sym(s, _)) if s == "define" => {}
        Some(other) => {
            return Err(cx.err(
                other.pos(),
                format!("expected `define`, found {}", other.describe()),
            ));
        }
        None => return Err(cx.err(top.pos(), "expected `(define ...)`, found `()`")),
    }
    let what = format!("`({kind} NAME)` after `define`");
    let Some(head) = items.get(1) else {
        return Err(cx.err(top.pos(), format!("expected {what}")));
    };
    let h = cx.list(head, &what)?;
    match h.first().and_then(SExpr::sym) {
        Some(s) if s == kind => {}
        Some(s) if s == "domain" || s == "problem" => {
            return Err(cx.err(
                head.pos(),
                format!("expected a {kind} definition, found a {s} definition"),
            ));
        }
        _ => return Err(cx.err(head.pos(), format!("expected {what}"))),
    }
    let name = cx.name(h.get(1), head.pos(), &format!("a {kind} name"))?;
    if let Some(extra) = h.get(2) {
        return Err(cx.err(
            extra.pos(),
            format!(
                "expected `)` after the {kind} name, found {}",
                extra.describe()
            ),
        ));
    }
    Ok((name, head.pos(), &items[2..]))
}

/// A typed list `a b - t c` → `[(a, object-or-t, pos), ...]`. `vars` selects `?x` names.
fn typed_list(
    cx: Cx<'_>,
    items: &[SExpr],
    vars: bool,
) -> Result<Vec<(String, String, Pos)>, PddlError> {
    let mut out = Vec::new();
    let mut pending: Vec<(String, Pos)> = Vec::new();
    let mut it = items.iter();
    while let Some(e) = it.next() {
        match e {
            SExpr::Sym(s, p) if s == "-" => {
                if pending.is_empty() {
                    return Err(cx.err(*p, "`- TYPE` must follow at least one name"));
                }
                let ty = match it.next() {
                    None => return Err(cx.err(*p, "expected a type after `-`, found `)`")),
                    Some(t @ SExpr::List(..)) if t.head() == Some("either") => {
                        return Err(cx.unsupported(t, "union types (either ...)"));
                    }
                    Some(t) => match t.sym() {
                        Some(s) if is_name(s) => s.to_string(),
                        _ => {
                            return Err(cx.err(
                                t.pos(),
                                format!("expected a type after `-`, found {}", t.describe()),
                            ));
                        }
                    },
                };
                out.extend(pending.drain(..).map(|(n, p)| (n, ty.clone(), p)));
            }
            SExpr::Sym(s, p) if vars && is_var(s) => pending.push((s.clone(), *p)),
            SExpr::Sym(s, p) if !vars && is_name(s) => pending.push((s.clone(), *p)),
            _ => {
                let what = if vars { "a variable `?name`" } else { "a name" };
                return Err(cx.err(
                    e.pos(),
                    format!("expected {what} or `- TYPE`, found {}", e.describe()),
                ));
            }
        }
    }
    out.extend(pending.into_iter().map(|(n, p)| (n, OBJECT.to_string(), p)));
    Ok(out)
}

/// What a term may refer to, and the type each name has.
struct Scope<'a> {
    /// Where the atom is, for messages: "action `pick`", ":init", ":goal".
    context: &'a str,
    vars: HashMap<&'a str, &'a str>,
    /// Constants (in a domain) or constants and objects (in a problem).
    names: &'a HashMap<String, String>,
    /// Whether names are "constants" (domain) or "objects" (problem).
    in_problem: bool,
}

/// Parses `(pred t1 ... tn)`, checking the predicate, arity and argument types.
fn atom(
    cx: Cx<'_>,
    domain_preds: &HashMap<String, Predicate>,
    types: &Types,
    e: &SExpr,
    scope: &Scope<'_>,
) -> Result<Atom, PddlError> {
    let items = cx.list(e, "an atom `(predicate ...)`")?;
    let Some(head) = items.first() else {
        return Err(cx.err(e.pos(), "expected an atom `(predicate ...)`, found `()`"));
    };
    let pred_name = match head.sym() {
        Some(s) if is_name(s) => s,
        _ => {
            return Err(cx.err(
                head.pos(),
                format!("expected a predicate name, found {}", head.describe()),
            ));
        }
    };
    let Some(pred) = domain_preds.get(pred_name) else {
        return Err(cx.err(
            head.pos(),
            format!(
                "unknown predicate `{pred_name}` in {} (not in :predicates)",
                scope.context
            ),
        ));
    };
    let args = &items[1..];
    if args.len() != pred.parameters.len() {
        let sig: Vec<String> = pred
            .parameters
            .iter()
            .map(|(v, t)| format!("{v} - {t}"))
            .collect();
        return Err(cx.err(
            e.pos(),
            format!(
                "wrong arity: `{pred_name}` takes {} argument{} ({}), found {} in {}",
                pred.parameters.len(),
                if pred.parameters.len() == 1 { "" } else { "s" },
                sig.join(" "),
                args.len(),
                scope.context
            ),
        ));
    }
    let mut terms = Vec::with_capacity(args.len());
    for (i, (a, (pvar, pty))) in args.iter().zip(&pred.parameters).enumerate() {
        let (term, ty) = term(cx, a, scope)?;
        if !types.is_subtype(&ty, pty) {
            return Err(cx.err(
                a.pos(),
                format!(
                    "type mismatch: argument {} of `{pred_name}` ({pvar}) must be a `{pty}`, \
                     but `{term}` is a `{ty}` in {}",
                    i + 1,
                    scope.context
                ),
            ));
        }
        terms.push(term);
    }
    Ok(Atom {
        predicate: pred_name.to_string(),
        args: terms,
    })
}

/// Resolves a term to a variable or a constant/object, with its type.
fn term(cx: Cx<'_>, e: &SExpr, scope: &Scope<'_>) -> Result<(Term, String), PddlError> {
    let s = match e {
        SExpr::Sym(s, _) => s.as_str(),
        SExpr::List(..) => {
            return Err(cx.unsupported(
                e,
                &format!(
                    "function term {} (arguments must be variables or objects)",
                    e.describe()
                ),
            ));
        }
    };
    if s.starts_with('?') {
        if scope.in_problem {
            return Err(cx.err(
                e.pos(),
                format!(
                    "variable `{s}` in {} (it must be ground: objects only)",
                    scope.context
                ),
            ));
        }
        return match scope.vars.get(s) {
            Some(ty) => Ok((Term::Var(s.to_string()), ty.to_string())),
            None => Err(cx.err(
                e.pos(),
                format!(
                    "undeclared parameter `{s}` in {} (not in :parameters)",
                    scope.context
                ),
            )),
        };
    }
    if !is_name(s) {
        return Err(cx.err(
            e.pos(),
            format!("expected a variable or object, found `{s}`"),
        ));
    }
    match scope.names.get(s) {
        Some(ty) => Ok((Term::Const(s.to_string()), ty.clone())),
        None if scope.in_problem => Err(cx.err(
            e.pos(),
            format!(
                "unknown object `{s}` in {} (not in :objects or the domain's :constants)",
                scope.context
            ),
        )),
        None => Err(cx.err(
            e.pos(),
            format!(
                "unknown constant `{s}` in {} (not a parameter and not in :constants)",
                scope.context
            ),
        )),
    }
}

/// The type hierarchy while parsing: type → parent.
struct Types {
    parent: BTreeMap<String, String>,
}

impl Types {
    fn has(&self, t: &str) -> bool {
        t == OBJECT || self.parent.contains_key(t)
    }

    fn is_subtype(&self, sub: &str, sup: &str) -> bool {
        let mut t = sub;
        for _ in 0..=self.parent.len() {
            if t == sup {
                return true;
            }
            match self.parent.get(t) {
                Some(p) => t = p,
                None => return false,
            }
        }
        false
    }

    fn check(&self, cx: Cx<'_>, t: &str, pos: Pos) -> Result<(), PddlError> {
        if self.has(t) {
            Ok(())
        } else {
            Err(cx.err(pos, format!("unknown type `{t}` (not in :types)")))
        }
    }
}

/// Parses `(:types ...)`: explicit declarations, parents declared implicitly, no cycles.
fn parse_types(cx: Cx<'_>, items: &[SExpr]) -> Result<Types, PddlError> {
    let mut parent: BTreeMap<String, String> = BTreeMap::new();
    // Explicit declarations (as opposed to types that only appear as a parent).
    let mut declared: HashMap<String, Pos> = HashMap::new();
    for (name, ty, pos) in typed_list(cx, items, false)? {
        if name == OBJECT {
            if ty != OBJECT {
                return Err(cx.err(pos, "the root type `object` cannot have a parent"));
            }
            continue;
        }
        if let Some(first) = declared.get(&name) {
            if parent.get(&name) != Some(&ty) {
                return Err(cx.err(
                    pos,
                    format!(
                        "type `{name}` declared again with parent `{ty}` (first declared at {first} \
                         with parent `{}`)",
                        parent.get(&name).map_or(OBJECT, String::as_str)
                    ),
                ));
            }
            continue;
        }
        declared.insert(name.clone(), pos);
        if ty != OBJECT && !parent.contains_key(&ty) {
            parent.insert(ty.clone(), OBJECT.to_string());
        }
        parent.insert(name, ty);
    }
    // Cycle check: from each type, walking up must reach `object`.
    for start in parent.keys() {
        let mut t = start.as_str();
        let mut steps = 0;
        while t != OBJECT {
            steps += 1;
            match parent.get(t) {
                Some(p) if steps <= parent.len() => t = p,
                _ => {
                    let pos = declared.get(start).copied().unwrap_or_default();
                    return Err(
                        cx.err(pos, format!("type hierarchy has a cycle through `{start}`"))
                    );
                }
            }
        }
    }
    Ok(Types { parent })
}

/// Collects sections `(:keyword ...)`, returning them with their keyword.
fn sections<'e>(cx: Cx<'_>, items: &'e [SExpr]) -> Result<Vec<(&'e str, &'e SExpr)>, PddlError> {
    let mut out = Vec::new();
    for e in items {
        match e.head() {
            Some(k) if k.starts_with(':') => out.push((k, e)),
            _ => {
                return Err(cx.err(
                    e.pos(),
                    format!(
                        "expected a section `(:keyword ...)`, found {}",
                        e.describe()
                    ),
                ));
            }
        }
    }
    Ok(out)
}

/// Records a once-only section, rejecting a repeat.
fn once<'e>(
    cx: Cx<'_>,
    slot: &mut Option<&'e SExpr>,
    key: &str,
    e: &'e SExpr,
) -> Result<(), PddlError> {
    if let Some(first) = slot {
        return Err(cx.err(
            e.pos(),
            format!("duplicate section `({key} ...)` (first at {})", first.pos()),
        ));
    }
    *slot = Some(e);
    Ok(())
}

fn requirements(cx: Cx<'_>, items: &[SExpr]) -> Result<Vec<String>, PddlError> {
    let mut out = Vec::new();
    for r in items {
        match r.sym() {
            Some(s) if KNOWN_REQUIREMENTS.contains(&s) => out.push(s.to_string()),
            _ => {
                return Err(cx.err(r.pos(), format!("unknown requirement {}", r.describe())));
            }
        }
    }
    Ok(out)
}

pub(super) fn domain(text: &str, origin: &str) -> Result<Domain, PddlError> {
    let cx = Cx { origin };
    let top = sexpr::read_one(text, origin)?;
    let (name, _, body) = header(cx, &top, "domain")?;

    let mut reqs = None;
    let mut types_sec = None;
    let mut consts_sec = None;
    let mut preds_sec = None;
    let mut actions_sec = Vec::new();
    for (key, e) in sections(cx, body)? {
        match key {
            ":requirements" => once(cx, &mut reqs, key, e)?,
            ":types" => once(cx, &mut types_sec, key, e)?,
            ":constants" => once(cx, &mut consts_sec, key, e)?,
            ":predicates" => once(cx, &mut preds_sec, key, e)?,
            ":action" => actions_sec.push(e),
            ":functions" => return Err(cx.unsupported(e, "numeric fluents (:functions ...)")),
            ":durative-action" => {
                return Err(cx.unsupported(e, "durative action (:durative-action ...)"));
            }
            ":derived" => return Err(cx.unsupported(e, "derived predicate (:derived ...)")),
            ":constraints" => return Err(cx.unsupported(e, "constraints (:constraints ...)")),
            ":process" | ":event" => {
                return Err(cx.unsupported(e, &format!("PDDL+ ({key} ...)")));
            }
            _ => {
                return Err(cx.err(
                    e.pos(),
                    format!(
                        "unknown domain section `{key}` (expected :requirements, :types, \
                         :constants, :predicates or :action)"
                    ),
                ));
            }
        }
    }
    let tail = |e: Option<&SExpr>| -> Result<Vec<SExpr>, PddlError> {
        match e {
            Some(e) => Ok(cx.list(e, "a section")?[1..].to_vec()),
            None => Ok(Vec::new()),
        }
    };

    let requirements = requirements(cx, &tail(reqs)?)?;
    let types = parse_types(cx, &tail(types_sec)?)?;

    let mut constants = Vec::new();
    let mut const_map: HashMap<String, String> = HashMap::new();
    for (c, ty, pos) in typed_list(cx, &tail(consts_sec)?, false)? {
        types.check(cx, &ty, pos)?;
        if const_map.insert(c.clone(), ty.clone()).is_some() {
            return Err(cx.err(pos, format!("duplicate constant `{c}`")));
        }
        constants.push((c, ty));
    }

    let mut predicates = Vec::new();
    let mut pred_map: HashMap<String, Predicate> = HashMap::new();
    for p in tail(preds_sec)? {
        let items = cx.list(&p, "a predicate declaration `(name ?x - type ...)`")?;
        let pname = cx.name(items.first(), p.pos(), "a predicate name")?;
        if pname == "=" || is_connective(pname) {
            return Err(cx.err(
                p.pos(),
                format!("`{pname}` is a PDDL keyword and cannot be a predicate name"),
            ));
        }
        let mut params = Vec::new();
        let mut seen: HashMap<String, Pos> = HashMap::new();
        for (v, ty, pos) in typed_list(cx, &items[1..], true)? {
            types.check(cx, &ty, pos)?;
            if let Some(first) = seen.insert(v.clone(), pos) {
                return Err(cx.err(
                    pos,
                    format!("duplicate parameter `{v}` in predicate `{pname}` (first at {first})"),
                ));
            }
            params.push((v, ty));
        }
        let pred = Predicate {
            name: pname.to_string(),
            parameters: params,
        };
        if pred_map.insert(pname.to_string(), pred.clone()).is_some() {
            return Err(cx.err(p.pos(), format!("duplicate predicate `{pname}`")));
        }
        predicates.push(pred);
    }

    let mut actions: Vec<Action> = Vec::new();
    for e in actions_sec {
        let action = parse_action(cx, e, &types, &pred_map, &const_map)?;
        if let Some(first) = actions.iter().find(|a| a.name == action.name) {
            return Err(cx.err(
                e.pos(),
                format!(
                    "duplicate action `{}` (first defined at {})",
                    action.name, first.pos
                ),
            ));
        }
        actions.push(action);
    }

    Ok(Domain {
        name: name.to_string(),
        origin: origin.to_string(),
        requirements,
        types: types.parent,
        constants,
        predicates,
        actions,
    })
}

fn parse_action(
    cx: Cx<'_>,
    e: &SExpr,
    types: &Types,
    preds: &HashMap<String, Predicate>,
    consts: &HashMap<String, String>,
) -> Result<Action, PddlError> {
    let items = cx.list(e, "an action")?;
    let name = cx.name(items.get(1), e.pos(), "an action name after `:action`")?;
    let mut params_e: Option<&SExpr> = None;
    let mut pre_e: Option<&SExpr> = None;
    let mut eff_e: Option<&SExpr> = None;
    let mut it = items[2..].iter();
    while let Some(k) = it.next() {
        let key = k.sym().unwrap_or_default();
        let slot = match key {
            ":parameters" => &mut params_e,
            ":precondition" => &mut pre_e,
            ":effect" => &mut eff_e,
            _ => {
                return Err(cx.err(
                    k.pos(),
                    format!(
                        "expected :parameters, :precondition or :effect in action `{name}`, \
                         found {}",
                        k.describe()
                    ),
                ));
            }
        };
        let Some(v) = it.next() else {
            return Err(cx.err(
                k.pos(),
                format!("expected a value after `{key}` in action `{name}`, found `)`"),
            ));
        };
        if let Some(first) = slot {
            return Err(cx.err(
                k.pos(),
                format!(
                    "duplicate `{key}` in action `{name}` (first at {})",
                    SExpr::pos(first)
                ),
            ));
        }
        *slot = Some(v);
    }

    let mut parameters = Vec::new();
    if let Some(p) = params_e {
        let list = cx.list(p, "a parameter list `(?x - type ...)`")?;
        let mut seen: HashMap<String, Pos> = HashMap::new();
        for (v, ty, pos) in typed_list(cx, list, true)? {
            types.check(cx, &ty, pos)?;
            if let Some(first) = seen.insert(v.clone(), pos) {
                return Err(cx.err(
                    pos,
                    format!("duplicate parameter `{v}` in action `{name}` (first at {first})"),
                ));
            }
            parameters.push((v, ty));
        }
    }

    let context = format!("action `{name}`");
    let scope = Scope {
        context: &context,
        vars: parameters
            .iter()
            .map(|(v, t)| (v.as_str(), t.as_str()))
            .collect(),
        names: consts,
        in_problem: false,
    };

    let mut precondition = Vec::new();
    if let Some(p) = pre_e {
        precondition_formula(cx, preds, types, p, &scope, &mut precondition)?;
    }
    let mut effect_add = Vec::new();
    let mut effect_del = Vec::new();
    if let Some(p) = eff_e {
        effect(
            cx,
            preds,
            types,
            p,
            &scope,
            &mut effect_add,
            &mut effect_del,
        )?;
    }
    Ok(Action {
        name: name.to_string(),
        parameters,
        precondition,
        effect_add,
        effect_del,
        pos: e.pos(),
    })
}

/// Logical connectives and other formula heads that are not atoms.
fn is_connective(h: &str) -> bool {
    matches!(
        h,
        "and"
            | "or"
            | "not"
            | "imply"
            | "exists"
            | "forall"
            | "when"
            | "preference"
            | "increase"
            | "decrease"
            | "assign"
            | "scale-up"
            | "scale-down"
            | "<"
            | ">"
            | "<="
            | ">="
    )
}

/// Rejects formula heads outside the subset, naming the construct.
fn unsupported_formula(cx: Cx<'_>, e: &SExpr, head: &str, in_effect: bool) -> Option<PddlError> {
    let what = match head {
        "or" => "disjunction (or ...)",
        "imply" => "implication (imply ...)",
        "exists" => "existential quantifier (exists ...)",
        "forall" if in_effect => "universal effect (forall ...)",
        "forall" => "universal quantifier (forall ...)",
        "when" => "conditional effect (when ...)",
        "<" | ">" | "<=" | ">=" => "numeric comparison",
        "increase" | "decrease" | "assign" | "scale-up" | "scale-down" => "numeric effect",
        "at" | "over" if in_effect => "temporal annotation",
        "preference" => "preference (preference ...)",
        _ => return None,
    };
    let what = if what.ends_with(')') {
        what.to_string()
    } else {
        format!("{what} ({head} ...)")
    };
    Some(cx.unsupported(e, &what))
}

/// Flattens a precondition into literals.
fn precondition_formula(
    cx: Cx<'_>,
    preds: &HashMap<String, Predicate>,
    types: &Types,
    e: &SExpr,
    scope: &Scope<'_>,
    out: &mut Vec<Literal>,
) -> Result<(), PddlError> {
    let items = cx.list(e, "a precondition `(...)`")?;
    let Some(head) = items.first() else {
        return Ok(()); // `()`: the empty conjunction.
    };
    match head.sym() {
        Some("and") => {
            for sub in &items[1..] {
                precondition_formula(cx, preds, types, sub, scope, out)?;
            }
            Ok(())
        }
        Some("not") => {
            let inner = single_arg(cx, e, items, "not")?;
            let inner_items = cx.list(inner, "an atom or `(= a b)` inside `not`")?;
            match inner_items.first().and_then(SExpr::sym) {
                Some("=") => {
                    let (a, b) = equality(cx, inner, inner_items, scope)?;
                    out.push(Literal::NotEq(a, b));
                    Ok(())
                }
                Some(h) if !preds.contains_key(h) && is_connective(h) => {
                    Err(cx.unsupported(inner, &format!("negated compound formula (not ({h} ...))")))
                }
                _ => {
                    out.push(Literal::Neg(atom(cx, preds, types, inner, scope)?));
                    Ok(())
                }
            }
        }
        Some("=") => {
            let (a, b) = equality(cx, e, items, scope)?;
            out.push(Literal::Eq(a, b));
            Ok(())
        }
        Some(h) => {
            if !preds.contains_key(h)
                && let Some(err) = unsupported_formula(cx, e, h, false)
            {
                return Err(err);
            }
            out.push(Literal::Pos(atom(cx, preds, types, e, scope)?));
            Ok(())
        }
        None => Err(cx.err(
            head.pos(),
            format!(
                "expected a predicate or `and`/`not`, found {}",
                head.describe()
            ),
        )),
    }
}

fn single_arg<'e>(
    cx: Cx<'_>,
    e: &SExpr,
    items: &'e [SExpr],
    op: &str,
) -> Result<&'e SExpr, PddlError> {
    match &items[1..] {
        [one] => Ok(one),
        rest => Err(cx.err(
            e.pos(),
            format!("`{op}` takes exactly one argument, found {}", rest.len()),
        )),
    }
}

fn equality(
    cx: Cx<'_>,
    e: &SExpr,
    items: &[SExpr],
    scope: &Scope<'_>,
) -> Result<(Term, Term), PddlError> {
    match &items[1..] {
        [a, b] => Ok((term(cx, a, scope)?.0, term(cx, b, scope)?.0)),
        rest => Err(cx.err(
            e.pos(),
            format!("wrong arity: `=` takes 2 arguments, found {}", rest.len()),
        )),
    }
}

/// Flattens an effect into added and deleted atoms.
fn effect(
    cx: Cx<'_>,
    preds: &HashMap<String, Predicate>,
    types: &Types,
    e: &SExpr,
    scope: &Scope<'_>,
    add: &mut Vec<Atom>,
    del: &mut Vec<Atom>,
) -> Result<(), PddlError> {
    let items = cx.list(e, "an effect `(...)`")?;
    let Some(head) = items.first() else {
        return Ok(());
    };
    match head.sym() {
        Some("and") => {
            for sub in &items[1..] {
                effect(cx, preds, types, sub, scope, add, del)?;
            }
            Ok(())
        }
        Some("not") => {
            let inner = single_arg(cx, e, items, "not")?;
            match inner.head() {
                Some("=") => Err(cx.err(inner.pos(), "an equality cannot be an effect")),
                Some(h) if !preds.contains_key(h) && is_connective(h) => {
                    Err(cx.unsupported(inner, &format!("negated compound effect (not ({h} ...))")))
                }
                _ => {
                    del.push(atom(cx, preds, types, inner, scope)?);
                    Ok(())
                }
            }
        }
        Some("=") => Err(cx.err(e.pos(), "an equality cannot be an effect")),
        Some(h) => {
            if !preds.contains_key(h)
                && let Some(err) = unsupported_formula(cx, e, h, true)
            {
                return Err(err);
            }
            add.push(atom(cx, preds, types, e, scope)?);
            Ok(())
        }
        None => Err(cx.err(
            head.pos(),
            format!(
                "expected a predicate or `and`/`not`, found {}",
                head.describe()
            ),
        )),
    }
}

pub(super) fn problem(text: &str, origin: &str, domain: &Domain) -> Result<Problem, PddlError> {
    let cx = Cx { origin };
    let top = sexpr::read_one(text, origin)?;
    let (name, head_pos, body) = header(cx, &top, "problem")?;

    let mut dom_sec = None;
    let mut reqs = None;
    let mut objs_sec = None;
    let mut init_sec = None;
    let mut goal_sec = None;
    for (key, e) in sections(cx, body)? {
        match key {
            ":domain" => once(cx, &mut dom_sec, key, e)?,
            ":requirements" => once(cx, &mut reqs, key, e)?,
            ":objects" => once(cx, &mut objs_sec, key, e)?,
            ":init" => once(cx, &mut init_sec, key, e)?,
            ":goal" => once(cx, &mut goal_sec, key, e)?,
            ":metric" => return Err(cx.unsupported(e, "plan metric (:metric ...)")),
            ":constraints" => return Err(cx.unsupported(e, "constraints (:constraints ...)")),
            _ => {
                return Err(cx.err(
                    e.pos(),
                    format!(
                        "unknown problem section `{key}` (expected :domain, :requirements, \
                         :objects, :init or :goal)"
                    ),
                ));
            }
        }
    }
    let Some(dom_e) = dom_sec else {
        return Err(cx.err(head_pos, "missing `(:domain NAME)` section"));
    };
    let dname = problem_domain(cx, dom_e, domain)?;
    if let Some(r) = reqs {
        requirements(cx, &cx.list(r, "a section")?[1..])?;
    }
    let types = Types {
        parent: domain.types.clone(),
    };
    let (names, objects) = problem_objects(cx, objs_sec, domain, &types)?;
    let preds: HashMap<String, Predicate> = domain
        .predicates
        .iter()
        .map(|p| (p.name.clone(), p.clone()))
        .collect();
    let init = problem_init(cx, init_sec, &names, &preds, &types)?;
    let Some(g) = goal_sec else {
        return Err(cx.err(head_pos, "missing `(:goal ...)` section"));
    };
    let goal = problem_goal(cx, g, &names, &preds, &types)?;
    Ok(Problem {
        name: name.to_string(),
        origin: origin.to_string(),
        pos: dom_e.pos(),
        domain: dname.to_string(),
        objects,
        init,
        goal,
    })
}

/// The `(:domain NAME)` section: one name, the given domain's.
fn problem_domain<'e>(cx: Cx<'_>, dom_e: &'e SExpr, domain: &Domain) -> Result<&'e str, PddlError> {
    let dom_items = cx.list(dom_e, "`(:domain NAME)`")?;
    let dname = cx.name(
        dom_items.get(1),
        dom_e.pos(),
        "a domain name after `:domain`",
    )?;
    if let Some(extra) = dom_items.get(2) {
        return Err(cx.err(
            extra.pos(),
            format!(
                "expected `)` after the domain name, found {}",
                extra.describe()
            ),
        ));
    }
    if dname != domain.name {
        return Err(cx.err(
            dom_items[1].pos(),
            format!(
                "problem is for domain `{dname}`, but the domain given is `{}`",
                domain.name
            ),
        ));
    }
    Ok(dname)
}

/// The `:objects` section over the domain's constants: each object once, typed with a known
/// type (a constant repeated with its own type is harmless). Returns every name's type and
/// the problem's own objects.
#[allow(clippy::type_complexity)]
fn problem_objects(
    cx: Cx<'_>,
    objs_sec: Option<&SExpr>,
    domain: &Domain,
    types: &Types,
) -> Result<(HashMap<String, String>, Vec<(String, String)>), PddlError> {
    let mut names: HashMap<String, String> = domain.constants.iter().cloned().collect();
    let mut objects = Vec::new();
    if let Some(o) = objs_sec {
        let mut seen: HashMap<String, Pos> = HashMap::new();
        for (obj, ty, pos) in typed_list(cx, &cx.list(o, "a section")?[1..], false)? {
            types.check(cx, &ty, pos)?;
            if let Some(first) = seen.insert(obj.clone(), pos) {
                return Err(cx.err(pos, format!("duplicate object `{obj}` (first at {first})")));
            }
            match names.get(&obj) {
                // Repeating a domain constant with its own type is harmless.
                Some(t) if *t == ty => continue,
                Some(t) => {
                    return Err(cx.err(
                        pos,
                        format!("object `{obj}` is a domain constant of type `{t}`, not `{ty}`"),
                    ));
                }
                None => {}
            }
            names.insert(obj.clone(), ty.clone());
            objects.push((obj, ty));
        }
    }

    Ok((names, objects))
}

/// The `:init` section: true ground facts only (closed world; no numeric fluents or timed
/// literals).
fn problem_init(
    cx: Cx<'_>,
    init_sec: Option<&SExpr>,
    names: &HashMap<String, String>,
    preds: &HashMap<String, Predicate>,
    types: &Types,
) -> Result<State, PddlError> {
    let mut init = State::new();
    if let Some(i) = init_sec {
        let scope = Scope {
            context: ":init",
            vars: HashMap::new(),
            names,
            in_problem: true,
        };
        for f in &cx.list(i, "a section")?[1..] {
            match f.head() {
                Some("=") => {
                    return Err(cx.unsupported(f, "numeric fluents in :init (= ...)"));
                }
                Some("not") => {
                    return Err(cx.err(
                        f.pos(),
                        "`(not ...)` in :init: list only the true facts (closed world)",
                    ));
                }
                Some("at") if !preds.contains_key("at") => {
                    return Err(cx.unsupported(f, "timed initial literal (at ...)"));
                }
                _ => {}
            }
            init.insert(ground_atom(atom(cx, preds, types, f, &scope)?));
        }
    }

    Ok(init)
}

/// The `:goal` section: one formula of positive and negative ground literals.
fn problem_goal(
    cx: Cx<'_>,
    g: &SExpr,
    names: &HashMap<String, String>,
    preds: &HashMap<String, Predicate>,
    types: &Types,
) -> Result<Goal, PddlError> {
    let goal_items = cx.list(g, "a section")?;
    let goal_e = match &goal_items[1..] {
        [one] => one,
        rest => {
            return Err(cx.err(
                g.pos(),
                format!("`:goal` takes exactly one formula, found {}", rest.len()),
            ));
        }
    };
    let scope = Scope {
        context: ":goal",
        vars: HashMap::new(),
        names,
        in_problem: true,
    };
    let mut lits = Vec::new();
    precondition_formula(cx, preds, types, goal_e, &scope, &mut lits)?;
    let mut goal = Goal::default();
    for l in lits {
        match l {
            Literal::Pos(a) => goal.positive.push(ground_atom(a)),
            Literal::Neg(a) => goal.negative.push(ground_atom(a)),
            Literal::Eq(..) | Literal::NotEq(..) => {
                return Err(cx.unsupported(goal_e, "equality in :goal (= ...)"));
            }
        }
    }

    Ok(goal)
}

/// An atom whose terms are all objects (as `atom` produces in a problem scope).
fn ground_atom(a: Atom) -> Fact {
    Fact {
        predicate: a.predicate,
        args: a
            .args
            .into_iter()
            .map(|t| match t {
                Term::Var(s) | Term::Const(s) => s,
            })
            .collect(),
    }
}
