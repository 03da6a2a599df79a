//! The deployment files against the binaries they run: `deploy/systemd/reach-server@.service`
//! and its example settings. Every flag they pass must be one `reach-server` takes, the library
//! must lie in the unit's state directory, the default address must be loopback, and the
//! hardening settings must be there. Each check is also shown to reject a unit that breaks it.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::collections::BTreeMap;
use std::path::Path;

fn repo() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

/// `key -> values` of a unit's `[Service]` section (a key may repeat).
fn service_section(unit: &str) -> BTreeMap<String, Vec<String>> {
    let mut out: BTreeMap<String, Vec<String>> = BTreeMap::new();
    let mut in_service = false;
    for line in unit.lines().map(str::trim) {
        if line.starts_with('[') {
            in_service = line == "[Service]";
            continue;
        }
        if !in_service || line.is_empty() || line.starts_with('#') {
            continue;
        }
        if let Some((k, v)) = line.split_once('=') {
            out.entry(k.trim().to_owned())
                .or_default()
                .push(v.trim().to_owned());
        }
    }
    out
}

/// The long flags `reach-server --help` lists.
fn server_flags() -> Vec<String> {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_reach-server"))
        .arg("--help")
        .output()
        .unwrap();
    assert!(out.status.success());
    String::from_utf8_lossy(&out.stdout)
        .split_whitespace()
        .filter(|w| w.starts_with("--"))
        .map(|w| w.trim_end_matches(',').to_owned())
        .collect()
}

/// What is wrong with `unit` (empty when nothing is).
fn problems(unit: &str, flags: &[String]) -> Vec<String> {
    let s = service_section(unit);
    let one = |k: &str| s.get(k).and_then(|v| v.last()).cloned().unwrap_or_default();
    let mut out = Vec::new();
    let exec = one("ExecStart");
    let words: Vec<&str> = exec.split_whitespace().collect();
    if !words.first().is_some_and(|w| w.ends_with("/reach-server")) {
        out.push(format!("ExecStart does not run reach-server: {exec}"));
    }
    for w in words.iter().filter(|w| w.starts_with("--")) {
        if !flags.iter().any(|f| f == w) {
            out.push(format!(
                "ExecStart passes {w}, which reach-server does not take"
            ));
        }
    }
    let value_of = |flag: &str| {
        words
            .iter()
            .position(|w| *w == flag)
            .and_then(|i| words.get(i + 1))
            .map(|w| (*w).to_owned())
    };
    let state = format!("/var/lib/{}/", one("StateDirectory"));
    match value_of("--db") {
        Some(db) if db.starts_with(&state) => {}
        other => out.push(format!(
            "--db {other:?} is not under the state directory {state}"
        )),
    }
    if value_of("--listen").is_none() {
        out.push("ExecStart gives no --listen".to_owned());
    }
    let listen = s
        .get("Environment")
        .into_iter()
        .flatten()
        .flat_map(|e| e.split_whitespace())
        .find_map(|kv| kv.strip_prefix("LISTEN="))
        .unwrap_or("");
    if !listen.starts_with("127.0.0.1:") {
        out.push(format!("the default LISTEN is {listen:?}, not loopback"));
    }
    for (k, want) in [
        ("NoNewPrivileges", "yes"),
        ("ProtectSystem", "strict"),
        ("ProtectHome", "yes"),
        ("PrivateTmp", "yes"),
        ("Restart", "on-failure"),
        ("KillSignal", "SIGTERM"),
    ] {
        if one(k) != want {
            out.push(format!("{k}={} (want {want})", one(k)));
        }
    }
    if one("DynamicUser") != "yes" && one("User").is_empty() {
        out.push("the service runs as root (no DynamicUser or User)".to_owned());
    }
    out
}

#[test]
fn the_systemd_unit_runs_the_binary_it_names_hardened() {
    let unit =
        std::fs::read_to_string(repo().join("deploy/systemd/reach-server@.service")).unwrap();
    let flags = server_flags();
    assert!(flags.iter().any(|f| f == "--scenario"), "{flags:?}");
    let found = problems(&unit, &flags);
    assert!(found.is_empty(), "{found:#?}");
    // Each check rejects a unit that breaks it.
    for (from, to, says) in [
        (
            "--listen ${LISTEN}",
            "--listen ${LISTEN} --verbose",
            "--verbose",
        ),
        (
            "--db /var/lib/reach-server/%i/db",
            "--db /srv/db",
            "state directory",
        ),
        (
            "LISTEN=127.0.0.1:50051",
            "LISTEN=0.0.0.0:50051",
            "not loopback",
        ),
        (
            "ProtectSystem=strict",
            "ProtectSystem=full",
            "ProtectSystem",
        ),
        ("DynamicUser=yes", "#", "root"),
    ] {
        assert!(unit.contains(from), "{from}");
        let broken = unit.replacen(from, to, 1);
        let found = problems(&broken, &flags);
        assert!(
            found.iter().any(|p| p.contains(says)),
            "{from} -> {to}: {found:?}"
        );
    }
}

#[test]
fn the_example_settings_pass_flags_the_binary_takes_and_listen_on_loopback() {
    let env = std::fs::read_to_string(repo().join("deploy/systemd/sorting.env.example")).unwrap();
    let flags = server_flags();
    let mut listen = None;
    for line in env.lines().map(|l| l.trim().trim_start_matches("# ")) {
        if let Some(v) = line.strip_prefix("LISTEN=") {
            listen.get_or_insert(v.to_owned());
        }
        if let Some(v) = line.strip_prefix("EXTRA_FLAGS=") {
            for w in v.split_whitespace().filter(|w| w.starts_with("--")) {
                assert!(flags.iter().any(|f| f == w), "EXTRA_FLAGS passes {w}");
            }
        }
    }
    assert_eq!(
        listen.as_deref(),
        Some("127.0.0.1:50051"),
        "the first LISTEN is loopback"
    );
}
