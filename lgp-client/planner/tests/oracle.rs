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

/// A CA and a certificate for `localhost` signed by it, PEM: (ca, cert, key).
fn test_certificates() -> (String, String, String) {
    use rcgen::{BasicConstraints, CertificateParams, IsCa, Issuer, KeyPair};
    let mut ca_params = CertificateParams::new(Vec::<String>::new()).unwrap();
    ca_params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    let ca_key = KeyPair::generate().unwrap();
    let ca = ca_params.self_signed(&ca_key).unwrap();
    let issuer = Issuer::new(ca_params, ca_key);
    let key = KeyPair::generate().unwrap();
    let cert = CertificateParams::new(vec!["localhost".to_owned()])
        .unwrap()
        .signed_by(&key, &issuer)
        .unwrap();
    (ca.pem(), cert.pem(), key.serialize_pem())
}

#[test]
fn the_planner_reaches_a_server_over_tls_with_a_token() {
    use lgp::oracle::ConnectOptions;
    use reach_server::auth::{Role, Tokens};
    use reach_server::service::{ServeOptions, TlsIdentity};
    const TOKEN: &str = "planner-token-0123456789";
    let (ca, cert, key) = test_certificates();
    let mut tokens = Tokens::new();
    tokens.add(Role::Query, TOKEN, "test").unwrap();
    let options = ServeOptions {
        tls: Some(TlsIdentity {
            cert_pem: cert.into_bytes(),
            key_pem: key.into_bytes(),
        }),
        tokens,
        ..ServeOptions::default()
    };
    let served = reach_server::background::Background::start_with(engine(), options).unwrap();
    assert!(
        served.url.starts_with("https://localhost:"),
        "{}",
        served.url
    );
    let with = |token: Option<&str>| ConnectOptions {
        tls_ca: Some(ca.clone().into_bytes()),
        token: token.map(str::to_owned),
    };
    let remote = Grpc::connect_with(&served.url, None, &with(Some(TOKEN))).unwrap();
    let pairs = [(Point3::new(1.4, 0.4, 0.8), Point3::new(1.4, -0.4, 0.8))];
    assert_eq!(remote.heuristic(&pairs).unwrap().len(), 1);
    // GetGraph needs an admin token: refused, saying so.
    let e = remote.graph().unwrap_err().to_string();
    assert!(e.contains("PermissionDenied") && e.contains("admin"), "{e}");
    // No token, a wrong one: refused at connect, with the code.
    let e = Grpc::connect_with(&served.url, None, &with(None))
        .unwrap_err()
        .to_string();
    assert!(e.contains("Unauthenticated"), "{e}");
    let e = Grpc::connect_with(&served.url, None, &with(Some("wrong-token-0123456789")))
        .unwrap_err()
        .to_string();
    assert!(e.contains("Unauthenticated"), "{e}");
    // The CA given for a plaintext address is a mistake, said before connecting.
    let e = Grpc::connect_with("127.0.0.1:1", None, &with(Some(TOKEN)))
        .unwrap_err()
        .to_string();
    assert!(e.contains("https://"), "{e}");
}
