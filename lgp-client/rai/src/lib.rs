//! Import of rai `.g` scene files into scenario files (`lgp import-rai`).
//!
//! rai describes a world as a list of frames. This module reads the subset of the `.g` format
//! that scene files use, composes the frames' world poses, decides what each shape is in our
//! scene format (robots/SCENES.md) and writes a scenario file: the scene plus `robot`, `[graph]`
//! and, when the caller knows it, `[task]`. The written text is loaded with
//! [`robots::Scene::from_toml_str`] before it is returned, so an import never produces a file our
//! loader refuses.
//!
//! # The `.g` subset
//!
//! - `#` starts a comment that runs to the end of the line (so `#Edit ...` lines are comments).
//! - A node is `tag1 tag2 name (parent) { attributes }`. The words must be on one line; the last
//!   one is the frame name and the others are tags (`Frame table1` is the frame `table1`, and
//!   `rame table0` is the frame `table0`). At most one parent: two parents (`(a b)`, a joint
//!   between frames) are refused. A parent must be defined before the frame. A name may be
//!   defined once, except the unnamed `_`, which may repeat (and then cannot be a parent).
//! - `Edit name { attributes }` merges attributes into a frame defined before it: a key it gives
//!   replaces the frame's value of that key, and a pose it gives replaces the frame's pose.
//! - Attributes are `key`, `key=value` or `key:value`, separated by commas, semicolons or white
//!   space. Values are numbers, words, quoted strings, lists of numbers `[...]`, transforms
//!   `<...>` and blocks `{...}`.
//! - `shape` (with `size`): `ssBox [sx sy sz r]` (full edges; the corner radius r is dropped, the
//!   outer extent is kept), `box [sx sy sz]`, `cylinder` and `capsule [height radius]` (rai reads
//!   the last two entries, so the old four-entry form `[_ _ height radius]` is read the same
//!   way), `ssCylinder [height radius r]`, `sphere [radius]` (or `[_ _ _ radius]`). A capsule's
//!   height is the length of its cylindrical part (its extent is height + 2 radius). `marker`
//!   is a visual marker and is not written.
//! - Poses: `X` is the world pose; `Q`, `rel` and `pose` are relative to the parent, and `pre`
//!   (a joint's origin) comes before them: world = parent · pre · Q. A transform is a string
//!   (`<...>` or `"..."`) of tokens composed left to right, each relative to the previous one:
//!   `t(x y z)`, `d(deg ax ay az)` (degrees about an axis; a zero angle is the identity whatever
//!   the axis, so `d(0 0 -0.70 0.71)` is the identity), `r(rad ax ay az)`, `q(w x y z)`,
//!   `E(roll pitch yaw)` (`Rz(yaw) Ry(pitch) Rx(roll)`, as rai's `setRpy`), seven bare numbers
//!   `x y z qw qx qy qz`; the tag `T` is skipped. A list gives `[x, y, z]`, `[qw, qx, qy, qz]` or
//!   `[x, y, z, qw, qx, qy, qz]`. Quaternions are normalised.
//! - `color`/`colour`: 3 or 4 numbers in `[0, 1]` (alpha is dropped).
//! - `logical={ a, b }`: tags (`table`, `is_place`, `object`, `is_object`, `wall`, `knob`,
//!   `drawer` decide the mapping below; other tags have no effect).
//! - `fixed`, `contact` (with or without a value), `joint:<type>` are recorded. Joint parameters
//!   and physics keys (`limits`, `q`, `ctrl_H`, `ctrl_limits`, `gains`, `sampleUniform`, `mimic`,
//!   `mass`, `inertia`, `friction`, `base`, `armL`, `armR`, `noVisual`) are read and ignored,
//!   and listed in the written file. A joint other than `rigid` is ignored too (the scene is
//!   static: the frames below it are at the joint's zero position), and said so in the file.
//!
//! Anything else is an error that names the file, the line and what was found: other shapes
//! (`mesh`, `ssCvx`, ...), mesh and SDF attributes, the old `type=` shapes, `A`/`B` joint
//! offsets, unknown attributes, malformed values or transform tokens, unbalanced brackets,
//! `Include`, `Delete`, top-level attributes and files that are FOL domains (`FOL_World`,
//! `DecisionRule`) rather than scenes.
//!
//! # Mapping to the scenario format
//!
//! - **Trays**: a level box (rotated about z only) whose parent is a table-like static shape (or
//!   a tray), which lies over the parent's footprint and whose bottom is at the parent's top (up
//!   to [`SNAP_GAP`] above it), and which is tagged `table` or `is_place` or is thin (at most
//!   0.1 m and at most half its shorter side thick), is a `[[tray]]` with `on = <parent>`. A
//!   child box of a tray at the tray's own pose that is larger than the tray (the 0.27 m plate
//!   under the 0.15 m tray in the rhh-lgp files) is the tray's plate: one tray is written with
//!   the union of both boxes. A tray is written resting on its support (its z is the support's
//!   top plus half its thickness).
//! - **Objects**: frames tagged `object` or `is_object`, and frames with `joint:rigid` under a
//!   table-like shape, are `[[object]]`s (a cylinder, sphere or capsule becomes its bounding box).
//!   An object whose bottom is at the top of its parent, or else of any table or tray under its
//!   centre, up to [`SNAP_GAP`] above it, is written with `on = <support>` and lowered onto that
//!   top (the file says by how much). Any other object is written with its full position and no
//!   `on` (and so no `(on ...)` fact in the planner's initial state).
//! - **Drawers**: a frame tagged `knob` whose child (or parent) is tagged `drawer` is a
//!   `[[cabinet]]` with that `[cabinet.drawer]` and `[cabinet.drawer.knob]`. rai's `open` symbol
//!   moves the knob 0.5 m along the knob frame's +y (kept level), so the drawer opens along that
//!   direction with [`DRAWER_TRAVEL`]. The cabinet has no static parts: the frames around the
//!   drawer (a tabletop above it) stay `[[box]]`es.
//! - **Static shapes**: everything else. Kind `table` when the frame carries a tray or an object,
//!   is tagged `table`/`is_place`, or is named `table*`; `wall` when tagged `wall`, or when it
//!   is tall and thin (at least 0.5 m high, thinner than 0.3 m in one horizontal direction and
//!   at least 0.3 m long in the other) and is named `wall*` or stands on the floor (bottom within
//!   5 cm of z = 0); `obstacle` otherwise. Boxes are `[[box]]`es; cylinders are `[[cylinder]]`s,
//!   and spheres and capsules become their bounding cylinders.
//! - **Names**: rai names are kept. Unnamed frames (`_`, `_1`, ...) are renamed after their role:
//!   `_<n>` becomes `<role>_<n>` (`_3`, a wall, becomes `wall_3`), `_` becomes `<parent>_<role>`
//!   or `<role>_1`; a suffix `_2`, `_3`, ... keeps every name unique.
//! - **Top level**: `name` and `robot` from the options (the robot path is written as given and is
//!   read relative to the written file). `[graph]`: bounds covering the tables, trays, drawers
//!   (closed and open), objects and knobs (closed and open) in x and y with a 0.3 m margin, in
//!   z from 2 cm above the lowest top (as the shipped scenarios do; lower when an object or knob
//!   centre is lower, to 5 cm below it) to 0.5 m above the highest top or centre, and 200 nodes.
//!   `[task]` only when a domain and at least one goal are given; otherwise a commented example.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, Unit, UnitQuaternion, Vector3};
use robots::Scene;

/// Robot written when the caller names none (relative to the written scenario file).
pub const DEFAULT_ROBOT: &str = "../robots/pr2";

/// Largest gap, metres, between a tray's or object's bottom and a support's top at which it is
/// still taken to rest on that support (and is lowered onto it).
pub const SNAP_GAP: f64 = 0.05;

/// Travel of an imported drawer, metres: rai's `open` symbol moves the knob this far.
pub const DRAWER_TRAVEL: f64 = 0.5;

/// Gap or overlap, metres, that still counts as touching.
const REST_EPS: f64 = 1e-4;
/// Largest distance of a frame's bottom from z = 0 that counts as standing on the floor.
const FLOOR_EPS: f64 = 0.05;
/// Walls are at least this tall, metres.
const WALL_MIN_HEIGHT: f64 = 0.5;
/// Walls are thinner than this in one horizontal direction and at least this long in the other.
const WALL_THICKNESS: f64 = 0.3;
/// An untagged tray is at most this thick, metres.
const TRAY_MAX_THICKNESS: f64 = 0.1;
/// Margin of the graph's bounds around the supports in x and y, metres.
const GRAPH_MARGIN: f64 = 0.3;
/// Lowest graph node height above the lowest support top, metres.
const GRAPH_ABOVE_TOP: f64 = 0.02;
/// Margin of the graph's bounds below the lowest object or knob centre, metres.
const GRAPH_TARGET_MARGIN: f64 = 0.05;
/// Highest graph node height above the highest support top (or target), metres.
const GRAPH_HEADROOM: f64 = 0.5;
/// Nodes of the written graph (the paper's value).
const GRAPH_NODES: usize = 200;
/// Angles and offsets below this count as zero.
const POSE_EPS: f64 = 1e-9;
/// Deepest nesting of `{ }` blocks read.
const MAX_DEPTH: usize = 16;

/// Attributes read and ignored (joint parameters, physics and control settings).
const IGNORED_KEYS: [&str; 14] = [
    "limits",
    "q",
    "ctrl_H",
    "ctrl_limits",
    "gains",
    "sampleUniform",
    "mimic",
    "mass",
    "inertia",
    "friction",
    "base",
    "armL",
    "armR",
    "noVisual",
];

// ---------------------------------------------------------------------------------------------
// Errors
// ---------------------------------------------------------------------------------------------

/// Why a rai file could not be imported. Every variant with a line names the file and the
/// 1-based line of the offending text.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RaiError {
    /// The file could not be read.
    #[error("cannot read {}: {source}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The text is not well-formed `.g` (unbalanced brackets, a missing value, a stray
    /// character, a bad number).
    #[error("{file}:{line}: {message}")]
    Syntax {
        /// The file.
        file: String,
        /// 1-based line.
        line: usize,
        /// What was found and what was expected.
        message: String,
    },
    /// Well-formed `.g` that this importer does not read (a mesh, `Include`, a joint between
    /// two frames, ...).
    #[error("{file}:{line}: {construct} is not supported: {detail}")]
    Unsupported {
        /// The file.
        file: String,
        /// 1-based line.
        line: usize,
        /// The construct, e.g. `shape 'mesh'`.
        construct: String,
        /// Why, or what to do instead.
        detail: String,
    },
    /// A frame's attributes are not acceptable (a bad transform, a size that does not fit the
    /// shape, an unknown attribute, an unknown parent, ...).
    #[error("{file}:{line}: frame '{frame}': {message}")]
    Frame {
        /// The file.
        file: String,
        /// 1-based line of the attribute (or of the frame).
        line: usize,
        /// The frame.
        frame: String,
        /// What is wrong.
        message: String,
    },
    /// The file is a FOL domain (the rules of a task), not a scene.
    #[error(
        "{file}:{line}: '{found}' starts a FOL domain, not a scene: import-rai reads scene \
         files (frames with shapes)"
    )]
    NotAScene {
        /// The file.
        file: String,
        /// 1-based line of the first domain keyword.
        line: usize,
        /// The keyword (`FOL_World` or `DecisionRule`).
        found: String,
    },
    /// An import option is not acceptable (an empty name, ...).
    #[error("{0}")]
    Options(String),
    /// The scenario written from the file does not load (a mapping rule produced something our
    /// scene loader refuses).
    #[error("{file}: the scenario written from this file does not load: {message}")]
    Output {
        /// The rai file.
        file: String,
        /// The loader's error.
        message: String,
    },
}

// ---------------------------------------------------------------------------------------------
// Syntax
// ---------------------------------------------------------------------------------------------

/// The value of an attribute.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// A key on its own (`fixed`).
    Flag,
    /// A number (`contact=-2`).
    Number(f64),
    /// A bare word (`shape:ssBox`, `joint:rigid`).
    Word(String),
    /// A quoted string (`"t(0 0 .2)"`, `'file.g'`), without the quotes.
    Str(String),
    /// A list of numbers (`[1 1.9 .1 .02]`).
    List(Vec<f64>),
    /// The text between `<` and `>` (`<T t(2.2 1.25 .6)>` gives `T t(2.2 1.25 .6)`).
    Transform(String),
    /// A block of attributes (`{ object, knob }`).
    Block(Vec<Attribute>),
}

impl Value {
    fn describe(&self) -> String {
        match self {
            Value::Flag => "no value".to_string(),
            Value::Number(v) => format!("the number {v}"),
            Value::Word(w) => format!("the word '{w}'"),
            Value::Str(s) => format!("the string \"{s}\""),
            Value::List(v) => format!("a list of {} numbers", v.len()),
            Value::Transform(t) => format!("the transform <{t}>"),
            Value::Block(_) => "a block { ... }".to_string(),
        }
    }
}

/// One attribute of a node: `key`, `key=value` or `key:value`.
#[derive(Debug, Clone, PartialEq)]
pub struct Attribute {
    /// The key as written.
    pub key: String,
    /// The value ([`Value::Flag`] when the key stands alone).
    pub value: Value,
    /// 1-based line of the key.
    pub line: usize,
}

/// A top-level node: `tag1 tag2 name (parent) { attributes }`.
#[derive(Debug, Clone, PartialEq)]
pub struct Node {
    /// The words before the name (`Frame`, `Edit`, ...).
    pub tags: Vec<String>,
    /// The last word before `(` or `{`: the frame name.
    pub name: String,
    /// The parent named in parentheses, if any.
    pub parent: Option<String>,
    /// The attributes in the order written.
    pub attributes: Vec<Attribute>,
    /// 1-based line of the node's first word.
    pub line: usize,
}

/// Characters that end a word.
fn is_delimiter(c: char) -> bool {
    c.is_whitespace()
        || matches!(
            c,
            '{' | '}'
                | '('
                | ')'
                | '['
                | ']'
                | '<'
                | '>'
                | '='
                | ':'
                | ','
                | ';'
                | '"'
                | '\''
                | '#'
        )
}

fn found(c: Option<char>) -> String {
    match c {
        None => "the end of the file".to_string(),
        Some(c) if c.is_control() => format!("the character U+{:04X}", c as u32),
        Some(c) => format!("'{c}'"),
    }
}

/// A position in the text, counting lines.
struct Cursor<'a> {
    chars: Vec<char>,
    pos: usize,
    line: usize,
    file: &'a str,
}

