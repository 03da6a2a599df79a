//! A top-down picture of a plan, in the style of the paper's Fig. 5, written as SVG by hand.
//!
//! The picture shows the world's xy plane (y up), fitted to the scene's bodies and the base path
//! with a margin: a metre grid with a 1 m scale bar; tables, walls, obstacles and cabinet parts
//! as their footprints (rotated rectangles, circles, or the convex hull of a tilted shape's
//! outline) in their colours with a darker outline; trays; drawers at their initial opening;
//! objects at their initial poses as small squares labelled with their names; the base path as
//! an orange polyline; action keyframes as numbered dots; the start pose as a triangle pointing
//! along the base yaw; and, when a [`VerifyReport`] is given, every colliding stretch in red
//! (joint-limit stretches dashed purple). A legend and the title sit beside and above the map.

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::Isometry3;
use robots::footprint::{Footprint, footprint};
use robots::scene::{Body, Colour};
use robots::{Scene, Shape};

use lgp::trajectory::Trajectory;
use lgp::verify::{Issue, IssueKind, VerifyReport};

/// Margin round the content, metres.
const MARGIN_M: f64 = 0.5;
/// Longest side of the map, pixels (before clamping the scale).
const MAP_PX: f64 = 800.0;
/// Padding round the map for axis labels, pixels.
const PAD: f64 = 40.0;
/// Height of the title band, pixels.
const TITLE_H: f64 = 36.0;
/// Width of the legend column, pixels.
const LEGEND_W: f64 = 230.0;
/// Height of the band below the map holding the scale bar, pixels.
const BOTTOM_H: f64 = 44.0;
/// Smallest drawn edge of an object square, pixels.
const MIN_OBJECT_PX: f64 = 6.0;

/// Colour of the base path (the paper's yellow-orange).
const PATH_COLOUR: &str = "#f0a000";
/// Colour of colliding stretches.
const COLLISION_COLOUR: &str = "#e00000";
/// Colour of joint-limit stretches.
const LIMIT_COLOUR: &str = "#9b30c8";
/// Colour of the start pose.
const START_COLOUR: &str = "#2a9d3a";

/// Renders the plan as an SVG document (UTF-8 text starting with `<svg`).
///
/// `traj` supplies the base path (the first two values of every point; points with fewer or
/// non-finite values are left out) and the phase switches; `report`, when given, adds the
/// colliding stretches of its [`IssueKind::Collision`] issues.
pub fn plan_svg(
    scene: &Scene,
    traj: &Trajectory,
    report: Option<&VerifyReport>,
    title: &str,
) -> String {
    let items = scene_items(scene);
    let base: Vec<Option<(f64, f64)>> = traj.points.iter().map(|q| base_xy(q)).collect();

    let outline = items
        .iter()
        .flat_map(|item| item.footprint.outline())
        .chain(base.iter().flatten().copied());
    let bounds = Bounds::fit(outline);
    let scale = bounds.scale_for(MAP_PX);
    let view = View {
        xmin: bounds.xmin,
        ymax: bounds.ymax,
        scale,
        ox: PAD,
        oy: TITLE_H + PAD * 0.5,
    };
    let map_w = bounds.width() * scale;
    let map_h = bounds.height() * scale;
    let width = PAD + map_w + PAD * 0.5 + LEGEND_W;
    let height = view.oy + map_h + BOTTOM_H;

    let mut s = String::with_capacity(16 * 1024);
    open_document(&mut s, width, height, title);

    draw_grid(&mut s, &view, &bounds);
    draw_scene(&mut s, &view, &items);

    draw_base_path(&mut s, &view, &base);
    let drawn = report.map_or((false, false), |r| draw_issues(&mut s, &view, &base, r));
    draw_keyframes(&mut s, &view, &base, traj);
    draw_start(&mut s, &view, traj);
    // Scale bar below the map.
    draw_scale_bar(&mut s, view.ox, view.oy + map_h + 30.0, scale);

    // Title.
    let _ = writeln!(
        s,
        r##"<text class="title" x="{:.1}" y="24" font-size="16" font-weight="bold" fill="#111111">{}</text>"##,
        PAD,
        esc(title)
    );

    // Legend.
    legend(
        &mut s,
        &items,
        traj,
        report,
        (view.ox + map_w + PAD * 0.5, view.oy),
        drawn,
    );

    s.push_str("</svg>\n");
    s
}

