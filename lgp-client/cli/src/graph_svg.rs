//! The reachability graph drawn top-down before and after a set of queries (the paper's Fig. 7),
//! written as SVG by hand in the style of [`crate::svg`].
//!
//! Two panels side by side show the scene (as in the plan picture) with the graph over it: edges
//! as thin grey lines between their nodes' xy positions, nodes as small dots shaded by height.
//! The second panel marks what the queries changed: nodes and edges added since the first
//! snapshot in green, edges and nodes removed (present before and absent after, or listed among
//! the removed edges since) in red. A legend and a caption give the counts.

use std::collections::{BTreeSet, HashMap};
use std::fmt::Write as _;

use nalgebra::Point3;
use reach_core::graph::GraphSnapshot;
use robots::Scene;
use robots::scene::BodyKind;

use crate::svg::{
    Bounds, View, draw_grid, draw_scale_bar, draw_scene, esc, open_document, scene_items,
};

/// Longest side of one panel's map, pixels.
const PANEL_PX: f64 = 560.0;
/// Padding round each map for axis labels, pixels.
const PAD: f64 = 40.0;
/// Height of the title band, pixels.
const TITLE_H: f64 = 36.0;
/// Height of a panel's heading band, pixels.
const HEAD_H: f64 = 22.0;
/// Height of the band below the maps (scale bar, caption), pixels.
const BOTTOM_H: f64 = 80.0;
/// Width of the legend column, pixels.
const LEGEND_W: f64 = 220.0;
/// Height above a tray's centre of a query's end-effector target, metres.
pub const TARGET_ABOVE: f64 = 0.05;

/// Colour of unchanged edges.
const EDGE_COLOUR: &str = "#9a9a9a";
/// Colour of what the queries added.
pub const ADDED_COLOUR: &str = "#1a9e2e";
/// Colour of what the queries removed.
pub const REMOVED_COLOUR: &str = "#e00000";

/// What changed between two snapshots of one graph.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct GraphDiff {
    /// Ids of nodes in the second snapshot only.
    pub added_nodes: BTreeSet<u32>,
    /// Ids of nodes in the first snapshot only.
    pub removed_nodes: BTreeSet<u32>,
    /// Edges (smaller id first) in the second snapshot only.
    pub added_edges: BTreeSet<(u32, u32)>,
    /// Edges (smaller id first) in the first snapshot and not the second, or listed among the
    /// second snapshot's removed edges and not the first's.
    pub removed_edges: BTreeSet<(u32, u32)>,
}

impl GraphDiff {
    /// The changes from `before` to `after`.
    pub fn between(before: &GraphSnapshot, after: &GraphSnapshot) -> GraphDiff {
        let ids = |g: &GraphSnapshot| g.nodes.iter().map(|n| n.id).collect::<BTreeSet<u32>>();
        let edges = |g: &GraphSnapshot| {
            g.edges
                .iter()
                .map(|&(a, b, _)| (a.min(b), a.max(b)))
                .collect::<BTreeSet<(u32, u32)>>()
        };
        let listed = |g: &GraphSnapshot| {
            g.removed
                .iter()
                .map(|r| (r.from_id.min(r.to_id), r.from_id.max(r.to_id)))
                .collect::<BTreeSet<(u32, u32)>>()
        };
        let (ids_b, ids_a) = (ids(before), ids(after));
        let (edges_b, edges_a) = (edges(before), edges(after));
        let listed_b = listed(before);
        let mut removed_edges: BTreeSet<(u32, u32)> =
            edges_b.difference(&edges_a).copied().collect();
        removed_edges.extend(
            listed(after)
                .difference(&listed_b)
                .filter(|e| !edges_a.contains(e)),
        );
        GraphDiff {
            added_nodes: ids_a.difference(&ids_b).copied().collect(),
            removed_nodes: ids_b.difference(&ids_a).copied().collect(),
            added_edges: edges_a.difference(&edges_b).copied().collect(),
            removed_edges,
        }
    }
}

/// How the queries between the two snapshots went.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct QueryTally {
    /// Queries asked.
    pub asked: usize,
    /// Queries answered with a path.
    pub answered: usize,
    /// Queries that failed (bad or unreachable point, no path).
    pub failed: usize,
}

