//! The container deployment against the binaries it runs: `deploy/compose/compose.yaml` (one
//! reach-server per workspace, lgp bench workers, the Python tools) and the default command of
//! `deploy/container/Containerfile`. Every flag they pass must be one the binary takes
//! (`reach-server --help`, `reach-probe --help`, `lgp bench --help`); a server listening beyond
//! loopback has TLS and tokens (or `--insecure` on an internal network with no published port);
//! its certificate, key and tokens are mounted secrets; the library lies on a named volume; the
//! health check runs reach-probe at the port the server listens on; published ports are on
//! 127.0.0.1; a client names a server of the file at its port, with the scheme, CA and token
//! that server wants, and waits for it to be healthy. Each check is also shown to reject a file
//! that breaks it.

#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use yaml_rust2::{Yaml, YamlLoader};

fn repo() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

/// The long flags `program args... --help` lists.
fn long_flags(program: &Path, args: &[&str]) -> Vec<String> {
    let out = Command::new(program)
        .args(args)
        .arg("--help")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{} {args:?} --help",
        program.display()
    );
    String::from_utf8_lossy(&out.stdout)
        .split_whitespace()
        .filter(|w| w.starts_with("--"))
        .map(|w| w.trim_end_matches([',', '.']).to_owned())
        .collect()
}

/// The `lgp` binary: `RLGP_LGP_BIN`, else the one of this test's profile, built now if needed
/// (`lgp` is a binary of another package, so cargo does not build it for this test); bounded.
fn lgp_binary() -> PathBuf {
    static LGP: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    LGP.get_or_init(build_lgp).clone()
}

fn build_lgp() -> PathBuf {
    if let Some(bin) = std::env::var_os("RLGP_LGP_BIN") {
        return PathBuf::from(bin);
    }
    // target/<profile>/deps/deploy_compose-<hash>
    let exe = std::env::current_exe().unwrap();
    let profile_dir = exe.parent().and_then(Path::parent).unwrap().to_path_buf();
    let release = profile_dir.file_name().is_some_and(|n| n == "release");
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut build = Command::new(cargo);
    build.args(["build", "--quiet", "-p", "lgp-client", "--bin", "lgp"]);
    if release {
        build.arg("--release");
    }
    let mut child = build.current_dir(repo()).spawn().unwrap();
    let deadline = Instant::now() + Duration::from_secs(1200);
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            assert!(status.success(), "cargo build -p lgp-client: {status}");
            break;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("cargo build -p lgp-client took over 20 minutes");
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    profile_dir.join("lgp")
}

/// The flags of the three binaries.
struct Flags {
    server: Vec<String>,
    probe: Vec<String>,
    bench: Vec<String>,
}

impl Flags {
    fn of_the_binaries() -> Flags {
        let flags = Flags {
            server: long_flags(Path::new(env!("CARGO_BIN_EXE_reach-server")), &[]),
            probe: long_flags(Path::new(env!("CARGO_BIN_EXE_reach-probe")), &[]),
            bench: long_flags(&lgp_binary(), &["bench"]),
        };
        for (list, want) in [
            (&flags.server, "--scenario"),
            (&flags.probe, "--addr"),
            (&flags.bench, "--server"),
        ] {
            assert!(list.iter().any(|f| f == want), "{want} not in {list:?}");
        }
        flags
    }
}

/// A scalar as text (compose takes numbers where it wants strings).
fn text(y: &Yaml) -> Option<String> {
    match y {
        Yaml::String(s) | Yaml::Real(s) => Some(s.clone()),
        Yaml::Integer(i) => Some(i.to_string()),
        Yaml::Boolean(b) => Some(b.to_string()),
        _ => None,
    }
}

/// A list of scalars (`command`, `entrypoint`, a health check's `test`); a single string is
/// one word.
fn words(y: &Yaml) -> Option<Vec<String>> {
    match y {
        Yaml::Array(items) => items.iter().map(text).collect(),
        Yaml::String(s) => Some(vec![s.clone()]),
        _ => None,
    }
}

/// The word after `flag` in `args`.
fn value_of<'a>(args: &'a [String], flag: &str) -> Option<&'a str> {
    args.iter()
        .position(|w| w == flag)
        .and_then(|i| args.get(i + 1))
        .map(String::as_str)
}