/// The base path, split where points are unusable.
fn draw_base_path(s: &mut String, view: &View, base: &[Option<(f64, f64)>]) {
    let _ = writeln!(s, r#"<g class="path">"#);
    for run in base.split(|p| p.is_none()) {
        let pts: Vec<(f64, f64)> = run.iter().flatten().copied().collect();
        if pts.is_empty() {
            continue;
        }
        let _ = writeln!(
            s,
            r#"<polyline class="base-path" points="{}" fill="none" stroke="{PATH_COLOUR}" stroke-width="2" stroke-linejoin="round" stroke-linecap="round"/>"#,
            view.points(&pts)
        );
    }
    let _ = writeln!(s, "</g>");
}

/// The verifier's findings along the base path (collisions red, limits dashed purple).
/// Returns whether a collision and whether a limit was drawn.
fn draw_issues(
    s: &mut String,
    view: &View,
    base: &[Option<(f64, f64)>],
    report: &VerifyReport,
) -> (bool, bool) {
    let mut drew_collision = false;
    let mut drew_limit = false;
    {
        let _ = writeln!(s, r#"<g class="issues">"#);
        for issue in &report.issues {
            let (class, colour, dash) = match issue.kind {
                IssueKind::Collision | IssueKind::Settle | IssueKind::Switch => {
                    ("collision", COLLISION_COLOUR, "")
                }
                IssueKind::JointLimit | IssueKind::Timing | IssueKind::Continuity => {
                    ("limit", LIMIT_COLOUR, r#" stroke-dasharray="6 4""#)
                }
                IssueKind::Malformed => continue,
            };
            let pts = stretch(base, issue);
            let Some(&first) = pts.first() else {
                continue;
            };
            let mut pts = pts;
            if pts.len() == 1 {
                pts.push(first);
            }
            let _ = writeln!(
                s,
                r#"<polyline class="{class}" points="{}" fill="none" stroke="{colour}" stroke-width="4" stroke-opacity="0.85" stroke-linecap="round"{dash}><title>{}</title></polyline>"#,
                view.points(&pts),
                esc(&issue.to_string())
            );
            let _ = writeln!(
                s,
                r#"<circle cx="{:.1}" cy="{:.1}" r="3.5" fill="{colour}"/>"#,
                view.x(first.0),
                view.y(first.1)
            );
            match issue.kind {
                IssueKind::Collision => drew_collision = true,
                _ => drew_limit = true,
            }
        }
        let _ = writeln!(s, "</g>");
    }

    (drew_collision, drew_limit)
}

/// Keyframes: the end of phase k is the keyframe of action k + 1 (1-based).
fn draw_keyframes(s: &mut String, view: &View, base: &[Option<(f64, f64)>], traj: &Trajectory) {
    let _ = writeln!(
        s,
        r##"<g class="keyframes" font-size="11" font-weight="bold" fill="#222222">"##
    );
    let n_phases = traj.phase_starts.len();
    let last = traj.points.len().checked_sub(1);
    let ends = traj
        .phase_starts
        .iter()
        .skip(1)
        .copied()
        .chain(last.filter(|_| n_phases > 0));
    for (k, index) in ends.enumerate() {
        let Some(&Some((x, y))) = base.get(index) else {
            continue;
        };
        let (px, py) = (view.x(x), view.y(y));
        let _ = writeln!(
            s,
            r##"<circle class="keyframe" cx="{px:.1}" cy="{py:.1}" r="4.5" fill="#222222" stroke="#ffffff" stroke-width="1"/>"##
        );
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}">{}</text>"#,
            px + 6.0,
            py - 6.0,
            k + 1
        );
    }
    let _ = writeln!(s, "</g>");
}

/// The start pose, an arrow along the base's x axis.
fn draw_start(s: &mut String, view: &View, traj: &Trajectory) {
    if let Some(q) = traj.points.first()
        && let Some((x, y)) = base_xy(q)
    {
        let yaw = q.get(2).copied().filter(|v| v.is_finite()).unwrap_or(0.0);
        let (px, py) = (view.x(x), view.y(y));
        // Screen direction of the base x axis (y flipped).
        let (dx, dy) = (yaw.cos(), -yaw.sin());
        let tip = (px + 14.0 * dx, py + 14.0 * dy);
        let l = (px - 7.0 * dx - 7.0 * dy, py - 7.0 * dy + 7.0 * dx);
        let r = (px - 7.0 * dx + 7.0 * dy, py - 7.0 * dy - 7.0 * dx);
        let _ = writeln!(
            s,
            r##"<polygon class="start" points="{:.1},{:.1} {:.1},{:.1} {:.1},{:.1}" fill="{START_COLOUR}" stroke="#145a1e" stroke-width="1"/>"##,
            tip.0, tip.1, l.0, l.1, r.0, r.1
        );
    }
}

/// Writes [`plan_svg`] to `path`.
pub fn write_plan_svg(
    path: impl AsRef<Path>,
    scene: &Scene,
    traj: &Trajectory,
    report: Option<&VerifyReport>,
    title: &str,
) -> std::io::Result<()> {
    std::fs::write(path, plan_svg(scene, traj, report, title))
}

/// World bounds of a map, metres: the content with a margin, at least 2 m each way.
pub(crate) struct Bounds {
    pub(crate) xmin: f64,
    pub(crate) xmax: f64,
    pub(crate) ymin: f64,
    pub(crate) ymax: f64,
}

impl Bounds {
    /// The bounds of `points` (non-finite ones ignored) grown by [`MARGIN_M`], widened to at
    /// least 2 m each way about their centre; -1..1 both ways when there is no point.
    pub(crate) fn fit(points: impl IntoIterator<Item = (f64, f64)>) -> Bounds {
        let mut lo = (f64::INFINITY, f64::INFINITY);
        let mut hi = (f64::NEG_INFINITY, f64::NEG_INFINITY);
        for (x, y) in points {
            if x.is_finite() && y.is_finite() {
                lo = (lo.0.min(x), lo.1.min(y));
                hi = (hi.0.max(x), hi.1.max(y));
            }
        }
        if !lo.0.is_finite() {
            lo = (-1.0, -1.0);
            hi = (1.0, 1.0);
        }
        let (mut xmin, mut ymin) = (lo.0 - MARGIN_M, lo.1 - MARGIN_M);
        let (mut xmax, mut ymax) = (hi.0 + MARGIN_M, hi.1 + MARGIN_M);
        for (a, b) in [(&mut xmin, &mut xmax), (&mut ymin, &mut ymax)] {
            let w = *b - *a;
            if w < 2.0 {
                let c = 0.5 * (*a + *b);
                *a = c - 1.0;
                *b = c + 1.0;
            }
        }
        Bounds {
            xmin,
            xmax,
            ymin,
            ymax,
        }
    }

    /// Width, metres.
    pub(crate) fn width(&self) -> f64 {
        self.xmax - self.xmin
    }

    /// Height, metres.
    pub(crate) fn height(&self) -> f64 {
        self.ymax - self.ymin
    }

    /// Pixels per metre for a map whose longest side is about `map_px` pixels.
    pub(crate) fn scale_for(&self, map_px: f64) -> f64 {
        (map_px / self.width().max(self.height())).clamp(40.0, 250.0)
    }
}

/// The opening of an SVG document of `width` x `height` pixels (rounded up): the `<svg>`
/// element, its `<title>` and a white background.
pub(crate) fn open_document(s: &mut String, width: f64, height: f64, title: &str) {
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w:.0}" height="{h:.0}" viewBox="0 0 {w:.0} {h:.0}" font-family="Helvetica, Arial, sans-serif">"#,
        w = width.ceil(),
        h = height.ceil()
    );
    let _ = writeln!(s, "<title>{}</title>", esc(title));
    let _ = writeln!(
        s,
        r##"<rect x="0" y="0" width="{:.0}" height="{:.0}" fill="#ffffff"/>"##,
        width.ceil(),
        height.ceil()
    );
}

