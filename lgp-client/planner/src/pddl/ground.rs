//! Grounding: action schemas × type-consistent argument tuples, pruned by static predicates
//! and (in)equalities as soon as the variables they mention are bound.

use std::collections::{BTreeSet, HashMap};

use super::{
    Action, Atom, Domain, Fact, GroundAction, Literal, MAX_GROUND_ACTIONS, PddlError, Pos, Problem,
    Term,
};

fn err(origin: &str, pos: Pos, message: String) -> PddlError {
    PddlError::At {
        origin: origin.to_string(),
        line: pos.line,
        column: pos.column,
        message,
    }
}

pub(super) fn ground(domain: &Domain, problem: &Problem) -> Result<Vec<GroundAction>, PddlError> {
    if problem.domain != domain.name {
        return Err(err(
            &problem.origin,
            problem.pos,
            format!(
                "problem is for domain `{}`, but the domain given is `{}`",
                problem.domain, domain.name
            ),
        ));
    }
    let statics = domain.static_predicates();
    let mut out = Vec::new();
    for action in &domain.actions {
        ground_action(domain, problem, action, &statics, &mut out)?;
    }
    Ok(out)
}

/// The variable indices a literal mentions, or an error for an undeclared one.
fn vars_of<'a>(
    domain: &Domain,
    action: &Action,
    index: &HashMap<&str, usize>,
    terms: impl IntoIterator<Item = &'a Term>,
) -> Result<Option<usize>, PddlError> {
    let mut last = None;
    for t in terms {
        if let Term::Var(v) = t {
            let Some(&i) = index.get(v.as_str()) else {
                return Err(err(
                    &domain.origin,
                    action.pos,
                    format!("undeclared parameter `{v}` in action `{}`", action.name),
                ));
            };
            last = Some(last.map_or(i, |l: usize| l.max(i)));
        }
    }
    Ok(last)
}

fn resolve<'a>(t: &'a Term, index: &HashMap<&str, usize>, binding: &[&'a str]) -> &'a str {
    match t {
        // `vars_of` has checked every variable, and checks run only once it is bound.
        Term::Var(v) => index
            .get(v.as_str())
            .and_then(|&i| binding.get(i))
            .copied()
            .unwrap_or(v),
        Term::Const(c) => c,
    }
}

fn instantiate(a: &Atom, index: &HashMap<&str, usize>, binding: &[&str]) -> Fact {
    Fact {
        predicate: a.predicate.clone(),
        args: a
            .args
            .iter()
            .map(|t| resolve(t, index, binding).to_string())
            .collect(),
    }
}

/// Whether a pruning literal (static atom or (in)equality) holds under `binding`.
fn holds(lit: &Literal, index: &HashMap<&str, usize>, binding: &[&str], problem: &Problem) -> bool {
    match lit {
        Literal::Pos(a) => problem.init.contains(&instantiate(a, index, binding)),
        Literal::Neg(a) => !problem.init.contains(&instantiate(a, index, binding)),
        Literal::Eq(a, b) => resolve(a, index, binding) == resolve(b, index, binding),
        Literal::NotEq(a, b) => resolve(a, index, binding) != resolve(b, index, binding),
    }
}

fn dedup(v: Vec<Fact>) -> Vec<Fact> {
    let mut seen = BTreeSet::new();
    v.into_iter().filter(|f| seen.insert(f.clone())).collect()
}

fn ground_action(
    domain: &Domain,
    problem: &Problem,
    action: &Action,
    statics: &BTreeSet<String>,
    out: &mut Vec<GroundAction>,
) -> Result<(), PddlError> {
    let n = action.parameters.len();
    let mut candidates: Vec<Vec<String>> = Vec::with_capacity(n);
    for (v, ty) in &action.parameters {
        if !domain.has_type(ty) {
            return Err(err(
                &domain.origin,
                action.pos,
                format!(
                    "unknown type `{ty}` of parameter `{v}` in action `{}`",
                    action.name
                ),
            ));
        }
        let objs = problem.objects_of_type(domain, ty);
        if objs.is_empty() {
            return Ok(()); // No object of this type: the action has no grounding.
        }
        candidates.push(objs);
    }
    let index: HashMap<&str, usize> = action
        .parameters
        .iter()
        .enumerate()
        .map(|(i, (v, _))| (v.as_str(), i))
        .collect();

    // checks[0]: literals without variables; checks[k + 1]: literals whose last variable is k.
    let mut checks: Vec<Vec<&Literal>> = vec![Vec::new(); n + 1];
    for lit in &action.precondition {
        let (terms, prune): (Vec<&Term>, bool) = match lit {
            Literal::Pos(a) | Literal::Neg(a) => {
                (a.args.iter().collect(), statics.contains(&a.predicate))
            }
            Literal::Eq(a, b) | Literal::NotEq(a, b) => (vec![a, b], true),
        };
        let last = vars_of(domain, action, &index, terms)?;
        if prune {
            checks[last.map_or(0, |l| l + 1)].push(lit);
        }
    }
    for a in action.effect_add.iter().chain(&action.effect_del) {
        vars_of(domain, action, &index, &a.args)?;
    }

    let ok = |level: usize, binding: &[&str]| {
        checks[level]
            .iter()
            .all(|l| holds(l, &index, binding, problem))
    };
    let mut emit = |binding: &[&str]| -> Result<(), PddlError> {
        let mut pre_pos = Vec::new();
        let mut pre_neg = Vec::new();
        for lit in &action.precondition {
            match lit {
                Literal::Pos(a) => pre_pos.push(instantiate(a, &index, binding)),
                Literal::Neg(a) => pre_neg.push(instantiate(a, &index, binding)),
                Literal::Eq(..) | Literal::NotEq(..) => {}
            }
        }
        let pre_pos = dedup(pre_pos);
        let pre_neg = dedup(pre_neg);
        if pre_pos.iter().any(|f| pre_neg.contains(f)) {
            return Ok(()); // Contradictory precondition: never applicable.
        }
        if out.len() >= MAX_GROUND_ACTIONS {
            return Err(err(
                &domain.origin,
                action.pos,
                format!(
                    "grounding stopped at action `{}`: more than {MAX_GROUND_ACTIONS} ground \
                     actions",
                    action.name
                ),
            ));
        }
        let inst = |atoms: &[Atom]| {
            dedup(
                atoms
                    .iter()
                    .map(|a| instantiate(a, &index, binding))
                    .collect(),
            )
        };
        out.push(GroundAction {
            name: action.name.clone(),
            args: binding.iter().map(|s| s.to_string()).collect(),
            pre_pos,
            pre_neg,
            add: inst(&action.effect_add),
            del: inst(&action.effect_del),
        });
        Ok(())
    };

    let mut binding: Vec<&str> = Vec::with_capacity(n);
    if !ok(0, &binding) {
        return Ok(());
    }
    if n == 0 {
        return emit(&binding);
    }
    // Depth-first enumeration without recursion: next[k] is the next candidate to try at k.
    let mut next = vec![0usize; n];
    let mut level = 0;
    loop {
        if let Some(obj) = candidates[level].get(next[level]) {
            next[level] += 1;
            binding.truncate(level);
            binding.push(obj);
            if !ok(level + 1, &binding) {
                continue;
            }
            if level + 1 == n {
                emit(&binding)?;
            } else {
                level += 1;
                next[level] = 0;
            }
        } else if level == 0 {
            return Ok(());
        } else {
            level -= 1;
        }
    }
}