/// `KEY` of a service's `environment` (a map or a list of `KEY=VALUE`).
fn env_of(service: &Yaml, key: &str) -> Option<String> {
    match &service["environment"] {
        Yaml::Hash(_) => text(&service["environment"][key]),
        Yaml::Array(items) => items
            .iter()
            .filter_map(Yaml::as_str)
            .find_map(|kv| kv.strip_prefix(key)?.strip_prefix('=').map(str::to_owned)),
        _ => None,
    }
}

/// `HOST:PORT` (or `[V6]:PORT`) split; None when the port is not a number.
fn host_port(addr: &str) -> Option<(String, u16)> {
    let (host, port) = addr.rsplit_once(':')?;
    Some((
        host.trim_start_matches('[')
            .trim_end_matches(']')
            .to_owned(),
        port.parse().ok()?,
    ))
}

fn is_loopback(host: &str) -> bool {
    host == "localhost" || host == "::1" || host.starts_with("127.")
}

/// The mount targets of a service's named volumes (`NAME:/path[:mode]` with NAME declared under
/// the top-level `volumes`), and its problems with the others.
fn named_mounts(name: &str, service: &Yaml, doc: &Yaml, out: &mut Vec<String>) -> Vec<String> {
    let mut targets = Vec::new();
    for v in service["volumes"].as_vec().into_iter().flatten() {
        let Some(spec) = v.as_str() else {
            out.push(format!("{name}: a volume that is not SOURCE:TARGET"));
            continue;
        };
        let mut parts = spec.split(':');
        let (source, target) = (parts.next().unwrap_or(""), parts.next().unwrap_or(""));
        if source.starts_with(['/', '.', '~']) {
            continue; // a bind mount: not a named volume
        }
        if doc["volumes"][source].is_badvalue() {
            out.push(format!(
                "{name}: volume {source} is not declared under the top-level volumes"
            ));
            continue;
        }
        targets.push(target.to_owned());
    }
    targets
}

/// Whether `path` lies in one of `mounts` (mount targets).
fn under(path: &str, mounts: &[String]) -> bool {
    mounts.iter().any(|m| {
        path.strip_prefix(m.as_str())
            .is_some_and(|r| r.starts_with('/'))
    })
}

/// The files a service's secrets are mounted as (`/run/secrets/TARGET`, TARGET defaulting to the
/// secret's name), and its problems with secrets not declared with a file.
fn secret_files(name: &str, service: &Yaml, doc: &Yaml, out: &mut Vec<String>) -> Vec<String> {
    let mut files = Vec::new();
    for s in service["secrets"].as_vec().into_iter().flatten() {
        let (source, target) = match s {
            Yaml::String(src) => (src.clone(), src.clone()),
            _ => {
                let source = text(&s["source"]).unwrap_or_default();
                let target = text(&s["target"]).unwrap_or_else(|| source.clone());
                (source, target)
            }
        };
        if text(&doc["secrets"][source.as_str()]["file"]).is_none() {
            out.push(format!(
                "{name}: secret {source} is not declared with a file under the top-level secrets"
            ));
        }
        files.push(if target.starts_with('/') {
            target
        } else {
            format!("/run/secrets/{target}")
        });
    }
    files
}

/// A server of the file, as its clients must see it.
struct Server {
    name: String,
    scenario: String,
    port: u16,
    tls: bool,
    tokens: bool,
}