/// The map frame and its metre grid with axis labels.
pub(crate) fn draw_grid(s: &mut String, view: &View, b: &Bounds) {
    let map_w = b.width() * view.scale;
    let map_h = b.height() * view.scale;
    let _ = writeln!(
        s,
        r##"<rect class="map" x="{:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="#fbfbf8" stroke="#999999" stroke-width="1"/>"##,
        view.ox, view.oy, map_w, map_h
    );
    let _ = writeln!(s, r##"<g class="grid" font-size="10" fill="#666666">"##);
    let mut x = b.xmin.ceil();
    while x <= b.xmax {
        let px = view.x(x);
        let stroke = if x == 0.0 { "#bbbbbb" } else { "#e2e2e2" };
        let _ = writeln!(
            s,
            r#"<line x1="{px:.1}" y1="{:.1}" x2="{px:.1}" y2="{:.1}" stroke="{stroke}" stroke-width="1"/>"#,
            view.oy,
            view.oy + map_h
        );
        let _ = writeln!(
            s,
            r#"<text x="{px:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
            view.oy + map_h + 12.0,
            fmt_metre(x)
        );
        x += 1.0;
    }
    let mut y = b.ymin.ceil();
    while y <= b.ymax {
        let py = view.y(y);
        let stroke = if y == 0.0 { "#bbbbbb" } else { "#e2e2e2" };
        let _ = writeln!(
            s,
            r#"<line x1="{:.1}" y1="{py:.1}" x2="{:.1}" y2="{py:.1}" stroke="{stroke}" stroke-width="1"/>"#,
            view.ox,
            view.ox + map_w
        );
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"#,
            view.ox - 4.0,
            py + 3.5,
            fmt_metre(y)
        );
        y += 1.0;
    }
    let _ = writeln!(s, "</g>");
}

