//! Scenes: the static world of a mobile-manipulation task and its TOML file format.
//!
//! A [`Scene`] holds the things that never move (tables, walls, obstacles, trays and the static
//! parts of cabinets), the cabinets' prismatic drawers with their knobs, the movable objects and
//! named regions used to randomise object placements. The world frame has z up and the floor at
//! z = 0; lengths are metres and angles radians.
//!
//! Scenes are read from TOML with [`Scene::from_toml_str`] or [`Scene::load`]. The file is first
//! parsed into plain serde structures (unknown keys are errors), then validated into the types of
//! this module; every validation error names the offending element and field. The format is
//! described field by field in `SCENES.md` next to this crate's manifest.
//!
//! [`Scene::signature`] hashes the static world only, so caches built against the static
//! geometry (such as a reachability graph) can be keyed by it.

use std::collections::HashMap;
use std::fmt;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use serde::Deserialize;
use serde::de::{self, Deserializer, SeqAccess, Visitor};

use crate::geometry::{Shape, hash_isometry};

/// Slack, in metres, when checking that a point lies above a support's footprint.
const FOOTPRINT_SLACK: f64 = 1e-9;
/// Largest accepted difference, in metres, between an explicit z and the computed resting z.
const REST_TOLERANCE: f64 = 1e-4;

// ---------------------------------------------------------------------------------------------
// Scene model
// ---------------------------------------------------------------------------------------------

/// The world of a task: static bodies, trays, cabinets, movable objects and sampling regions.
///
/// Every thing in a scene has a name, unique across all kinds (bodies, trays, cabinets and their
/// parts, drawers and knobs, objects and regions).
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Scene name, from the file's top-level `name` key.
    pub name: String,
    /// Static boxes and cylinders: all `[[box]]` entries in file order, then all `[[cylinder]]`
    /// entries in file order.
    pub bodies: Vec<Body>,
    /// Trays (thin boxes with a flat top, used as place targets), in file order.
    pub trays: Vec<Tray>,
    /// Cabinets, each with static parts and one drawer, in file order.
    pub cabinets: Vec<Cabinet>,
    /// Movable objects at their initial poses, in file order.
    pub objects: Vec<Object>,
    /// Named regions for randomising object placements, in file order.
    pub regions: Vec<Region>,
}

/// What a static body is used for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum BodyKind {
    /// A support surface: objects, trays and regions may rest on its top.
    Table,
    /// A wall.
    Wall,
    /// Any other static obstacle.
    #[default]
    Obstacle,
}

impl BodyKind {
    /// The lower-case name used in scene files (`"table"`, `"wall"`, `"obstacle"`).
    pub fn as_str(self) -> &'static str {
        match self {
            BodyKind::Table => "table",
            BodyKind::Wall => "wall",
            BodyKind::Obstacle => "obstacle",
        }
    }
}

impl fmt::Display for BodyKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A static body of the world (a box or a z-axis cylinder from the file).
#[derive(Debug, Clone, PartialEq)]
pub struct Body {
    /// Unique name.
    pub name: String,
    /// What the body is used for.
    pub kind: BodyKind,
    /// Collision shape in the body frame.
    pub shape: Shape,
    /// Pose of the body frame (the shape's centre) in the world.
    pub world_from_body: Isometry3<f64>,
    /// Display colour.
    pub colour: Colour,
}

impl Body {
    /// Height of the body's top surface: the top of its world-frame bounding box.
    pub fn top(&self) -> f64 {
        shape_top(&self.shape, &self.world_from_body)
    }
}

/// Named colours accepted in scene files, with their RGB values (CSS definitions).
pub const NAMED_COLOURS: [(&str, [f64; 3]); 12] = [
    ("red", [1.0, 0.0, 0.0]),
    ("green", [0.0, 128.0 / 255.0, 0.0]),
    ("blue", [0.0, 0.0, 1.0]),
    ("yellow", [1.0, 1.0, 0.0]),
    ("orange", [1.0, 165.0 / 255.0, 0.0]),
    ("purple", [128.0 / 255.0, 0.0, 128.0 / 255.0]),
    ("grey", [128.0 / 255.0, 128.0 / 255.0, 128.0 / 255.0]),
    ("black", [0.0, 0.0, 0.0]),
    ("white", [1.0, 1.0, 1.0]),
    ("brown", [165.0 / 255.0, 42.0 / 255.0, 42.0 / 255.0]),
    ("cyan", [0.0, 1.0, 1.0]),
    ("magenta", [1.0, 0.0, 1.0]),
];

/// A display colour: RGB components in `[0, 1]`, plus the colour's name when it was given by
/// name.
#[derive(Debug, Clone, PartialEq)]
pub struct Colour {
    /// Canonical name (one of [`NAMED_COLOURS`]; `"gray"` is stored as `"grey"`), or `None` for
    /// colours given as hex or components.
    pub name: Option<String>,
    /// Red, green and blue in `[0, 1]`.
    pub rgb: [f64; 3],
}

impl Default for Colour {
    /// Grey.
    fn default() -> Self {
        Colour::named("grey").unwrap_or(Colour {
            name: None,
            rgb: [0.5; 3],
        })
    }
}

impl Colour {
    /// The named colour `name` (case-insensitive; `"gray"` is accepted for `"grey"`).
    pub fn named(name: &str) -> Option<Colour> {
        let lower = name.trim().to_ascii_lowercase();
        let canonical = if lower == "gray" {
            "grey"
        } else {
            lower.as_str()
        };
        NAMED_COLOURS
            .iter()
            .find(|(n, _)| *n == canonical)
            .map(|(n, rgb)| Colour {
                name: Some((*n).to_string()),
                rgb: *rgb,
            })
    }

    /// Parses a colour name or a `"#rrggbb"` hex string.
    pub fn parse(text: &str) -> Result<Colour, String> {
        let t = text.trim();
        if let Some(hex) = t.strip_prefix('#') {
            if hex.len() != 6 || !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
                return Err(format!("'{t}' is not a '#rrggbb' hex colour"));
            }
            let mut rgb = [0.0; 3];
            for (i, c) in rgb.iter_mut().enumerate() {
                let byte = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16)
                    .map_err(|e| format!("'{t}' is not a '#rrggbb' hex colour: {e}"))?;
                *c = f64::from(byte) / 255.0;
            }
            return Ok(Colour { name: None, rgb });
        }
        Colour::named(t).ok_or_else(|| {
            let names: Vec<&str> = NAMED_COLOURS.iter().map(|(n, _)| *n).collect();
            format!(
                "unknown colour '{t}'; use one of {}, a '#rrggbb' string or [r, g, b] in 0..1",
                names.join(", ")
            )
        })
    }

    /// A colour from components, each of which must be finite and within `[0, 1]`.
    pub fn from_rgb(rgb: [f64; 3]) -> Result<Colour, String> {
        if rgb.iter().all(|c| c.is_finite() && (0.0..=1.0).contains(c)) {
            Ok(Colour { name: None, rgb })
        } else {
            Err(format!(
                "colour components must be within [0, 1], got {rgb:?}"
            ))
        }
    }
}

/// A tray: a thin box with a flat top lying on a support, used as a place target.
#[derive(Debug, Clone, PartialEq)]
pub struct Tray {
    /// Unique name.
    pub name: String,
    /// Name of the table or tray the tray rests on, if any.
    pub on: Option<String>,
    /// Full edge lengths of the box along the tray's x, y and z axes.
    pub size: Vector3<f64>,
    /// Pose of the tray's centre in the world (a rotation about z only).
    pub world_from_tray: Isometry3<f64>,
    /// Display colour.
    pub colour: Colour,
}

impl Tray {
    /// Height of the top surface: centre z plus half the thickness.
    pub fn top(&self) -> f64 {
        self.world_from_tray.translation.vector.z + 0.5 * self.size.z
    }

    /// The tray's box shape.
    pub fn shape(&self) -> Shape {
        Shape::Box {
            half_extents: 0.5 * self.size,
        }
    }
}

/// A cabinet: static parts (carcass panels, steps, ...) and one prismatic drawer.
#[derive(Debug, Clone, PartialEq)]
pub struct Cabinet {
    /// Unique name.
    pub name: String,
    /// Static boxes of the cabinet.
    pub parts: Vec<Body>,
    /// The drawer.
    pub drawer: Drawer,
}

/// Thickness of a drawer's bottom and walls, metres: a drawer is an open box this thick inside
/// its outer box ([`Drawer::parts`]).
pub const DRAWER_WALL: f64 = 0.015;

/// A drawer that slides along a fixed world direction.
#[derive(Debug, Clone, PartialEq)]
pub struct Drawer {
    /// Unique name.
    pub name: String,
    /// Full edge lengths of the drawer's outer box in the drawer frame.
    pub size: Vector3<f64>,
    /// Pose of the drawer's centre in the world when closed.
    pub world_from_closed: Isometry3<f64>,
    /// World direction in which the drawer opens.
    pub axis: Unit<Vector3<f64>>,
    /// Largest opening, metres (`>= 0`).
    pub travel: f64,
    /// Initial opening, metres, within `[0, travel]` (0 = closed).
    pub opening: f64,
    /// Display colour.
    pub colour: Colour,
    /// The knob used to pull the drawer.
    pub knob: Knob,
}