/// What is wrong with the server `name`; its view for the clients.
fn check_server(
    name: &str,
    service: &Yaml,
    doc: &Yaml,
    flags: &Flags,
    out: &mut Vec<String>,
) -> Option<Server> {
    let Some(args) = words(&service["command"]) else {
        out.push(format!("{name}: no command"));
        return None;
    };
    for w in args.iter().filter(|w| w.starts_with("--")) {
        if !flags.server.iter().any(|f| f == w) {
            out.push(format!(
                "{name} passes {w}, which reach-server does not take"
            ));
        }
    }
    let secrets = secret_files(name, service, doc, out);
    let mounts = named_mounts(name, service, doc, out);
    let Some((host, port)) = value_of(&args, "--listen").and_then(host_port) else {
        out.push(format!("{name}: no --listen HOST:PORT"));
        return None;
    };
    let tls = value_of(&args, "--tls-cert").is_some() && value_of(&args, "--tls-key").is_some();
    let tokens = value_of(&args, "--token-file").is_some()
        || env_of(service, "RLGP_ADMIN_TOKEN").is_some()
        || env_of(service, "RLGP_QUERY_TOKEN").is_some();
    let insecure = args.iter().any(|w| w == "--insecure");
    for flag in ["--tls-cert", "--tls-key", "--token-file"] {
        if let Some(file) = value_of(&args, flag)
            && !secrets.iter().any(|s| s == file)
        {
            out.push(format!(
                "{name}: {flag} {file} is not a secret mounted in the service"
            ));
        }
    }
    let published = service["ports"].as_vec().map_or(0, Vec::len);
    if is_loopback(&host) {
        if published > 0 {
            out.push(format!(
                "{name} listens on {host}, which its published ports cannot reach"
            ));
        }
    } else if insecure {
        let internal = service["networks"].as_vec().is_some_and(|nets| {
            nets.iter()
                .filter_map(Yaml::as_str)
                .all(|n| doc["networks"][n]["internal"].as_bool() == Some(true))
        });
        if published > 0 || !internal {
            out.push(format!(
                "{name} passes --insecure (plaintext, no tokens) but is not on internal networks \
                 only with no published port"
            ));
        }
    } else if !(tls && tokens) {
        out.push(format!(
            "{name} listens on {host}, not loopback, without TLS and tokens: reach-server refuses \
             that unless --insecure"
        ));
    }
    match value_of(&args, "--db") {
        Some(db) if under(db, &mounts) => {}
        other => out.push(format!("{name}: --db {other:?} is not on a named volume")),
    }
    for p in service["ports"].as_vec().into_iter().flatten() {
        let spec = text(p).unwrap_or_default();
        let parts: Vec<&str> = spec.split(':').collect();
        match parts.as_slice() {
            [ip, _, container] => {
                if !is_loopback(ip) {
                    out.push(format!(
                        "{name}: port {spec} is published on {ip}, not 127.0.0.1"
                    ));
                }
                if container.parse::<u16>().ok() != Some(port) {
                    out.push(format!(
                        "{name}: port {spec} publishes {container}, not the port {port} it listens on"
                    ));
                }
            }
            _ => out.push(format!(
                "{name}: port {spec} is published on every address (give 127.0.0.1:HOST:CONTAINER)"
            )),
        }
    }
    check_health(name, service, port, tls, &secrets, flags, out);
    if service["read_only"].as_bool() != Some(true) {
        out.push(format!("{name}: no read_only: true"));
    }
    Some(Server {
        name: name.to_owned(),
        scenario: value_of(&args, "--scenario").unwrap_or("").to_owned(),
        port,
        tls,
        tokens,
    })
}

/// The health check of a server listening on `port`: reach-probe, flags it takes, that port,
/// TLS when the server has it.
fn check_health(
    name: &str,
    service: &Yaml,
    port: u16,
    tls: bool,
    secrets: &[String],
    flags: &Flags,
    out: &mut Vec<String>,
) {
    let test = words(&service["healthcheck"]["test"]).unwrap_or_default();
    if test.first().map(String::as_str) != Some("CMD")
        || !test.get(1).is_some_and(|p| p.ends_with("/reach-probe"))
    {
        out.push(format!(
            "{name}: the health check is not [CMD, .../reach-probe, ...]: {test:?}"
        ));
        return;
    }
    for w in test.iter().skip(2).filter(|w| w.starts_with("--")) {
        if !flags.probe.iter().any(|f| f == w) {
            out.push(format!(
                "{name}: the health check passes {w}, which reach-probe does not take"
            ));
        }
    }
    let addr = value_of(&test, "--addr").unwrap_or("127.0.0.1:50051");
    let (scheme, rest) = addr.split_once("://").unwrap_or(("http", addr));
    match host_port(rest) {
        Some((host, p)) if is_loopback(&host) && p == port => {}
        _ => out.push(format!(
            "{name}: the health check probes {addr}, not the port {port} the server listens on \
             (on loopback)"
        )),
    }
    if (scheme == "https") != tls {
        out.push(format!(
            "{name}: the health check probes {addr} but the server {} TLS",
            if tls { "serves" } else { "does not serve" }
        ));
    }
    if let Some(ca) = value_of(&test, "--tls-ca")
        && !secrets.iter().any(|s| s == ca)
    {
        out.push(format!(
            "{name}: the health check's --tls-ca {ca} is not a mounted secret"
        ));
    }
}