/// End-effector targets for `n` path queries in `scene`: from each object's centre to a
/// support's, in turn, each end moved by up to 3 cm in x and y (seeded by `seed`, so that the
/// queries differ and the library does not answer them all). The supports are the trays'
/// centres raised by [`TARGET_ABOVE`], or, without trays, the tables' top centres (cabinet
/// steps included) raised by it.
/// Empty when the scene has no object or no support.
pub fn query_targets(scene: &Scene, n: usize, seed: u64) -> Vec<(Point3<f64>, Point3<f64>)> {
    use rand::rngs::SmallRng;
    use rand::{RngExt, SeedableRng};

    let objects: Vec<Point3<f64>> = scene
        .objects
        .iter()
        .map(|o| Point3::from(o.world_from_object.translation.vector))
        .collect();
    let mut supports: Vec<Point3<f64>> = scene
        .trays
        .iter()
        .map(|t| {
            let c = t.world_from_tray.translation.vector;
            Point3::new(c.x, c.y, c.z + TARGET_ABOVE)
        })
        .collect();
    if supports.is_empty() {
        supports = scene
            .bodies
            .iter()
            .chain(scene.cabinets.iter().flat_map(|c| &c.parts))
            .filter(|b| b.kind == BodyKind::Table)
            .map(|b| {
                let c = b.world_from_body.translation.vector;
                let top = crate::svg::shape_top(&b.shape, &b.world_from_body);
                Point3::new(c.x, c.y, top + TARGET_ABOVE)
            })
            .collect();
    }
    if objects.is_empty() || supports.is_empty() {
        return Vec::new();
    }
    let mut rng = SmallRng::seed_from_u64(seed);
    let mut jitter = |p: &Point3<f64>| {
        Point3::new(
            p.x + rng.random_range(-0.03..=0.03),
            p.y + rng.random_range(-0.03..=0.03),
            p.z,
        )
    };
    (0..n)
        .map(|i| {
            let from = jitter(&objects[i % objects.len()]);
            let to = jitter(&supports[(i / objects.len()) % supports.len()]);
            (from, to)
        })
        .collect()
}

/// Renders the two snapshots over the scene as an SVG document (UTF-8 text starting with
/// `<svg`): "before" on the left, "after N queries" on the right with the changes of
/// [`GraphDiff::between`] marked, a legend, and a caption with the counts.
pub fn graph_svg(
    scene: &Scene,
    before: &GraphSnapshot,
    after: &GraphSnapshot,
    tally: &QueryTally,
    title: &str,
) -> String {
    let items = scene_items(scene);
    let diff = GraphDiff::between(before, after);
    let xy = |g: &GraphSnapshot| -> Vec<(f64, f64)> {
        g.nodes
            .iter()
            .map(|n| (n.position[0], n.position[1]))
            .collect()
    };
    let bounds = Bounds::fit(
        items
            .iter()
            .flat_map(|i| i.footprint.outline())
            .chain(xy(before))
            .chain(xy(after)),
    );
    let scale = bounds.scale_for(PANEL_PX);
    let map_w = bounds.width() * scale;
    let map_h = bounds.height() * scale;
    let panel_w = PAD + map_w + PAD * 0.5;
    let width = 2.0 * panel_w + LEGEND_W;
    let oy = TITLE_H + HEAD_H + PAD * 0.25;
    let height = oy + map_h + BOTTOM_H;

    // Height range of every node, for the dots' shade.
    let (zlo, zhi) = before
        .nodes
        .iter()
        .chain(&after.nodes)
        .map(|n| n.position[2])
        .filter(|z| z.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), z| {
            (lo.min(z), hi.max(z))
        });
    let zrange = if zlo.is_finite() {
        (zlo, zhi)
    } else {
        (0.0, 1.0)
    };

    let mut s = String::with_capacity(64 * 1024);
    open_document(&mut s, width, height, title);
    let _ = writeln!(
        s,
        r##"<text class="title" x="{PAD:.1}" y="24" font-size="16" font-weight="bold" fill="#111111">{}</text>"##,
        esc(title)
    );

    let panels = [
        (
            "before",
            "before".to_string(),
            before,
            None,
            format!("{} nodes, {} edges", before.nodes.len(), before.edges.len()),
        ),
        (
            "after",
            format!(
                "after {} quer{}",
                tally.asked,
                if tally.asked == 1 { "y" } else { "ies" }
            ),
            after,
            Some(&diff),
            format!(
                "{} nodes, {} edges: {} nodes and {} edges added, {} edges and {} nodes removed",
                after.nodes.len(),
                after.edges.len(),
                diff.added_nodes.len(),
                diff.added_edges.len(),
                diff.removed_edges.len(),
                diff.removed_nodes.len()
            ),
        ),
    ];
    for (k, (class, heading, snap, marks, caption)) in panels.iter().enumerate() {
        let view = View {
            xmin: bounds.xmin,
            ymax: bounds.ymax,
            scale,
            ox: k as f64 * panel_w + PAD,
            oy,
        };
        let _ = writeln!(s, r#"<g class="panel {class}">"#);
        let _ = writeln!(
            s,
            r##"<text class="heading" x="{:.1}" y="{:.1}" font-size="14" font-weight="bold" fill="#111111">{}</text>"##,
            view.ox,
            TITLE_H + HEAD_H * 0.6,
            esc(heading)
        );
        draw_grid(&mut s, &view, &bounds);
        draw_scene(&mut s, &view, &items);
        draw_graph(&mut s, &view, snap, before, *marks, zrange);
        draw_scale_bar(&mut s, view.ox, oy + map_h + 28.0, scale);
        let _ = writeln!(
            s,
            r##"<text class="caption" x="{:.1}" y="{:.1}" font-size="11" fill="#222222">{}</text>"##,
            view.ox,
            oy + map_h + 52.0,
            esc(caption)
        );
        if *class == "after" {
            let _ = writeln!(
                s,
                r##"<text class="caption" x="{:.1}" y="{:.1}" font-size="11" fill="#222222">{}</text>"##,
                view.ox,
                oy + map_h + 68.0,
                esc(&format!(
                    "queries: {} answered, {} failed",
                    tally.answered, tally.failed
                ))
            );
        }
        let _ = writeln!(s, "</g>");
    }
    legend(&mut s, &items, (2.0 * panel_w, oy), zrange);
    s.push_str("</svg>\n");
    s
}