impl Drawer {
    /// `opening` clamped to `[0, travel]`; NaN counts as closed.
    pub fn clamp_opening(&self, opening: f64) -> f64 {
        let travel = self.travel.max(0.0);
        if opening.is_nan() {
            0.0
        } else {
            opening.max(0.0).min(travel)
        }
    }

    /// Pose of the drawer's centre at `opening` (clamped to `[0, travel]`).
    pub fn world_from_drawer(&self, opening: f64) -> Isometry3<f64> {
        let shift = self.axis.into_inner() * self.clamp_opening(opening);
        Isometry3::from_parts(Translation3::from(shift), UnitQuaternion::identity())
            * self.world_from_closed
    }

    /// Pose of the knob's centre at `opening` (clamped to `[0, travel]`).
    pub fn world_from_knob(&self, opening: f64) -> Isometry3<f64> {
        self.world_from_drawer(opening) * self.knob.drawer_from_knob
    }

    /// The drawer as an open box at `opening` (clamped to `[0, travel]`): its bottom and four
    /// walls, each [`DRAWER_WALL`] thick inside the outer box, named `<drawer> bottom`,
    /// `<drawer> +x wall`, `-x wall`, `+y wall`, `-y wall` (drawer-frame sides), so objects can
    /// lie inside it. The knob is not included ([`Drawer::world_from_knob`]).
    pub fn parts(&self, opening: f64) -> Vec<StaticBody> {
        let pose = self.world_from_drawer(opening);
        let h = 0.5 * self.size;
        let t = 0.5 * DRAWER_WALL;
        let boxed = |name: &str, half: Vector3<f64>, at: Vector3<f64>| StaticBody {
            name: format!("{} {name}", self.name),
            shape: Shape::Box { half_extents: half },
            world_from_body: pose
                * Isometry3::from_parts(Translation3::from(at), UnitQuaternion::identity()),
        };
        vec![
            boxed(
                "bottom",
                Vector3::new(h.x, h.y, t),
                Vector3::new(0.0, 0.0, -h.z + t),
            ),
            boxed(
                "+x wall",
                Vector3::new(t, h.y, h.z),
                Vector3::new(h.x - t, 0.0, 0.0),
            ),
            boxed(
                "-x wall",
                Vector3::new(t, h.y, h.z),
                Vector3::new(-h.x + t, 0.0, 0.0),
            ),
            boxed(
                "+y wall",
                Vector3::new(h.x - DRAWER_WALL, t, h.z),
                Vector3::new(0.0, h.y - t, 0.0),
            ),
            boxed(
                "-y wall",
                Vector3::new(h.x - DRAWER_WALL, t, h.z),
                Vector3::new(0.0, -h.y + t, 0.0),
            ),
        ]
    }

    /// The knob's box at `opening`.
    pub fn knob_body(&self, opening: f64) -> StaticBody {
        StaticBody {
            name: self.knob.name.clone(),
            shape: Shape::Box {
                half_extents: 0.5 * self.knob.size,
            },
            world_from_body: self.world_from_knob(opening),
        }
    }

    /// Inner height of the drawer (from the top of its bottom to its rim), metres.
    pub fn inner_height(&self) -> f64 {
        self.size.z - DRAWER_WALL
    }

    /// The drawer box and the knob box at `opening` (clamped to `[0, travel]`), in this order.
    pub fn bodies(&self, opening: f64) -> Vec<StaticBody> {
        vec![
            StaticBody {
                name: self.name.clone(),
                shape: Shape::Box {
                    half_extents: 0.5 * self.size,
                },
                world_from_body: self.world_from_drawer(opening),
            },
            StaticBody {
                name: self.knob.name.clone(),
                shape: Shape::Box {
                    half_extents: 0.5 * self.knob.size,
                },
                world_from_body: self.world_from_knob(opening),
            },
        ]
    }
}

/// The knob of a drawer, rigidly attached to it.
#[derive(Debug, Clone, PartialEq)]
pub struct Knob {
    /// Unique name.
    pub name: String,
    /// Full edge lengths of the knob's box.
    pub size: Vector3<f64>,
    /// Pose of the knob's centre in the drawer frame.
    pub drawer_from_knob: Isometry3<f64>,
    /// Display colour.
    pub colour: Colour,
}

/// A movable box-shaped object at its initial pose.
#[derive(Debug, Clone, PartialEq)]
pub struct Object {
    /// Unique name.
    pub name: String,
    /// Full edge lengths along the object's x, y and z axes.
    pub size: Vector3<f64>,
    /// Pose of the object's centre in the world.
    pub world_from_object: Isometry3<f64>,
    /// Display colour.
    pub colour: Colour,
    /// Name of the table or tray the object initially rests on, if any.
    pub on: Option<String>,
}

impl Object {
    /// The object's box shape.
    pub fn shape(&self) -> Shape {
        Shape::Box {
            half_extents: 0.5 * self.size,
        }
    }
}

/// A named world-frame box in which an object's centre is sampled, with an optional yaw range.
#[derive(Debug, Clone, PartialEq)]
pub struct Region {
    /// Unique name.
    pub name: String,
    /// The table or tray the region lies on. When set, a sampled object is meant to rest on this
    /// support at the sampled x and y; when the file gives only x and y bounds, `min.z` and
    /// `max.z` both equal the support's top.
    pub on: Option<String>,
    /// Lower corner (world frame).
    pub min: Point3<f64>,
    /// Upper corner (world frame), component-wise `>= min`.
    pub max: Point3<f64>,
    /// Yaw range `[lo, hi]` (radians, `lo <= hi`) sampled for the object, if any.
    pub yaw: Option<[f64; 2]>,
}

impl Region {
    /// Whether `p` lies inside the region's box (bounds included).
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        (0..3).all(|i| self.min[i] <= p[i] && p[i] <= self.max[i])
    }
}

/// A shape at a fixed world pose, as handed to collision checking.
#[derive(Debug, Clone, PartialEq)]
pub struct StaticBody {
    /// Name of the scene element the body comes from.
    pub name: String,
    /// Collision shape in the body frame.
    pub shape: Shape,
    /// Pose of the body frame in the world.
    pub world_from_body: Isometry3<f64>,
}

