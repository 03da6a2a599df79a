//! The two ReachOracle adapters answer alike: the in-process engine, and a real reach-server
//! (its service on 127.0.0.1:0, talked to over gRPC) built from the same scenario.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::Path;
use std::sync::Arc;

use lgp::oracle::{Grpc, InProcess, OracleError, ReachOracle};
use nalgebra::Point3;
use reach_core::store::MemoryStore;
use reach_core::{Engine, Workspace};

const SCENARIO: &str = r#"
robot = "pr2"
name = "one_table"
[[box]]
name = "table"
kind = "table"
size = [0.8, 1.2, 0.1]
position = [1.6, 0.0, 0.6]
[graph]
bounds_min = [0.3, -1.5, 0.5]
bounds_max = [2.2, 1.5, 1.1]
n_nodes = 120
seed = 5
"#;

fn engine() -> Arc<Engine> {
    let robots = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots");
    let ws = Arc::new(Workspace::from_toml_str(SCENARIO, &robots, "one_table").unwrap());
    let engine = Engine::open(ws, Arc::new(MemoryStore::new())).unwrap();
    engine.build(&mut |_| {}).unwrap();
    Arc::new(engine)
}

#[test]
fn in_process_and_grpc_agree() {
    let local = InProcess::new(engine());
    let served = reach_server::background::Background::start(engine()).unwrap();
    let url = served.url.clone();
    let remote = Grpc::connect(&url, Some(&local.signature())).unwrap();
    assert_eq!(remote.signature(), local.signature());

    let points = [
        Point3::new(1.4, 0.4, 0.8),
        Point3::new(1.4, -0.4, 0.8),
        Point3::new(0.6, 1.0, 0.9),
        Point3::new(1.6, 0.0, 0.6), // inside the table: unreachable
    ];
    let pairs: Vec<_> = [(0, 1), (1, 2), (0, 2), (0, 3)]
        .iter()
        .map(|&(a, b)| (points[a], points[b]))
        .collect();
    let a = local.heuristic(&pairs).unwrap();
    let b = remote.heuristic(&pairs).unwrap();
    assert_eq!(a.len(), 4);
    for (x, y) in a.iter().zip(&b) {
        if x.cost.is_finite() {
            assert!((x.cost - y.cost).abs() < 1e-9, "{x:?} vs {y:?}");
        } else {
            assert!(y.cost.is_infinite() && !y.reason.is_empty() && !x.reason.is_empty());
        }
    }
    assert!(
        a[3].cost.is_infinite() && a[3].reason.contains("inside"),
        "{:?}",
        a[3]
    );
    let pa = local.waypoints(&points[0], &points[1]).unwrap();
    let pb = remote.waypoints(&points[0], &points[1]).unwrap();
    assert!(pa.from_library && pb.from_library);
    assert_eq!(pa.configurations, pb.configurations);
    assert_eq!(pa.positions, pb.positions);

    // Bad questions and unreachable points map to the same errors.
    let nan = Point3::new(f64::NAN, 0.0, 0.8);
    assert!(matches!(
        local.waypoints(&nan, &points[0]),
        Err(OracleError::BadQuestion(_))
    ));
    assert!(matches!(
        remote.waypoints(&nan, &points[0]),
        Err(OracleError::BadQuestion(_))
    ));
    assert!(matches!(
        local.waypoints(&points[0], &points[3]),
        Err(OracleError::NoPath(_))
    ));
    assert!(matches!(
        remote.waypoints(&points[0], &points[3]),
        Err(OracleError::NoPath(_))
    ));

    // A server for another workspace is refused with a message naming both.
    let e = Grpc::connect(&url, Some("0000")).unwrap_err();
    assert!(e.to_string().contains("0000"), "{e}");
    drop(remote); // close the connection so the server drains at once
    drop(served);
    // Nobody listening: a readable error.
    let e = Grpc::connect(&url, None).unwrap_err();
    assert!(e.to_string().contains("cannot reach"), "{e}");
}