/// The scene's items (from [`scene_items`], in their drawing order) as one group.
pub(crate) fn draw_scene(s: &mut String, view: &View, items: &[Item]) {
    // Lowest tops first so that what lies on top stays visible; objects last.
    let _ = writeln!(s, r#"<g class="scene">"#);
    for item in items {
        draw_item(s, view, item);
    }
    let _ = writeln!(s, "</g>");
}

/// A 1 m scale bar starting at pixel `(x, y)`.
pub(crate) fn draw_scale_bar(s: &mut String, x: f64, y: f64, scale: f64) {
    let _ = writeln!(
        s,
        r##"<g class="scale-bar" stroke="#222222" stroke-width="2" font-size="11" fill="#222222"><line x1="{x:.1}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}"/><line x1="{x:.1}" y1="{:.1}" x2="{x:.1}" y2="{:.1}"/><line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}"/><text x="{:.1}" y="{:.1}" stroke="none">1 m</text></g>"##,
        x + scale,
        y - 4.0,
        y + 4.0,
        x + scale,
        y - 4.0,
        x + scale,
        y + 4.0,
        x + scale + 6.0,
        y + 4.0
    );
}

/// World-to-pixel mapping (y flipped).
pub(crate) struct View {
    pub(crate) xmin: f64,
    pub(crate) ymax: f64,
    pub(crate) scale: f64,
    pub(crate) ox: f64,
    pub(crate) oy: f64,
}

impl View {
    pub(crate) fn x(&self, x: f64) -> f64 {
        self.ox + (x - self.xmin) * self.scale
    }
    pub(crate) fn y(&self, y: f64) -> f64 {
        self.oy + (self.ymax - y) * self.scale
    }
    /// `x,y x,y ...` in pixels.
    pub(crate) fn points(&self, pts: &[(f64, f64)]) -> String {
        let mut out = String::with_capacity(pts.len() * 14);
        for (i, &(x, y)) in pts.iter().enumerate() {
            if i > 0 {
                out.push(' ');
            }
            let _ = write!(out, "{:.1},{:.1}", self.x(x), self.y(y));
        }
        out
    }
}

/// A scene element to draw.
pub(crate) struct Item {
    name: String,
    /// Height of the top of its world bounding box (drawing order).
    top: f64,
    /// A movable object (drawn last, at least a few pixels, with its name).
    object: bool,
    pub(crate) kind: &'static str,
    pub(crate) colour: [f64; 3],
    pub(crate) footprint: Footprint,
}

/// The scene's tables, walls, obstacles, cabinet parts, drawers, trays and objects, in drawing
/// order (lowest tops first, objects last).
pub(crate) fn scene_items(scene: &Scene) -> Vec<Item> {
    let item =
        |name: &str, kind: &'static str, shape: &Shape, pose: &Isometry3<f64>, colour: &Colour| {
            Item {
                name: name.to_string(),
                top: shape_top(shape, pose),
                object: false,
                kind,
                colour: colour.rgb,
                footprint: footprint(shape, pose),
            }
        };
    let body_item = |b: &Body| {
        item(
            &b.name,
            b.kind.as_str(),
            &b.shape,
            &b.world_from_body,
            &b.colour,
        )
    };
    let mut items: Vec<Item> = scene.bodies.iter().map(body_item).collect();
    for c in &scene.cabinets {
        items.extend(c.parts.iter().map(body_item));
        let d = &c.drawer;
        let bodies = scene.drawer_bodies(d, d.opening);
        for ((body, colour), kind) in bodies
            .iter()
            .zip([&d.colour, &d.knob.colour])
            .zip(["drawer", "knob"])
        {
            items.push(item(
                &body.name,
                kind,
                &body.shape,
                &body.world_from_body,
                colour,
            ));
        }
    }
    for t in &scene.trays {
        items.push(item(
            &t.name,
            "tray",
            &t.shape(),
            &t.world_from_tray,
            &t.colour,
        ));
    }
    items.sort_by(|a, b| a.top.total_cmp(&b.top));
    for o in &scene.objects {
        let mut it = item(
            &o.name,
            "object",
            &o.shape(),
            &o.world_from_object,
            &o.colour,
        );
        it.object = true;
        items.push(it);
    }
    items
}

