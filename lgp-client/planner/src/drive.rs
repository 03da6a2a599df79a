//! How far the base drives between two stances round the static world.
//!
//! A [`DriveMap`] is a coarse occupancy grid of where the base's centre may stand: a cell is
//! blocked when a static body lies closer to it than the robot's own body reaches at that
//! body's height. The robot's reach at each height comes from its collision geometry at the
//! start posture, as the least distance from the base's centre to the side of each geometry
//! that encloses that centre (the robot may turn, so its narrowest side counts): for the PR2,
//! 0.33 m at the height of the base box and 0.06 m at the torso's (it stands with its front
//! against a table edge and its base under the top). The distance between two points is the
//! straight line when the grid sees no obstacle on it, else the grid's shortest 8-connected path
//! pulled taut (each point joined to the farthest later one in view).
//!
//! It is an estimate for ranking and for deciding whether another action order may drive less,
//! not a motion plan: it ignores the movable objects and the arm, and assumes the base can turn
//! wherever it stands.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use robots::{CollisionWorld, FkState, RobotModel};

/// Edge of a grid cell, metres.
pub const CELL_M: f64 = 0.05;
/// Free space round the world's bodies, the start and the graph's box, metres.
const PAD_M: f64 = 1.0;
/// Most cells a map has (a 25 x 25 m floor at 5 cm); larger worlds get coarser cells.
const MAX_CELLS: usize = 250_000;

/// One height band of the robot's body: from `z0` to `z1` its sides are at least `reach` from
/// the base's centre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Band {
    /// Bottom, metres above the floor.
    pub z0: f64,
    /// Top, metres above the floor.
    pub z1: f64,
    /// Least distance from the base's centre to the side, metres.
    pub reach: f64,
}

/// The robot's body as height bands, from its collision geometry at configuration `q` moved to
/// the origin (base x, y and yaw zero). Geometries whose box does not enclose the base's centre
/// in xy (an arm held out, the PR2's rear spine) give no band: they bound nothing for certain.
pub fn body_bands(model: &RobotModel, q: &[f64]) -> Vec<Band> {
    let mut at_origin = q.to_vec();
    for v in at_origin.iter_mut().take(3) {
        *v = 0.0;
    }
    let mut state = FkState::new(model);
    state.update(model, &at_origin);
    state
        .geometry_aabbs(model)
        .into_iter()
        .filter_map(|(_, lo, hi)| {
            let reach = hi.x.min(-lo.x).min(hi.y).min(-lo.y);
            (reach > 0.0 && hi.z > lo.z).then_some(Band {
                z0: lo.z,
                z1: hi.z,
                reach,
            })
        })
        .collect()
}

/// An occupancy grid of the base's centre over the static world (module docs).
#[derive(Debug, Clone)]
pub struct DriveMap {
    x0: f64,
    y0: f64,
    cell: f64,
    nx: usize,
    ny: usize,
    blocked: Vec<bool>,
}

impl DriveMap {
    /// The map of `world` for a robot of `bands`, covering the world's bodies, `extra` points
    /// (the start, the graph's box corners) and [`PAD_M`] round them.
    pub fn new(world: &CollisionWorld, bands: &[Band], extra: &[(f64, f64)]) -> DriveMap {
        let mut lo = (f64::INFINITY, f64::INFINITY);
        let mut hi = (f64::NEG_INFINITY, f64::NEG_INFINITY);
        let mut grow = |x: f64, y: f64| {
            if x.is_finite() && y.is_finite() {
                lo = (lo.0.min(x), lo.1.min(y));
                hi = (hi.0.max(x), hi.1.max(y));
            }
        };
        for b in world.bodies() {
            let (a, z) = b.aabb();
            grow(a.x, a.y);
            grow(z.x, z.y);
        }
        for &(x, y) in extra {
            grow(x, y);
        }
        if !lo.0.is_finite() {
            lo = (0.0, 0.0);
            hi = (0.0, 0.0);
        }
        let (x0, y0) = (lo.0 - PAD_M, lo.1 - PAD_M);
        let (w, h) = (hi.0 - lo.0 + 2.0 * PAD_M, hi.1 - lo.1 + 2.0 * PAD_M);
        let cell = CELL_M.max((w * h / MAX_CELLS as f64).sqrt());
        let nx = (w / cell).ceil() as usize + 1;
        let ny = (h / cell).ceil() as usize + 1;
        let mut map = DriveMap {
            x0,
            y0,
            cell,
            nx,
            ny,
            blocked: vec![false; nx * ny],
        };
        for b in world.bodies() {
            let (a, z) = b.aabb();
            // The most the robot reaches at any height the body spans.
            let reach = bands
                .iter()
                .filter(|band| band.z0 < z.z && band.z1 > a.z)
                .map(|band| band.reach)
                .fold(0.0, f64::max);
            if reach <= 0.0 {
                continue;
            }
            let outline = robots::footprint::footprint_polygon(&b.shape, &b.world_from_body);
            map.block_near(&outline, reach);
        }
        map
    }