/// A reference to any named element of a scene, as returned by [`Scene::find`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NamedThing<'a> {
    /// A static box or cylinder.
    Body(&'a Body),
    /// A tray.
    Tray(&'a Tray),
    /// A cabinet.
    Cabinet(&'a Cabinet),
    /// A static part of a cabinet.
    CabinetPart {
        /// The cabinet owning the part.
        cabinet: &'a Cabinet,
        /// The part.
        part: &'a Body,
    },
    /// A cabinet's drawer.
    Drawer {
        /// The cabinet owning the drawer.
        cabinet: &'a Cabinet,
        /// The drawer.
        drawer: &'a Drawer,
    },
    /// A drawer's knob.
    Knob {
        /// The cabinet owning the drawer.
        cabinet: &'a Cabinet,
        /// The drawer carrying the knob.
        drawer: &'a Drawer,
        /// The knob.
        knob: &'a Knob,
    },
    /// A movable object.
    Object(&'a Object),
    /// A sampling region.
    Region(&'a Region),
}

impl NamedThing<'_> {
    /// The element's name.
    pub fn name(&self) -> &str {
        match self {
            NamedThing::Body(b) => &b.name,
            NamedThing::Tray(t) => &t.name,
            NamedThing::Cabinet(c) => &c.name,
            NamedThing::CabinetPart { part, .. } => &part.name,
            NamedThing::Drawer { drawer, .. } => &drawer.name,
            NamedThing::Knob { knob, .. } => &knob.name,
            NamedThing::Object(o) => &o.name,
            NamedThing::Region(r) => &r.name,
        }
    }
}

/// Errors from reading or validating a scene.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SceneError {
    /// The scene file could not be read.
    #[error("cannot read scene file {}: {source}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The text is not valid TOML or does not match the scene schema (unknown key, wrong type,
    /// missing field).
    #[error("{origin}{}: {message}", location(.line, .column))]
    Parse {
        /// Name of the file or text being parsed.
        origin: String,
        /// 1-based line of the error, when known.
        line: Option<usize>,
        /// 1-based column (in characters) of the error, when known.
        column: Option<usize>,
        /// What went wrong.
        message: String,
    },
    /// The file is well formed but a value is not acceptable.
    #[error("{origin}: {element}: {message}")]
    Invalid {
        /// Name of the file or text being parsed.
        origin: String,
        /// The offending element and field, e.g. `box 'table_2'.size` or `tray 'tray_red'.on`.
        element: String,
        /// What is wrong with it.
        message: String,
    },
}

fn location(line: &Option<usize>, column: &Option<usize>) -> String {
    match (line, column) {
        (Some(l), Some(c)) => format!(":{l}:{c}"),
        (Some(l), None) => format!(":{l}"),
        _ => String::new(),
    }
}

impl Scene {
    /// Parses and validates a scene from TOML text; `origin` names the text (usually its file)
    /// in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Scene, SceneError> {
        let raw: RawScene = toml::from_str(text).map_err(|e| {
            let (line, column) = match e.span() {
                Some(span) => {
                    let (l, c) = line_column(text, span.start);
                    (Some(l), Some(c))
                }
                None => (None, None),
            };
            SceneError::Parse {
                origin: origin.to_string(),
                line,
                column,
                message: e.message().trim().to_string(),
            }
        })?;
        build(raw, origin)
    }

    /// Reads, parses and validates the scene file at `path`.
    pub fn load(path: &Path) -> Result<Scene, SceneError> {
        let text = std::fs::read_to_string(path).map_err(|source| SceneError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Scene::from_toml_str(&text, &path.display().to_string())
    }

    /// Everything that never moves: the bodies, then the trays (as boxes), then the cabinets'
    /// static parts. Drawers, knobs and objects are not included.
    pub fn static_bodies(&self) -> Vec<StaticBody> {
        let mut out = Vec::with_capacity(
            self.bodies.len()
                + self.trays.len()
                + self.cabinets.iter().map(|c| c.parts.len()).sum::<usize>(),
        );
        out.extend(self.bodies.iter().map(static_of_body));
        out.extend(self.trays.iter().map(|t| StaticBody {
            name: t.name.clone(),
            shape: t.shape(),
            world_from_body: t.world_from_tray,
        }));
        for cabinet in &self.cabinets {
            out.extend(cabinet.parts.iter().map(static_of_body));
        }
        out
    }

    /// The drawer box and its knob at `opening` (clamped to `[0, travel]`); see
    /// [`Drawer::bodies`].
    pub fn drawer_bodies(&self, drawer: &Drawer, opening: f64) -> Vec<StaticBody> {
        drawer.bodies(opening)
    }

    /// Blake3 hash of the static world (see [`Scene::hash_static_into`]).
    pub fn signature(&self) -> [u8; 32] {
        let mut hasher = blake3::Hasher::new();
        self.hash_static_into(&mut hasher);
        *hasher.finalize().as_bytes()
    }

    /// Feeds a canonical encoding of the static world into `hasher`: the bodies of
    /// [`Scene::static_bodies`] in order, each with its name, shape and pose. Colours, kinds,
    /// drawers, objects, regions and the scene name are not part of it.
    pub fn hash_static_into(&self, hasher: &mut blake3::Hasher) {
        hasher.update(b"r-lgp scene static world v1\0");
        let bodies = self.static_bodies();
        hasher.update(&(bodies.len() as u64).to_le_bytes());
        for body in &bodies {
            hasher.update(&(body.name.len() as u64).to_le_bytes());
            hasher.update(body.name.as_bytes());
            body.shape.hash_into(hasher);
            hash_isometry(hasher, &body.world_from_body);
        }
    }

    /// Looks up any named element.
    pub fn find(&self, name: &str) -> Option<NamedThing<'_>> {
        if let Some(b) = self.bodies.iter().find(|b| b.name == name) {
            return Some(NamedThing::Body(b));
        }
        if let Some(t) = self.trays.iter().find(|t| t.name == name) {
            return Some(NamedThing::Tray(t));
        }
        for cabinet in &self.cabinets {
            if cabinet.name == name {
                return Some(NamedThing::Cabinet(cabinet));
            }
            if let Some(part) = cabinet.parts.iter().find(|p| p.name == name) {
                return Some(NamedThing::CabinetPart { cabinet, part });
            }
            let drawer = &cabinet.drawer;
            if drawer.name == name {
                return Some(NamedThing::Drawer { cabinet, drawer });
            }
            if drawer.knob.name == name {
                return Some(NamedThing::Knob {
                    cabinet,
                    drawer,
                    knob: &drawer.knob,
                });
            }
        }
        if let Some(o) = self.objects.iter().find(|o| o.name == name) {
            return Some(NamedThing::Object(o));
        }
        self.regions
            .iter()
            .find(|r| r.name == name)
            .map(NamedThing::Region)
    }

    /// Top surface height of the table (a body or cabinet part of kind table) or tray `name`;
    /// `None` for anything else.
    pub fn support_top(&self, name: &str) -> Option<f64> {
        match self.find(name)? {
            NamedThing::Body(b) | NamedThing::CabinetPart { part: b, .. }
                if b.kind == BodyKind::Table =>
            {
                Some(b.top())
            }
            NamedThing::Tray(t) => Some(t.top()),
            _ => None,
        }
    }
}

fn static_of_body(b: &Body) -> StaticBody {
    StaticBody {
        name: b.name.clone(),
        shape: b.shape.clone(),
        world_from_body: b.world_from_body,
    }
}

/// Half of the world-frame vertical extent of a box with `half_extents` rotated by `rotation`.
fn vertical_half_extent(rotation: &UnitQuaternion<f64>, half_extents: &Vector3<f64>) -> f64 {
    let r = rotation.to_rotation_matrix();
    (0..3).map(|i| r[(2, i)].abs() * half_extents[i]).sum()
}

/// Top of the world-frame bounding box of `shape` at `pose`.
fn shape_top(shape: &Shape, pose: &Isometry3<f64>) -> f64 {
    let (centre, half) = shape.local_aabb();
    (pose * centre).z + vertical_half_extent(&pose.rotation, &half)
}

/// Whether the world point `(x, y)` lies above the footprint of `shape` at `pose`.
fn shape_covers(shape: &Shape, pose: &Isometry3<f64>, x: f64, y: f64) -> bool {
    let p = pose.inverse_transform_point(&Point3::new(x, y, pose.translation.vector.z));
    match shape {
        Shape::Cylinder { radius, .. } => p.x.hypot(p.y) <= radius + FOOTPRINT_SLACK,
        _ => {
            let (c, half) = shape.local_aabb();
            (p.x - c.x).abs() <= half.x + FOOTPRINT_SLACK
                && (p.y - c.y).abs() <= half.y + FOOTPRINT_SLACK
        }
    }
}

/// 1-based line and column (in characters) of byte offset `offset` in `text`.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let bytes = text.as_bytes();
    let prefix = &bytes[..offset.min(bytes.len())];
    let line = prefix.iter().filter(|&&b| b == b'\n').count() + 1;
    let line_start = prefix
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |i| i + 1);
    let column = String::from_utf8_lossy(&prefix[line_start..])
        .chars()
        .count()
        + 1;
    (line, column)
}

// ---------------------------------------------------------------------------------------------
// File format (raw serde structures)
// ---------------------------------------------------------------------------------------------

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScene {
    name: String,
    #[serde(default, rename = "box")]
    boxes: Vec<RawBox>,
    #[serde(default, rename = "cylinder")]
    cylinders: Vec<RawCylinder>,
    #[serde(default, rename = "tray")]
    trays: Vec<RawTray>,
    #[serde(default, rename = "cabinet")]
    cabinets: Vec<RawCabinet>,
    #[serde(default, rename = "object")]
    objects: Vec<RawObject>,
    #[serde(default, rename = "region")]
    regions: Vec<RawRegion>,
}

#[derive(Debug, Clone, Copy, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
enum RawKind {
    Table,
    Wall,
    #[default]
    Obstacle,
}

