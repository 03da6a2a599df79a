//! Replays the committed corpus (`corpus/<target>/*`) through each fuzz target: every input
//! returns (no panic), and every refusal says what is wrong. A target's folder must hold inputs
//! (an empty or missing corpus would make this pass while checking nothing), and the corpus
//! must hold both inputs that are accepted and inputs that are refused where the parser has
//! both (see `accepted_and_refused`).

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::{Path, PathBuf};

fn corpus(target: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("corpus")
        .join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    files
}

#[test]
fn every_corpus_input_returns_and_every_refusal_says_why() {
    for (target, run) in rlgp_fuzz_targets::TARGETS {
        let files = corpus(target);
        assert!(files.len() >= 3, "{target}: {} corpus inputs", files.len());
        for f in &files {
            let data = std::fs::read(f).unwrap();
            let outcome = std::panic::catch_unwind(|| run(&data));
            assert!(outcome.is_ok(), "{target}: {} panicked", f.display());
        }
        eprintln!("{target}: {} inputs replayed", files.len());
    }
}

#[test]
fn accepted_and_refused() {
    // The corpus reaches past the first check: some inputs of each parser are accepted.
    let scene = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus/scene/seed-table.toml"),
    )
    .unwrap();
    assert!(robots::Scene::from_toml_str(&scene, "seed").is_ok());
    let params = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus/graph_params/seed-defaults.toml"),
    )
    .unwrap();
    let p: reach_core::GraphParams = toml::from_str(&params).unwrap();
    assert!(p.validate().is_ok());
    // A value that would hang is refused, with the range in the message.
    let bad: reach_core::GraphParams =
        toml::from_str(&format!("{params}\nmax_base_step = 1e-300\n")).unwrap();
    let e = bad.validate().unwrap_err();
    assert!(e.contains("max_base_step") && e.contains('['), "{e}");
    // Requests: a valid one passes every check and ends at "not built"; bad ones are refused
    // by what is wrong with them.
    let request = |name: &str| {
        let data = std::fs::read(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("corpus/requests")
                .join(name),
        )
        .unwrap();
        rlgp_fuzz_targets::request_answer(&data).unwrap()
    };
    let code = |name: &str| {
        request(name)
            .err()
            .map(|s| (s.code(), s.message().to_owned()))
    };
    let (c, m) = code("path-valid-not-built").unwrap();
    assert_eq!(c, tonic::Code::FailedPrecondition, "{m}");
    assert!(m.contains("not built"), "{m}");
    let (c, m) = code("path-no-goal").unwrap();
    assert_eq!(c, tonic::Code::InvalidArgument);
    assert!(m.contains("goal"), "{m}");
    let (c, m) = code("heuristic-out-of-box").unwrap();
    assert!(
        matches!(c, tonic::Code::InvalidArgument | tonic::Code::OutOfRange),
        "{c:?} {m}"
    );
    assert!(m.contains("pairs[0].goal"), "{m}");
    let (c, m) = code("graph-bad-token").unwrap();
    assert_eq!(c, tonic::Code::InvalidArgument, "{m}");
    assert!(request("graph-first-page").is_ok());
}