/// What is wrong with a client (`--server URL`) of the servers: URL names one at its port with
/// its scheme, the CA and token it wants are there, and the client waits until it is healthy.
fn check_client(
    name: &str,
    service: &Yaml,
    url: &str,
    servers: &[Server],
    secrets: &[String],
    out: &mut Vec<String>,
) -> Option<usize> {
    let (scheme, rest) = url.split_once("://").unwrap_or(("http", url));
    let Some((host, port)) = host_port(rest) else {
        out.push(format!(
            "{name}: --server {url} is not [SCHEME://]HOST:PORT"
        ));
        return None;
    };
    let Some(i) = servers.iter().position(|s| s.name == host) else {
        out.push(format!(
            "{name}: --server {url} names no server of the file"
        ));
        return None;
    };
    let server = &servers[i];
    if port != server.port {
        out.push(format!(
            "{name}: --server {url}, but {host} listens on port {}",
            server.port
        ));
    }
    if (scheme == "https") != server.tls {
        out.push(format!(
            "{name}: --server {url}, but {host} {} TLS",
            if server.tls {
                "serves"
            } else {
                "does not serve"
            }
        ));
    }
    if server.tls {
        match env_of(service, "RLGP_TLS_CA") {
            Some(ca) if secrets.contains(&ca) => {}
            other => out.push(format!(
                "{name}: RLGP_TLS_CA {other:?} is not a mounted secret (the CA of {host})"
            )),
        }
    }
    if server.tokens && env_of(service, "RLGP_TOKEN").is_none() {
        out.push(format!("{name}: no RLGP_TOKEN, but {host} wants a token"));
    }
    if text(&service["depends_on"][host.as_str()]["condition"]).as_deref()
        != Some("service_healthy")
    {
        out.push(format!(
            "{name} does not wait for {host} with depends_on condition: service_healthy"
        ));
    }
    Some(i)
}

