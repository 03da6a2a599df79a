//! Tokenizer and s-expression reader: symbols (lower-cased), lists, `;` comments.
//!
//! The reader is iterative and bounds the nesting depth, so no input can overflow the stack
//! here or in the recursive passes over the tree.

use super::{PddlError, Pos};

/// Deepest list nesting accepted. Real PDDL rarely goes past ten.
pub(super) const MAX_DEPTH: usize = 128;

/// A symbol or a parenthesised list, with the position of its first character.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) enum SExpr {
    /// A symbol, lower-cased.
    Sym(String, Pos),
    /// A list; the position is that of its `(`.
    List(Vec<SExpr>, Pos),
}

impl SExpr {
    /// Position of the first character.
    pub(super) fn pos(&self) -> Pos {
        match self {
            SExpr::Sym(_, p) | SExpr::List(_, p) => *p,
        }
    }

    /// The symbol text, if this is a symbol.
    pub(super) fn sym(&self) -> Option<&str> {
        match self {
            SExpr::Sym(s, _) => Some(s),
            SExpr::List(..) => None,
        }
    }

    /// The head symbol, if this is a list starting with a symbol.
    pub(super) fn head(&self) -> Option<&str> {
        match self {
            SExpr::List(items, _) => items.first().and_then(SExpr::sym),
            SExpr::Sym(..) => None,
        }
    }

    /// A short description for error messages: `` `foo` `` or `` `(foo ...)` ``.
    pub(super) fn describe(&self) -> String {
        match self {
            SExpr::Sym(s, _) => format!("`{s}`"),
            SExpr::List(items, _) => match items.first() {
                None => "`()`".to_string(),
                Some(SExpr::Sym(h, _)) if items.len() == 1 => format!("`({h})`"),
                Some(SExpr::Sym(h, _)) => format!("`({h} ...)`"),
                Some(SExpr::List(..)) => "`((...) ...)`".to_string(),
            },
        }
    }
}

fn err(origin: &str, pos: Pos, message: impl Into<String>) -> PddlError {
    PddlError::At {
        origin: origin.to_string(),
        line: pos.line,
        column: pos.column,
        message: message.into(),
    }
}

/// Reads every top-level form of `text`.
pub(super) fn read_all(text: &str, origin: &str) -> Result<Vec<SExpr>, PddlError> {
    let mut top: Vec<SExpr> = Vec::new();
    // Open lists: position of the `(` and the items so far.
    let mut stack: Vec<(Pos, Vec<SExpr>)> = Vec::new();
    let mut chars = text.chars().peekable();
    let mut pos = Pos { line: 1, column: 1 };
    // Whether nothing but whitespace precedes on this line.
    let mut line_start = true;
    // The first list that a later line starts at or left of while it is still open, and that
    // line's position: the likely culprit if a `)` turns out to be missing.
    let mut suspect: Option<(Pos, Pos)> = None;

    fn advance(pos: &mut Pos, c: char) {
        if c == '\n' {
            pos.line += 1;
            pos.column = 1;
        } else {
            pos.column += 1;
        }
    }

    while let Some(&c) = chars.peek() {
        let here = pos;
        if line_start
            && c != ')'
            && c != ';'
            && !c.is_whitespace()
            && suspect.is_none()
            && let Some((open, _)) = stack
                .iter()
                .rev()
                .find(|(open, _)| open.line < here.line && open.column >= here.column)
        {
            suspect = Some((*open, here));
        }
        if c == '\n' {
            line_start = true;
        } else if !c.is_whitespace() && c != ';' {
            line_start = false;
        }
        match c {
            '(' => {
                chars.next();
                advance(&mut pos, c);
                if stack.len() >= MAX_DEPTH {
                    return Err(err(
                        origin,
                        here,
                        format!("lists nested deeper than {MAX_DEPTH} levels"),
                    ));
                }
                stack.push((here, Vec::new()));
            }
            ')' => {
                chars.next();
                advance(&mut pos, c);
                let Some((open, items)) = stack.pop() else {
                    return Err(err(
                        origin,
                        here,
                        "unbalanced parentheses: unexpected `)` with no matching `(`",
                    ));
                };
                let list = SExpr::List(items, open);
                match stack.last_mut() {
                    Some((_, parent)) => parent.push(list),
                    None => top.push(list),
                }
            }
            ';' => {
                while let Some(&c) = chars.peek() {
                    if c == '\n' {
                        break;
                    }
                    chars.next();
                    advance(&mut pos, c);
                }
            }
            c if c.is_whitespace() => {
                chars.next();
                advance(&mut pos, c);
            }
            _ => {
                let mut s = String::new();
                while let Some(&c) = chars.peek() {
                    if c == '(' || c == ')' || c == ';' || c.is_whitespace() {
                        break;
                    }
                    s.push(c);
                    chars.next();
                    advance(&mut pos, c);
                }
                let sym = SExpr::Sym(s.to_lowercase(), here);
                match stack.last_mut() {
                    Some((_, parent)) => parent.push(sym),
                    None => top.push(sym),
                }
            }
        }
    }
    if let Some((innermost, _)) = stack.last() {
        let missing = stack.len();
        let s = if missing == 1 { "" } else { "s" };
        return Err(match suspect {
            Some((open, line)) => err(
                origin,
                open,
                format!(
                    "unbalanced parentheses: {missing} `)`{s} missing at end of input ({pos}); \
                     probably this `(` is not closed: line {} starts at or left of it while \
                     it is still open",
                    line.line
                ),
            ),
            None => err(
                origin,
                *innermost,
                format!(
                    "unbalanced parentheses: this `(` is never closed ({missing} `)`{s} \
                     missing at end of input, {pos})"
                ),
            ),
        });
    }
    Ok(top)
}

/// Reads `text`, which must hold exactly one list.
pub(super) fn read_one(text: &str, origin: &str) -> Result<SExpr, PddlError> {
    let mut forms = read_all(text, origin)?.into_iter();
    let Some(first) = forms.next() else {
        return Err(err(
            origin,
            Pos { line: 1, column: 1 },
            "expected `(define ...)`, found no PDDL (the input is empty or only comments)",
        ));
    };
    if let SExpr::Sym(..) = first {
        return Err(err(
            origin,
            first.pos(),
            format!("expected `(define ...)`, found {}", first.describe()),
        ));
    }
    if let Some(extra) = forms.next() {
        return Err(err(
            origin,
            extra.pos(),
            format!(
                "unexpected {} after the `(define ...)` form (one domain or problem per file)",
                extra.describe()
            ),
        ));
    }
    Ok(first)
}