impl Cursor<'_> {
    fn peek(&self) -> Option<char> {
        self.chars.get(self.pos).copied()
    }

    fn bump(&mut self) -> Option<char> {
        let c = self.peek()?;
        self.pos += 1;
        if c == '\n' {
            self.line += 1;
        }
        Some(c)
    }

    fn skip_comment(&mut self) {
        while let Some(c) = self.peek() {
            if c == '\n' {
                break;
            }
            self.pos += 1;
        }
    }

    /// Skips white space (newlines included) and comments.
    fn skip_ws(&mut self) {
        while let Some(c) = self.peek() {
            if c == '#' {
                self.skip_comment();
            } else if c.is_whitespace() {
                self.bump();
            } else {
                break;
            }
        }
    }

    /// Skips white space and a comment without leaving the line.
    fn skip_inline_ws(&mut self) {
        while let Some(c) = self.peek() {
            if c == '\n' {
                break;
            } else if c == '#' {
                self.skip_comment();
            } else if c.is_whitespace() {
                self.pos += 1;
            } else {
                break;
            }
        }
    }

    fn word(&mut self) -> String {
        let start = self.pos;
        while let Some(c) = self.peek() {
            if is_delimiter(c) {
                break;
            }
            self.pos += 1;
        }
        self.chars[start..self.pos].iter().collect()
    }

    fn syntax(&self, line: usize, message: impl Into<String>) -> RaiError {
        RaiError::Syntax {
            file: self.file.to_string(),
            line,
            message: message.into(),
        }
    }

    fn unsupported(&self, line: usize, construct: impl Into<String>, detail: &str) -> RaiError {
        RaiError::Unsupported {
            file: self.file.to_string(),
            line,
            construct: construct.into(),
            detail: detail.to_string(),
        }
    }

    /// A `{ ... }` block; the cursor is on `{`.
    fn block(&mut self, depth: usize) -> Result<Vec<Attribute>, RaiError> {
        if depth > MAX_DEPTH {
            return Err(self.syntax(self.line, "blocks { } are nested too deeply"));
        }
        self.sequence(
            ('}', &[',', ';']),
            "unclosed '{': no matching '}' before the end of the file",
            "an attribute name",
            |p, line| {
                let key = p.word();
                p.skip_inline_ws();
                let value = match p.peek() {
                    Some('=' | ':') => {
                        p.bump();
                        p.skip_ws();
                        p.value(&key, line, depth)?
                    }
                    Some('{' | '[' | '<' | '"' | '\'') => p.value(&key, line, depth)?,
                    Some('(') => {
                        return Err(p.syntax(
                            line,
                            format!(
                                "'(' after attribute '{key}': only a frame names a parent, \
                                 before its '{{'"
                            ),
                        ));
                    }
                    _ => Value::Flag,
                };
                Ok(Attribute { key, value, line })
            },
        )
    }

    /// The items of a bracketed sequence; the cursor is on its opening character. `close` (the
    /// closing character and the separators skipped between items) ends it; any other delimiter
    /// where an item should start is an error that names `what` was expected; `item` reads one
    /// item, which starts on the line it is given. `unclosed` is the error when the file ends
    /// first (on the opening line).
    fn sequence<T>(
        &mut self,
        (close, separators): (char, &[char]),
        unclosed: &str,
        what: &str,
        mut item: impl FnMut(&mut Self, usize) -> Result<T, RaiError>,
    ) -> Result<Vec<T>, RaiError> {
        let open = self.line;
        self.bump();
        let mut out = Vec::new();
        loop {
            self.skip_ws();
            let line = self.line;
            match self.peek() {
                None => return Err(self.syntax(open, unclosed)),
                Some(c) if c == close => {
                    self.bump();
                    return Ok(out);
                }
                Some(c) if separators.contains(&c) => {
                    self.bump();
                }
                Some(c) if is_delimiter(c) => {
                    return Err(
                        self.syntax(line, format!("expected {what}, found {}", found(Some(c))))
                    );
                }
                Some(_) => out.push(item(self, line)?),
            }
        }
    }

    /// The value of attribute `key` (on `line`); the cursor is on its first character.
    fn value(&mut self, key: &str, line: usize, depth: usize) -> Result<Value, RaiError> {
        match self.peek() {
            Some('{') => Ok(Value::Block(self.block(depth + 1)?)),
            Some('[') => self.list().map(Value::List),
            Some('<') => self
                .enclosed('>', || {
                    format!("unclosed '<' in the value of '{key}': no '>'")
                })
                .map(Value::Transform),
            Some(quote @ ('"' | '\'')) => self
                .enclosed(quote, || {
                    format!("unclosed {quote} in the value of '{key}'")
                })
                .map(Value::Str),
            Some(c) if !is_delimiter(c) => {
                let word = self.word();
                match word.parse::<f64>() {
                    Ok(v) if v.is_finite() => Ok(Value::Number(v)),
                    Ok(_) => {
                        Err(self.syntax(line, format!("'{key}={word}': numbers must be finite")))
                    }
                    Err(_) => Ok(Value::Word(word)),
                }
            }
            other => Err(self.syntax(
                line,
                format!("expected a value after '{key}=', found {}", found(other)),
            )),
        }
    }

    /// The text between the opening character under the cursor and the next `close`, taken as
    /// it stands; `unclosed` gives the error (on the opening line) when the file ends first.
    fn enclosed(
        &mut self,
        close: char,
        unclosed: impl FnOnce() -> String,
    ) -> Result<String, RaiError> {
        let open = self.line;
        self.bump();
        let mut text = String::new();
        loop {
            match self.bump() {
                None => return Err(self.syntax(open, unclosed())),
                Some(c) if c == close => return Ok(text),
                Some(c) => text.push(c),
            }
        }
    }

    /// A `[ ... ]` list of numbers; the cursor is on `[`.
    fn list(&mut self) -> Result<Vec<f64>, RaiError> {
        self.sequence(
            (']', &[',', ';']),
            "unclosed '[': no matching ']'",
            "a number in the list",
            |p, line| {
                let word = p.word();
                match word.parse::<f64>() {
                    Ok(v) if v.is_finite() => Ok(v),
                    _ => Err(p.syntax(
                        line,
                        format!("expected a finite number in the list, found '{word}'"),
                    )),
                }
            },
        )
    }

    /// A `( ... )` parent list; the cursor is on `(`.
    fn parents(&mut self) -> Result<Vec<String>, RaiError> {
        self.sequence(
            (')', &[',']),
            "unclosed '(': no matching ')'",
            "a parent frame name",
            |p, _| Ok(p.word()),
        )
    }
}

/// Refuses FOL domain files: their first `FOL_World` or `DecisionRule` names the line.
fn check_not_domain(text: &str, file: &str) -> Result<(), RaiError> {
    for (i, line) in text.lines().enumerate() {
        let first: String = line
            .trim_start()
            .chars()
            .take_while(|c| !is_delimiter(*c))
            .collect();
        if first == "FOL_World" || first == "DecisionRule" {
            return Err(RaiError::NotAScene {
                file: file.to_string(),
                line: i + 1,
                found: first,
            });
        }
    }
    Ok(())
}

/// Parses `.g` text into its top-level nodes, as written (`Edit` nodes not yet merged).
///
/// # Errors
/// [`RaiError::Syntax`], [`RaiError::Unsupported`] or [`RaiError::NotAScene`] naming `file` and
/// the line.
pub fn parse_nodes(text: &str, file: &str) -> Result<Vec<Node>, RaiError> {
    check_not_domain(text, file)?;
    let mut cur = Cursor {
        chars: text.chars().collect(),
        pos: 0,
        line: 1,
        file,
    };
    let mut nodes = Vec::new();
    loop {
        cur.skip_ws();
        let Some(c) = cur.peek() else { break };
        let line = cur.line;
        if is_delimiter(c) {
            return Err(if c == '}' {
                cur.syntax(line, "unmatched '}'")
            } else {
                cur.syntax(
                    line,
                    format!(
                        "expected a frame (`name (parent) {{ attributes }}`), found {}",
                        found(Some(c))
                    ),
                )
            });
        }
        let mut words = Vec::new();
        loop {
            words.push(cur.word());
            cur.skip_inline_ws();
            match cur.peek() {
                Some(c) if !is_delimiter(c) => {}
                _ => break,
            }
        }
        let first = words.first().map(String::as_str).unwrap_or_default();
        if first == "Include" {
            return Err(cur.unsupported(
                line,
                "Include",
                "import the included file on its own, or paste its frames into this one",
            ));
        }
        if first == "Delete" {
            return Err(cur.unsupported(line, "Delete", "remove the frame from the file"));
        }
        if matches!(cur.peek(), Some('=' | ':')) {
            return Err(cur.unsupported(
                line,
                format!("the top-level attribute '{}'", words.join(" ")),
                "a scene file holds frames `name (parent) { ... }` only",
            ));
        }
        cur.skip_ws();
        let mut parent = None;
        if cur.peek() == Some('(') {
            let parents = cur.parents()?;
            if parents.len() > 1 {
                return Err(cur.unsupported(
                    line,
                    format!("a joint between frames ({})", parents.join(" ")),
                    "give the frame one parent",
                ));
            }
            parent = parents.into_iter().next();
            cur.skip_ws();
        }
        if cur.peek() != Some('{') {
            return Err(cur.syntax(
                line,
                format!(
                    "expected '{{' (the attributes of frame '{}'), found {}",
                    words.join(" "),
                    found(cur.peek())
                ),
            ));
        }
        let attributes = cur.block(0)?;
        let name = words.pop().unwrap_or_default();
        nodes.push(Node {
            tags: words,
            name,
            parent,
            attributes,
            line,
        });
    }
    Ok(nodes)
}

/// The class of an attribute key: keys of one class replace each other in `Edit` and may not
/// appear together in one node.
fn key_class(key: &str) -> &str {
    match key {
        "colour" => "color",
        "rel" | "pose" => "Q",
        other => other,
    }
}

/// Classes an attribute of class `class` displaces when an `Edit` sets it.
fn displaced(class: &str) -> &'static [&'static str] {
    match class {
        "X" => &["X", "Q", "pre"],
        "Q" => &["Q", "X"],
        "pre" => &["pre", "X"],
        _ => &[],
    }
}

fn check_duplicates(node: &Node, file: &str) -> Result<(), RaiError> {
    let mut seen: HashMap<&str, &Attribute> = HashMap::new();
    for a in &node.attributes {
        if let Some(previous) = seen.insert(key_class(&a.key), a) {
            return Err(RaiError::Frame {
                file: file.to_string(),
                line: a.line,
                frame: node.name.clone(),
                message: format!(
                    "'{}' repeats '{}' (line {})",
                    a.key, previous.key, previous.line
                ),
            });
        }
    }
    Ok(())
}

/// Parses `.g` text into frames: the nodes with every `Edit` merged into the frame it names.
///
/// # Errors
/// As [`parse_nodes`], plus [`RaiError::Frame`] for a frame defined twice, an `Edit` of a frame
/// not defined before it, or an attribute given twice in one node.
pub fn parse_frames(text: &str, file: &str) -> Result<Vec<Node>, RaiError> {
    let mut frames: Vec<Node> = Vec::new();
    let mut index: HashMap<String, usize> = HashMap::new();
    let mut ambiguous: HashSet<String> = HashSet::new();
    for node in parse_nodes(text, file)? {
        check_duplicates(&node, file)?;
        let frame_error = |message: String| RaiError::Frame {
            file: file.to_string(),
            line: node.line,
            frame: node.name.clone(),
            message,
        };
        if node.tags.first().map(String::as_str) == Some("Edit") {
            if node.tags.len() > 1 {
                return Err(frame_error(format!(
                    "'Edit' takes one frame name, found '{} {}'",
                    node.tags.join(" "),
                    node.name
                )));
            }
            if node.parent.is_some() {
                return Err(RaiError::Unsupported {
                    file: file.to_string(),
                    line: node.line,
                    construct: "an Edit that changes the parent".to_string(),
                    detail: "give the frame its parent where it is defined".to_string(),
                });
            }
            if ambiguous.contains(&node.name) {
                return Err(frame_error(format!(
                    "Edit of '{}', a name several frames share",
                    node.name
                )));
            }
            let Some(&i) = index.get(&node.name) else {
                return Err(frame_error(
                    "Edit of a frame that is not defined before this line".to_string(),
                ));
            };
            let target = &mut frames[i];
            for a in node.attributes {
                let class = key_class(&a.key).to_string();
                let mut gone: Vec<&str> = displaced(&class).to_vec();
                gone.push(&class);
                target
                    .attributes
                    .retain(|b| !gone.contains(&key_class(&b.key)));
                target.attributes.push(a);
            }
        } else {
            if node.name == "_" && index.contains_key("_") {
                // Unnamed frames may repeat; none of them can be named as a parent.
                ambiguous.insert(node.name.clone());
            } else if let Some(&i) = index.get(&node.name) {
                return Err(frame_error(format!(
                    "defined twice (first at line {}); rename one of them",
                    frames[i].line
                )));
            }
            index.insert(node.name.clone(), frames.len());
            frames.push(node);
        }
    }
    Ok(frames)
}

// ---------------------------------------------------------------------------------------------
// Transforms
// ---------------------------------------------------------------------------------------------

/// A translation and a rotation as an isometry.
fn iso(t: Vector3<f64>, r: UnitQuaternion<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(t), r)
}

fn quaternion(w: f64, x: f64, y: f64, z: f64, token: &str) -> Result<UnitQuaternion<f64>, String> {
    UnitQuaternion::try_new(Quaternion::new(w, x, y, z), 1e-12)
        .ok_or_else(|| format!("'{token}' is a zero quaternion, not a rotation"))
}

fn axis_angle(angle: f64, axis: Vector3<f64>, token: &str) -> Result<UnitQuaternion<f64>, String> {
    if angle == 0.0 {
        return Ok(UnitQuaternion::identity());
    }
    let axis =
        Unit::try_new(axis, 1e-12).ok_or_else(|| format!("'{token}' rotates about a zero axis"))?;
    Ok(UnitQuaternion::from_axis_angle(&axis, angle))
}