/// What is wrong with `compose` (empty when nothing is).
fn problems(compose: &str, flags: &Flags) -> Vec<String> {
    let docs = match YamlLoader::load_from_str(compose) {
        Ok(docs) => docs,
        Err(e) => return vec![format!("not YAML: {e}")],
    };
    let Some(doc) = docs.first() else {
        return vec!["empty file".to_owned()];
    };
    let Some(services) = doc["services"].as_hash() else {
        return vec!["no services".to_owned()];
    };
    let mut out = Vec::new();
    let named: Vec<(String, &Yaml)> = services
        .iter()
        .filter_map(|(k, v)| Some((k.as_str()?.to_owned(), v)))
        .collect();
    let entrypoint = |s: &Yaml| words(&s["entrypoint"]).unwrap_or_default();
    let is_server = |s: &Yaml| {
        let e = entrypoint(s);
        (e.is_empty() && words(&s["command"]).is_some_and(|c| c.iter().any(|w| w == "--scenario")))
            || e.first().is_some_and(|p| p.ends_with("/reach-server"))
    };
    let servers: Vec<Server> = named
        .iter()
        .filter(|(_, s)| is_server(s))
        .filter_map(|(name, s)| check_server(name, s, doc, flags, &mut out))
        .collect();
    if servers.is_empty() {
        out.push("no reach-server service".to_owned());
    }
    let mut benches = 0;
    for (name, s) in named.iter().filter(|(_, s)| !is_server(s)) {
        let secrets = secret_files(name, s, doc, &mut out);
        let mounts = named_mounts(name, s, doc, &mut out);
        let args = words(&s["command"]).unwrap_or_default();
        let url = value_of(&args, "--server");
        if entrypoint(s).first().is_some_and(|p| p.ends_with("/lgp")) {
            benches += 1;
            if args.first().map(String::as_str) != Some("bench") {
                out.push(format!(
                    "{name}: runs lgp {:?}, not lgp bench",
                    args.first()
                ));
            }
            for w in args.iter().filter(|w| w.starts_with("--")) {
                if !flags.bench.iter().any(|f| f == w) {
                    out.push(format!("{name} passes {w}, which lgp bench does not take"));
                }
            }
            match value_of(&args, "--out") {
                Some(o) if under(o, &mounts) => {}
                other => out.push(format!("{name}: --out {other:?} is not on a named volume")),
            }
            let Some(url) = url else {
                out.push(format!("{name}: no --server (a bench worker of no server)"));
                continue;
            };
            if let Some(i) = check_client(name, s, url, &servers, &secrets, &mut out) {
                let scenario = value_of(&args, "--scenario").unwrap_or("");
                if scenario != servers[i].scenario {
                    out.push(format!(
                        "{name} benches {scenario}, another workspace than its server's {}",
                        servers[i].scenario
                    ));
                }
            }
        } else if s["build"].is_badvalue() {
            out.push(format!(
                "{name} is none of a reach-server, an lgp bench worker or the built tools"
            ));
        } else if let Some(url) = url {
            check_client(name, s, url, &servers, &secrets, &mut out);
        }
        if s["read_only"].as_bool() != Some(true) {
            out.push(format!("{name}: no read_only: true"));
        }
        // A client of the image would inherit its HEALTHCHECK, which probes a server.
        if s["healthcheck"]["disable"].as_bool() != Some(true) {
            out.push(format!(
                "{name}: a client without healthcheck: disable: true (it would probe a server)"
            ));
        }
    }
    if benches == 0 {
        out.push("no lgp bench worker".to_owned());
    }
    for (name, s) in &named {
        if let Some(user) = text(&s["user"])
            && (user == "root" || user == "0" || user.starts_with("0:"))
        {
            out.push(format!("{name} runs as root"));
        }
    }
    out
}

#[test]
fn the_compose_file_runs_the_binaries_it_names_with_tls_tokens_and_named_volumes() {
    let compose = std::fs::read_to_string(repo().join("deploy/compose/compose.yaml")).unwrap();
    let flags = Flags::of_the_binaries();
    let found = problems(&compose, &flags);
    assert!(found.is_empty(), "{found:#?}");
    // Each check rejects a file that breaks it.
    let tls_and_tokens = "      - --tls-cert\n      - /run/secrets/tls.crt\n      - --tls-key\n      \
                          - /run/secrets/tls.key\n      - --token-file\n      - /run/secrets/tokens\n";
    for (from, to, says) in [
        (
            "      - --tls-cert\n",
            "      - --tls-certificate\n",
            "reach-server does not take",
        ),
        (
            "      - --runs\n",
            "      - --no-such-flag\n",
            "lgp bench does not take",
        ),
        (
            "        - --timeout\n",
            "        - --deadline\n",
            "reach-probe does not take",
        ),
        (
            "      - --token-file\n      - /run/secrets/tokens\n",
            "",
            "without TLS and tokens",
        ),
        (tls_and_tokens, "      - --insecure\n", "--insecure"),
        (
            "      - 0.0.0.0:50051\n",
            "      - 127.0.0.1:50051\n",
            "published ports cannot reach",
        ),
        (
            "      - source: tls_key\n        target: tls.key\n",
            "",
            "not a secret mounted",
        ),
        (
            "  tokens:\n    file: ./secrets/tokens\n",
            "",
            "not declared with a file",
        ),
        (
            "      - /var/lib/reach-server/db\n",
            "      - /srv/db\n",
            "not on a named volume",
        ),
        (
            "      - db-pick-place:/var/lib/reach-server\n",
            "      - ./db:/var/lib/reach-server\n",
            "not on a named volume",
        ),
        (
            "  db-sorting: {}\n",
            "",
            "not declared under the top-level volumes",
        ),
        (
            "      - 127.0.0.1:50061:50051\n",
            "      - 50061:50051\n",
            "every address",
        ),
        (
            "      - 127.0.0.1:50061:50051\n",
            "      - 0.0.0.0:50061:50051\n",
            "not 127.0.0.1",
        ),
        (
            "      - 127.0.0.1:50061:50051\n",
            "      - 127.0.0.1:50061:50052\n",
            "not the port",
        ),
        (
            "        - https://localhost:50051\n",
            "        - https://localhost:50052\n",
            "the health check probes",
        ),
        (
            "        - https://localhost:50051\n",
            "        - localhost:50051\n",
            "but the server serves TLS",
        ),
        (
            "        - /usr/local/bin/reach-probe\n",
            "        - /usr/local/bin/reach-server\n",
            "is not [CMD, .../reach-probe",
        ),
        (
            "      - https://reach-pick-place:50051\n",
            "      - https://reach-pick-place:50052\n",
            "listens on port",
        ),
        (
            "      - https://reach-pick-place:50051\n",
            "      - http://reach-pick-place:50051\n",
            "serves TLS",
        ),
        (
            "      - https://reach-pick-place:50051\n",
            "      - https://reach-elsewhere:50051\n",
            "names no server",
        ),
        (
            "      RLGP_TLS_CA: /run/secrets/ca.pem\n      RLGP_TOKEN:",
            "      RLGP_TOKEN:",
            "RLGP_TLS_CA",
        ),
        (
            "        condition: service_healthy\n",
            "        condition: service_started\n",
            "service_healthy",
        ),
        (
            "      - /srv/rlgp/scenarios/pick_place.toml\n      - --server\n",
            "      - /srv/rlgp/scenarios/sorting.toml\n      - --server\n",
            "another workspace",
        ),
        (
            "      - /var/lib/lgp/pick_place-1\n",
            "      - /tmp/pick_place-1\n",
            "--out",
        ),
        (
            "    read_only: true\n",
            "    read_only: false\n",
            "read_only",
        ),
        (
            "    healthcheck:\n      disable: true\n",
            "",
            "healthcheck: disable: true",
        ),
        (
            "    read_only: true\n",
            "    read_only: true\n    user: root\n",
            "runs as root",
        ),
    ] {
        assert!(compose.contains(from), "{from}");
        let broken = compose.replacen(from, to, 1);
        let found = problems(&broken, &flags);
        assert!(
            found.iter().any(|p| p.contains(says)),
            "{from:?} -> {to:?}: {found:#?}"
        );
    }
}