    /// Blocks every cell whose centre lies within `reach` of the convex polygon `outline`.
    fn block_near(&mut self, outline: &[(f64, f64)], reach: f64) {
        if outline.is_empty() {
            return;
        }
        let (mut lx, mut ly, mut hx, mut hy) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for &(x, y) in outline {
            lx = lx.min(x);
            ly = ly.min(y);
            hx = hx.max(x);
            hy = hy.max(y);
        }
        let (i0, j0) = self.cell_of(lx - reach, ly - reach);
        let (i1, j1) = self.cell_of(hx + reach, hy + reach);
        for j in j0..=j1 {
            for i in i0..=i1 {
                let c = self.centre(i, j);
                if polygon_distance(outline, c) < reach {
                    self.blocked[j * self.nx + i] = true;
                }
            }
        }
    }

    /// The cell containing `(x, y)`, clamped into the grid.
    fn cell_of(&self, x: f64, y: f64) -> (usize, usize) {
        let f = |v: f64, n: usize| ((v / self.cell).round().max(0.0) as usize).min(n - 1);
        (f(x - self.x0, self.nx), f(y - self.y0, self.ny))
    }

    fn centre(&self, i: usize, j: usize) -> (f64, f64) {
        (
            self.x0 + i as f64 * self.cell,
            self.y0 + j as f64 * self.cell,
        )
    }

    fn inside(&self, x: f64, y: f64) -> bool {
        let (ax, ay) = (x - self.x0, y - self.y0);
        ax >= 0.0
            && ay >= 0.0
            && ax <= (self.nx - 1) as f64 * self.cell
            && ay <= (self.ny - 1) as f64 * self.cell
    }

    /// Whether the base's centre may stand at `(x, y)` (outside the map: yes).
    pub fn free(&self, x: f64, y: f64) -> bool {
        if !self.inside(x, y) {
            return true;
        }
        let (i, j) = self.cell_of(x, y);
        !self.blocked[j * self.nx + i]
    }