/// Parses a transform string (the text of `<...>` or `"..."`): tokens composed left to right.
fn parse_transform(text: &str) -> Result<Isometry3<f64>, String> {
    let chars: Vec<char> = text.chars().collect();
    let mut i = 0;
    let mut pose = Isometry3::identity();
    let separator = |c: char| c.is_whitespace() || c == ',';
    loop {
        while i < chars.len() && separator(chars[i]) {
            i += 1;
        }
        let Some(&c) = chars.get(i) else { break };
        if c.is_alphabetic() {
            let start = i;
            while i < chars.len() && chars[i].is_alphabetic() {
                i += 1;
            }
            let op: String = chars[start..i].iter().collect();
            if op == "T" {
                continue;
            }
            while i < chars.len() && chars[i].is_whitespace() {
                i += 1;
            }
            if chars.get(i) != Some(&'(') {
                return Err(format!(
                    "'{op}' is not a transform token (t, d, r, q, E followed by '(')"
                ));
            }
            let Some(close) = chars[i..].iter().position(|&c| c == ')').map(|p| i + p) else {
                return Err(format!("'{op}(' has no closing ')'"));
            };
            let token: String = chars[start..=close].iter().collect();
            let inner: String = chars[i + 1..close].iter().collect();
            i = close + 1;
            let mut v = Vec::new();
            for part in inner.split(separator).filter(|p| !p.is_empty()) {
                match part.parse::<f64>() {
                    Ok(x) if x.is_finite() => v.push(x),
                    _ => return Err(format!("'{part}' in '{token}' is not a finite number")),
                }
            }
            let want = match op.as_str() {
                "t" | "E" => 3,
                "d" | "r" | "q" => 4,
                _ => {
                    return Err(format!(
                        "unknown transform token '{token}' (known: t, d, r, q, E, T, 7 numbers)"
                    ));
                }
            };
            if v.len() != want {
                return Err(format!("'{token}' needs {want} numbers, found {}", v.len()));
            }
            let step = match op.as_str() {
                "t" => iso(Vector3::new(v[0], v[1], v[2]), UnitQuaternion::identity()),
                "E" => iso(
                    Vector3::zeros(),
                    UnitQuaternion::from_euler_angles(v[0], v[1], v[2]),
                ),
                "d" => iso(
                    Vector3::zeros(),
                    axis_angle(v[0].to_radians(), Vector3::new(v[1], v[2], v[3]), &token)?,
                ),
                "r" => iso(
                    Vector3::zeros(),
                    axis_angle(v[0], Vector3::new(v[1], v[2], v[3]), &token)?,
                ),
                _ => iso(
                    Vector3::zeros(),
                    quaternion(v[0], v[1], v[2], v[3], &token)?,
                ),
            };
            pose *= step;
        } else if c.is_ascii_digit() || matches!(c, '-' | '+' | '.') {
            let mut v = Vec::new();
            let start = i;
            while v.len() < 7 {
                while i < chars.len() && separator(chars[i]) {
                    i += 1;
                }
                let from = i;
                while i < chars.len()
                    && (chars[i].is_ascii_digit()
                        || matches!(chars[i], '.' | '-' | '+' | 'e' | 'E'))
                {
                    i += 1;
                }
                if i == from {
                    break;
                }
                let part: String = chars[from..i].iter().collect();
                match part.parse::<f64>() {
                    Ok(x) if x.is_finite() => v.push(x),
                    _ => return Err(format!("'{part}' is not a finite number")),
                }
            }
            if v.len() != 7 {
                let token: String = chars[start..i].iter().collect();
                return Err(format!(
                    "bare numbers give a pose as 7 numbers (x y z qw qx qy qz), found {} in '{}'",
                    v.len(),
                    token.trim()
                ));
            }
            let token: String = chars[start..i].iter().collect();
            pose *= iso(
                Vector3::new(v[0], v[1], v[2]),
                quaternion(v[3], v[4], v[5], v[6], token.trim())?,
            );
        } else {
            return Err(format!("unexpected '{c}' in the transform"));
        }
    }
    Ok(pose)
}

/// A pose in list form: `[x, y, z]`, `[qw, qx, qy, qz]` or `[x, y, z, qw, qx, qy, qz]`.
fn pose_from_list(v: &[f64]) -> Result<Isometry3<f64>, String> {
    let token = format!("{v:?}");
    match *v {
        [x, y, z] => Ok(iso(Vector3::new(x, y, z), UnitQuaternion::identity())),
        [w, a, b, c] => Ok(iso(Vector3::zeros(), quaternion(w, a, b, c, &token)?)),
        [x, y, z, w, a, b, c] => Ok(iso(Vector3::new(x, y, z), quaternion(w, a, b, c, &token)?)),
        _ => Err(format!(
            "a pose list has 3 (x y z), 4 (qw qx qy qz) or 7 numbers, found {}",
            v.len()
        )),
    }
}

fn pose_value(value: &Value) -> Result<Isometry3<f64>, String> {
    match value {
        Value::Transform(t) | Value::Str(t) => parse_transform(t),
        Value::List(v) => pose_from_list(v),
        other => Err(format!(
            "expected a pose (<t(x y z) ...>, \"...\" or a list), found {}",
            other.describe()
        )),
    }
}

// ---------------------------------------------------------------------------------------------
// Frames with geometry and world poses
// ---------------------------------------------------------------------------------------------

/// Collision geometry of a frame, in its own frame (centred; round shapes along local z).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Geom {
    Box(Vector3<f64>),
    Cylinder {
        radius: f64,
        height: f64,
    },
    Sphere {
        radius: f64,
    },
    /// `height` is the cylindrical part; the extent along z is `height + 2 radius`.
    Capsule {
        radius: f64,
        height: f64,
    },
}

impl Geom {
    /// Half extents of the local bounding box.
    fn half(&self) -> Vector3<f64> {
        match *self {
            Geom::Box(s) => 0.5 * s,
            Geom::Cylinder { radius, height } => Vector3::new(radius, radius, 0.5 * height),
            Geom::Sphere { radius } => Vector3::repeat(radius),
            Geom::Capsule { radius, height } => Vector3::new(radius, radius, 0.5 * height + radius),
        }
    }

    /// Whether the footprint is a disc (as written: a cylinder).
    fn is_round(&self) -> bool {
        !matches!(self, Geom::Box(_))
    }
}

/// A frame of the file with its world pose and geometry.
#[derive(Debug, Clone)]
struct Frame {
    name: String,
    line: usize,
    parent: Option<usize>,
    tags: Vec<String>,
    geom: Option<Geom>,
    /// The `shape` as written.
    shape: Option<String>,
    marker: bool,
    world: Isometry3<f64>,
    colour: Option<[f64; 3]>,
    joint: Option<String>,
    contact: bool,
    ignored: Vec<String>,
}

impl Frame {
    fn tagged(&self, tag: &str) -> bool {
        self.tags.iter().any(|t| t == tag)
    }

    fn half(&self) -> Vector3<f64> {
        self.geom.map_or_else(Vector3::zeros, |g| g.half())
    }

    /// Half extents of the world-frame bounding box.
    fn world_half(&self) -> Vector3<f64> {
        world_half(&self.world, &self.half())
    }

    fn centre(&self) -> Vector3<f64> {
        self.world.translation.vector
    }

    fn top(&self) -> f64 {
        self.centre().z + self.world_half().z
    }

    fn bottom(&self) -> f64 {
        self.centre().z - self.world_half().z
    }

    /// Whether the world point `(x, y)` lies above the footprint (as our loader checks it).
    fn covers(&self, x: f64, y: f64) -> bool {
        covers(
            &self.world,
            &self.half(),
            self.geom.is_some_and(|g| g.is_round()),
            x,
            y,
        )
    }
}

fn world_half(pose: &Isometry3<f64>, half: &Vector3<f64>) -> Vector3<f64> {
    pose.rotation.to_rotation_matrix().matrix().abs() * half
}

fn covers(pose: &Isometry3<f64>, half: &Vector3<f64>, round: bool, x: f64, y: f64) -> bool {
    let p = pose.inverse_transform_point(&Point3::new(x, y, pose.translation.vector.z));
    if round {
        p.x.hypot(p.y) <= half.x + 1e-9
    } else {
        p.x.abs() <= half.x + 1e-9 && p.y.abs() <= half.y + 1e-9
    }
}

fn is_level(rotation: &UnitQuaternion<f64>) -> bool {
    (rotation * Vector3::z()).z > 1.0 - POSE_EPS
}

fn yaw_of(rotation: &UnitQuaternion<f64>) -> f64 {
    rotation.euler_angles().2
}

/// What a frame's attributes say, before poses are composed.
#[derive(Debug, Default)]
struct Spec {
    shape: Option<(String, usize)>,
    size: Option<(Vec<f64>, usize)>,
    world: Option<Isometry3<f64>>,
    rel: Option<Isometry3<f64>>,
    pre: Option<Isometry3<f64>>,
    colour: Option<[f64; 3]>,
    tags: Vec<String>,
    joint: Option<String>,
    contact: bool,
    ignored: Vec<String>,
}

fn spec_of(node: &Node, file: &str) -> Result<Spec, RaiError> {
    let mut spec = Spec::default();
    for a in &node.attributes {
        let error = |message: String| RaiError::Frame {
            file: file.to_string(),
            line: a.line,
            frame: node.name.clone(),
            message,
        };
        let unsupported = |construct: &str, detail: &str| RaiError::Unsupported {
            file: file.to_string(),
            line: a.line,
            construct: construct.to_string(),
            detail: detail.to_string(),
        };
        let pose = |value: &Value| pose_value(value).map_err(|m| error(format!("{}: {m}", a.key)));
        match a.key.as_str() {
            "shape" => match &a.value {
                Value::Word(w) | Value::Str(w) => spec.shape = Some((w.clone(), a.line)),
                other => {
                    return Err(error(format!(
                        "shape: expected a shape name (ssBox, box, cylinder, ...), found {}",
                        other.describe()
                    )));
                }
            },
            "size" => match &a.value {
                Value::List(v) => spec.size = Some((v.clone(), a.line)),
                Value::Number(v) => spec.size = Some((vec![*v], a.line)),
                other => {
                    return Err(error(format!(
                        "size: expected a list of numbers, found {}",
                        other.describe()
                    )));
                }
            },
            "X" => spec.world = Some(pose(&a.value)?),
            "Q" | "rel" | "pose" => spec.rel = Some(pose(&a.value)?),
            "pre" => spec.pre = Some(pose(&a.value)?),
            "color" | "colour" => match &a.value {
                Value::List(v) if v.len() == 3 || v.len() == 4 => {
                    if v.iter().any(|c| !(0.0..=1.0).contains(c)) {
                        return Err(error(format!(
                            "{}: components must be within [0, 1], found {v:?}",
                            a.key
                        )));
                    }
                    spec.colour = Some([v[0], v[1], v[2]]);
                }
                other => {
                    return Err(error(format!(
                        "{}: expected [r g b] or [r g b a], found {}",
                        a.key,
                        other.describe()
                    )));
                }
            },
            "logical" => match &a.value {
                Value::Block(entries) => {
                    for e in entries {
                        if e.value != Value::Flag {
                            return Err(error(format!(
                                "logical: expected tags {{ a, b }}, found '{}' with {}",
                                e.key,
                                e.value.describe()
                            )));
                        }
                        spec.tags.push(e.key.clone());
                    }
                }
                other => {
                    return Err(error(format!(
                        "logical: expected a block of tags {{ a, b }}, found {}",
                        other.describe()
                    )));
                }
            },
            "fixed" => match &a.value {
                Value::Flag | Value::Number(_) | Value::Word(_) => {}
                other => return Err(error(format!("fixed: unexpected {}", other.describe()))),
            },
            "contact" => match &a.value {
                Value::Flag => spec.contact = true,
                Value::Number(v) => spec.contact = *v != 0.0,
                other => {
                    return Err(error(format!(
                        "contact: expected no value or a number, found {}",
                        other.describe()
                    )));
                }
            },
            "joint" => match &a.value {
                Value::Word(w) | Value::Str(w) => spec.joint = Some(w.clone()),
                other => {
                    return Err(error(format!(
                        "joint: expected a joint type (rigid, hingeZ, transXYPhi, ...), found {}",
                        other.describe()
                    )));
                }
            },
            "mesh" | "meshscale" | "mesh_scale" | "texture" => {
                return Err(unsupported(
                    &format!("the attribute '{}'", a.key),
                    "mesh geometry cannot be written in a scenario; give the frame a primitive \
                     shape",
                ));
            }
            "core" | "sdf" => {
                return Err(unsupported(
                    &format!("the attribute '{}'", a.key),
                    "only primitive shapes (ssBox, box, cylinder, sphere, capsule) are read",
                ));
            }
            "type" => {
                return Err(unsupported(
                    "the old-format attribute 'type'",
                    "write the shape as shape:ssBox (or box, cylinder, sphere, capsule)",
                ));
            }
            "A" | "B" => {
                return Err(unsupported(
                    &format!("the joint offset '{}'", a.key),
                    "write the offset as pre (before the joint) or Q (after it)",
                ));
            }
            key if IGNORED_KEYS.contains(&key) => spec.ignored.push(key.to_string()),
            key => {
                return Err(error(format!(
                    "unknown attribute '{key}' (read: shape, size, X, Q, rel, pose, pre, color, \
                     logical, fixed, contact, joint, {})",
                    IGNORED_KEYS.join(", ")
                )));
            }
        }
    }
    if spec.world.is_some() && (spec.rel.is_some() || spec.pre.is_some()) {
        return Err(RaiError::Frame {
            file: file.to_string(),
            line: node.line,
            frame: node.name.clone(),
            message: "both a world pose (X) and a relative pose (Q, rel, pose or pre); give one"
                .to_string(),
        });
    }
    Ok(spec)
}