/// The Containerfile's instructions, continuation lines joined, comments dropped.
fn instructions(containerfile: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut current = String::new();
    for line in containerfile.lines() {
        let t = line.trim();
        if t.starts_with('#') || (t.is_empty() && current.is_empty()) {
            continue;
        }
        match t.strip_suffix('\\') {
            Some(head) => {
                current.push_str(head);
                current.push(' ');
            }
            None => {
                current.push_str(t);
                out.push(std::mem::take(&mut current));
            }
        }
    }
    out
}

/// The JSON array of the last `KEYWORD [...]` instruction (a JSON array is YAML).
fn exec_form(instructions: &[String], keyword: &str) -> Vec<String> {
    let line = instructions
        .iter()
        .rev()
        .find_map(|i| i.strip_prefix(keyword)?.strip_prefix(' '))
        .unwrap_or("");
    let array = &line[line.find('[').unwrap_or(0)..];
    YamlLoader::load_from_str(array)
        .ok()
        .and_then(|d| d.first().and_then(words))
        .unwrap_or_default()
}

/// What is wrong with the image's runtime settings (empty when nothing is).
fn containerfile_problems(containerfile: &str, flags: &Flags) -> Vec<String> {
    let ins = instructions(containerfile);
    let mut out = Vec::new();
    let entrypoint = exec_form(&ins, "ENTRYPOINT");
    if !entrypoint
        .first()
        .is_some_and(|p| p.ends_with("/reach-server"))
    {
        out.push(format!(
            "the ENTRYPOINT is not reach-server: {entrypoint:?}"
        ));
    }
    let cmd = exec_form(&ins, "CMD");
    for w in cmd.iter().filter(|w| w.starts_with("--")) {
        if !flags.server.iter().any(|f| f == w) {
            out.push(format!("CMD passes {w}, which reach-server does not take"));
        }
    }
    let listen = value_of(&cmd, "--listen").and_then(host_port);
    let tls = value_of(&cmd, "--tls-cert").is_some() && value_of(&cmd, "--tls-key").is_some();
    let tokens = value_of(&cmd, "--token-file").is_some();
    match &listen {
        Some((host, _)) if is_loopback(host) => {
            out.push(format!(
                "CMD listens on {host}: unreachable from outside the container"
            ));
        }
        Some(_) if !(tls && tokens || cmd.iter().any(|w| w == "--insecure")) => {
            out.push("CMD listens beyond loopback without TLS and tokens".to_owned());
        }
        Some(_) => {}
        None => out.push("CMD gives no --listen HOST:PORT".to_owned()),
    }
    let volumes: Vec<String> = ins
        .iter()
        .filter_map(|i| i.strip_prefix("VOLUME "))
        .flat_map(|v| v.split_whitespace().map(str::to_owned))
        .collect();
    match value_of(&cmd, "--db") {
        Some(db) if under(db, &volumes) => {}
        other => out.push(format!(
            "CMD's --db {other:?} is not under a VOLUME {volumes:?}"
        )),
    }
    let health = exec_form(&ins, "HEALTHCHECK");
    let probe_at = health.iter().position(|w| w.ends_with("/reach-probe"));
    match (probe_at, &listen) {
        (Some(i), Some((_, port))) => {
            for w in health.iter().skip(i + 1).filter(|w| w.starts_with("--")) {
                if !flags.probe.iter().any(|f| f == w) {
                    out.push(format!(
                        "HEALTHCHECK passes {w}, which reach-probe does not take"
                    ));
                }
            }
            let addr = value_of(&health, "--addr").unwrap_or("127.0.0.1:50051");
            let (scheme, rest) = addr.split_once("://").unwrap_or(("http", addr));
            if host_port(rest).map(|(_, p)| p) != Some(*port) {
                out.push(format!(
                    "HEALTHCHECK probes {addr}, not the port {port} of --listen"
                ));
            }
            if (scheme == "https") != tls {
                out.push(format!("HEALTHCHECK probes {addr}, but TLS is {tls}"));
            }
        }
        _ => out.push(format!(
            "the HEALTHCHECK does not run reach-probe: {health:?}"
        )),
    }
    let user = ins
        .iter()
        .rev()
        .find_map(|i| i.strip_prefix("USER "))
        .unwrap_or("");
    let uid = user.split(':').next().unwrap_or("");
    if !uid.parse::<u32>().is_ok_and(|u| u != 0) {
        out.push(format!(
            "USER {user:?} is not a numeric user other than root"
        ));
    }
    out
}