    /// Whether the straight drive from `a` to `b` keeps to free cells (sampled at half a cell).
    pub fn in_view(&self, a: (f64, f64), b: (f64, f64)) -> bool {
        let d = (b.0 - a.0).hypot(b.1 - a.1);
        let n = (d / (0.5 * self.cell)).ceil().max(1.0) as usize;
        (0..=n).all(|k| {
            let t = k as f64 / n as f64;
            self.free(a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1))
        })
    }

    /// The length of the drive from `a` to `b` round the blocked cells, metres: the straight
    /// line when it is in view; else the grid's shortest path, pulled taut. An end standing in a
    /// blocked cell starts from the nearest free one (plus the straight step to it). When no
    /// path joins them, or an end is off the map, the straight line: the estimate then never
    /// exceeds the truth.
    pub fn distance(&self, a: (f64, f64), b: (f64, f64)) -> f64 {
        let straight = (b.0 - a.0).hypot(b.1 - a.1);
        if !straight.is_finite() || !self.inside(a.0, a.1) || !self.inside(b.0, b.1) {
            return straight;
        }
        if self.in_view(a, b) {
            return straight;
        }
        let (Some(sa), Some(sb)) = (self.nearest_free(a), self.nearest_free(b)) else {
            return straight;
        };
        let Some(cells) = self.astar(sa, sb) else {
            return straight;
        };
        let mut pts: Vec<(f64, f64)> = Vec::with_capacity(cells.len() + 2);
        pts.push(a);
        pts.extend(cells.iter().map(|&(i, j)| self.centre(i, j)));
        pts.push(b);
        // Pull taut: from each point, on to the farthest later one in view (the ends may sit in
        // blocked cells, so their neighbours are joined as they are).
        let mut length = 0.0;
        let mut at = 0;
        while at + 1 < pts.len() {
            let mut next = at + 1;
            for k in (at + 2..pts.len()).rev() {
                if self.in_view(pts[at], pts[k]) {
                    next = k;
                    break;
                }
            }
            length += (pts[next].0 - pts[at].0).hypot(pts[next].1 - pts[at].1);
            at = next;
        }
        length.max(straight)
    }

    /// The free cell nearest `p` (its own when free), breadth first; `None` when none is.
    fn nearest_free(&self, p: (f64, f64)) -> Option<(usize, usize)> {
        let start = self.cell_of(p.0, p.1);
        let index = |(i, j): (usize, usize)| j * self.nx + i;
        if !self.blocked[index(start)] {
            return Some(start);
        }
        let mut seen = vec![false; self.blocked.len()];
        let mut queue = std::collections::VecDeque::from([start]);
        seen[index(start)] = true;
        while let Some(c) = queue.pop_front() {
            if !self.blocked[index(c)] {
                return Some(c);
            }
            for n in self.neighbours(c) {
                if !seen[index(n.0)] {
                    seen[index(n.0)] = true;
                    queue.push_back(n.0);
                }
            }
        }
        None
    }

    /// The 8 neighbours of a cell inside the grid, with the step's length in cells.
    fn neighbours(&self, (i, j): (usize, usize)) -> impl Iterator<Item = ((usize, usize), f64)> {
        let (nx, ny) = (self.nx as i64, self.ny as i64);
        const STEPS: [(i64, i64); 8] = [
            (1, 0),
            (-1, 0),
            (0, 1),
            (0, -1),
            (1, 1),
            (1, -1),
            (-1, 1),
            (-1, -1),
        ];
        STEPS.iter().filter_map(move |&(di, dj)| {
            let (a, b) = (i as i64 + di, j as i64 + dj);
            (a >= 0 && b >= 0 && a < nx && b < ny).then(|| {
                let len = if di != 0 && dj != 0 {
                    std::f64::consts::SQRT_2
                } else {
                    1.0
                };
                ((a as usize, b as usize), len)
            })
        })
    }

    /// A* over free cells with the octile distance; the cells from `from` to `to`.
    fn astar(&self, from: (usize, usize), to: (usize, usize)) -> Option<Vec<(usize, usize)>> {
        let index = |(i, j): (usize, usize)| j * self.nx + i;
        let octile = |(i, j): (usize, usize)| {
            let dx = i.abs_diff(to.0) as f64;
            let dy = j.abs_diff(to.1) as f64;
            dx.max(dy) + (std::f64::consts::SQRT_2 - 1.0) * dx.min(dy)
        };
        let mut g = vec![f64::INFINITY; self.blocked.len()];
        let mut parent = vec![usize::MAX; self.blocked.len()];
        let mut open = BinaryHeap::new();
        g[index(from)] = 0.0;
        open.push(Open {
            f: octile(from),
            cell: from,
        });
        while let Some(Open { f, cell }) = open.pop() {
            if cell == to {
                let mut path = vec![cell];
                let mut k = index(cell);
                while parent[k] != usize::MAX {
                    k = parent[k];
                    path.push((k % self.nx, k / self.nx));
                }
                path.reverse();
                return Some(path);
            }
            let gc = g[index(cell)];
            if f > gc + octile(cell) + 1e-9 {
                continue;
            }
            for (n, len) in self.neighbours(cell) {
                let k = index(n);
                // No corner cutting: a diagonal step needs both side cells free.
                if self.blocked[k]
                    || self.blocked[n.1 * self.nx + cell.0]
                    || self.blocked[cell.1 * self.nx + n.0]
                {
                    continue;
                }
                let gn = gc + len;
                if gn < g[k] {
                    g[k] = gn;
                    parent[k] = index(cell);
                    open.push(Open {
                        f: gn + octile(n),
                        cell: n,
                    });
                }
            }
        }
        None
    }
}

/// An entry of A*'s open list, least `f` first.
struct Open {
    f: f64,
    cell: (usize, usize),
}

