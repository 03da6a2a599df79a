//! Builds the graph of a scenario in-process and runs a few queries, printing what happened.
//!
//! `cargo run --release -p reach-server --example graph_probe -- scenarios/sorting.toml`

use std::sync::Arc;
use std::time::Instant;

use nalgebra::Point3;
use reach_core::store::MemoryStore;
use reach_core::{Engine, Workspace};

fn main() -> anyhow::Result<()> {
    let path = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "scenarios/sorting.toml".to_string());
    let ws = Arc::new(Workspace::load(std::path::Path::new(&path))?);
    let engine = Engine::open(Arc::clone(&ws), Arc::new(MemoryStore::new()))?;
    let t = Instant::now();
    let report = engine.build(&mut |_| {})?;
    println!(
        "built {} nodes, {} edges ({} samples, {} rejected, {} bridges) in {:.1} ms",
        report.nodes,
        report.edges,
        report.samples,
        report.rejected,
        report.bridges,
        t.elapsed().as_secs_f64() * 1e3
    );
    let pairs = [
        ((1.6, 0.3, 0.75), (0.0, 1.9, 0.8)),
        ((2.4, -0.2, 0.75), (0.0, -1.9, 0.8)),
        ((2.4, 0.5, 0.8), (1.6, -0.5, 0.8)),
        ((0.0, -1.9, 0.8), (0.0, 1.9, 0.8)),
    ];
    for ((a, b, c), (d, e, f)) in pairs {
        let (s, g) = (Point3::new(a, b, c), Point3::new(d, e, f));
        for _ in 0..2 {
            let t = Instant::now();
            match engine.query_path(&s, &g) {
                Ok(r) => println!(
                    "{s:?} -> {g:?}: {} waypoints, cost {:.3}, library {}, {:?} in {:.2} ms",
                    r.path.len(),
                    r.cost,
                    r.from_library,
                    r.repairs,
                    t.elapsed().as_secs_f64() * 1e3
                ),
                Err(e) => println!(
                    "{s:?} -> {g:?}: {e} ({:.2} ms)",
                    t.elapsed().as_secs_f64() * 1e3
                ),
            }
        }
    }
    println!("{:?}", engine.stats());
    Ok(())
}