/// The geometry `shape` and `size` describe; `Ok((None, true))` for a marker.
fn geometry(spec: &Spec, node: &Node, file: &str) -> Result<(Option<Geom>, bool), RaiError> {
    let frame_error = |line: usize, message: String| RaiError::Frame {
        file: file.to_string(),
        line,
        frame: node.name.clone(),
        message,
    };
    let (shape, shape_line) = match (&spec.shape, &spec.size) {
        (None, None) => return Ok((None, false)),
        (None, Some((_, line))) => {
            return Err(frame_error(
                *line,
                "size without a shape: add shape:ssBox (or box, cylinder, sphere, capsule)"
                    .to_string(),
            ));
        }
        (Some((s, line)), _) => (s.as_str(), *line),
    };
    let lower = shape.to_ascii_lowercase();
    if lower == "marker" {
        return Ok((None, true));
    }
    let known = [
        "ssbox",
        "box",
        "cylinder",
        "sscylinder",
        "capsule",
        "sphere",
    ];
    if !known.contains(&lower.as_str()) {
        return Err(RaiError::Unsupported {
            file: file.to_string(),
            line: shape_line,
            construct: format!("shape '{shape}'"),
            detail: "the shapes read are ssBox, box, cylinder, ssCylinder, capsule, sphere \
                     and marker"
                .to_string(),
        });
    }
    let Some((v, size_line)) = &spec.size else {
        return Err(frame_error(
            shape_line,
            format!("shape '{shape}' needs a size"),
        ));
    };
    let bad_size = |expected: &str| {
        frame_error(
            *size_line,
            format!(
                "size of a {shape} is {expected}, found {} numbers {v:?}",
                v.len()
            ),
        )
    };
    let geom = match (lower.as_str(), v.as_slice()) {
        ("ssbox" | "box", [x, y, z, _] | [x, y, z]) => Geom::Box(Vector3::new(*x, *y, *z)),
        ("ssbox", _) => return Err(bad_size("[sx sy sz r]")),
        ("box", _) => return Err(bad_size("[sx sy sz]")),
        ("cylinder", [height, radius] | [_, _, height, radius]) => Geom::Cylinder {
            radius: *radius,
            height: *height,
        },
        ("sscylinder", [height, radius, _]) => Geom::Cylinder {
            radius: *radius,
            height: *height,
        },
        ("capsule", [height, radius] | [_, _, height, radius]) => Geom::Capsule {
            radius: *radius,
            height: *height,
        },
        ("sphere", [radius] | [_, _, _, radius]) => Geom::Sphere { radius: *radius },
        ("cylinder" | "capsule", _) => return Err(bad_size("[height radius]")),
        ("sscylinder", _) => return Err(bad_size("[height radius r]")),
        _ => return Err(bad_size("[radius]")),
    };
    let positive = match geom {
        Geom::Box(s) => s.iter().all(|&c| c > 0.0),
        Geom::Cylinder { radius, height } => radius > 0.0 && height > 0.0,
        Geom::Capsule { radius, height } => radius > 0.0 && height >= 0.0,
        Geom::Sphere { radius } => radius > 0.0,
    };
    if !positive {
        return Err(frame_error(
            *size_line,
            format!("size {v:?}: edge lengths and radii must be positive"),
        ));
    }
    Ok((Some(geom), false))
}

/// Interprets the frames: geometry, colours, tags and world poses.
fn resolve(nodes: &[Node], file: &str) -> Result<Vec<Frame>, RaiError> {
    let mut frames: Vec<Frame> = Vec::with_capacity(nodes.len());
    let mut index: HashMap<&str, usize> = HashMap::new();
    let mut unnamed = 0;
    for node in nodes {
        let spec = spec_of(node, file)?;
        let (geom, marker) = geometry(&spec, node, file)?;
        let frame_error = |message: String| RaiError::Frame {
            file: file.to_string(),
            line: node.line,
            frame: node.name.clone(),
            message,
        };
        let parent = match &node.parent {
            None => None,
            Some(p) if p == "_" && unnamed > 1 => {
                return Err(frame_error(
                    "its parent '_' is ambiguous: several unnamed frames come before it"
                        .to_string(),
                ));
            }
            Some(p) => Some(*index.get(p.as_str()).ok_or_else(|| {
                frame_error(format!(
                    "parent '{p}' is not a frame defined before this line"
                ))
            })?),
        };
        let rel = spec.pre.unwrap_or_else(Isometry3::identity)
            * spec.rel.unwrap_or_else(Isometry3::identity);
        let world = match (spec.world, parent) {
            (Some(x), _) => x,
            (None, Some(p)) => frames[p].world * rel,
            (None, None) => rel,
        };
        let finite = world.translation.vector.iter().all(|v| v.is_finite())
            && world.rotation.coords.iter().all(|v| v.is_finite())
            && geom.is_none_or(|g| g.half().iter().all(|v| v.is_finite()));
        if !finite {
            return Err(frame_error(
                "its world pose or size is not finite".to_string(),
            ));
        }
        if node.name == "_" {
            unnamed += 1;
        }
        index.insert(&node.name, frames.len());
        frames.push(Frame {
            name: node.name.clone(),
            line: node.line,
            parent,
            tags: spec.tags,
            geom,
            shape: spec.shape.map(|(s, _)| s),
            marker,
            world,
            colour: spec.colour,
            joint: spec.joint,
            contact: spec.contact,
            ignored: spec.ignored,
        });
    }
    Ok(frames)
}

// ---------------------------------------------------------------------------------------------
// Mapping
// ---------------------------------------------------------------------------------------------

/// What a frame becomes in the scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Role {
    /// No collision geometry (no shape, or a marker): not written.
    Empty,
    /// A static body (`[[box]]` or `[[cylinder]]`).
    Static,
    /// A tray resting on the frame `on` (a static body or a tray).
    Tray { on: usize },
    /// The plate of the tray frame `tray`, merged into it.
    Plate { tray: usize },
    /// A movable object.
    Object,
    /// The drawer pulled by the knob frame `knob`.
    Drawer { knob: usize },
    /// The knob of the drawer frame `drawer`.
    Knob { drawer: usize },
}

/// A world-frame bounding box: centre and half extents.
type WorldBox = (Vector3<f64>, Vector3<f64>);

/// A written `[[cabinet]]`, with what the graph's box must hold of it.
#[derive(Debug)]
struct CabinetOut {
    text: String,
    /// The drawer's world box closed and fully open.
    drawer_boxes: [WorldBox; 2],
    /// The knob's centre closed and fully open.
    knob_centres: [Vector3<f64>; 2],
}

/// A tray as written: the union of the tray and its plates, resting on its support.
#[derive(Debug, Clone)]
struct TrayOut {
    size: Vector3<f64>,
    pose: Isometry3<f64>,
    plates: Vec<usize>,
}

impl TrayOut {
    fn top(&self) -> f64 {
        self.pose.translation.vector.z + 0.5 * self.size.z
    }
}

/// Why a static body got its kind (for the file's comments).
#[derive(Debug, Clone)]
struct KindOf {
    kind: &'static str,
    why: String,
}

/// What the caller knows and the rai file does not.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportOptions {
    /// Scene name (`name`).
    pub name: String,
    /// Robot folder or URDF (`robot`), written as given: it is read relative to the written file.
    pub robot: String,
    /// PDDL domain for `[task]`, relative to the written file.
    pub domain: Option<String>,
    /// Goal atoms for `[task]`, e.g. `(on obj0 tray)`.
    pub goals: Vec<String>,
}

impl ImportOptions {
    /// Options with scene name `name`, the [`DEFAULT_ROBOT`] and no task.
    pub fn new(name: impl Into<String>) -> ImportOptions {
        ImportOptions {
            name: name.into(),
            robot: DEFAULT_ROBOT.to_string(),
            domain: None,
            goals: Vec::new(),
        }
    }
}

/// Counts of an import, for the one-line summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ImportSummary {
    /// Frames in the file (after `Edit` merges).
    pub frames: usize,
    /// `[[box]]` entries written.
    pub boxes: usize,
    /// `[[cylinder]]` entries written.
    pub cylinders: usize,
    /// `[[tray]]` entries written.
    pub trays: usize,
    /// `[[object]]` entries written.
    pub objects: usize,
    /// `[[cabinet]]` entries written.
    pub cabinets: usize,
    /// Notes in the written file's header (renamed, merged, lowered or ignored frames).
    pub notes: usize,
}

impl std::fmt::Display for ImportSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let plural =
            |n: usize, one: &str, many: &str| format!("{n} {}", if n == 1 { one } else { many });
        write!(
            f,
            "{} -> {}, {}, {}, {}, {} ({})",
            plural(self.frames, "frame", "frames"),
            plural(self.boxes, "box", "boxes"),
            plural(self.cylinders, "cylinder", "cylinders"),
            plural(self.trays, "tray", "trays"),
            plural(self.objects, "object", "objects"),
            plural(self.cabinets, "cabinet", "cabinets"),
            plural(self.notes, "note", "notes"),
        )
    }
}

/// The result of an import.
#[derive(Debug, Clone)]
pub struct Imported {
    /// The scenario file's text.
    pub scenario: String,
    /// The scene it describes, as our loader reads it.
    pub scene: Scene,
    /// Counts.
    pub summary: ImportSummary,
    /// Notes written in the file's header: what was renamed, merged, lowered or ignored.
    pub notes: Vec<String>,
}

/// Reads and imports the rai file at `path`.
///
/// # Errors
/// [`RaiError::Io`] when the file cannot be read, [`RaiError::Syntax`] when it is not UTF-8
/// text, and the errors of [`import_str`].
pub fn import_file(path: &Path, options: &ImportOptions) -> Result<Imported, RaiError> {
    let bytes = std::fs::read(path).map_err(|source| RaiError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let file = path.display().to_string();
    let text = String::from_utf8(bytes).map_err(|e| {
        let valid = &e.as_bytes()[..e.utf8_error().valid_up_to()];
        RaiError::Syntax {
            file: file.clone(),
            line: valid.iter().filter(|&&b| b == b'\n').count() + 1,
            message: "the text is not UTF-8".to_string(),
        }
    })?;
    import_str(&text, &file, options)
}

/// Imports rai `.g` text; `file` names it in errors and in the written header.
///
/// # Errors
/// A [`RaiError`] naming `file` and the line of the first construct that cannot be read or
/// mapped; [`RaiError::Options`] for an empty scene name; [`RaiError::Output`] when the written
/// scenario does not load.
pub fn import_str(text: &str, file: &str, options: &ImportOptions) -> Result<Imported, RaiError> {
    if options.name.trim().is_empty() {
        return Err(RaiError::Options(
            "the scene name must not be empty".to_string(),
        ));
    }
    if options.robot.trim().is_empty() {
        return Err(RaiError::Options(
            "the robot path must not be empty".to_string(),
        ));
    }
    let nodes = parse_frames(text, file)?;
    let frames = resolve(&nodes, file)?;
    let mut mapping = Mapping::new(file, frames);
    mapping.classify()?;
    mapping.place_trays();
    mapping.place_objects();
    mapping.choose_kinds();
    mapping.choose_names();
    let (scenario, summary, notes) = mapping.write(options);
    let scene = scene_of_scenario(&scenario, file).map_err(|message| RaiError::Output {
        file: file.to_string(),
        message,
    })?;
    Ok(Imported {
        scenario,
        scene,
        summary,
        notes,
    })
}

/// The scene part of a scenario text (without `robot`, `[graph]`, `[task]`, `[randomise]`),
/// loaded with our scene loader.
fn scene_of_scenario(text: &str, file: &str) -> Result<Scene, String> {
    let mut table: toml::Table = toml::from_str(text).map_err(|e| e.to_string())?;
    for key in ["robot", "graph", "task", "randomise", "description"] {
        table.remove(key);
    }
    let scene_text = toml::to_string(&table).map_err(|e| e.to_string())?;
    Scene::from_toml_str(&scene_text, file).map_err(|e| e.to_string())
}

fn is_anonymous(name: &str) -> bool {
    name == "_"
        || name
            .strip_prefix('_')
            .is_some_and(|d| !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit()))
}

/// The frames and what each becomes, built up step by step.
struct Mapping<'a> {
    file: &'a str,
    frames: Vec<Frame>,
    roles: Vec<Role>,
    trays: BTreeMap<usize, TrayOut>,
    /// Support of each object frame (a static body or a tray), when it rests on one.
    object_on: BTreeMap<usize, usize>,
    kinds: BTreeMap<usize, KindOf>,
    names: Vec<Option<String>>,
    /// Per-frame notes, written as comments on the element.
    remarks: Vec<Vec<String>>,
    /// Notes for the header.
    notes: Vec<String>,
}

impl<'a> Mapping<'a> {
    fn new(file: &'a str, frames: Vec<Frame>) -> Mapping<'a> {
        let n = frames.len();
        Mapping {
            file,
            frames,
            roles: vec![Role::Empty; n],
            trays: BTreeMap::new(),
            object_on: BTreeMap::new(),
            kinds: BTreeMap::new(),
            names: vec![None; n],
            remarks: vec![Vec::new(); n],
            notes: Vec::new(),
        }
    }

    fn frame_error(&self, i: usize, message: String) -> RaiError {
        RaiError::Frame {
            file: self.file.to_string(),
            line: self.frames[i].line,
            frame: self.frames[i].name.clone(),
            message,
        }
    }

    fn label(&self, i: usize) -> String {
        format!("'{}' (line {})", self.frames[i].name, self.frames[i].line)
    }

    fn children(&self, i: usize) -> impl Iterator<Item = usize> + '_ {
        (0..self.frames.len()).filter(move |&j| self.frames[j].parent == Some(i))
    }

    /// The support a frame's parent stands for: the frame itself (static body or tray), the
    /// tray of a plate, or none.
    fn support_of(&self, i: usize) -> Option<usize> {
        match self.roles[i] {
            Role::Static | Role::Tray { .. } => Some(i),
            Role::Plate { tray } => Some(tray),
            _ => None,
        }
    }

    /// The nearest ancestor that moves (an object, a drawer or a knob).
    fn moving_ancestor(&self, i: usize) -> Option<usize> {
        let mut at = self.frames[i].parent;
        let mut steps = 0;
        while let Some(p) = at {
            if matches!(
                self.roles[p],
                Role::Object | Role::Drawer { .. } | Role::Knob { .. }
            ) {
                return Some(p);
            }
            at = self.frames[p].parent;
            steps += 1;
            if steps > self.frames.len() {
                break;
            }
        }
        None
    }

    fn object_like(&self, i: usize) -> bool {
        let f = &self.frames[i];
        if f.tagged("object") || f.tagged("is_object") {
            return true;
        }
        f.joint.as_deref() == Some("rigid")
            && !f.tagged("table")
            && !f.tagged("is_place")
            && f.parent.and_then(|p| self.support_of(p)).is_some()
    }

    /// Whether frame `i` is a tray resting on support `s` (judged by the rai geometry).
    fn is_tray(&self, i: usize, s: usize) -> bool {
        let f = &self.frames[i];
        let Some(Geom::Box(size)) = f.geom else {
            return false;
        };
        let support = &self.frames[s];
        let c = f.centre();
        let gap = f.bottom() - support.top();
        let thin = size.z <= TRAY_MAX_THICKNESS && size.z <= 0.5 * size.x.min(size.y);
        is_level(&f.world.rotation)
            && support.covers(c.x, c.y)
            && (-REST_EPS..=SNAP_GAP).contains(&gap)
            && (f.tagged("table") || f.tagged("is_place") || thin)
    }

    /// Whether frame `i` is the plate of tray frame `t`: a box at the tray's pose, larger.
    fn is_plate(&self, i: usize, t: usize) -> bool {
        let (f, tray) = (&self.frames[i], &self.frames[t]);
        let (Some(Geom::Box(plate)), Some(Geom::Box(own))) = (f.geom, tray.geom) else {
            return false;
        };
        let rel = tray.world.inverse() * f.world;
        let eps = 1e-6;
        rel.translation.vector.norm() < eps
            && rel.rotation.angle() < eps
            && plate.x >= own.x - eps
            && plate.y >= own.y - eps
            && (plate.x > own.x + eps || plate.y > own.y + eps)
            && !f.tagged("object")
            && !f.tagged("is_object")
    }