/// Top of the world bounding box of `shape` at `pose`.
pub(crate) fn shape_top(shape: &Shape, pose: &Isometry3<f64>) -> f64 {
    let (centre, half) = shape.local_aabb();
    let r = pose.rotation.to_rotation_matrix();
    (pose * centre).z + (0..3).map(|i| r[(2, i)].abs() * half[i]).sum::<f64>()
}

fn draw_item(s: &mut String, view: &View, item: &Item) {
    let fill = rgb(item.colour, 1.0);
    let stroke = rgb(item.colour, 0.55);
    let is_object = item.object;
    let width = if is_object { 1.0 } else { 1.5 };
    let head = format!(
        r#"class="{}" fill="{fill}" stroke="{stroke}" stroke-width="{width}""#,
        item.kind
    );
    let tip = format!("<title>{}</title>", esc(&item.name));
    match &item.footprint {
        Footprint::Rect { cx, cy, w, h, yaw } => {
            let (mut pw, mut ph) = (w * view.scale, h * view.scale);
            if is_object {
                pw = pw.max(MIN_OBJECT_PX);
                ph = ph.max(MIN_OBJECT_PX);
            }
            let (px, py) = (view.x(*cx), view.y(*cy));
            let _ = writeln!(
                s,
                r#"<rect {head} x="{:.1}" y="{:.1}" width="{pw:.1}" height="{ph:.1}" transform="rotate({:.2} {px:.1} {py:.1})">{tip}</rect>"#,
                px - 0.5 * pw,
                py - 0.5 * ph,
                -yaw.to_degrees()
            );
        }
        Footprint::Circle { cx, cy, r } => {
            let mut pr = r * view.scale;
            if is_object {
                pr = pr.max(0.5 * MIN_OBJECT_PX);
            }
            let _ = writeln!(
                s,
                r#"<circle {head} cx="{:.1}" cy="{:.1}" r="{pr:.1}">{tip}</circle>"#,
                view.x(*cx),
                view.y(*cy)
            );
        }
        Footprint::Polygon(pts) => {
            if pts.is_empty() {
                return;
            }
            let _ = writeln!(
                s,
                r#"<polygon {head} points="{}">{tip}</polygon>"#,
                view.points(pts)
            );
        }
    }
    if is_object {
        let outline = item.footprint.outline();
        let n = outline.len().max(1) as f64;
        let (cx, cy) = outline
            .iter()
            .fold((0.0, 0.0), |a, p| (a.0 + p.0 / n, a.1 + p.1 / n));
        let _ = writeln!(
            s,
            r##"<text class="object-name" x="{:.1}" y="{:.1}" font-size="9" fill="#333333">{}</text>"##,
            view.x(cx) + 5.0,
            view.y(cy) - 5.0,
            esc(&item.name)
        );
    }
}