/// Edges then nodes of `snap`; with `marks`, what they list in green (added) and red (removed,
/// drawn at their positions in `before`).
fn draw_graph(
    s: &mut String,
    view: &View,
    snap: &GraphSnapshot,
    before: &GraphSnapshot,
    marks: Option<&GraphDiff>,
    zrange: (f64, f64),
) {
    let pos: HashMap<u32, [f64; 3]> = snap.nodes.iter().map(|n| (n.id, n.position)).collect();
    let old: HashMap<u32, [f64; 3]> = before.nodes.iter().map(|n| (n.id, n.position)).collect();
    let at = |id: u32| pos.get(&id).or_else(|| old.get(&id)).copied();
    let added = |e: (u32, u32)| marks.is_some_and(|d| d.added_edges.contains(&e));
    let line = |s: &mut String, a: [f64; 3], b: [f64; 3], class: &str, colour: &str, w: f64| {
        let _ = writeln!(
            s,
            r#"<line class="{class}" x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{colour}" stroke-width="{w}"/>"#,
            view.x(a[0]),
            view.y(a[1]),
            view.x(b[0]),
            view.y(b[1])
        );
    };
    let _ = writeln!(s, r#"<g class="edges" stroke-opacity="0.8">"#);
    for &(a, b, _) in &snap.edges {
        let e = (a.min(b), a.max(b));
        if added(e) {
            continue;
        }
        if let (Some(pa), Some(pb)) = (at(a), at(b)) {
            line(s, pa, pb, "edge", EDGE_COLOUR, 0.6);
        }
    }
    let _ = writeln!(s, "</g>");
    if let Some(d) = marks {
        let _ = writeln!(s, r#"<g class="changes">"#);
        for &(a, b) in &d.removed_edges {
            if let (Some(pa), Some(pb)) = (at(a), at(b)) {
                line(s, pa, pb, "removed-edge", REMOVED_COLOUR, 1.6);
            }
        }
        for &(a, b) in &d.added_edges {
            if let (Some(pa), Some(pb)) = (at(a), at(b)) {
                line(s, pa, pb, "added-edge", ADDED_COLOUR, 1.6);
            }
        }
        let _ = writeln!(s, "</g>");
    }
    let _ = writeln!(s, r#"<g class="nodes">"#);
    for n in &snap.nodes {
        if marks.is_some_and(|d| d.added_nodes.contains(&n.id)) {
            continue;
        }
        let _ = writeln!(
            s,
            r#"<circle class="node" cx="{:.1}" cy="{:.1}" r="1.8" fill="{}"/>"#,
            view.x(n.position[0]),
            view.y(n.position[1]),
            z_colour(n.position[2], zrange)
        );
    }
    if let Some(d) = marks {
        for n in snap.nodes.iter().filter(|n| d.added_nodes.contains(&n.id)) {
            let _ = writeln!(
                s,
                r##"<circle class="added-node" cx="{:.1}" cy="{:.1}" r="3" fill="{ADDED_COLOUR}" stroke="#ffffff" stroke-width="0.6"><title>node {} ({})</title></circle>"##,
                view.x(n.position[0]),
                view.y(n.position[1]),
                n.id,
                n.origin.as_str()
            );
        }
        for n in before
            .nodes
            .iter()
            .filter(|n| d.removed_nodes.contains(&n.id))
        {
            let (px, py) = (view.x(n.position[0]), view.y(n.position[1]));
            let _ = writeln!(
                s,
                r#"<path class="removed-node" d="M{:.1},{:.1}L{:.1},{:.1}M{:.1},{:.1}L{:.1},{:.1}" stroke="{REMOVED_COLOUR}" stroke-width="1.6"><title>node {} removed</title></path>"#,
                px - 3.0,
                py - 3.0,
                px + 3.0,
                py + 3.0,
                px - 3.0,
                py + 3.0,
                px + 3.0,
                py - 3.0,
                n.id
            );
        }
    }
    let _ = writeln!(s, "</g>");
}

/// A node's shade: dark blue at the lowest height of `range`, light blue at the highest.
fn z_colour(z: f64, (lo, hi): (f64, f64)) -> String {
    let t = if hi > lo && z.is_finite() {
        ((z - lo) / (hi - lo)).clamp(0.0, 1.0)
    } else {
        0.5
    };
    let mix = |a: f64, b: f64| (a + t * (b - a)).round();
    format!(
        "rgb({:.0},{:.0},{:.0})",
        mix(20.0, 140.0),
        mix(40.0, 190.0),
        mix(110.0, 240.0)
    )
}

/// Draws a legend symbol centred vertically on a pixel row.
type Symbol<'a> = Box<dyn Fn(f64) -> String + 'a>;

fn legend(s: &mut String, items: &[crate::svg::Item], (x, y0): (f64, f64), zrange: (f64, f64)) {
    let _ = writeln!(s, r##"<g class="legend" font-size="11" fill="#222222">"##);
    let _ = writeln!(
        s,
        r#"<text x="{x:.1}" y="{:.1}" font-size="12" font-weight="bold">Legend</text>"#,
        y0 + 10.0
    );
    let line = |y: f64, colour: &str, w: f64| {
        format!(
            r#"<line x1="{x:.1}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="{colour}" stroke-width="{w}"/>"#,
            x + 22.0
        )
    };
    let dot = |y: f64, colour: &str, r: f64| {
        format!(
            r#"<circle cx="{:.1}" cy="{y:.1}" r="{r}" fill="{colour}"/>"#,
            x + 11.0
        )
    };
    let cross = |y: f64| {
        format!(
            r#"<path d="M{:.1},{:.1}L{:.1},{:.1}M{:.1},{:.1}L{:.1},{:.1}" stroke="{REMOVED_COLOUR}" stroke-width="1.6"/>"#,
            x + 8.0,
            y - 3.0,
            x + 14.0,
            y + 3.0,
            x + 8.0,
            y + 3.0,
            x + 14.0,
            y - 3.0
        )
    };
    let swatch = |y: f64, colour: [f64; 3]| {
        format!(
            r#"<rect x="{:.1}" y="{:.1}" width="16" height="10" fill="{}" stroke="{}" stroke-width="1"/>"#,
            x + 3.0,
            y - 5.0,
            crate::svg::rgb(colour, 1.0),
            crate::svg::rgb(colour, 0.55)
        )
    };
    let (low, high) = (z_colour(zrange.0, zrange), z_colour(zrange.1, zrange));
    let mut entries: Vec<(Symbol<'_>, String)> = vec![
        (Box::new(|y| line(y, EDGE_COLOUR, 1.0)), "edge".to_string()),
        (
            Box::new(|y| dot(y, &low, 2.5)),
            format!("node, z = {:.2} m", zrange.0),
        ),
        (
            Box::new(|y| dot(y, &high, 2.5)),
            format!("node, z = {:.2} m", zrange.1),
        ),
        (
            Box::new(|y| dot(y, ADDED_COLOUR, 3.0)),
            "node added (after)".to_string(),
        ),
        (
            Box::new(|y| line(y, ADDED_COLOUR, 1.6)),
            "edge added (after)".to_string(),
        ),
        (
            Box::new(|y| line(y, REMOVED_COLOUR, 1.6)),
            "edge removed (after)".to_string(),
        ),
        (Box::new(cross), "node removed (after)".to_string()),
    ];
    // One swatch per kind of scene element, in the colour of its first instance.
    for kind in ["table", "wall", "obstacle", "drawer", "tray", "object"] {
        if let Some(item) = items.iter().find(|i| i.kind == kind) {
            let colour = item.colour;
            entries.push((Box::new(move |y| swatch(y, colour)), kind.to_string()));
        }
    }
    for (k, (symbol, label)) in entries.iter().enumerate() {
        let y = y0 + 30.0 + 20.0 * k as f64;
        let _ = writeln!(s, "{}", symbol(y));
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}">{}</text>"#,
            x + 30.0,
            y + 4.0,
            esc(label)
        );
    }
    let _ = writeln!(s, "</g>");
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

    use reach_core::graph::{Edge, GraphCounters, Node, NodeOrigin, RemovedEdge};

    use super::*;

    fn empty_scene() -> Scene {
        Scene::from_toml_str(r#"name = "empty""#, "test").unwrap()
    }

    fn node(id: u32, x: f64, y: f64, origin: NodeOrigin) -> Node {
        Node {
            id,
            position: [x, y, 0.8],
            q: vec![0.0; 3],
            ik_cost: 0.0,
            origin,
        }
    }

    fn edge(a: u32, b: u32) -> (u32, u32, Edge) {
        (
            a,
            b,
            Edge {
                cost: 1.0,
                checked: false,
            },
        )
    }

    fn snapshot(nodes: Vec<Node>, edges: Vec<(u32, u32, Edge)>) -> GraphSnapshot {
        GraphSnapshot {
            next_id: nodes.iter().map(|n| n.id + 1).max().unwrap_or(0),
            nodes,
            edges,
            removed: Vec::new(),
            built: true,
            build_seconds: 0.0,
            counters: GraphCounters::default(),
        }
    }

    /// Three nodes in a triangle; after: edge 0-1 removed, node 3 and edge 2-3 added.
    fn pair() -> (GraphSnapshot, GraphSnapshot) {
        let nodes = vec![
            node(0, 0.0, 0.0, NodeOrigin::Sampled),
            node(1, 1.0, 0.0, NodeOrigin::Sampled),
            node(2, 0.5, 1.0, NodeOrigin::Sampled),
        ];
        let before = snapshot(nodes.clone(), vec![edge(0, 1), edge(0, 2), edge(1, 2)]);
        let mut after_nodes = nodes;
        after_nodes.push(node(3, 1.5, 1.5, NodeOrigin::Endpoint));
        let mut after = snapshot(after_nodes, vec![edge(0, 2), edge(1, 2), edge(2, 3)]);
        after.removed.push(RemovedEdge {
            from_id: 1,
            to_id: 0,
            reason: "hits the table".to_string(),
        });
        (before, after)
    }

    #[test]
    fn diff_finds_added_and_removed() {
        let (before, after) = pair();
        let d = GraphDiff::between(&before, &after);
        assert_eq!(d.added_nodes, BTreeSet::from([3]));
        assert!(d.removed_nodes.is_empty());
        assert_eq!(d.added_edges, BTreeSet::from([(2, 3)]));
        assert_eq!(d.removed_edges, BTreeSet::from([(0, 1)]));
        // Nothing changed between a snapshot and itself.
        assert_eq!(GraphDiff::between(&after, &after), GraphDiff::default());
    }

    #[test]
    fn picture_marks_changes_and_counts_them() {
        let (before, after) = pair();
        let tally = QueryTally {
            asked: 2,
            answered: 1,
            failed: 1,
        };
        let svg = graph_svg(&empty_scene(), &before, &after, &tally, "test <graph>");
        assert!(svg.starts_with("<svg"));
        assert!(svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains("test &lt;graph&gt;"));
        assert!(svg.contains(">before<"));
        assert!(svg.contains(">after 2 queries<"));
        // The added node is green, the removed edge red, in the "after" panel only.
        let after_panel = &svg[svg.find(r#"class="panel after""#).unwrap()..];
        let before_panel = &svg[..svg.find(r#"class="panel after""#).unwrap()];
        let added = after_panel
            .lines()
            .find(|l| l.contains(r#"class="added-node""#))
            .unwrap();
        assert!(added.contains(ADDED_COLOUR), "{added}");
        assert!(added.contains("node 3 (endpoint)"), "{added}");
        assert_eq!(after_panel.matches(r#"class="added-edge""#).count(), 1);
        let removed = after_panel
            .lines()
            .find(|l| l.contains(r#"class="removed-edge""#))
            .unwrap();
        assert!(removed.contains(REMOVED_COLOUR), "{removed}");
        assert!(!before_panel.contains("added-"));
        assert!(!before_panel.contains("removed-"));
        // Before: three edges drawn grey; after: two grey plus the green one.
        assert_eq!(before_panel.matches(r#"class="edge""#).count(), 3);
        assert_eq!(after_panel.matches(r#"class="edge""#).count(), 2);
        // Counts in the captions.
        assert!(svg.contains(">3 nodes, 3 edges<"));
        assert!(svg.contains(
            ">4 nodes, 3 edges: 1 nodes and 1 edges added, 1 edges and 0 nodes removed<"
        ));
        assert!(svg.contains(">queries: 1 answered, 1 failed<"));
    }

    #[test]
    fn removed_node_is_a_red_cross() {
        let (before, mut after) = pair();
        after.nodes.retain(|n| n.id != 1);
        after.edges.retain(|e| e.0 != 1 && e.1 != 1);
        let d = GraphDiff::between(&before, &after);
        assert_eq!(d.removed_nodes, BTreeSet::from([1]));
        assert_eq!(d.removed_edges, BTreeSet::from([(0, 1), (1, 2)]));
        let svg = graph_svg(&empty_scene(), &before, &after, &QueryTally::default(), "t");
        let cross = svg
            .lines()
            .find(|l| l.contains(r#"class="removed-node""#))
            .unwrap();
        assert!(cross.contains(REMOVED_COLOUR));
        assert_eq!(svg.matches(r#"class="removed-edge""#).count(), 2);
    }

    #[test]
    fn targets_go_from_objects_to_trays() {
        let scene = Scene::from_toml_str(
            r#"
            name = "t"
            [[box]]
            name = "table"
            kind = "table"
            size = [0.6, 1.4, 0.1]
            position = [1.1, 0.0, 0.65]
            [[tray]]
            name = "tray"
            on = "table"
            size = [0.3, 0.4, 0.03]
            position = [1.0, 0.45]
            [[object]]
            name = "a"
            on = "table"
            size = [0.05, 0.05, 0.1]
            position = [1.0, -0.4]
            "#,
            "test",
        )
        .unwrap();
        let t = query_targets(&scene, 4, 7);
        assert_eq!(t.len(), 4);
        let tray = scene.trays[0].world_from_tray.translation.vector;
        for (from, to) in &t {
            assert!((from.x - 1.0).abs() <= 0.03 + 1e-12);
            assert!((from.y + 0.4).abs() <= 0.03 + 1e-12);
            assert!((to.z - tray.z - TARGET_ABOVE).abs() < 1e-12);
            assert!((to.y - 0.45).abs() <= 0.03 + 1e-12);
        }
        assert_ne!(t[0], t[1]);
        assert_eq!(t, query_targets(&scene, 4, 7));
        assert!(query_targets(&empty_scene(), 4, 7).is_empty());
    }
}