    /// Pairs drawers with knobs, then gives every other frame its role.
    fn classify(&mut self) -> Result<(), RaiError> {
        let n = self.frames.len();
        for d in 0..n {
            if !self.frames[d].tagged("drawer") {
                continue;
            }
            let parent_knob = self.frames[d]
                .parent
                .filter(|&p| self.frames[p].tagged("knob"));
            let child_knobs: Vec<usize> = self
                .children(d)
                .filter(|&c| self.frames[c].tagged("knob"))
                .collect();
            let k = match (parent_knob, child_knobs.as_slice()) {
                (Some(p), []) => p,
                (None, [c]) => *c,
                (None, []) => {
                    return Err(self.frame_error(
                        d,
                        "tagged drawer, but neither its parent nor a child is tagged knob \
                         (a drawer needs a knob to be pulled by)"
                            .to_string(),
                    ));
                }
                _ => {
                    return Err(self.frame_error(
                        d,
                        "tagged drawer, with more than one frame tagged knob next to it"
                            .to_string(),
                    ));
                }
            };
            if let Role::Knob { drawer } = self.roles[k] {
                return Err(self.frame_error(
                    d,
                    format!(
                        "its knob {} already pulls the drawer {}",
                        self.label(k),
                        self.label(drawer)
                    ),
                ));
            }
            for (i, what) in [(d, "drawer"), (k, "knob")] {
                if self.frames[i].geom.is_none() {
                    return Err(self.frame_error(i, format!("tagged {what}, but it has no shape")));
                }
            }
            self.roles[d] = Role::Drawer { knob: k };
            self.roles[k] = Role::Knob { drawer: d };
        }
        for i in 0..n {
            if matches!(self.roles[i], Role::Drawer { .. } | Role::Knob { .. }) {
                continue;
            }
            if self.frames[i].tagged("knob") {
                return Err(self.frame_error(
                    i,
                    "tagged knob, but neither its parent nor a child is tagged drawer".to_string(),
                ));
            }
            self.roles[i] = self.role_of(i)?;
        }
        Ok(())
    }

    fn role_of(&mut self, i: usize) -> Result<Role, RaiError> {
        let label = self.label(i);
        let (geom, marker) = (self.frames[i].geom, self.frames[i].marker);
        let ignored = if self.frames[i].ignored.is_empty() {
            String::new()
        } else {
            format!(
                " (ignored attributes: {})",
                self.frames[i].ignored.join(", ")
            )
        };
        if let Some(joint) = self.frames[i].joint.clone().filter(|j| j != "rigid") {
            self.notes.push(format!(
                "frame {label}: joint '{joint}' ignored; the scene is static, so the frame and \
                 the frames below it are at the joint's zero position"
            ));
        }
        if let Some(m) = self.moving_ancestor(i) {
            if geom.is_none() {
                let note = format!(
                    "frame {label} (below the movable {}) has no shape: not written{ignored}",
                    self.label(m)
                );
                self.notes.push(note);
                return Ok(Role::Empty);
            }
            if self.roles[m] == Role::Object && self.object_like(i) {
                return Ok(Role::Object);
            }
            return Err(self.frame_error(
                i,
                format!(
                    "it is attached to the movable {}: shapes that move with an object or a \
                     drawer are not supported",
                    self.label(m)
                ),
            ));
        }
        if geom.is_none() {
            let why = if marker {
                "is a marker (visual only)"
            } else {
                "has no shape"
            };
            self.notes
                .push(format!("frame {label} {why}: not written{ignored}"));
            return Ok(Role::Empty);
        }
        if self.object_like(i) {
            return Ok(Role::Object);
        }
        if let Some(p) = self.frames[i].parent {
            if matches!(self.roles[p], Role::Tray { .. }) && self.is_plate(i, p) {
                return Ok(Role::Plate { tray: p });
            }
            if let Some(s) = self.support_of(p)
                && self.is_tray(i, s)
            {
                return Ok(Role::Tray { on: s });
            }
        }
        Ok(Role::Static)
    }

    /// Top of support `s` as written, and whether it covers `(x, y)`.
    fn support_top_covers(&self, s: usize, x: f64, y: f64) -> (f64, bool) {
        match self.trays.get(&s) {
            Some(t) => (t.top(), covers(&t.pose, &(0.5 * t.size), false, x, y)),
            None => (self.frames[s].top(), self.frames[s].covers(x, y)),
        }
    }

    /// Trays as written, in file order (a tray's support tray comes before it).
    fn place_trays(&mut self) {
        for i in 0..self.frames.len() {
            let Role::Tray { on } = self.roles[i] else {
                continue;
            };
            let f = &self.frames[i];
            let mut size = match f.geom {
                Some(Geom::Box(s)) => s,
                _ => f.half() * 2.0,
            };
            let plates: Vec<usize> = (0..self.frames.len())
                .filter(|&j| self.roles[j] == Role::Plate { tray: i })
                .collect();
            for &p in &plates {
                if let Some(Geom::Box(s)) = self.frames[p].geom {
                    size = size.sup(&s);
                }
            }
            let c = f.centre();
            let (top, _) = self.support_top_covers(on, c.x, c.y);
            let z = top + 0.5 * size.z;
            let yaw = yaw_of(&f.world.rotation);
            let mut remarks = Vec::new();
            for &p in &plates {
                let note = format!(
                    "plate {} merged into tray {}: one tray with the union of both boxes, {} x {} \
                     m",
                    self.label(p),
                    self.label(i),
                    num(size.x),
                    num(size.y)
                );
                remarks.push(note.clone());
                self.notes.push(note);
            }
            if (z - c.z).abs() > REST_EPS {
                let note = format!(
                    "tray {}: centre z {} in rai, written resting on '{}' at z {}",
                    self.label(i),
                    num(c.z),
                    self.frames[on].name,
                    num(z)
                );
                remarks.push(note.clone());
                self.notes.push(note);
            }
            self.remarks[i].extend(remarks);
            self.trays.insert(
                i,
                TrayOut {
                    size,
                    pose: iso(
                        Vector3::new(c.x, c.y, z),
                        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
                    ),
                    plates,
                },
            );
        }
    }

    /// Whether object `i` (bottom at `bottom`, centre `(x, y)`) rests on support `s`.
    fn rests_on(&self, s: usize, x: f64, y: f64, bottom: f64) -> Option<f64> {
        let (top, covered) = self.support_top_covers(s, x, y);
        let gap = bottom - top;
        (covered && (-REST_EPS..=SNAP_GAP).contains(&gap)).then_some(top)
    }

    /// Supports of the objects: the parent when the object rests on it, else the highest table
    /// or tray under the object's centre that it rests on.
    fn place_objects(&mut self) {
        for i in 0..self.frames.len() {
            if self.roles[i] != Role::Object {
                continue;
            }
            let f = &self.frames[i];
            let c = f.centre();
            let bottom = f.bottom();
            let from_parent = f
                .parent
                .and_then(|p| self.support_of(p))
                .filter(|&s| self.rests_on(s, c.x, c.y, bottom).is_some());
            let support = from_parent.or_else(|| {
                (0..self.frames.len())
                    .filter(|&s| matches!(self.roles[s], Role::Static | Role::Tray { .. }))
                    .filter_map(|s| self.rests_on(s, c.x, c.y, bottom).map(|top| (s, top)))
                    .max_by(|a, b| a.1.total_cmp(&b.1))
                    .map(|(s, _)| s)
            });
            match support {
                Some(s) => {
                    self.object_on.insert(i, s);
                    let (top, _) = self.support_top_covers(s, c.x, c.y);
                    let gap = bottom - top;
                    if gap.abs() > REST_EPS {
                        let note = format!(
                            "object {}: its bottom is {} m above the top of '{}' in rai; written \
                             resting on it",
                            self.label(i),
                            num(gap),
                            self.frames[s].name
                        );
                        self.remarks[i].push(note.clone());
                        self.notes.push(note);
                    }
                }
                None => {
                    let note = format!(
                        "object {} rests on no table or tray (within {} m): written with its \
                         full position and no `on`",
                        self.label(i),
                        num(SNAP_GAP)
                    );
                    self.remarks[i].push(note.clone());
                    self.notes.push(note);
                }
            }
        }
    }

    /// Whether a static frame is tall and thin: a wall's proportions.
    fn tall_thin(&self, i: usize) -> bool {
        let f = &self.frames[i];
        let h = f.world_half();
        let (a, b) = match f.geom {
            Some(Geom::Box(s)) if is_level(&f.world.rotation) => (s.x, s.y),
            _ => (2.0 * h.x, 2.0 * h.y),
        };
        2.0 * h.z >= WALL_MIN_HEIGHT && a.min(b) < WALL_THICKNESS && a.max(b) >= WALL_THICKNESS
    }

    fn choose_kinds(&mut self) {
        // The first tray or object (in file order) each support carries.
        let mut supports: BTreeMap<usize, usize> = BTreeMap::new();
        for i in 0..self.frames.len() {
            if let Role::Tray { on } = self.roles[i] {
                supports.entry(on).or_insert(i);
            }
        }
        for (&o, &s) in &self.object_on {
            supports.entry(s).or_insert(o);
        }
        for i in 0..self.frames.len() {
            if self.roles[i] != Role::Static {
                continue;
            }
            let f = &self.frames[i];
            let named = |prefix: &str| f.name.to_ascii_lowercase().starts_with(prefix);
            let on_floor = f.bottom().abs() <= FLOOR_EPS;
            let (kind, why) = if let Some(&child) = supports.get(&i) {
                ("table", format!("carries '{}'", self.frames[child].name))
            } else if f.tagged("wall") {
                ("wall", "tagged wall".to_string())
            } else if f.tagged("table") || f.tagged("is_place") {
                ("table", "tagged table/is_place".to_string())
            } else if named("table") {
                ("table", "named table*".to_string())
            } else if named("wall") && self.tall_thin(i) {
                ("wall", "named wall*, tall and thin".to_string())
            } else if on_floor && self.tall_thin(i) {
                ("wall", "stands on the floor, tall and thin".to_string())
            } else {
                ("obstacle", "no table or wall rule applies".to_string())
            };
            self.kinds.insert(i, KindOf { kind, why });
        }
    }