impl From<RawKind> for BodyKind {
    fn from(k: RawKind) -> Self {
        match k {
            RawKind::Table => BodyKind::Table,
            RawKind::Wall => BodyKind::Wall,
            RawKind::Obstacle => BodyKind::Obstacle,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBox {
    name: String,
    #[serde(default)]
    kind: RawKind,
    size: [f64; 3],
    position: [f64; 3],
    yaw: Option<f64>,
    rpy: Option<[f64; 3]>,
    #[serde(alias = "color")]
    colour: Option<RawColour>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCylinder {
    name: String,
    #[serde(default)]
    kind: RawKind,
    radius: f64,
    height: f64,
    position: [f64; 3],
    yaw: Option<f64>,
    rpy: Option<[f64; 3]>,
    #[serde(alias = "color")]
    colour: Option<RawColour>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTray {
    name: String,
    on: Option<String>,
    size: [f64; 3],
    position: Vec<f64>,
    yaw: Option<f64>,
    #[serde(alias = "color")]
    colour: Option<RawColour>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCabinet {
    name: String,
    #[serde(default, rename = "part")]
    parts: Vec<RawBox>,
    drawer: RawDrawer,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDrawer {
    name: String,
    size: [f64; 3],
    position: [f64; 3],
    yaw: Option<f64>,
    rpy: Option<[f64; 3]>,
    open_direction: [f64; 3],
    travel: f64,
    #[serde(default)]
    opening: f64,
    #[serde(alias = "color")]
    colour: Option<RawColour>,
    knob: RawKnob,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawKnob {
    name: String,
    size: [f64; 3],
    offset: [f64; 3],
    #[serde(alias = "color")]
    colour: Option<RawColour>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawObject {
    name: String,
    size: [f64; 3],
    on: Option<String>,
    position: Vec<f64>,
    yaw: Option<f64>,
    rpy: Option<[f64; 3]>,
    #[serde(alias = "color")]
    colour: Option<RawColour>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRegion {
    name: String,
    on: Option<String>,
    min: Vec<f64>,
    max: Vec<f64>,
    yaw: Option<[f64; 2]>,
}

/// A colour as written: a name or hex string, or a list of components.
#[derive(Debug)]
enum RawColour {
    Text(String),
    Components(Vec<f64>),
}

impl<'de> Deserialize<'de> for RawColour {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct ColourVisitor;
        impl<'de> Visitor<'de> for ColourVisitor {
            type Value = RawColour;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(
                    "a colour name, a \"#rrggbb\" string or [r, g, b] with components in 0..1",
                )
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<RawColour, E> {
                Ok(RawColour::Text(v.to_string()))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<RawColour, A::Error> {
                let mut values = Vec::new();
                while let Some(v) = seq.next_element::<f64>()? {
                    values.push(v);
                }
                Ok(RawColour::Components(values))
            }
        }
        deserializer.deserialize_any(ColourVisitor)
    }
}

// ---------------------------------------------------------------------------------------------
// Validation
// ---------------------------------------------------------------------------------------------

/// Label of the `index`-th element of kind `kind`: `kind 'name'`, or `kind #n` when unnamed.
fn label(kind: &str, index: usize, name: &str) -> String {
    if name.trim().is_empty() {
        format!("{kind} #{}", index + 1)
    } else {
        format!("{kind} '{name}'")
    }
}

struct Ctx<'a> {
    origin: &'a str,
}

impl Ctx<'_> {
    fn invalid(&self, element: String, message: String) -> SceneError {
        SceneError::Invalid {
            origin: self.origin.to_string(),
            element,
            message,
        }
    }

    fn finite(&self, el: &str, field: &str, values: &[f64]) -> Result<(), SceneError> {
        match values.iter().position(|v| !v.is_finite()) {
            None => Ok(()),
            Some(i) => {
                let message = if values.len() == 1 {
                    format!("{} is not a finite number", values[i])
                } else {
                    format!(
                        "component {} is {}; all numbers must be finite",
                        i + 1,
                        values[i]
                    )
                };
                Err(self.invalid(format!("{el}.{field}"), message))
            }
        }
    }

    fn vector(&self, el: &str, field: &str, v: [f64; 3]) -> Result<Vector3<f64>, SceneError> {
        self.finite(el, field, &v)?;
        Ok(Vector3::from(v))
    }

    fn positive(&self, el: &str, field: &str, v: f64) -> Result<f64, SceneError> {
        self.finite(el, field, &[v])?;
        if v > 0.0 {
            Ok(v)
        } else {
            Err(self.invalid(
                format!("{el}.{field}"),
                format!("must be positive, got {v}"),
            ))
        }
    }

    fn size(&self, el: &str, v: [f64; 3]) -> Result<Vector3<f64>, SceneError> {
        self.finite(el, "size", &v)?;
        if v.iter().all(|&c| c > 0.0) {
            Ok(Vector3::from(v))
        } else {
            Err(self.invalid(
                format!("{el}.size"),
                format!("all edge lengths must be positive, got {v:?}"),
            ))
        }
    }

    fn rotation(
        &self,
        el: &str,
        yaw: Option<f64>,
        rpy: Option<[f64; 3]>,
    ) -> Result<UnitQuaternion<f64>, SceneError> {
        match (yaw, rpy) {
            (Some(_), Some(_)) => Err(self.invalid(
                format!("{el}.rpy"),
                "yaw and rpy are both given; give one of them".to_string(),
            )),
            (Some(y), None) => {
                self.finite(el, "yaw", &[y])?;
                Ok(UnitQuaternion::from_euler_angles(0.0, 0.0, y))
            }
            (None, Some([r, p, y])) => {
                self.finite(el, "rpy", &[r, p, y])?;
                Ok(UnitQuaternion::from_euler_angles(r, p, y))
            }
            (None, None) => Ok(UnitQuaternion::identity()),
        }
    }

    fn colour(&self, el: &str, raw: Option<RawColour>) -> Result<Colour, SceneError> {
        let element = || format!("{el}.colour");
        match raw {
            None => Ok(Colour::default()),
            Some(RawColour::Text(t)) => Colour::parse(&t).map_err(|m| self.invalid(element(), m)),
            Some(RawColour::Components(c)) => {
                let rgb: [f64; 3] = c.as_slice().try_into().map_err(|_| {
                    self.invalid(
                        element(),
                        format!("expected [r, g, b], got {} components", c.len()),
                    )
                })?;
                Colour::from_rgb(rgb).map_err(|m| self.invalid(element(), m))
            }
        }
    }

    /// A position with an optional z: `[x, y, z]`, or `[x, y]` when `z_optional`.
    fn position(
        &self,
        el: &str,
        field: &str,
        values: &[f64],
        z_optional: bool,
    ) -> Result<(f64, f64, Option<f64>), SceneError> {
        self.finite(el, field, values)?;
        match *values {
            [x, y, z] => Ok((x, y, Some(z))),
            [x, y] if z_optional => Ok((x, y, None)),
            _ => {
                let expected = if z_optional {
                    "[x, y] or [x, y, z]"
                } else {
                    "[x, y, z] (only an element with `on` may omit z)"
                };
                Err(self.invalid(
                    format!("{el}.{field}"),
                    format!("expected {expected}, got {} components", values.len()),
                ))
            }
        }
    }
}

/// Everything that can carry other things.
#[derive(Clone, Copy)]
enum Support<'s> {
    Table(&'s Body),
    Tray(&'s Tray),
}

impl Support<'_> {
    fn top(&self) -> f64 {
        match self {
            Support::Table(b) => b.top(),
            Support::Tray(t) => t.top(),
        }
    }

    fn covers(&self, x: f64, y: f64) -> bool {
        match self {
            Support::Table(b) => shape_covers(&b.shape, &b.world_from_body, x, y),
            Support::Tray(t) => shape_covers(&t.shape(), &t.world_from_tray, x, y),
        }
    }

    fn describe(&self) -> String {
        match self {
            Support::Table(b) => format!("table '{}'", b.name),
            Support::Tray(t) => format!("tray '{}'", t.name),
        }
    }
}

#[derive(Debug)]
struct NameEntry {
    label: String,
    is_tray: bool,
}

/// Every name in the file, mapped to the element that uses it.
#[derive(Debug, Default)]
struct Names {
    entries: HashMap<String, NameEntry>,
}

impl Names {
    fn claim(
        &mut self,
        cx: &Ctx<'_>,
        label: &str,
        name: &str,
        is_tray: bool,
    ) -> Result<(), SceneError> {
        if name.trim().is_empty() {
            return Err(cx.invalid(
                format!("{label}.name"),
                "name must not be empty".to_string(),
            ));
        }
        if let Some(previous) = self.entries.get(name) {
            return Err(cx.invalid(
                format!("{label}.name"),
                format!(
                    "duplicate name '{name}', already used by {}",
                    previous.label
                ),
            ));
        }
        self.entries.insert(
            name.to_string(),
            NameEntry {
                label: label.to_string(),
                is_tray,
            },
        );
        Ok(())
    }

    /// Claims every name in file-section order so that lookups can tell "missing" from "not yet
    /// declared".
    fn collect(cx: &Ctx<'_>, raw: &RawScene) -> Result<Names, SceneError> {
        let mut names = Names::default();
        for (i, b) in raw.boxes.iter().enumerate() {
            names.claim(cx, &label("box", i, &b.name), &b.name, false)?;
        }
        for (i, c) in raw.cylinders.iter().enumerate() {
            names.claim(cx, &label("cylinder", i, &c.name), &c.name, false)?;
        }
        for (i, t) in raw.trays.iter().enumerate() {
            names.claim(cx, &label("tray", i, &t.name), &t.name, true)?;
        }
        for (i, c) in raw.cabinets.iter().enumerate() {
            let el = label("cabinet", i, &c.name);
            names.claim(cx, &el, &c.name, false)?;
            for (j, p) in c.parts.iter().enumerate() {
                names.claim(
                    cx,
                    &format!("{el}.{}", label("part", j, &p.name)),
                    &p.name,
                    false,
                )?;
            }
            let d = &c.drawer;
            let el_d = format!("{el}.{}", label("drawer", 0, &d.name));
            names.claim(cx, &el_d, &d.name, false)?;
            let k = &d.knob;
            names.claim(
                cx,
                &format!("{el_d}.{}", label("knob", 0, &k.name)),
                &k.name,
                false,
            )?;
        }
        for (i, o) in raw.objects.iter().enumerate() {
            names.claim(cx, &label("object", i, &o.name), &o.name, false)?;
        }
        for (i, r) in raw.regions.iter().enumerate() {
            names.claim(cx, &label("region", i, &r.name), &r.name, false)?;
        }
        Ok(names)
    }
}

/// The scene under construction, used to resolve `on` references.
struct Partial<'s> {
    bodies: &'s [Body],
    cabinets: &'s [Cabinet],
    trays: &'s [Tray],
    names: &'s Names,
}

impl<'s> Partial<'s> {
    fn support(&self, cx: &Ctx<'_>, el: &str, target: &str) -> Result<Support<'s>, SceneError> {
        let element = format!("{el}.on");
        let body = self
            .bodies
            .iter()
            .chain(self.cabinets.iter().flat_map(|c| c.parts.iter()))
            .find(|b| b.name == target);
        if let Some(b) = body {
            return if b.kind == BodyKind::Table {
                Ok(Support::Table(b))
            } else {
                Err(cx.invalid(
                    element,
                    format!("'{target}' is a {} body, not a table or tray", b.kind),
                ))
            };
        }
        if let Some(t) = self.trays.iter().find(|t| t.name == target) {
            return Ok(Support::Tray(t));
        }
        let message = match self.names.entries.get(target) {
            Some(entry) if entry.is_tray => {
                format!("tray '{target}' must be declared before the trays resting on it")
            }
            Some(entry) => format!("{} is not a table or tray", entry.label),
            None => format!("there is no table or tray named '{target}'"),
        };
        Err(cx.invalid(element, message))
    }
}

/// Resolves the position of an element with an optional support: the z of something resting on
/// `support` with vertical half extent `half_height`, checked against an explicit z.
fn resting_position(
    cx: &Ctx<'_>,
    el: &str,
    support: Option<Support<'_>>,
    (x, y, z): (f64, f64, Option<f64>),
    half_height: f64,
) -> Result<Vector3<f64>, SceneError> {
    let Some(support) = support else {
        // Without a support the position was required to have three components.
        return Ok(Vector3::new(x, y, z.unwrap_or(0.0)));
    };
    if !support.covers(x, y) {
        return Err(cx.invalid(
            format!("{el}.position"),
            format!("({x}, {y}) is not above {}", support.describe()),
        ));
    }
    let rest = support.top() + half_height;
    if let Some(z) = z
        && (z - rest).abs() > REST_TOLERANCE
    {
        return Err(cx.invalid(
            format!("{el}.position"),
            format!(
                "z = {z} does not rest on {} (resting z is {rest}); omit z to compute it",
                support.describe()
            ),
        ));
    }
    Ok(Vector3::new(x, y, rest))
}

fn build_box(cx: &Ctx<'_>, el: &str, raw: RawBox) -> Result<Body, SceneError> {
    let size = cx.size(el, raw.size)?;
    let position = cx.vector(el, "position", raw.position)?;
    let rotation = cx.rotation(el, raw.yaw, raw.rpy)?;
    let colour = cx.colour(el, raw.colour)?;
    Ok(Body {
        name: raw.name,
        kind: raw.kind.into(),
        shape: Shape::Box {
            half_extents: 0.5 * size,
        },
        world_from_body: Isometry3::from_parts(Translation3::from(position), rotation),
        colour,
    })
}

fn build_cylinder(cx: &Ctx<'_>, el: &str, raw: RawCylinder) -> Result<Body, SceneError> {
    let radius = cx.positive(el, "radius", raw.radius)?;
    let height = cx.positive(el, "height", raw.height)?;
    let position = cx.vector(el, "position", raw.position)?;
    let rotation = cx.rotation(el, raw.yaw, raw.rpy)?;
    let colour = cx.colour(el, raw.colour)?;
    Ok(Body {
        name: raw.name,
        kind: raw.kind.into(),
        shape: Shape::Cylinder {
            radius,
            half_length: 0.5 * height,
        },
        world_from_body: Isometry3::from_parts(Translation3::from(position), rotation),
        colour,
    })
}

fn build_cabinet(cx: &Ctx<'_>, el: &str, raw: RawCabinet) -> Result<Cabinet, SceneError> {
    let mut parts = Vec::with_capacity(raw.parts.len());
    for (j, p) in raw.parts.into_iter().enumerate() {
        let el_p = format!("{el}.{}", label("part", j, &p.name));
        parts.push(build_box(cx, &el_p, p)?);
    }
    let d = raw.drawer;
    let el_d = format!("{el}.{}", label("drawer", 0, &d.name));
    let size = cx.size(&el_d, d.size)?;
    let position = cx.vector(&el_d, "position", d.position)?;
    let rotation = cx.rotation(&el_d, d.yaw, d.rpy)?;
    let direction = cx.vector(&el_d, "open_direction", d.open_direction)?;
    let Some(axis) = Unit::try_new(direction, 1e-9) else {
        return Err(cx.invalid(
            format!("{el_d}.open_direction"),
            format!("must be a non-zero vector, got {:?}", d.open_direction),
        ));
    };
    cx.finite(&el_d, "travel", &[d.travel])?;
    if d.travel < 0.0 {
        return Err(cx.invalid(
            format!("{el_d}.travel"),
            format!("must be >= 0, got {}", d.travel),
        ));
    }
    cx.finite(&el_d, "opening", &[d.opening])?;
    if !(0.0..=d.travel).contains(&d.opening) {
        return Err(cx.invalid(
            format!("{el_d}.opening"),
            format!("{} is outside [0, travel = {}]", d.opening, d.travel),
        ));
    }
    let colour = cx.colour(&el_d, d.colour)?;
    let k = d.knob;
    let el_k = format!("{el_d}.{}", label("knob", 0, &k.name));
    let knob = Knob {
        size: cx.size(&el_k, k.size)?,
        drawer_from_knob: Isometry3::from_parts(
            Translation3::from(cx.vector(&el_k, "offset", k.offset)?),
            UnitQuaternion::identity(),
        ),
        colour: cx.colour(&el_k, k.colour)?,
        name: k.name,
    };
    Ok(Cabinet {
        name: raw.name,
        parts,
        drawer: Drawer {
            name: d.name,
            size,
            world_from_closed: Isometry3::from_parts(Translation3::from(position), rotation),
            axis,
            travel: d.travel,
            opening: d.opening,
            colour,
            knob,
        },
    })
}

fn build_tray(
    cx: &Ctx<'_>,
    el: &str,
    raw: RawTray,
    world: &Partial<'_>,
) -> Result<Tray, SceneError> {
    let size = cx.size(el, raw.size)?;
    let support = raw
        .on
        .as_deref()
        .map(|on| world.support(cx, el, on))
        .transpose()?;
    let xyz = cx.position(el, "position", &raw.position, support.is_some())?;
    let rotation = cx.rotation(el, raw.yaw, None)?;
    let position = resting_position(cx, el, support, xyz, 0.5 * size.z)?;
    let colour = cx.colour(el, raw.colour)?;
    Ok(Tray {
        name: raw.name,
        on: raw.on,
        size,
        world_from_tray: Isometry3::from_parts(Translation3::from(position), rotation),
        colour,
    })
}

fn build_object(
    cx: &Ctx<'_>,
    el: &str,
    raw: RawObject,
    world: &Partial<'_>,
) -> Result<Object, SceneError> {
    let size = cx.size(el, raw.size)?;
    let support = raw
        .on
        .as_deref()
        .map(|on| world.support(cx, el, on))
        .transpose()?;
    let xyz = cx.position(el, "position", &raw.position, support.is_some())?;
    let rotation = cx.rotation(el, raw.yaw, raw.rpy)?;
    let half_height = vertical_half_extent(&rotation, &(0.5 * size));
    let position = resting_position(cx, el, support, xyz, half_height)?;
    let colour = cx.colour(el, raw.colour)?;
    Ok(Object {
        name: raw.name,
        size,
        world_from_object: Isometry3::from_parts(Translation3::from(position), rotation),
        colour,
        on: raw.on,
    })
}

fn build_region(
    cx: &Ctx<'_>,
    el: &str,
    raw: RawRegion,
    world: &Partial<'_>,
) -> Result<Region, SceneError> {
    let support = raw
        .on
        .as_deref()
        .map(|on| world.support(cx, el, on))
        .transpose()?;
    let lo = cx.position(el, "min", &raw.min, support.is_some())?;
    let hi = cx.position(el, "max", &raw.max, support.is_some())?;
    let (min, max) = match (lo, hi, support) {
        ((x0, y0, Some(z0)), (x1, y1, Some(z1)), _) => {
            (Point3::new(x0, y0, z0), Point3::new(x1, y1, z1))
        }
        ((x0, y0, None), (x1, y1, None), Some(s)) => {
            let top = s.top();
            (Point3::new(x0, y0, top), Point3::new(x1, y1, top))
        }
        _ => {
            return Err(cx.invalid(
                format!("{el}.max"),
                format!(
                    "min has {} components but max has {}; give both as [x, y] or [x, y, z]",
                    raw.min.len(),
                    raw.max.len()
                ),
            ));
        }
    };
    for (i, axis) in ["x", "y", "z"].iter().enumerate() {
        if min[i] > max[i] {
            return Err(cx.invalid(
                format!("{el}.min"),
                format!(
                    "min.{axis} = {} is greater than max.{axis} = {}",
                    min[i], max[i]
                ),
            ));
        }
    }
    if let Some(s) = support {
        let corners = [
            (min.x, min.y),
            (min.x, max.y),
            (max.x, min.y),
            (max.x, max.y),
        ];
        if !corners.iter().all(|&(x, y)| s.covers(x, y)) {
            return Err(cx.invalid(
                el.to_string(),
                format!(
                    "the xy box [{}, {}]..[{}, {}] is not entirely above {}",
                    min.x,
                    min.y,
                    max.x,
                    max.y,
                    s.describe()
                ),
            ));
        }
    }
    if let Some([a, b]) = raw.yaw {
        cx.finite(el, "yaw", &[a, b])?;
        if a > b {
            return Err(cx.invalid(
                format!("{el}.yaw"),
                format!("lower bound {a} is greater than upper bound {b}"),
            ));
        }
    }
    Ok(Region {
        name: raw.name,
        on: raw.on,
        min,
        max,
        yaw: raw.yaw,
    })
}

fn build(raw: RawScene, origin: &str) -> Result<Scene, SceneError> {
    let cx = Ctx { origin };
    let names = Names::collect(&cx, &raw)?;

    let mut bodies = Vec::with_capacity(raw.boxes.len() + raw.cylinders.len());
    for (i, b) in raw.boxes.into_iter().enumerate() {
        let el = label("box", i, &b.name);
        bodies.push(build_box(&cx, &el, b)?);
    }
    for (i, c) in raw.cylinders.into_iter().enumerate() {
        let el = label("cylinder", i, &c.name);
        bodies.push(build_cylinder(&cx, &el, c)?);
    }
    let mut cabinets = Vec::with_capacity(raw.cabinets.len());
    for (i, c) in raw.cabinets.into_iter().enumerate() {
        let el = label("cabinet", i, &c.name);
        cabinets.push(build_cabinet(&cx, &el, c)?);
    }
    let mut trays: Vec<Tray> = Vec::with_capacity(raw.trays.len());
    for (i, t) in raw.trays.into_iter().enumerate() {
        let el = label("tray", i, &t.name);
        let world = Partial {
            bodies: &bodies,
            cabinets: &cabinets,
            trays: &trays,
            names: &names,
        };
        let tray = build_tray(&cx, &el, t, &world)?;
        trays.push(tray);
    }
    let world = Partial {
        bodies: &bodies,
        cabinets: &cabinets,
        trays: &trays,
        names: &names,
    };
    let mut objects = Vec::with_capacity(raw.objects.len());
    for (i, o) in raw.objects.into_iter().enumerate() {
        let el = label("object", i, &o.name);
        objects.push(build_object(&cx, &el, o, &world)?);
    }
    let mut regions = Vec::with_capacity(raw.regions.len());
    for (i, r) in raw.regions.into_iter().enumerate() {
        let el = label("region", i, &r.name);
        regions.push(build_region(&cx, &el, r, &world)?);
    }
    Ok(Scene {
        name: raw.name,
        bodies,
        trays,
        cabinets,
        objects,
        regions,
    })
}

// ---------------------------------------------------------------------------------------------
// Tests
// ---------------------------------------------------------------------------------------------

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = include_str!("../examples/scenes/example.toml");

    fn example() -> Scene {
        Scene::from_toml_str(EXAMPLE, "example.toml").expect("example scene is valid")
    }

    const BASE: &str = r#"
name = "base"

[[box]]
name = "table_1"
kind = "table"
size = [0.8, 2.2, 0.1]
position = [2.0, 0.0, 0.6]

[[box]]
name = "wall_1"
kind = "wall"
size = [4.0, 0.1, 1.5]
position = [0.0, 3.0, 0.75]
"#;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    /// Parses `BASE` followed by `extra` and returns the Invalid error's element and message.
    fn invalid(extra: &str) -> (String, String) {
        let text = format!("{BASE}\n{extra}");
        match Scene::from_toml_str(&text, "test.toml") {
            Err(SceneError::Invalid {
                origin,
                element,
                message,
            }) => {
                assert_eq!(origin, "test.toml");
                (element, message)
            }
            other => panic!("expected an Invalid error for\n{extra}\ngot {other:?}"),
        }
    }

    fn cabinet(travel: &str, opening: &str, direction: &str) -> String {
        format!(
            r#"
[[cabinet]]
name = "cab"
[cabinet.drawer]
name = "drawer"
size = [0.4, 0.5, 0.2]
position = [0.0, -2.0, 0.5]
open_direction = {direction}
travel = {travel}
opening = {opening}
[cabinet.drawer.knob]
name = "knob"
size = [0.03, 0.1, 0.03]
offset = [0.215, 0.0, 0.0]
"#
        )
    }

    #[test]
    fn example_parses_with_expected_contents() {
        let scene = example();
        assert_eq!(scene.name, "example");
        assert_eq!(scene.bodies.len(), 4);
        assert_eq!(scene.trays.len(), 2);
        assert_eq!(scene.cabinets.len(), 1);
        assert_eq!(scene.cabinets[0].parts.len(), 5);
        assert_eq!(scene.objects.len(), 3);
        assert_eq!(scene.regions.len(), 2);

        // table_1: centre z 0.6, thickness 0.1.
        assert!(close(scene.support_top("table_1").expect("table"), 0.65));
        // table_2 is yawed by 90 degrees; its top is unaffected.
        assert!(close(scene.support_top("table_2").expect("table"), 0.75));
        // tray_red rests on table_1: centre 0.65 + 0.01, top 0.67.
        let tray = &scene.trays[0];
        assert_eq!(tray.name, "tray_red");
        assert_eq!(tray.on.as_deref(), Some("table_1"));
        assert!(close(tray.world_from_tray.translation.vector.z, 0.66));
        assert!(close(scene.support_top("tray_red").expect("tray"), 0.67));
        assert_eq!(tray.colour, Colour::named("red").expect("named"));
        // The cabinet top is a table; the green cube rests on it.
        assert!(close(scene.support_top("cabinet_top").expect("part"), 0.8));
        let green = scene.find("cube_green").expect("object");
        let NamedThing::Object(green) = green else {
            panic!("cube_green is an object")
        };
        assert!(close(green.world_from_object.translation.vector.z, 0.825));
        // Walls, objects and regions are no supports.
        assert_eq!(scene.support_top("wall_north"), None);
        assert_eq!(scene.support_top("cube_red"), None);
        assert_eq!(scene.support_top("nothing"), None);

        // A region on a table with xy bounds only gets the table top as its z range.
        let NamedThing::Region(region) = scene.find("table_1_left").expect("region") else {
            panic!("table_1_left is a region")
        };
        assert!(close(region.min.z, 0.65) && close(region.max.z, 0.65));
        assert!(region.yaw.is_some());

        // Colours in all three notations.
        let NamedThing::Body(pillar) = scene.find("pillar").expect("body") else {
            panic!("pillar is a body")
        };
        assert_eq!(pillar.colour.name, None);
        assert!(close(pillar.colour.rgb[0], 128.0 / 255.0));
        assert!(
            matches!(pillar.shape, Shape::Cylinder { radius, half_length }
            if close(radius, 0.15) && close(half_length, 1.25))
        );
        assert!(close(scene.trays[1].colour.rgb[2], 0.9));
    }

    #[test]
    fn find_reaches_every_kind_of_thing() {
        let scene = example();
        for (name, expected) in [
            ("table_1", "body"),
            ("tray_blue", "tray"),
            ("cabinet", "cabinet"),
            ("cabinet_back", "part"),
            ("drawer", "drawer"),
            ("drawer_knob", "knob"),
            ("cube_red", "object"),
            ("handover_zone", "region"),
        ] {
            let thing = scene
                .find(name)
                .unwrap_or_else(|| panic!("{name} not found"));
            assert_eq!(thing.name(), name);
            let kind = match thing {
                NamedThing::Body(_) => "body",
                NamedThing::Tray(_) => "tray",
                NamedThing::Cabinet(_) => "cabinet",
                NamedThing::CabinetPart { .. } => "part",
                NamedThing::Drawer { .. } => "drawer",
                NamedThing::Knob { .. } => "knob",
                NamedThing::Object(_) => "object",
                NamedThing::Region(_) => "region",
            };
            assert_eq!(kind, expected, "{name}");
        }
        assert!(scene.find("missing").is_none());
    }

    #[test]
    fn static_bodies_exclude_drawer_knob_and_objects() {
        let scene = example();
        let bodies = scene.static_bodies();
        assert_eq!(bodies.len(), 4 + 2 + 5);
        let names: Vec<&str> = bodies.iter().map(|b| b.name.as_str()).collect();
        for present in ["table_1", "pillar", "tray_red", "cabinet_top"] {
            assert!(names.contains(&present), "{present} missing from {names:?}");
        }
        for absent in [
            "drawer",
            "drawer_knob",
            "cube_red",
            "cube_green",
            "table_1_left",
        ] {
            assert!(!names.contains(&absent), "{absent} in {names:?}");
        }
        // Order: bodies, trays, cabinet parts.
        assert_eq!(names[0], "table_1");
        assert_eq!(names[4], "tray_red");
        assert_eq!(names[6], "cabinet_base");
    }

    #[test]
    fn drawer_bodies_follow_the_opening() {
        let scene = example();
        let drawer = &scene.cabinets[0].drawer;
        assert!(close(drawer.travel, 0.35));
        assert!(close(drawer.opening, 0.0));
        let at = |opening: f64| {
            let bodies = scene.drawer_bodies(drawer, opening);
            assert_eq!(bodies.len(), 2);
            assert_eq!(bodies[0].name, "drawer");
            assert_eq!(bodies[1].name, "drawer_knob");
            (
                bodies[0].world_from_body.translation.vector,
                bodies[1].world_from_body.translation.vector,
            )
        };
        let (d, k) = at(0.0);
        assert!((d - Vector3::new(0.02, -2.5, 0.6)).norm() < 1e-9, "{d}");
        assert!((k - Vector3::new(0.265, -2.5, 0.6)).norm() < 1e-9, "{k}");
        let (d, k) = at(drawer.travel);
        assert!((d - Vector3::new(0.37, -2.5, 0.6)).norm() < 1e-9, "{d}");
        assert!((k - Vector3::new(0.615, -2.5, 0.6)).norm() < 1e-9, "{k}");
        // Openings are clamped to [0, travel]; NaN counts as closed.
        assert_eq!(at(5.0), at(drawer.travel));
        assert_eq!(at(-1.0), at(0.0));
        assert_eq!(at(f64::NAN), at(0.0));
        let Some(Shape::Box { half_extents }) = scene
            .drawer_bodies(drawer, 0.1)
            .first()
            .map(|b| b.shape.clone())
        else {
            panic!("drawer is a box")
        };
        assert!((half_extents - Vector3::new(0.23, 0.27, 0.15)).norm() < 1e-9);
    }

    #[test]
    fn signature_tracks_static_geometry_only() {
        let a = example();
        let b = example();
        assert_eq!(a.signature(), b.signature());

        let recoloured = EXAMPLE.replace("colour = \"brown\"", "colour = \"cyan\"");
        assert_ne!(recoloured, EXAMPLE);
        let recoloured = Scene::from_toml_str(&recoloured, "x").expect("valid");
        assert_eq!(recoloured.signature(), a.signature());

        let moved_object = EXAMPLE.replace("position = [2.1, 0.3]", "position = [2.2, 0.4]");
        assert_ne!(moved_object, EXAMPLE);
        let moved_object = Scene::from_toml_str(&moved_object, "x").expect("valid");
        assert_ne!(moved_object.objects, a.objects);
        assert_eq!(moved_object.signature(), a.signature());

        let mut no_regions = a.clone();
        no_regions.regions.clear();
        no_regions.objects.clear();
        no_regions.cabinets[0].drawer.opening = 0.2;
        assert_eq!(no_regions.signature(), a.signature());

        let moved_table =
            EXAMPLE.replace("position = [2.0, 0.0, 0.6]", "position = [2.001, 0.0, 0.6]");
        assert_ne!(moved_table, EXAMPLE);
        let moved_table = Scene::from_toml_str(&moved_table, "x").expect("valid");
        assert_ne!(moved_table.signature(), a.signature());

        let mut resized = a.clone();
        resized.trays[0].size.x += 0.001;
        assert_ne!(resized.signature(), a.signature());
    }

    #[test]
    fn empty_scene_is_valid() {
        let scene = Scene::from_toml_str("name = \"empty\"\n", "empty.toml").expect("valid");
        assert_eq!(scene.name, "empty");
        assert!(scene.static_bodies().is_empty());
        assert!(scene.find("anything").is_none());
        // A stable, non-trivial signature.
        let again = Scene::from_toml_str("name = \"other\"", "x").expect("valid");
        assert_eq!(scene.signature(), again.signature());
    }

    #[test]
    fn integers_are_accepted_as_numbers() {
        let scene = Scene::from_toml_str(
            "name = \"ints\"\n[[box]]\nname = \"b\"\nsize = [1, 2, 1]\nposition = [0, 0, 0]\ncolour = [1, 0, 0]\n",
            "x",
        )
        .expect("valid");
        assert_eq!(scene.bodies[0].kind, BodyKind::Obstacle);
        assert_eq!(scene.bodies[0].colour.rgb, [1.0, 0.0, 0.0]);
    }

    #[test]
    fn colours_parse_in_all_notations() {
        assert_eq!(Colour::named("Gray"), Colour::named("grey"));
        assert_eq!(
            Colour::parse("gray").expect("ok").name.as_deref(),
            Some("grey")
        );
        assert_eq!(Colour::parse("#ff0000").expect("ok").rgb, [1.0, 0.0, 0.0]);
        assert!(Colour::parse("#ff00").is_err());
        assert!(Colour::parse("#ffé000").is_err());
        assert!(Colour::parse("chartreuse").is_err());
        assert!(Colour::from_rgb([1.5, 0.0, 0.0]).is_err());
        assert!(Colour::from_rgb([f64::NAN, 0.0, 0.0]).is_err());
        for (name, _) in NAMED_COLOURS {
            assert!(Colour::named(name).is_some());
        }
        let (el, msg) = invalid(
            "[[object]]\nname = \"o\"\nsize = [0.1, 0.1, 0.1]\nposition = [0, 0, 0.5]\ncolour = \"chartreuse\"\n",
        );
        assert_eq!(el, "object 'o'.colour");
        assert!(msg.contains("chartreuse"), "{msg}");
        let (el, _) = invalid(
            "[[object]]\nname = \"o\"\nsize = [0.1, 0.1, 0.1]\nposition = [0, 0, 0.5]\ncolour = [1, 0]\n",
        );
        assert_eq!(el, "object 'o'.colour");
    }

    #[test]
    fn non_finite_numbers_are_rejected() {
        let (el, msg) =
            invalid("[[box]]\nname = \"b\"\nsize = [1, 1, 1]\nposition = [0, nan, 0]\n");
        assert_eq!(el, "box 'b'.position");
        assert!(msg.contains("finite"), "{msg}");
        let (el, _) = invalid("[[box]]\nname = \"b\"\nsize = [1, 1, inf]\nposition = [0, 0, 0]\n");
        assert_eq!(el, "box 'b'.size");
        let (el, _) =
            invalid("[[box]]\nname = \"b\"\nsize = [1, 1, 1]\nposition = [0, 0, 0]\nyaw = -inf\n");
        assert_eq!(el, "box 'b'.yaw");
        let (el, _) = invalid(
            "[[object]]\nname = \"o\"\nsize = [0.1, 0.1, 0.1]\non = \"table_1\"\nposition = [2.0, nan]\n",
        );
        assert_eq!(el, "object 'o'.position");
        let (el, _) = invalid("[[region]]\nname = \"r\"\nmin = [0, 0, 0]\nmax = [1, 1, nan]\n");
        assert_eq!(el, "region 'r'.max");
        let (el, _) =
            invalid("[[region]]\nname = \"r\"\nmin = [0, 0, 0]\nmax = [1, 1, 1]\nyaw = [0, nan]\n");
        assert_eq!(el, "region 'r'.yaw");
        let (el, _) = invalid(&cabinet("nan", "0.0", "[1, 0, 0]"));
        assert_eq!(el, "cabinet 'cab'.drawer 'drawer'.travel");
        let (el, _) = invalid(&cabinet("0.3", "0.0", "[1, inf, 0]"));
        assert_eq!(el, "cabinet 'cab'.drawer 'drawer'.open_direction");
    }

    #[test]
    fn non_positive_sizes_are_rejected() {
        let (el, msg) =
            invalid("[[box]]\nname = \"table_2\"\nsize = [1, 0, 1]\nposition = [0, 0, 0]\n");
        assert_eq!(el, "box 'table_2'.size");
        assert!(msg.contains("positive"), "{msg}");
        let (el, _) = invalid(
            "[[cylinder]]\nname = \"c\"\nradius = -0.1\nheight = 1\nposition = [0, 0, 0]\n",
        );
        assert_eq!(el, "cylinder 'c'.radius");
        let (el, _) =
            invalid("[[cylinder]]\nname = \"c\"\nradius = 0.1\nheight = 0\nposition = [0, 0, 0]\n");
        assert_eq!(el, "cylinder 'c'.height");
        let (el, _) =
            invalid("[[object]]\nname = \"o\"\nsize = [0.1, -0.1, 0.1]\nposition = [0, 0, 0]\n");
        assert_eq!(el, "object 'o'.size");
        let (el, _) = invalid(
            "[[tray]]\nname = \"t\"\non = \"table_1\"\nsize = [0.3, 0.3, 0]\nposition = [2.0, 0.0]\n",
        );
        assert_eq!(el, "tray 't'.size");
        let text =
            cabinet("0.3", "0.0", "[1, 0, 0]").replace("[0.03, 0.1, 0.03]", "[0.03, 0.0, 0.03]");
        let (el, _) = invalid(&text);
        assert_eq!(el, "cabinet 'cab'.drawer 'drawer'.knob 'knob'.size");
    }

    #[test]
    fn duplicate_and_empty_names_are_rejected() {
        let (el, msg) = invalid(
            "[[object]]\nname = \"table_1\"\nsize = [0.1, 0.1, 0.1]\nposition = [0, 0, 0]\n",
        );
        assert_eq!(el, "object 'table_1'.name");
        assert!(
            msg.contains("duplicate") && msg.contains("box 'table_1'"),
            "{msg}"
        );
        let (el, msg) = invalid(
            &cabinet("0.3", "0.0", "[1, 0, 0]").replace("name = \"knob\"", "name = \"cab\""),
        );
        assert_eq!(el, "cabinet 'cab'.drawer 'drawer'.knob 'cab'.name");
        assert!(msg.contains("cabinet 'cab'"), "{msg}");
        let (el, _) = invalid("[[region]]\nname = \"\"\nmin = [0, 0, 0]\nmax = [1, 1, 1]\n");
        assert_eq!(el, "region #1.name");
    }

    #[test]
    fn bad_supports_are_rejected() {
        let (el, msg) = invalid(
            "[[tray]]\nname = \"tray_red\"\non = \"table_9\"\nsize = [0.3, 0.3, 0.02]\nposition = [2.0, 0.0]\n",
        );
        assert_eq!(el, "tray 'tray_red'.on");
        assert!(msg.contains("table_9"), "{msg}");
        let (el, msg) = invalid(
            "[[object]]\nname = \"o\"\non = \"wall_1\"\nsize = [0.1, 0.1, 0.1]\nposition = [0.0, 3.0]\n",
        );
        assert_eq!(el, "object 'o'.on");
        assert!(msg.contains("wall"), "{msg}");
        let (el, msg) = invalid(
            "[[object]]\nname = \"o\"\nsize = [0.1, 0.1, 0.1]\nposition = [0, 0, 1]\n[[object]]\nname = \"p\"\non = \"o\"\nsize = [0.1, 0.1, 0.1]\nposition = [0, 0]\n",
        );
        assert_eq!(el, "object 'p'.on");
        assert!(msg.contains("object 'o'"), "{msg}");
        let (el, msg) =
            invalid("[[region]]\nname = \"r\"\non = \"wall_1\"\nmin = [0, 0]\nmax = [1, 1]\n");
        assert_eq!(el, "region 'r'.on");
        assert!(msg.contains("wall"), "{msg}");
        // A tray may rest on a tray declared before it, not after.
        let stacked = "[[tray]]\nname = \"low\"\non = \"table_1\"\nsize = [0.3, 0.3, 0.02]\nposition = [2.0, 0.0]\n[[tray]]\nname = \"high\"\non = \"low\"\nsize = [0.2, 0.2, 0.02]\nposition = [2.0, 0.0]\n";
        let scene = Scene::from_toml_str(&format!("{BASE}\n{stacked}"), "x").expect("valid");
        assert!(close(scene.support_top("high").expect("tray"), 0.69));
        let swapped = "[[tray]]\nname = \"high\"\non = \"low\"\nsize = [0.2, 0.2, 0.02]\nposition = [2.0, 0.0]\n[[tray]]\nname = \"low\"\non = \"table_1\"\nsize = [0.3, 0.3, 0.02]\nposition = [2.0, 0.0]\n";
        let (el, msg) = invalid(swapped);
        assert_eq!(el, "tray 'high'.on");
        assert!(msg.contains("declared before"), "{msg}");
    }

    #[test]
    fn resting_positions_are_checked() {
        // Off the table footprint (table_1 spans x 1.6..2.4).
        let (el, msg) = invalid(
            "[[object]]\nname = \"o\"\non = \"table_1\"\nsize = [0.1, 0.1, 0.1]\nposition = [3.0, 0.0]\n",
        );
        assert_eq!(el, "object 'o'.position");
        assert!(msg.contains("table 'table_1'"), "{msg}");
        // Explicit z that disagrees with the resting height.
        let (el, msg) = invalid(
            "[[object]]\nname = \"o\"\non = \"table_1\"\nsize = [0.1, 0.1, 0.1]\nposition = [2.0, 0.0, 0.9]\n",
        );
        assert_eq!(el, "object 'o'.position");
        assert!(msg.contains("0.7"), "{msg}");
        // z is required without a support.
        let (el, _) =
            invalid("[[object]]\nname = \"o\"\nsize = [0.1, 0.1, 0.1]\nposition = [2.0, 0.0]\n");
        assert_eq!(el, "object 'o'.position");
        // A consistent explicit z and a rotated object resting on its side.
        let text = format!(
            "{BASE}\n[[object]]\nname = \"o\"\non = \"table_1\"\nsize = [0.1, 0.1, 0.3]\nposition = [2.0, 0.0]\nrpy = [{}, 0, 0]\n[[object]]\nname = \"p\"\non = \"table_1\"\nsize = [0.1, 0.1, 0.1]\nposition = [2.0, 0.5, 0.7]\n",
            std::f64::consts::FRAC_PI_2
        );
        let scene = Scene::from_toml_str(&text, "x").expect("valid");
        assert!(close(
            scene.objects[0].world_from_object.translation.vector.z,
            0.70
        ));
        assert!(close(
            scene.objects[1].world_from_object.translation.vector.z,
            0.70
        ));
    }

    #[test]
    fn yaw_and_rpy_together_are_rejected() {
        let (el, msg) = invalid(
            "[[box]]\nname = \"b\"\nsize = [1, 1, 1]\nposition = [0, 0, 0]\nyaw = 0.1\nrpy = [0, 0, 0.1]\n",
        );
        assert_eq!(el, "box 'b'.rpy");
        assert!(msg.contains("both"), "{msg}");
        let (el, _) = invalid(
            "[[object]]\nname = \"o\"\nsize = [0.1, 0.1, 0.1]\nposition = [0, 0, 0]\nyaw = 0.1\nrpy = [0, 0, 0.1]\n",
        );
        assert_eq!(el, "object 'o'.rpy");
    }

    #[test]
    fn regions_are_checked() {
        let (el, msg) = invalid("[[region]]\nname = \"r\"\nmin = [0, 2, 0]\nmax = [1, 1, 1]\n");
        assert_eq!(el, "region 'r'.min");
        assert!(msg.contains("min.y"), "{msg}");
        let (el, _) =
            invalid("[[region]]\nname = \"r\"\nmin = [0, 0, 0]\nmax = [1, 1, 1]\nyaw = [1, -1]\n");
        assert_eq!(el, "region 'r'.yaw");
        let (el, _) = invalid("[[region]]\nname = \"r\"\nmin = [0, 0]\nmax = [1, 1]\n");
        assert_eq!(el, "region 'r'.min");
        let (el, _) = invalid(
            "[[region]]\nname = \"r\"\non = \"table_1\"\nmin = [1.8, 0.0]\nmax = [2.2, 0.2, 0.8]\n",
        );
        assert_eq!(el, "region 'r'.max");
        let (el, msg) = invalid(
            "[[region]]\nname = \"r\"\non = \"table_1\"\nmin = [1.8, 0.0]\nmax = [2.6, 0.2]\n",
        );
        assert_eq!(el, "region 'r'");
        assert!(msg.contains("table 'table_1'"), "{msg}");
        let text = format!("{BASE}\n[[region]]\nname = \"r\"\nmin = [0, 0, 0]\nmax = [1, 1, 1]\n");
        let scene = Scene::from_toml_str(&text, "x").expect("valid");
        assert!(scene.regions[0].contains(&Point3::new(0.5, 0.5, 1.0)));
        assert!(!scene.regions[0].contains(&Point3::new(0.5, 0.5, 1.1)));
    }

    #[test]
    fn drawer_values_are_checked() {
        let (el, msg) = invalid(&cabinet("-0.1", "0.0", "[1, 0, 0]"));
        assert_eq!(el, "cabinet 'cab'.drawer 'drawer'.travel");
        assert!(msg.contains(">= 0"), "{msg}");
        let (el, msg) = invalid(&cabinet("0.3", "0.4", "[1, 0, 0]"));
        assert_eq!(el, "cabinet 'cab'.drawer 'drawer'.opening");
        assert!(msg.contains("outside"), "{msg}");
        let (el, _) = invalid(&cabinet("0.3", "-0.1", "[1, 0, 0]"));
        assert_eq!(el, "cabinet 'cab'.drawer 'drawer'.opening");
        let (el, msg) = invalid(&cabinet("0.3", "0.0", "[0, 0, 0]"));
        assert_eq!(el, "cabinet 'cab'.drawer 'drawer'.open_direction");
        assert!(msg.contains("non-zero"), "{msg}");
        // A valid drawer with an unnormalised direction and an initial opening.
        let text = format!("{BASE}\n{}", cabinet("0.3", "0.1", "[0, 2, 0]"));
        let scene = Scene::from_toml_str(&text, "x").expect("valid");
        let drawer = &scene.cabinets[0].drawer;
        assert!((drawer.axis.into_inner() - Vector3::y()).norm() < 1e-12);
        let centre = drawer.world_from_drawer(drawer.opening).translation.vector;
        assert!((centre - Vector3::new(0.0, -1.9, 0.5)).norm() < 1e-9);
    }

    #[test]
    fn syntax_errors_report_line_and_column() {
        let text = "name = \"x\"\n\n[[box]\nname = \"b\"\n";
        match Scene::from_toml_str(text, "broken.toml") {
            Err(e @ SceneError::Parse { line, column, .. }) => {
                assert_eq!(line, Some(3), "{e}");
                assert!(column.is_some());
                assert!(e.to_string().starts_with("broken.toml:3:"), "{e}");
            }
            other => panic!("expected a parse error, got {other:?}"),
        }
    }

    #[test]
    fn schema_errors_are_parse_errors_with_location() {
        // A misspelt key.
        let text = "name = \"x\"\n[[box]]\nname = \"b\"\nsise = [1, 1, 1]\nposition = [0, 0, 0]\n";
        match Scene::from_toml_str(text, "typo.toml") {
            Err(e @ SceneError::Parse { line, .. }) => {
                assert_eq!(line, Some(4), "{e}");
                assert!(e.to_string().contains("sise"), "{e}");
            }
            other => panic!("expected a parse error, got {other:?}"),
        }
        // An unknown kind and a misspelt section.
        let text = "name = \"x\"\n[[box]]\nname = \"b\"\nkind = \"shelf\"\nsize = [1, 1, 1]\nposition = [0, 0, 0]\n";
        assert!(matches!(
            Scene::from_toml_str(text, "x"),
            Err(SceneError::Parse { line: Some(4), .. })
        ));
        let text = "name = \"x\"\n[[boxes]]\nname = \"b\"\n";
        assert!(matches!(
            Scene::from_toml_str(text, "x"),
            Err(SceneError::Parse { .. })
        ));
        // A missing scene name.
        assert!(matches!(
            Scene::from_toml_str("", "x"),
            Err(SceneError::Parse { .. })
        ));
    }

    #[test]
    fn load_reports_missing_files() {
        let err = Scene::load(Path::new("/nonexistent/scene.toml")).expect_err("missing");
        assert!(matches!(err, SceneError::Io { .. }));
        assert!(err.to_string().contains("/nonexistent/scene.toml"));
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/scenes/example.toml");
        assert_eq!(Scene::load(&path).expect("loads"), example());
    }

    #[test]
    fn truncated_input_never_panics() {
        let mut cut = 0;
        while cut < EXAMPLE.len() {
            if EXAMPLE.is_char_boundary(cut) {
                let _ = Scene::from_toml_str(&EXAMPLE[..cut], "cut");
            }
            cut += 13;
        }
        assert!(close(line_column("ab\ncd", 4).0 as f64, 2.0));
        assert_eq!(line_column("ab\ncd", 100), (2, 3));
        assert_eq!(line_column("", 0), (1, 1));
    }
}