fn legend(
    s: &mut String,
    items: &[Item],
    traj: &Trajectory,
    report: Option<&VerifyReport>,
    (x, y0): (f64, f64),
    (collision, limit): (bool, bool),
) {
    let _ = writeln!(s, r##"<g class="legend" font-size="11" fill="#222222">"##);
    let _ = writeln!(
        s,
        r#"<text x="{x:.1}" y="{:.1}" font-size="12" font-weight="bold">Legend</text>"#,
        y0 + 10.0
    );
    let text_x = x + 30.0;
    let entry = |s: &mut String, y: f64, symbol: String, label: &str| {
        let _ = writeln!(s, "{symbol}");
        let _ = writeln!(
            s,
            r#"<text x="{text_x:.1}" y="{:.1}">{}</text>"#,
            y + 4.0,
            esc(label)
        );
    };
    let line = |y: f64, colour: &str, w: f64, dash: &str| {
        format!(
            r#"<line x1="{x:.1}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="{colour}" stroke-width="{w}"{dash}/>"#,
            x + 22.0
        )
    };
    let mut cur = y0 + 30.0;
    entry(
        s,
        cur,
        line(cur, PATH_COLOUR, 2.0, ""),
        &format!("base path ({:.1} m)", path_length(traj)),
    );
    cur += 20.0;
    if collision || report.is_some() {
        entry(
            s,
            cur,
            line(cur, COLLISION_COLOUR, 4.0, ""),
            "colliding stretch",
        );
        cur += 20.0;
    }
    if limit {
        entry(
            s,
            cur,
            line(cur, LIMIT_COLOUR, 4.0, r#" stroke-dasharray="6 4""#),
            "joint beyond its limit",
        );
        cur += 20.0;
    }
    entry(
        s,
        cur,
        format!(
            r##"<polygon points="{:.1},{cur:.1} {:.1},{:.1} {:.1},{:.1}" fill="{START_COLOUR}" stroke="#145a1e"/>"##,
            x + 18.0,
            x + 4.0,
            cur - 6.0,
            x + 4.0,
            cur + 6.0
        ),
        "start pose (points along yaw)",
    );
    cur += 20.0;
    entry(
        s,
        cur,
        format!(
            r##"<circle cx="{:.1}" cy="{cur:.1}" r="4.5" fill="#222222"/>"##,
            x + 11.0
        ),
        "n: keyframe of action n",
    );
    cur += 20.0;
    // One swatch per kind of scene element, in the colour of its first instance.
    for kind in ["table", "wall", "obstacle", "drawer", "tray", "object"] {
        let Some(item) = items.iter().find(|i| i.kind == kind) else {
            continue;
        };
        entry(
            s,
            cur,
            format!(
                r#"<rect x="{:.1}" y="{:.1}" width="16" height="10" fill="{}" stroke="{}" stroke-width="1"/>"#,
                x + 3.0,
                cur - 5.0,
                rgb(item.colour, 1.0),
                rgb(item.colour, 0.55)
            ),
            kind,
        );
        cur += 20.0;
    }
    let (status, detail) = match report {
        None => ("not verified".to_string(), None),
        Some(r) if r.ok => (
            "verified: ok".to_string(),
            Some(format!("{} states checked", r.checked_states)),
        ),
        Some(r) => {
            let count = |k: IssueKind| r.issues.iter().filter(|i| i.kind == k).count();
            (
                format!(
                    "verified: {} issue{}",
                    r.issues.len(),
                    if r.issues.len() == 1 { "" } else { "s" }
                ),
                Some(format!(
                    "{} collision, {} limit, {} malformed",
                    count(IssueKind::Collision),
                    count(IssueKind::JointLimit),
                    count(IssueKind::Malformed)
                )),
            )
        }
    };
    let _ = writeln!(
        s,
        r#"<text class="status" x="{x:.1}" y="{:.1}" font-weight="bold">{}</text>"#,
        cur + 8.0,
        esc(&status)
    );
    if let Some(detail) = detail {
        let _ = writeln!(
            s,
            r#"<text x="{x:.1}" y="{:.1}" font-size="10">{}</text>"#,
            cur + 22.0,
            esc(&detail)
        );
    }
    let _ = writeln!(s, "</g>");
}

/// The base positions along an issue's stretch, from `(point_index, t)` to
/// `(until_point, until_t)`.
fn stretch(base: &[Option<(f64, f64)>], issue: &Issue) -> Vec<(f64, f64)> {
    let at = |i: usize, t: f64| -> Option<(f64, f64)> {
        let a = (*base.get(i)?)?;
        if t <= 0.0 {
            return Some(a);
        }
        match base.get(i + 1).copied().flatten() {
            Some(b) => Some((a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1))),
            None => Some(a),
        }
    };
    let mut pts = Vec::new();
    pts.extend(at(issue.point_index, issue.t));
    let until = issue.until_point.max(issue.point_index);
    for i in issue.point_index + 1..=until {
        pts.extend(at(i, 0.0));
    }
    if issue.until_t > 0.0 || until == issue.point_index {
        pts.extend(at(until, issue.until_t));
    }
    pts
}

/// xy length of the base path over the usable points.
fn path_length(traj: &Trajectory) -> f64 {
    let base: Vec<Option<(f64, f64)>> = traj.points.iter().map(|q| base_xy(q)).collect();
    base.windows(2)
        .filter_map(|w| Some((w[0]?, w[1]?)))
        .map(|(a, b)| (b.0 - a.0).hypot(b.1 - a.1))
        .sum()
}

fn base_xy(q: &[f64]) -> Option<(f64, f64)> {
    match q {
        [x, y, ..] if x.is_finite() && y.is_finite() => Some((*x, *y)),
        _ => None,
    }
}

/// `rgb(r,g,b)` of a colour with components in `[0, 1]`, scaled by `factor` (darker below 1).
pub(crate) fn rgb(c: [f64; 3], factor: f64) -> String {
    let v = |x: f64| {
        let x = if x.is_finite() { x } else { 0.5 };
        (x * factor).clamp(0.0, 1.0) * 255.0
    };
    format!(
        "rgb({:.0},{:.0},{:.0})",
        v(c[0]).round(),
        v(c[1]).round(),
        v(c[2]).round()
    )
}

fn fmt_metre(v: f64) -> String {
    let v = if v == 0.0 { 0.0 } else { v };
    format!("{v:.0}")
}

/// Escapes text for XML content and attribute values; drops characters XML 1.0 forbids.
pub(crate) fn esc(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            '\t' | '\n' | '\r' => out.push(c),
            c if (c as u32) < 0x20 || c == '\u{fffe}' || c == '\u{ffff}' => {}
            c => out.push(c),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_markup() {
        assert_eq!(esc(r#"a<b>&"c'"#), "a&lt;b&gt;&amp;&quot;c&apos;");
        assert_eq!(esc("bell\u{7}"), "bell");
    }
}