    fn role_word(&self, i: usize) -> &'static str {
        match self.roles[i] {
            Role::Static => self.kinds.get(&i).map_or("obstacle", |k| k.kind),
            Role::Tray { .. } => "tray",
            Role::Object => "object",
            Role::Drawer { .. } => "drawer",
            Role::Knob { .. } => "knob",
            Role::Empty | Role::Plate { .. } => "frame",
        }
    }

    fn written(&self, i: usize) -> bool {
        !matches!(self.roles[i], Role::Empty | Role::Plate { .. })
    }

    fn choose_names(&mut self) {
        let mut used: HashSet<String> = HashSet::new();
        for i in 0..self.frames.len() {
            if self.written(i) && !is_anonymous(&self.frames[i].name) {
                used.insert(self.frames[i].name.clone());
                self.names[i] = Some(self.frames[i].name.clone());
            }
        }
        for i in 0..self.frames.len() {
            if !self.written(i) || self.names[i].is_some() {
                continue;
            }
            let role = self.role_word(i);
            let name = &self.frames[i].name;
            let parent_name = self.frames[i].parent.map(|p| {
                let p = match self.roles[p] {
                    Role::Plate { tray } => tray,
                    _ => p,
                };
                self.names[p]
                    .clone()
                    .unwrap_or_else(|| self.frames[p].name.clone())
            });
            let base = match (
                name.strip_prefix('_').filter(|d| !d.is_empty()),
                parent_name,
            ) {
                (Some(digits), _) => format!("{role}_{digits}"),
                (None, Some(p)) if !is_anonymous(&p) => format!("{p}_{role}"),
                _ => format!("{role}_1"),
            };
            let unique = unique_name(&base, &used);
            used.insert(unique.clone());
            self.notes.push(format!(
                "unnamed frame {} written as '{unique}'",
                self.label(i)
            ));
            self.names[i] = Some(unique);
        }
    }

    fn name(&self, i: usize) -> String {
        self.names[i]
            .clone()
            .unwrap_or_else(|| self.frames[i].name.clone())
    }

    /// Comment lines for element `i`: where it comes from and its notes.
    fn provenance(&self, i: usize, what: &str) -> String {
        let f = &self.frames[i];
        let mut out = String::new();
        let shape = f.shape.as_deref().unwrap_or("-");
        let _ = writeln!(
            out,
            "{}",
            comment(&format!(
                "rai frame '{}' (line {}), {shape}: {what}",
                f.name, f.line
            ))
        );
        if !f.contact {
            let _ = writeln!(
                out,
                "{}",
                comment("no `contact` in rai (no collisions there); here every shape collides")
            );
        }
        if !f.ignored.is_empty() {
            let _ = writeln!(
                out,
                "{}",
                comment(&format!("ignored rai attributes: {}", f.ignored.join(", ")))
            );
        }
        for r in &self.remarks[i] {
            let _ = writeln!(out, "{}", comment(r));
        }
        out
    }

    fn write(&self, options: &ImportOptions) -> (String, ImportSummary, Vec<String>) {
        let mut w = Sections {
            summary: ImportSummary {
                frames: self.frames.len(),
                ..ImportSummary::default()
            },
            ..Sections::default()
        };
        let mut notes = self.notes.clone();
        let mut cabinet_names: HashSet<String> = (0..self.frames.len())
            .filter(|&i| self.written(i))
            .map(|i| self.name(i))
            .collect();

        for i in 0..self.frames.len() {
            match self.roles[i] {
                Role::Empty | Role::Plate { .. } => {}
                Role::Static => self.write_static(i, &mut w),
                Role::Tray { on } => self.write_tray(i, on, &mut w),
                Role::Object => self.write_object(i, &mut w),
                Role::Knob { .. } => {}
                Role::Drawer { knob } => {
                    w.summary.cabinets += 1;
                    let cabinet = unique_name("cabinet", &cabinet_names);
                    cabinet_names.insert(cabinet.clone());
                    let out = self.cabinet(i, knob, &cabinet, &mut notes);
                    for (centre, half) in out.drawer_boxes {
                        w.extent.support(centre, half);
                    }
                    for centre in out.knob_centres {
                        w.extent.target(centre);
                    }
                    w.cabinets.push_str(&out.text);
                }
            }
        }

        let mut out = String::new();
        self.header(&mut out, &notes);
        let _ = writeln!(
            out,
            "robot = {}   # relative to this file",
            toml_string(&options.robot)
        );
        let _ = writeln!(out, "name = {}", toml_string(&options.name));
        for part in [&w.boxes, &w.cylinders, &w.trays, &w.cabinets, &w.objects] {
            out.push_str(part);
        }
        out.push('\n');
        w.extent.write_graph(&mut out);
        out.push('\n');
        write_task(&mut out, options);
        w.summary.notes = notes.len();
        (out, w.summary, notes)
    }

    /// A static body: a `[[box]]`, or a `[[cylinder]]` (spheres and capsules as their bounding
    /// cylinders).
    fn write_static(&self, i: usize, w: &mut Sections) {
        let f = &self.frames[i];
        let Some(geom) = f.geom else { return };
        let kind = self.kinds.get(&i).map_or(
            KindOf {
                kind: "obstacle",
                why: String::new(),
            },
            Clone::clone,
        );
        if kind.kind == "table" {
            w.extent.support(f.centre(), f.world_half());
        }
        let what = format!("a {} ({})", kind.kind, kind.why);
        match geom {
            Geom::Box(size) => {
                w.summary.boxes += 1;
                w.boxes.push('\n');
                w.boxes.push_str(&self.provenance(i, &what));
                w.boxes.push_str("[[box]]\n");
                let _ = writeln!(w.boxes, "name = {}", toml_string(&self.name(i)));
                let _ = writeln!(w.boxes, "kind = \"{}\"", kind.kind);
                let _ = writeln!(w.boxes, "size = {}", vector(&size));
                let _ = writeln!(w.boxes, "position = {}", vector(&f.centre()));
                w.boxes.push_str(&orientation(&f.world.rotation));
                w.boxes.push_str(&colour(f.colour));
            }
            _ => {
                w.summary.cylinders += 1;
                let h = geom.half();
                let approx = match geom {
                    Geom::Sphere { .. } => "; a sphere, written as its bounding cylinder",
                    Geom::Capsule { .. } => "; a capsule, written as its bounding cylinder",
                    _ => "",
                };
                w.cylinders.push('\n');
                w.cylinders
                    .push_str(&self.provenance(i, &format!("{what}{approx}")));
                w.cylinders.push_str("[[cylinder]]\n");
                let _ = writeln!(w.cylinders, "name = {}", toml_string(&self.name(i)));
                let _ = writeln!(w.cylinders, "kind = \"{}\"", kind.kind);
                let _ = writeln!(w.cylinders, "radius = {}", num(h.x));
                let _ = writeln!(w.cylinders, "height = {}", num(2.0 * h.z));
                let _ = writeln!(w.cylinders, "position = {}", vector(&f.centre()));
                w.cylinders.push_str(&orientation(&f.world.rotation));
                w.cylinders.push_str(&colour(f.colour));
            }
        }
    }

    /// A level box on a table as a `[[tray]]`.
    fn write_tray(&self, i: usize, on: usize, w: &mut Sections) {
        let f = &self.frames[i];
        let Some(t) = self.trays.get(&i) else {
            return;
        };
        w.summary.trays += 1;
        let c = t.pose.translation.vector;
        w.extent.support(c, world_half(&t.pose, &(0.5 * t.size)));
        let tagged = if f.tagged("table") || f.tagged("is_place") {
            "tagged table/is_place"
        } else {
            "thin"
        };
        w.trays.push('\n');
        w.trays.push_str(&self.provenance(
            i,
            &format!(
                "a tray ({tagged}, a level box on '{}')",
                self.frames[on].name
            ),
        ));
        w.trays.push_str("[[tray]]\n");
        let _ = writeln!(w.trays, "name = {}", toml_string(&self.name(i)));
        let _ = writeln!(w.trays, "on = {}", toml_string(&self.name(on)));
        let _ = writeln!(w.trays, "size = {}", vector(&t.size));
        let _ = writeln!(w.trays, "position = {}", vector(&c));
        w.trays.push_str(&orientation(&t.pose.rotation));
        let tray_colour = f
            .colour
            .or_else(|| t.plates.iter().find_map(|&p| self.frames[p].colour));
        w.trays.push_str(&colour(tray_colour));
    }

    /// A movable object as an `[[object]]` (other shapes as their bounding boxes), standing on
    /// its support's top.
    fn write_object(&self, i: usize, w: &mut Sections) {
        let f = &self.frames[i];
        w.summary.objects += 1;
        let Some(geom) = f.geom else { return };
        let size = 2.0 * geom.half();
        let rotation = f.world.rotation;
        let vertical = world_half(&f.world, &geom.half()).z;
        let mut c = f.centre();
        let on = self.object_on.get(&i).copied();
        if let Some(s) = on {
            let (top, _) = self.support_top_covers(s, c.x, c.y);
            c.z = top + vertical;
        }
        w.extent.target(c);
        let approx = match geom {
            Geom::Box(_) => String::new(),
            _ => format!(
                "; a {}, written as its bounding box",
                f.shape.as_deref().unwrap_or("shape")
            ),
        };
        let why = if f.tagged("object") || f.tagged("is_object") {
            "tagged object"
        } else {
            "joint:rigid below a table"
        };
        w.objects.push('\n');
        w.objects
            .push_str(&self.provenance(i, &format!("an object ({why}){approx}")));
        w.objects.push_str("[[object]]\n");
        let _ = writeln!(w.objects, "name = {}", toml_string(&self.name(i)));
        let _ = writeln!(w.objects, "size = {}", vector(&size));
        if let Some(s) = on {
            let _ = writeln!(w.objects, "on = {}", toml_string(&self.name(s)));
        }
        let _ = writeln!(w.objects, "position = {}", vector(&c));
        w.objects.push_str(&orientation(&rotation));
        w.objects.push_str(&colour(f.colour));
    }

    /// The `[[cabinet]]` of drawer frame `d` pulled by knob frame `k`.
    fn cabinet(&self, d: usize, k: usize, cabinet: &str, notes: &mut Vec<String>) -> CabinetOut {
        let (drawer, knob) = (&self.frames[d], &self.frames[k]);
        let drawer_half = drawer.half();
        let knob_in_drawer = drawer.world.inverse() * knob.world;
        let knob_size = 2.0 * world_half(&knob_in_drawer, &knob.half());
        let offset = knob_in_drawer.translation.vector;
        let knob_y = knob.world.rotation * Vector3::y();
        let horizontal = Vector3::new(knob_y.x, knob_y.y, 0.0);
        let direction = if horizontal.norm() > 1e-6 {
            horizontal.normalize()
        } else {
            notes.push(format!(
                "knob {}: its +y axis is vertical; the drawer opens along world +x instead",
                self.label(k)
            ));
            Vector3::x()
        };
        let mut text = String::new();
        text.push('\n');
        let _ = writeln!(
            text,
            "{}",
            comment(&format!(
                "rai frames '{}' (line {}, tagged drawer) and '{}' (line {}, tagged knob): a \
                 drawer that opens along the knob frame's +y by {} m (rai's open symbol moves \
                 the knob that far)",
                drawer.name,
                drawer.line,
                knob.name,
                knob.line,
                num(DRAWER_TRAVEL)
            ))
        );
        let _ = writeln!(
            text,
            "{}",
            comment("the cabinet has no static parts: the frames around the drawer are [[box]]es")
        );
        text.push_str("[[cabinet]]\n");
        let _ = writeln!(text, "name = {}", toml_string(cabinet));
        text.push('\n');
        text.push_str(&self.provenance(d, "the drawer's outer box"));
        if !matches!(drawer.geom, Some(Geom::Box(_))) {
            let _ = writeln!(text, "{}", comment("not a box in rai: its bounding box"));
        }
        text.push_str("[cabinet.drawer]\n");
        let _ = writeln!(text, "name = {}", toml_string(&self.name(d)));
        let _ = writeln!(text, "size = {}", vector(&(2.0 * drawer_half)));
        let _ = writeln!(text, "position = {}", vector(&drawer.centre()));
        text.push_str(&orientation(&drawer.world.rotation));
        let _ = writeln!(text, "open_direction = {}", vector(&direction));
        let _ = writeln!(text, "travel = {}", num(DRAWER_TRAVEL));
        text.push_str(&colour(drawer.colour));
        text.push('\n');
        text.push_str(&self.provenance(k, "the knob, fixed to the drawer"));
        if knob_in_drawer.rotation.angle() > 1e-9 {
            let _ = writeln!(
                text,
                "{}",
                comment("rotated against the drawer in rai: its bounding box in the drawer frame")
            );
        }
        text.push_str("[cabinet.drawer.knob]\n");
        let _ = writeln!(text, "name = {}", toml_string(&self.name(k)));
        let _ = writeln!(text, "size = {}", vector(&knob_size));
        let _ = writeln!(text, "offset = {}", vector(&offset));
        text.push_str(&colour(knob.colour));
        let half = drawer.world_half();
        let closed = drawer.centre();
        let open = closed + DRAWER_TRAVEL * direction;
        let knob_closed = knob.centre();
        CabinetOut {
            text,
            drawer_boxes: [(closed, half), (open, half)],
            knob_centres: [knob_closed, knob_closed + DRAWER_TRAVEL * direction],
        }
    }

    fn header(&self, out: &mut String, notes: &[String]) {
        let lines = [
            format!(
                "Scenario imported from the rai scene {} by `lgp import-rai` ({} frames).",
                self.file,
                self.frames.len()
            ),
            String::new(),
            "How rai frames became scenario elements (lgp-client/rai/src/lib.rs has the rules):"
                .into(),
            "- World poses compose each frame's parent pose with its relative pose (Q, rel, \
             pose); X is the world pose. ssBox corner radii are dropped (the outer extent stays)."
                .into(),
            "- A level box resting on a table's top (up to 5 cm above it), tagged table/is_place \
             or thin, is a [[tray]]; a larger box at the tray's own pose (its plate) is merged \
             into it. Trays are written resting on their support."
                .into(),
            "- Frames tagged object/is_object, or joint:rigid below a table, are [[object]]s, \
             with `on` when they rest on a table or tray (lowered onto it from up to 5 cm above)."
                .into(),
            "- A frame tagged knob next to a frame tagged drawer is a [[cabinet]] drawer that \
             opens 0.5 m along the knob frame's +y."
                .into(),
            "- Other shapes are static: tables (carrying a tray or object, tagged table/is_place \
             or named table*), walls (tagged wall, or tall and thin and named wall* or on the \
             floor), obstacles otherwise. Spheres and capsules become bounding cylinders \
             (objects: bounding boxes)."
                .into(),
            "- Unnamed frames (_, _1, ...) are named after their role. Joints are ignored (the \
             scene is static)."
                .into(),
        ];
        for line in &lines {
            let _ = writeln!(out, "{}", comment(line));
        }
        if !notes.is_empty() {
            let _ = writeln!(out, "#\n# Notes on this file:");
            for n in notes {
                let _ = writeln!(out, "{}", comment(&format!("- {n}")));
            }
        }
        let _ = writeln!(
            out,
            "#\n# World frame: z up, metres, radians, floor at z = 0. This file is a scene file\n\
             # (robots/SCENES.md) plus `robot`, the graph parameters in [graph] and the task in\n\
             # [task] (lgp-client/planner/src/task.rs).\n"
        );
    }
}

fn unique_name(base: &str, used: &HashSet<String>) -> String {
    if !used.contains(base) {
        return base.to_string();
    }
    (2..)
        .map(|n| format!("{base}_{n}"))
        .find(|c| !used.contains(c))
        .unwrap_or_else(|| base.to_string())
}

/// What the graph's box must hold: the supports (their xy extent and tops) and the targets a
/// plan reaches for (object and knob centres).
#[derive(Debug, Default)]
struct Extent {
    xy: Option<([f64; 2], [f64; 2])>,
    tops: Option<(f64, f64)>,
    targets: Option<(f64, f64)>,
}

fn widen(range: Option<(f64, f64)>, lo: f64, hi: f64) -> Option<(f64, f64)> {
    Some(match range {
        None => (lo, hi),
        Some((a, b)) => (a.min(lo), b.max(hi)),
    })
}

impl Extent {
    fn grow(&mut self, lo: [f64; 2], hi: [f64; 2]) {
        self.xy = Some(match self.xy {
            None => (lo, hi),
            Some((a, b)) => (
                [a[0].min(lo[0]), a[1].min(lo[1])],
                [b[0].max(hi[0]), b[1].max(hi[1])],
            ),
        });
    }

    fn support(&mut self, centre: Vector3<f64>, half: Vector3<f64>) {
        self.grow(
            [centre.x - half.x, centre.y - half.y],
            [centre.x + half.x, centre.y + half.y],
        );
        let top = centre.z + half.z;
        self.tops = widen(self.tops, top, top);
    }

    fn target(&mut self, centre: Vector3<f64>) {
        self.grow([centre.x, centre.y], [centre.x, centre.y]);
        self.targets = widen(self.targets, centre.z, centre.z);
    }

    /// The graph's z range: from 2 cm above the lowest top (or 5 cm below the lowest target,
    /// when that is lower) to 0.5 m above the highest top or target.
    fn z_range(&self) -> Option<(f64, f64)> {
        let lows = [
            self.tops.map(|t| t.0 + GRAPH_ABOVE_TOP),
            self.targets.map(|t| t.0 - GRAPH_TARGET_MARGIN),
        ];
        let highs = [self.tops.map(|t| t.1), self.targets.map(|t| t.1)];
        let lo = lows.into_iter().flatten().reduce(f64::min)?;
        let hi = highs.into_iter().flatten().reduce(f64::max)? + GRAPH_HEADROOM;
        Some((lo, hi))
    }

    fn write_graph(&self, out: &mut String) {
        match (self.xy, self.z_range()) {
            (Some((lo, hi)), Some((z_lo, z_hi))) => {
                out.push_str(&comment(&format!(
                    "The tables, trays, drawers (closed and open), objects and knobs in x and y \
                     with a {} m margin; z from {} m above the lowest top (or {} m below the \
                     lowest object or knob centre) to {} m above the highest top or centre.",
                    num(GRAPH_MARGIN),
                    num(GRAPH_ABOVE_TOP),
                    num(GRAPH_TARGET_MARGIN),
                    num(GRAPH_HEADROOM)
                )));
                out.push_str("\n[graph]\n");
                let _ = writeln!(
                    out,
                    "bounds_min = [{}, {}, {}]",
                    num(lo[0] - GRAPH_MARGIN),
                    num(lo[1] - GRAPH_MARGIN),
                    num(z_lo)
                );
                let _ = writeln!(
                    out,
                    "bounds_max = [{}, {}, {}]",
                    num(hi[0] + GRAPH_MARGIN),
                    num(hi[1] + GRAPH_MARGIN),
                    num(z_hi)
                );
            }
            _ => {
                out.push_str(
                    "# No table, tray, drawer or object: the graph's bounds are derived from the \
                     static\n# bodies when it is built (reach_core::workspace::default_bounds).\n",
                );
                out.push_str("[graph]\n");
            }
        }
        let _ = writeln!(out, "n_nodes = {GRAPH_NODES}\nseed = 1");
    }
}