#[test]
fn the_containerfile_default_command_listens_with_tls_tokens_and_a_probed_port() {
    let file = std::fs::read_to_string(repo().join("deploy/container/Containerfile")).unwrap();
    let flags = Flags::of_the_binaries();
    let found = containerfile_problems(&file, &flags);
    assert!(found.is_empty(), "{found:#?}");
    for (from, to, says) in [
        (
            "\"--listen\", ",
            "\"--listening\", ",
            "reach-server does not take",
        ),
        (
            "     \"--token-file\", \"/run/secrets/tokens\"]",
            "     \"--durability\", \"periodic\"]",
            "without TLS and tokens",
        ),
        ("\"0.0.0.0:50051\"", "\"127.0.0.1:50051\"", "unreachable"),
        (
            "\"/var/lib/reach-server/db\"",
            "\"/srv/db\"",
            "not under a VOLUME",
        ),
        (
            "https://localhost:50051",
            "https://localhost:50052",
            "not the port",
        ),
        ("https://localhost:50051", "localhost:50051", "TLS is true"),
        (
            "\"--timeout\", \"5\"",
            "\"--deadline\", \"5\"",
            "reach-probe does not take",
        ),
        ("USER 10001:10001", "USER 0:0", "not a numeric user"),
        ("USER 10001:10001", "USER rlgp", "not a numeric user"),
    ] {
        assert!(file.contains(from), "{from}");
        let broken = file.replacen(from, to, 1);
        let found = containerfile_problems(&broken, &flags);
        assert!(
            found.iter().any(|p| p.contains(says)),
            "{from:?} -> {to:?}: {found:#?}"
        );
    }
}