impl PartialEq for Open {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Open {}
impl PartialOrd for Open {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Open {
    fn cmp(&self, other: &Self) -> Ordering {
        other.f.total_cmp(&self.f)
    }
}

/// Distance from `p` to the convex polygon `poly`, in either winding (0 inside; a single point
/// or segment works too).
fn polygon_distance(poly: &[(f64, f64)], p: (f64, f64)) -> f64 {
    let n = poly.len();
    if n == 1 {
        return (p.0 - poly[0].0).hypot(p.1 - poly[0].1);
    }
    // Inside: on the same side of every edge.
    let (mut left, mut right) = (n >= 3, n >= 3);
    let mut best = f64::INFINITY;
    for k in 0..n {
        let a = poly[k];
        let b = poly[(k + 1) % n];
        let (ex, ey) = (b.0 - a.0, b.1 - a.1);
        let (px, py) = (p.0 - a.0, p.1 - a.1);
        let side = ex * py - ey * px;
        left &= side >= 0.0;
        right &= side <= 0.0;
        let len2 = ex * ex + ey * ey;
        let t = if len2 > 0.0 {
            ((px * ex + py * ey) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        best = best.min((px - t * ex).hypot(py - t * ey));
    }
    if left || right { 0.0 } else { best }
}

/// The map a task's planner uses: its static world, its robot's body at the start posture,
/// covering the start and the graph's box.
pub fn task_map(task: &crate::task::Task) -> DriveMap {
    let ws = &task.workspace;
    let bands = body_bands(ws.model(), &task.start);
    let p = ws.params();
    let extra = [
        (task.start[0], task.start[1]),
        (p.bounds_min[0], p.bounds_min[1]),
        (p.bounds_max[0], p.bounds_max[1]),
    ];
    DriveMap::new(ws.world(), &bands, &extra)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Vector3};
    use robots::Shape;

    fn wall_world() -> CollisionWorld {
        let mut w = CollisionWorld::new();
        // A wall along y = 0 from x = -5 to x = 1, 1 m tall: the way round is east of x = 1.
        w.add(
            "wall",
            Shape::Box {
                half_extents: Vector3::new(3.0, 0.05, 0.5),
            },
            Isometry3::translation(-2.0, 0.0, 0.5),
        )
        .unwrap();
        w
    }

    fn disc(reach: f64) -> Vec<Band> {
        vec![Band {
            z0: 0.0,
            z1: 0.3,
            reach,
        }]
    }

    #[test]
    fn polygon_distance_in_either_winding() {
        let ccw = [(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0)];
        let cw: Vec<(f64, f64)> = ccw.iter().rev().copied().collect();
        for poly in [&ccw[..], &cw[..]] {
            assert_eq!(polygon_distance(poly, (1.0, 1.0)), 0.0, "{poly:?}");
            assert!((polygon_distance(poly, (3.0, 1.0)) - 1.0).abs() < 1e-12);
            assert!((polygon_distance(poly, (3.0, 3.0)) - 2f64.sqrt()).abs() < 1e-12);
        }
        // A segment and a point.
        assert!((polygon_distance(&[(0.0, 0.0), (2.0, 0.0)], (1.0, 0.5)) - 0.5).abs() < 1e-12);
        assert!((polygon_distance(&[(1.0, 1.0)], (1.0, 2.0)) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn straight_when_in_view() {
        let map = DriveMap::new(&wall_world(), &disc(0.3), &[]);
        let d = map.distance((-1.0, 1.0), (1.0, 2.0));
        assert!((d - 5f64.sqrt()).abs() < 1e-12, "{d}");
    }

    #[test]
    fn round_the_end_of_a_wall() {
        let map = DriveMap::new(&wall_world(), &disc(0.3), &[]);
        assert!(!map.free(0.0, 0.2));
        assert!(map.free(0.0, 0.4));
        // From (0, 1) to (0, -1): round the wall's end at x = 1 with 0.3 m to spare, at least
        // 2 * hypot(1.3, 1) = 3.28 m; the taut grid path is within 10 % of that, not 2 m.
        let d = map.distance((0.0, 1.0), (0.0, -1.0));
        assert!(d > 3.28 && d < 3.6, "{d}");
    }

    #[test]
    fn a_body_above_the_robot_is_no_obstacle() {
        let mut w = CollisionWorld::new();
        // A shelf from 1.5 to 1.6 m: above the 0.3 m body band.
        w.add(
            "shelf",
            Shape::Box {
                half_extents: Vector3::new(3.0, 0.5, 0.05),
            },
            Isometry3::translation(0.0, 0.0, 1.55),
        )
        .unwrap();
        let map = DriveMap::new(&w, &disc(0.3), &[]);
        assert!(map.free(0.0, 0.0));
        assert!((map.distance((0.0, 2.0), (0.0, -2.0)) - 4.0).abs() < 1e-12);
    }

    #[test]
    fn enclosed_target_falls_back_to_the_straight_line() {
        let mut w = CollisionWorld::new();
        // A closed pen round (3, 0).
        for (x, y, hx, hy) in [
            (3.0, 1.0, 1.05, 0.05),
            (3.0, -1.0, 1.05, 0.05),
            (2.0, 0.0, 0.05, 1.05),
            (4.0, 0.0, 0.05, 1.05),
        ] {
            w.add(
                "pen",
                Shape::Box {
                    half_extents: Vector3::new(hx, hy, 0.5),
                },
                Isometry3::translation(x, y, 0.5),
            )
            .unwrap();
        }
        let map = DriveMap::new(&w, &disc(0.3), &[]);
        let d = map.distance((0.0, 0.0), (3.0, 0.0));
        assert!((d - 3.0).abs() < 1e-12, "{d}");
    }
}