fn write_task(out: &mut String, options: &ImportOptions) {
    match &options.domain {
        Some(domain) if !options.goals.is_empty() => {
            out.push_str("[task]\n");
            let _ = writeln!(
                out,
                "domain = {}   # relative to this file",
                toml_string(domain)
            );
            let goals: Vec<String> = options.goals.iter().map(|g| toml_string(g)).collect();
            let _ = writeln!(out, "goal = [{}]", goals.join(", "));
            out.push_str(
                "# grasp_axis = [1.0, 0.0, 0.0]   # optional: top-down grasps (PR2; [0.0, 0.0, \
                 1.0] for the HSR)\n",
            );
        }
        _ => {
            out.push_str(
                "# The rai file holds no task. To plan, name a PDDL domain and a goal, e.g.:\n\
                 # [task]\n\
                 # domain = \"domains/pick_place.pddl\"   # relative to this file\n\
                 # goal = [\"(on <object> <tray>)\"]\n\
                 # grasp_axis = [1.0, 0.0, 0.0]   # top-down grasps (PR2; [0.0, 0.0, 1.0] for the \
                 HSR)\n",
            );
        }
    }
}

// ---------------------------------------------------------------------------------------------
// TOML text
// ---------------------------------------------------------------------------------------------

/// A number as TOML: rounded to 1e-10 (composition noise such as 1.2500000000000002 goes),
/// always with a decimal point, never `-0.0`.
fn num(v: f64) -> String {
    let mut r = (v * 1e10).round() / 1e10;
    if r == 0.0 {
        r = 0.0;
    }
    let s = format!("{r}");
    if s.contains(['.', 'e', 'i', 'N']) {
        s
    } else {
        format!("{s}.0")
    }
}

fn vector(v: &Vector3<f64>) -> String {
    format!("[{}, {}, {}]", num(v.x), num(v.y), num(v.z))
}

/// `yaw = ...` for a level rotation (nothing for none), else `rpy = [...]`.
fn orientation(rotation: &UnitQuaternion<f64>) -> String {
    if is_level(rotation) {
        let yaw = yaw_of(rotation);
        if num(yaw) == "0.0" {
            String::new()
        } else {
            format!("yaw = {}\n", num(yaw))
        }
    } else {
        let (r, p, y) = rotation.euler_angles();
        format!("rpy = [{}, {}, {}]\n", num(r), num(p), num(y))
    }
}

fn colour(c: Option<[f64; 3]>) -> String {
    match c {
        Some([r, g, b]) => format!("colour = [{}, {}, {}]\n", num(r), num(g), num(b)),
        None => String::new(),
    }
}

/// A TOML basic string.
fn toml_string(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if c.is_control() => {
                let _ = write!(out, "\\u{:04X}", c as u32);
            }
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// Width of the written comment lines.
const COMMENT_WIDTH: usize = 100;

/// TOML comment lines for `text`, wrapped at [`COMMENT_WIDTH`] (a list item `- ...` continues
/// indented), with control characters replaced so that every line stays one valid comment.
fn comment(text: &str) -> String {
    let clean: String = text
        .chars()
        .map(|c| if c.is_control() { '?' } else { c })
        .collect();
    if clean.trim().is_empty() {
        return "#".to_string();
    }
    // A continuation line starts with this, and each word adds a space before itself.
    let continued = if clean.starts_with("- ") { "#  " } else { "#" };
    let mut lines: Vec<String> = Vec::new();
    let mut line = String::from("#");
    for word in clean.split(' ').filter(|w| !w.is_empty()) {
        let fresh = line == "#" || line == continued;
        if !fresh && line.chars().count() + 1 + word.chars().count() > COMMENT_WIDTH {
            lines.push(std::mem::replace(&mut line, continued.to_string()));
        }
        line.push(' ');
        line.push_str(word);
    }
    lines.push(line);
    lines.join("\n")
}

/// What [`Mapping::write`] gathers, section by section, before writing the scenario.
#[derive(Debug, Default)]
struct Sections {
    summary: ImportSummary,
    boxes: String,
    cylinders: String,
    trays: String,
    cabinets: String,
    objects: String,
    extent: Extent,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    fn t(text: &str) -> Isometry3<f64> {
        parse_transform(text).expect("parses")
    }

    fn same(a: &Isometry3<f64>, b: &Isometry3<f64>) -> bool {
        (a.translation.vector - b.translation.vector).norm() < 1e-9
            && a.rotation.angle_to(&b.rotation) < 1e-9
    }

    fn options() -> ImportOptions {
        ImportOptions::new("test")
    }

    fn import(text: &str) -> Result<Imported, RaiError> {
        import_str(text, "test.g", &options())
    }

    /// The error's line, for the variants that have one.
    fn line_of(e: &RaiError) -> Option<usize> {
        match e {
            RaiError::Syntax { line, .. }
            | RaiError::Unsupported { line, .. }
            | RaiError::Frame { line, .. }
            | RaiError::NotAScene { line, .. } => Some(*line),
            _ => None,
        }
    }

    #[test]
    fn translation_and_degrees() {
        let p = t("T t(1 2 3)");
        assert!(close(p.translation.vector.y, 2.0));
        assert!(p.rotation.angle() < 1e-12);
        let r = t("d(90 0 0 1)");
        let x = r * Vector3::x();
        assert!((x - Vector3::y()).norm() < 1e-12, "{x}");
        // Radians, and a space before the parenthesis.
        let r2 = t("r (1.5707963267948966 0 0 1)");
        assert!(same(&r, &r2));
    }

    #[test]
    fn zero_angle_is_identity_whatever_the_axis() {
        let p = t("d(0.000000 0.000000 -0.702110 0.712069)");
        assert!(p.rotation.angle() < 1e-15);
        assert!(t("d(0 0 0 1)").rotation.angle() < 1e-15);
        assert!(t("d(0 0 0 0)").rotation.angle() < 1e-15);
        assert!(parse_transform("d(10 0 0 0)").is_err());
    }

    #[test]
    fn quaternions_euler_and_bare_numbers() {
        let half = std::f64::consts::FRAC_1_SQRT_2;
        let q = t(&format!("q({half} 0 0 {half})"));
        assert!(same(&q, &t("d(90 0 0 1)")));
        // Unnormalised quaternions are normalised.
        assert!(same(&t("q(2 0 0 2)"), &q));
        let e = t("E(0 0 1.5707963267948966)");
        assert!(same(&e, &q));
        let e = t("E(0.1 0.2 0.3)");
        assert!(same(
            &e,
            &iso(
                Vector3::zeros(),
                UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3)
            )
        ));
        let bare = t(&format!("1 2 3 {half} 0 0 {half}"));
        assert!(same(&bare, &iso(Vector3::new(1.0, 2.0, 3.0), q.rotation)));
        let bare_commas = t(&format!("1, 2, 3, {half}, 0, 0, {half}"));
        assert!(same(&bare, &bare_commas));
        assert!(parse_transform("1 2 3").is_err());
        assert!(parse_transform("q(0 0 0 0)").is_err());
    }

    #[test]
    fn list_forms() {
        let half = std::f64::consts::FRAC_1_SQRT_2;
        let p = pose_from_list(&[1.0, 2.0, 3.0, half, 0.0, 0.0, half]).expect("7");
        assert!(same(&p, &t("t(1 2 3) d(90 0 0 1)")));
        let r = pose_from_list(&[half, 0.0, 0.0, half]).expect("4");
        assert!(same(&r, &t("d(90 0 0 1)")));
        let x = pose_from_list(&[1.0, 2.0, 3.0]).expect("3");
        assert!(same(&x, &t("t(1 2 3)")));
        assert!(pose_from_list(&[1.0, 2.0]).is_err());
    }

    #[test]
    fn tokens_compose_left_to_right() {
        // Rotate, then translate along the rotated x axis: ends at +y.
        let a = t("d(90 0 0 1) t(1 0 0)");
        assert!((a.translation.vector - Vector3::y()).norm() < 1e-12);
        // Translate, then rotate in place.
        let b = t("t(1 0 0) d(90 0 0 1)");
        assert!((b.translation.vector - Vector3::x()).norm() < 1e-12);
        assert!(same(
            &t("t(1 0 0) d(90 0 0 1) t(1 0 0)"),
            &t("t(1 1 0) d(90 0 0 1)")
        ));
    }

    #[test]
    fn bad_transform_tokens_are_errors() {
        let e = parse_transform("t(1 2)").expect_err("two numbers");
        assert!(e.contains("t(1 2)") && e.contains("3 numbers"), "{e}");
        assert!(parse_transform("x(1 2 3)").is_err());
        assert!(parse_transform("t(1 2 3").is_err());
        assert!(parse_transform("t(1 a 3)").is_err());
        assert!(parse_transform("t 1 2 3").is_err());
        assert!(parse_transform("@").is_err());
        // In a file: the line of the attribute is named.
        let text = "Frame a { shape:ssBox, size=[1 1 1 0],\n  X=<T t(1 2)> }\n";
        let err = import(text).expect_err("bad token");
        assert_eq!(line_of(&err), Some(2), "{err}");
        assert!(err.to_string().contains("t(1 2)"), "{err}");
    }

    #[test]
    fn node_syntax() {
        let text = "#Edit worldTranslationRotation {ctrl_H=1}\n\n\
                    rame table0{ shape:ssBox, X=<T t(1 0 .5)>, size=[2 0.5 0.1 .02], color=[0 1 0] fixed, contact, logical={  } }\n\
                    Frame tray (table0) {shape:ssBox, Q=<T t(0. 0 0.07)>, size=[.15 .15 .04 .02], color:[0. 1. 0. 1.], contact=-2,logical = { table, is_place }} # trailing comment\n";
        let frames = parse_frames(text, "x.g").expect("parses");
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[0].name, "table0");
        assert_eq!(frames[0].tags, vec!["rame".to_string()]);
        assert_eq!(frames[0].line, 3);
        assert_eq!(frames[1].name, "tray");
        assert_eq!(frames[1].parent.as_deref(), Some("table0"));
        let keys: Vec<&str> = frames[1]
            .attributes
            .iter()
            .map(|a| a.key.as_str())
            .collect();
        assert_eq!(keys, ["shape", "Q", "size", "color", "contact", "logical"]);
        assert_eq!(frames[1].attributes[4].value, Value::Number(-2.0));
        assert_eq!(
            frames[1].attributes[0].value,
            Value::Word("ssBox".to_string())
        );
        let Value::Block(tags) = &frames[1].attributes[5].value else {
            panic!("logical is a block");
        };
        assert_eq!(tags.len(), 2);
        let resolved = resolve(&frames, "x.g").expect("resolves");
        assert!(close(resolved[1].world.translation.vector.z, 0.57));
        assert_eq!(resolved[1].colour, Some([0.0, 1.0, 0.0]));
        assert!(resolved[1].tagged("is_place"));
        assert_eq!(
            resolved[0].geom,
            Some(Geom::Box(Vector3::new(2.0, 0.5, 0.1)))
        );
    }

    #[test]
    fn shapes_and_sizes() {
        let text = "a { shape:cylinder, size=[0.4 0.1], X=<t(0 0 .2)> }\n\
                    b { shape=capsule, size=[0 0 .4 .1] }\n\
                    c { shape:sphere, size=[.05] }\n\
                    d { shape:box, size=[1 2 3] }\n\
                    e { shape:ssCylinder, size=[.5 .1 .01] }\n\
                    m { shape:marker, size=[.1] }\n";
        let frames = resolve(&parse_frames(text, "x.g").expect("parses"), "x.g").expect("ok");
        assert_eq!(
            frames[0].geom,
            Some(Geom::Cylinder {
                radius: 0.1,
                height: 0.4
            })
        );
        assert_eq!(
            frames[1].geom,
            Some(Geom::Capsule {
                radius: 0.1,
                height: 0.4
            })
        );
        assert!(close(frames[1].half().z, 0.3));
        assert_eq!(frames[2].geom, Some(Geom::Sphere { radius: 0.05 }));
        assert_eq!(frames[3].geom, Some(Geom::Box(Vector3::new(1.0, 2.0, 3.0))));
        assert!(frames[5].geom.is_none() && frames[5].marker);
        let err = import("a { shape:ssBox, size=[1 1] }").expect_err("short size");
        assert!(err.to_string().contains("[sx sy sz r]"), "{err}");
        assert!(import("a { shape:ssBox }").is_err());
        assert!(import("a { size=[1 1 1] }").is_err());
        assert!(import("a { shape:ssBox, size=[1 0 1 0] }").is_err());
    }

    #[test]
    fn edit_merges_into_an_earlier_frame() {
        let text = "Frame a { shape:ssBox, size=[1 1 1 0], X=<t(0 0 .5)>, color=[1 0 0] }\n\
                    Frame b (a) { shape:ssBox, size=[.1 .1 .1 0], Q=<t(0 0 .55)> }\n\
                    Edit a { colour=[0 0 1], X=<t(1 0 .5)> }\n\
                    Edit b { rel=<t(0 0 .6)>, logical={ object } }\n";
        let nodes = parse_frames(text, "x.g").expect("parses");
        assert_eq!(nodes.len(), 2);
        let frames = resolve(&nodes, "x.g").expect("ok");
        assert_eq!(frames[0].colour, Some([0.0, 0.0, 1.0]));
        assert!(close(frames[0].world.translation.vector.x, 1.0));
        assert!(close(frames[1].world.translation.vector.x, 1.0));
        assert!(close(frames[1].world.translation.vector.z, 1.1));
        assert!(frames[1].tagged("object"));
        // An Edit replaces X by Q and the other way round.
        let text =
            "Frame w { X=<t(0 0 1)> }\nFrame a (w) { X=<t(5 0 0)> }\nEdit a { Q=<t(1 0 0)> }\n";
        let frames = resolve(&parse_frames(text, "x.g").expect("parses"), "x.g").expect("ok");
        assert!(same(&frames[1].world, &t("t(1 0 1)")));
        let err = parse_frames("Edit a { color=[1 0 0] }", "x.g").expect_err("no frame a");
        assert_eq!(line_of(&err), Some(1));
    }

    #[test]
    fn unsupported_constructs_name_their_line() {
        let cases: [(&str, usize, &str); 18] = [
            (
                "a { shape:ssBox, size=[1 1 1 0] }\nb {\n shape:mesh, size=[1] }\n",
                3,
                "mesh",
            ),
            (
                "a { shape:ssBox, size=[1 1 1 0] }\nInclude: 'other.g'\n",
                2,
                "Include",
            ),
            (
                "\n\nw { }\nj (w a) { joint:hingeZ }\n",
                4,
                "joint between frames",
            ),
            ("a { shape:ssBox, size=[1 1 1 0], mesh='x.stl' }", 1, "mesh"),
            ("a { shape:ssBox, size=[1 1 1 0]\n", 1, "unclosed '{'"),
            ("a { shape:ssBox, size=[1 1 1 0] }\n}\n", 2, "unmatched '}'"),
            (
                "a { shape:ssBox, size=[1 1 1 0], wobble=3 }",
                1,
                "unknown attribute",
            ),
            ("a { shape:ssBox, size=[1 x 1 0] }", 1, "'x'"),
            (
                "a { shape:ssBox, size=[1 1 1 0], X=<t(1 2 3) }",
                1,
                "unclosed '<'",
            ),
            (
                "a { shape:ssBox, size=[1 1 1 0], mesh='x.stl }",
                1,
                "unclosed '",
            ),
            ("\na { shape:ssBox, size=[1 1 1 0\n", 2, "unclosed '['"),
            ("a (w b\n", 1, "unclosed '('"),
            ("a (w; b) { }", 1, "expected a parent frame name"),
            ("a { shape:ssBox, size=[1 1 1 0], } }", 1, "unmatched '}'"),
            ("a { shape:ssBox, = }", 1, "expected an attribute name"),
            ("a (nowhere) { shape:ssBox, size=[1 1 1 0] }", 1, "nowhere"),
            ("a { type=1, size=[1 1 1] }", 1, "type"),
            ("QUIT\nWAIT\n", 1, "QUIT"),
        ];
        for (text, line, needle) in cases {
            let err = import(text).expect_err(text);
            assert_eq!(line_of(&err), Some(line), "{text:?}: {err}");
            let message = err.to_string();
            assert!(message.starts_with(&format!("test.g:{line}:")), "{message}");
            assert!(message.contains(needle), "{text:?}: {message}");
        }
    }

    #[test]
    fn domain_files_are_refused() {
        let text = "QUIT\nWAIT\n\nFOL_World{\n  hasWait=false\n}\nDecisionRule pick {\n X, Y\n}\n";
        let err = import(text).expect_err("domain");
        assert!(matches!(err, RaiError::NotAScene { line: 4, .. }), "{err}");
        assert!(err.to_string().contains("FOL domain"), "{err}");
    }

    #[test]
    fn defined_twice_and_repeated_keys_are_errors() {
        let err = import("a { }\na { }\n").expect_err("twice");
        assert_eq!(line_of(&err), Some(2));
        // Unnamed frames may repeat, but cannot then be a parent.
        assert!(import("_ { }\n_ { }\n").is_ok());
        let err = import("_ { }\n_ { }\nb (_) { }\n").expect_err("ambiguous");
        assert_eq!(line_of(&err), Some(3));
        let err = import("a { shape:ssBox,\n color=[1 0 0], colour=[0 1 0], size=[1 1 1 0] }")
            .expect_err("repeated");
        assert_eq!(line_of(&err), Some(2));
        let err = import("w { }\na (w) { X=<t(0 0 1)>, Q=<t(0 0 1)> }").expect_err("X and Q");
        assert_eq!(line_of(&err), Some(2));
    }

    #[test]
    fn tray_with_plate_object_and_anonymous_walls() {
        let text = "Frame table1 { shape:ssBox, X=<T t(2 0 .6)>, size=[1 2 .1 .02], color=[.3 .3 .3] fixed, contact }\n\
                    Frame tray (table1) { shape:ssBox, Q=<T t(0 .5 .07)>, size=[.15 .15 .04 .02], color=[0 1 0], contact, logical={ table } }\n\
                    Frame _ (tray) { shape:ssBox, size=[.27 .27 .04 .02], color=[0 1 0], contact }\n\
                    Frame obj0 (table1) { shape:ssBox, Q=<t(0 -.5 .15) d(30 0 0 1)>, size=[.1 .1 .2 .02], contact, logical={ object }, joint:rigid }\n\
                    Frame _1 { shape:ssBox, X=<t(0 3 .5)>, size=[4 .05 1 .02], contact }\n\
                    Frame _ { shape:ssBox, X=<t(0 -3 .25)>, size=[.5 .5 .5 .02], contact }\n\
                    Frame post { shape:cylinder, X=<t(-2 0 .5)>, size=[1 .1], contact }\n";
        let imported = import(text).expect("imports");
        let scene = &imported.scene;
        assert_eq!(scene.trays.len(), 1);
        let tray = &scene.trays[0];
        assert_eq!(tray.on.as_deref(), Some("table1"));
        assert!((tray.size - Vector3::new(0.27, 0.27, 0.04)).norm() < 1e-12);
        assert!(close(tray.top(), 0.69));
        assert_eq!(scene.objects.len(), 1);
        let obj = &scene.objects[0];
        assert_eq!(obj.on.as_deref(), Some("table1"));
        assert!(close(obj.world_from_object.translation.vector.z, 0.75));
        assert!(close(
            obj.world_from_object.rotation.angle(),
            30f64.to_radians()
        ));
        let names: Vec<&str> = scene.bodies.iter().map(|b| b.name.as_str()).collect();
        assert_eq!(names, ["table1", "wall_1", "obstacle_1", "post"]);
        let kinds: Vec<&str> = scene.bodies.iter().map(|b| b.kind.as_str()).collect();
        assert_eq!(kinds, ["table", "wall", "obstacle", "obstacle"]);
        assert!(matches!(
            scene.bodies[3].shape,
            robots::Shape::Cylinder { .. }
        ));
        assert_eq!(imported.summary.trays, 1);
        assert_eq!(imported.summary.boxes, 3);
        assert_eq!(imported.summary.cylinders, 1);
        assert!(imported.scenario.contains("plate '_' (line 3) merged"));
        assert!(imported.scenario.contains("[graph]"));
        assert!(imported.scenario.contains("# [task]"));
    }

    #[test]
    fn task_is_written_only_with_domain_and_goal() {
        let text = "table { shape:ssBox, X=<t(1 0 .6)>, size=[1 1 .1 0] }";
        let mut o = options();
        o.domain = Some("domains/pick_place.pddl".into());
        o.goals = vec!["(on a \"b\")".into()];
        let imported = import_str(text, "x.g", &o).expect("imports");
        let table: toml::Table = toml::from_str(&imported.scenario).expect("toml");
        let doc = toml::Value::Table(table);
        assert_eq!(
            doc["task"]["domain"].as_str(),
            Some("domains/pick_place.pddl")
        );
        assert_eq!(doc["task"]["goal"][0].as_str(), Some("(on a \"b\")"));
        assert_eq!(doc["robot"].as_str(), Some(DEFAULT_ROBOT));
        assert_eq!(doc["graph"]["n_nodes"].as_integer(), Some(200));
        let lo = doc["graph"]["bounds_min"].as_array().expect("lo");
        assert!(close(lo[0].as_float().expect("x"), 0.2));
        assert!(close(lo[2].as_float().expect("z"), 0.67));
        o.goals.clear();
        let imported = import_str(text, "x.g", &o).expect("imports");
        let table: toml::Table = toml::from_str(&imported.scenario).expect("toml");
        assert!(!table.contains_key("task"));
        assert!(import_str(text, "x.g", &ImportOptions::new(" ")).is_err());
    }

    #[test]
    fn floating_objects_and_joints_are_reported() {
        let text = "table { shape:ssBox, X=<t(1 0 .6)>, size=[1 1 .1 0], contact }\n\
                    near { shape:ssBox, X=<t(1 0 .72)>, size=[.1 .1 .1 0], logical={object}, mass=2 }\n\
                    far { shape:sphere, X=<t(1 0 1.5)>, size=[.05], logical={is_object} }\n\
                    base { joint:transXYPhi, limits=[-1 1 -1 1 -3 3] }\n\
                    body (base) { shape:ssBox, Q=<t(0 0 .2)>, size=[.4 .4 .4 .05], contact }\n";
        let imported = import(text).expect("imports");
        let scene = &imported.scene;
        assert_eq!(scene.objects[0].on.as_deref(), Some("table"));
        assert!(close(
            scene.objects[0].world_from_object.translation.vector.z,
            0.7
        ));
        assert_eq!(scene.objects[1].on, None);
        assert!((scene.objects[1].size - Vector3::repeat(0.1)).norm() < 1e-12);
        assert!(close(
            scene.objects[1].world_from_object.translation.vector.z,
            1.5
        ));
        assert!(imported.notes.iter().any(|n| n.contains("transXYPhi")));
        assert!(imported.notes.iter().any(|n| {
            n.contains("'base' (line 4) has no shape") && n.contains("ignored attributes: limits")
        }));
        assert!(imported.scenario.contains("ignored rai attributes: mass"));
        assert!(
            imported
                .scenario
                .contains("0.02 m above the top of 'table'")
        );
    }

    #[test]
    fn drawer_and_knob_make_a_cabinet() {
        let text = "Frame knob { shape:ssBox, X=<T t(0.8 -0.1 0.45) d(0 0 -0.70 0.71)>, size=[.05 .05 .05 .02], logical={object, knob } }\n\
                    Frame drawer (knob) { shape:ssBox, Q=<T t(0.0 -0.28 0.0)>, size=[.5 .5 .1 .02], logical={ object, drawer } }\n";
        let imported = import(text).expect("imports");
        let cabinet = &imported.scene.cabinets[0];
        assert_eq!(cabinet.name, "cabinet");
        assert!(cabinet.parts.is_empty());
        let drawer = &cabinet.drawer;
        assert_eq!(drawer.name, "drawer");
        assert!((drawer.axis.into_inner() - Vector3::y()).norm() < 1e-12);
        assert!(close(drawer.travel, 0.5));
        let knob = drawer.world_from_knob(0.0).translation.vector;
        assert!((knob - Vector3::new(0.8, -0.1, 0.45)).norm() < 1e-9);
        let open = drawer.world_from_knob(0.5).translation.vector;
        assert!((open - Vector3::new(0.8, 0.4, 0.45)).norm() < 1e-9);
        assert!(import("d { shape:ssBox, size=[1 1 1 0], logical={drawer} }").is_err());
        assert!(import("k { shape:ssBox, size=[1 1 1 0], logical={knob} }").is_err());
        let err = import(
            "o { shape:ssBox, size=[.1 .1 .1 0], logical={object} }\n\
             deco (o) { shape:ssBox, size=[.1 .1 .1 0] }",
        )
        .expect_err("attached");
        assert_eq!(line_of(&err), Some(2));
    }

    #[test]
    fn numbers_and_strings_are_valid_toml() {
        assert_eq!(num(1.2500000000000002), "1.25");
        assert_eq!(num(-0.0), "0.0");
        assert_eq!(num(2.0), "2.0");
        assert_eq!(num(-1e-12), "0.0");
        assert_eq!(toml_string("a\"b\\c\u{1}"), "\"a\\\"b\\\\c\\u0001\"");
        assert_eq!(comment("x\ny"), "# x?y");
        let long = format!("- {}", "word ".repeat(40));
        let wrapped = comment(&long);
        assert!(wrapped.lines().count() > 1, "{wrapped}");
        assert!(
            wrapped.lines().all(|l| l.len() <= COMMENT_WIDTH),
            "{wrapped}"
        );
        assert!(
            wrapped.lines().skip(1).all(|l| l.starts_with("#   word")),
            "{wrapped}"
        );
        assert!(is_anonymous("_") && is_anonymous("_12"));
        assert!(!is_anonymous("_a") && !is_anonymous("a_1") && !is_anonymous("__"));
    }

    /// A small deterministic generator for garbage input.
    fn xorshift(state: &mut u64) -> u64 {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        *state
    }

    #[test]
    fn garbage_and_truncated_input_never_panics() {
        let sample = "#Edit w {ctrl_H=1}\nrame table0{ shape:ssBox, X=<T t(0.8 -0.35 0.74) d(0 0 -0.7 0.71)>, size=[2 0.5 0.1 .02], color=[0 1 0] fixed, contact, logical={  } }\n\
                      Frame tray (table0) {shape:ssBox, Q=<T t(0. 0 0.07)>, size=[.15 .15 .04 .02], color=[0 1 0] fixed, contact,logical={ table }}\n\
                      Frame _ (tray) {shape:ssBox, size=[.27  .27 .04 .02], color=[0 1 0] fixed, contact}\n\
                      Frame knob { shape:ssBox, X=<T t(0.8 -0.1 0.45)>, size=[.05 .05 .05 .02], color:[0. 0. 1.], logical={object, knob } }\n\
                      Frame drawer (knob) { shape:ssBox, Q=\"t(0.0 -0.28 0.0)\", size=[.5 .5 .1 .02] ,color:[0. 1. 0. 1.], logical={ object, drawer } }\n\
                      Frame c{ shape:sphere, X=[0.55 -0.2 0.86 1 0 0 0], size=[0.05], logical={ object } }\n\
                      Edit c { Q=<E(0 0 1)> }\n";
        assert!(import(sample).is_ok());
        for (cut, _) in sample.char_indices() {
            let _ = import(&sample[..cut]);
        }
        let alphabet: Vec<char> = "{}()[]<>=:,;\"'# \n\tabtdqEXQT_019.-+eé\u{0}"
            .chars()
            .collect();
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        for _ in 0..3000 {
            let len = (xorshift(&mut state) % 80) as usize;
            let text: String = (0..len)
                .map(|_| alphabet[(xorshift(&mut state) % alphabet.len() as u64) as usize])
                .collect();
            let _ = import(&text);
            // Garbage spliced into a valid file.
            let at = (xorshift(&mut state) as usize) % sample.len();
            if sample.is_char_boundary(at) {
                let spliced = format!("{}{}{}", &sample[..at], text, &sample[at..]);
                let _ = import(&spliced);
            }
        }
        let deep = "a ".to_string() + &"{b".repeat(10_000);
        assert!(import(&deep).is_err());
        let _ = parse_transform(&"t(".repeat(1000));
        let _ = parse_transform(&"1 ".repeat(1000));
    }
}
