//! `reach-server`: serves the reachability graph of one workspace over gRPC.
//!
//! ```text
//! reach-server --scenario scenarios/sorting.toml [--db ./reach-db] [--listen 127.0.0.1:50051]
//!     [--no-build] [--recover] [--reflection] [--max-connections 256] [--max-concurrent-streams 64]
//!     [--keepalive-interval 60] [--keepalive-timeout 20] [--tcp-keepalive 60]
//! ```
//!
//! Prints `listening on ADDR` (the bound address) on stdout as soon as it accepts connections;
//! logs go to stderr (`RUST_LOG`, default `info`). Unless the graph is restored from the
//! database, it is built in the background while the server already answers (health
//! NOT_SERVING and queries FAILED_PRECONDITION until it is built). SIGTERM or SIGINT: health
//! NOT_SERVING, stop accepting, drain in-flight requests, flush the database, exit 0. Setup
//! failures print one `error: ...` line on stderr and exit 1; so does a damaged database
//! (naming what is wrong), unless `--recover` moves it aside and keeps what still checks.

use std::collections::BTreeMap;
use std::ffi::OsString;
use std::io::{IsTerminal as _, Write as _};
use std::net::{SocketAddr, ToSocketAddrs as _};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use anyhow::anyhow;
use clap::parser::ValueSource;
use clap::{CommandFactory as _, FromArgMatches as _, Parser};
use reach_core::engine::{Durability, Engine, EngineLimits};
use reach_core::graph::GraphLimits;
use reach_core::store::Store;
use reach_core::workspace::Workspace;
use reach_server::auth::Tokens;
use reach_server::config::{self, FileArgs, Source};
use reach_server::service::{self, ReachService, ServeOptions, TlsIdentity};
use reach_store::SledStore;
use tokio::signal::unix::{SignalKind, signal};

/// How often the solution library and a changed graph are flushed to disk.
const FLUSH_EVERY: Duration = Duration::from_secs(1);

/// How long the runtime waits for blocking work (a running build) when the process exits.
const EXIT_GRACE: Duration = Duration::from_millis(500);

/// The R-LGP reachability server: a lazily repaired reachability graph and solution library of
/// one workspace (robot + static world), served over gRPC.
///
/// Every setting is a flag, an `RLGP_*` environment variable (shown with each flag below) and
/// a key of the `--config` file (the flag's name with `_`), in falling order of precedence.
#[derive(Debug, Parser, serde::Serialize)]
#[command(name = "reach-server", version)]
struct Cli {
    /// A settings file (TOML): keys are the flags' names with `_`, e.g. `listen =
    /// "0.0.0.0:50051"`, `max_library_paths = 20000`, `reflection = true`; paths in it are
    /// relative to the working directory, as flags' are. Variables and flags override it.
    #[arg(long, env = "RLGP_CONFIG", value_name = "FILE")]
    #[serde(skip)]
    config: Option<PathBuf>,
    /// Check the settings (the scenario loads, TLS files and tokens read, the address is
    /// allowed), print them as a config file with where each came from, and exit.
    #[arg(long)]
    #[serde(skip)]
    print_config: bool,
    /// Scenario file (TOML): robot, static world and `[graph]` parameters (required).
    #[arg(long, env = "RLGP_SCENARIO", value_name = "FILE")]
    #[serde(skip_serializing_if = "Option::is_none")]
    scenario: Option<PathBuf>,
    /// Database directory of the solution library and the stored graph (created if missing).
    #[arg(
        long,
        env = "RLGP_DB",
        value_name = "DIR",
        default_value = "./reach-db"
    )]
    db: PathBuf,
    /// Address to listen on (port 0 picks a free port; the bound address is printed).
    #[arg(
        long,
        env = "RLGP_LISTEN",
        value_name = "ADDR",
        default_value = "127.0.0.1:50051"
    )]
    listen: String,
    /// If the database is damaged (a record that does not check, records or the graph lost, a
    /// missing part), move it aside to `<db>.damaged-<unix seconds>`, keep every record that
    /// still checks in a new one, say how many, and start. Without it a damaged database is
    /// refused (exit 1).
    #[arg(long, env = "RLGP_RECOVER")]
    recover: bool,
    /// When an answer counts as stored. `acknowledged`: a call returns only once its answer is
    /// on disk (answers written meanwhile share one flush), so a crash loses no answer a client
    /// has heard. `periodic`: answers are flushed every second in the background; a crash may
    /// lose those of the last second, already returned.
    #[arg(long, env = "RLGP_DURABILITY", value_enum, value_name = "MODE", default_value_t = DurabilityArg::Acknowledged)]
    durability: DurabilityArg,
    /// Most nodes the graph keeps. Query endpoints (and the enhancement samples that joined
    /// them) stay while they fit and leave least recently used first beyond it; the build's
    /// nodes always stay. Default: 4 times `[graph] n_nodes`, at least `n_nodes` + 2000.
    #[arg(long, env = "RLGP_MAX_NODES", value_name = "N",
          value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    #[serde(skip_serializing_if = "Option::is_none")]
    max_nodes: Option<u64>,
    /// Most paths the solution library keeps for this workspace; beyond it the least recently
    /// answered tenth is removed (and answered from the graph again when asked).
    #[arg(long, env = "RLGP_MAX_LIBRARY_PATHS", value_name = "N", default_value_t = 20_000,
          value_parser = clap::value_parser!(u64).range(1..=100_000_000))]
    max_library_paths: u64,
    /// Do not build the graph at start (clients call BuildGraph).
    #[arg(long, env = "RLGP_NO_BUILD")]
    no_build: bool,
    /// Serve gRPC reflection (v1 and v1alpha), for tools such as grpcurl; off unless given.
    #[arg(long, env = "RLGP_REFLECTION")]
    reflection: bool,
    /// Most connections open at once; one beyond it is closed as soon as it is accepted, with a
    /// WARN line naming the limit and the peer.
    #[arg(long, env = "RLGP_MAX_CONNECTIONS", value_name = "N", default_value_t = 256,
          value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    max_connections: u32,
    /// Most concurrent calls (HTTP/2 streams) per connection; a client queues calls beyond it.
    #[arg(long, env = "RLGP_MAX_CONCURRENT_STREAMS", value_name = "N", default_value_t = 64,
          value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    max_concurrent_streams: u32,
    /// Seconds between HTTP/2 keepalive pings on each connection (0: no pings).
    #[arg(long, env = "RLGP_KEEPALIVE_INTERVAL", value_name = "SECS", default_value_t = 60,
          value_parser = clap::value_parser!(u64).range(0..=86_400))]
    keepalive_interval: u64,
    /// Seconds a keepalive ping may go unanswered before the connection is closed.
    #[arg(long, env = "RLGP_KEEPALIVE_TIMEOUT", value_name = "SECS", default_value_t = 20,
          value_parser = clap::value_parser!(u64).range(1..=3_600))]
    keepalive_timeout: u64,
    /// Seconds a connection may be idle before TCP keepalive probes it (0: off).
    #[arg(long, env = "RLGP_TCP_KEEPALIVE", value_name = "SECS", default_value_t = 60,
          value_parser = clap::value_parser!(u64).range(0..=86_400))]
    tcp_keepalive: u64,
    /// Serve TLS with this certificate chain (PEM, the server's certificate first); needs
    /// `--tls-key`.
    #[arg(long, env = "RLGP_TLS_CERT", value_name = "FILE", requires = "tls_key")]
    #[serde(skip_serializing_if = "Option::is_none")]
    tls_cert: Option<PathBuf>,
    /// The private key (PEM) of `--tls-cert`.
    #[arg(long, env = "RLGP_TLS_KEY", value_name = "FILE", requires = "tls_cert")]
    #[serde(skip_serializing_if = "Option::is_none")]
    tls_key: Option<PathBuf>,
    /// Bearer tokens, one `ROLE TOKEN` per line (`admin`: everything; `query`: paths,
    /// heuristics, workspace and stats, not BuildGraph or GetGraph); `#` starts a comment.
    /// RLGP_ADMIN_TOKEN and RLGP_QUERY_TOKEN add one each. With any token, every call but a
    /// health check needs one.
    #[arg(long, env = "RLGP_TOKEN_FILE", value_name = "FILE")]
    #[serde(skip_serializing_if = "Option::is_none")]
    token_file: Option<PathBuf>,
    /// Allow a non-loopback `--listen` without TLS and tokens (anyone who reaches the port may
    /// then call the server, in plaintext).
    #[arg(long, env = "RLGP_INSECURE")]
    insecure: bool,
    /// Serve Prometheus metrics (text format, plain HTTP) at `http://ADDR/metrics`, on a port of
    /// their own: call latencies by RPC and answer source, library and graph sizes, repairs,
    /// calls in flight, refusals by limit. Off unless given. They hold counts, not requests.
    #[arg(long, env = "RLGP_METRICS_LISTEN", value_name = "ADDR")]
    #[serde(skip_serializing_if = "Option::is_none")]
    metrics_listen: Option<String>,
    /// Log lines on stderr as text, or one JSON object per line (for a log collector). The
    /// level: RUST_LOG (default `info`).
    #[arg(long, env = "RLGP_LOG_FORMAT", value_enum, value_name = "FORMAT", default_value_t = LogFormat::Text)]
    log_format: LogFormat,
}

/// `--log-format`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
enum LogFormat {
    /// Human-readable lines (colour only on a terminal).
    Text,
    /// One JSON object per line.
    Json,
}

/// `--durability`: [`Durability`] as a flag value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
enum DurabilityArg {
    /// OK means on disk.
    Acknowledged,
    /// Flushed every second; a crash may lose the last second's answers.
    Periodic,
}

impl From<DurabilityArg> for Durability {
    fn from(d: DurabilityArg) -> Durability {
        match d {
            DurabilityArg::Acknowledged => Durability::Acknowledged,
            DurabilityArg::Periodic => Durability::Periodic,
        }
    }
}

impl Cli {
    /// The connection limits, reflection, TLS and tokens of these flags (and the token
    /// variables).
    ///
    /// # Errors
    /// A TLS file that cannot be read, a token file or variable that is not valid.
    fn serve_options(&self) -> anyhow::Result<ServeOptions> {
        let secs = |s: u64| (s > 0).then(|| Duration::from_secs(s));
        let read = |what: &str, path: &PathBuf| {
            std::fs::read(path).map_err(|e| anyhow!("cannot read {what} {}: {e}", path.display()))
        };
        let tls = match (&self.tls_cert, &self.tls_key) {
            (Some(cert), Some(key)) => Some(TlsIdentity {
                cert_pem: read("--tls-cert", cert)?,
                key_pem: read("--tls-key", key)?,
            }),
            _ => None,
        };
        let mut tokens = Tokens::new();
        if let Some(file) = &self.token_file {
            tokens.add_file(file)?;
        }
        tokens.add_env()?;
        Ok(ServeOptions {
            max_connections: self.max_connections as usize,
            max_concurrent_streams: self.max_concurrent_streams,
            http2_keepalive_interval: secs(self.keepalive_interval),
            http2_keepalive_timeout: Duration::from_secs(self.keepalive_timeout),
            tcp_keepalive: secs(self.tcp_keepalive),
            reflection: self.reflection,
            tls,
            tokens,
        })
    }
}

/// Refuses to serve a non-loopback address in plaintext or without tokens, unless `insecure`.
///
/// # Errors
/// What is missing and how to allow it.
fn check_exposure(addr: SocketAddr, options: &ServeOptions, insecure: bool) -> anyhow::Result<()> {
    if addr.ip().is_loopback() || insecure {
        return Ok(());
    }
    let missing: Vec<&str> = [
        options
            .tls
            .is_none()
            .then_some("TLS (--tls-cert, --tls-key)"),
        options
            .tokens
            .is_empty()
            .then_some("tokens (--token-file or RLGP_ADMIN_TOKEN / RLGP_QUERY_TOKEN)"),
    ]
    .into_iter()
    .flatten()
    .collect();
    if missing.is_empty() {
        return Ok(());
    }
    Err(anyhow!(
        "refusing to serve {addr}, which is not loopback, without {}: give them, listen on \
         127.0.0.1, or pass --insecure",
        missing.join(" and ")
    ))
}

/// Why the settings cannot be used: a command-line error (clap prints it, with usage) or
/// anything else (one line).
enum SettingsError {
    Usage(clap::Error),
    Other(anyhow::Error),
}

impl From<anyhow::Error> for SettingsError {
    fn from(e: anyhow::Error) -> SettingsError {
        SettingsError::Other(e)
    }
}

/// The settings: the config file's (when `--config` or RLGP_CONFIG names one) under the
/// environment's under the flags; with where each came from.
fn settings() -> Result<(Cli, BTreeMap<String, Source>), SettingsError> {
    let raw: Vec<OsString> = std::env::args_os().collect();
    // A later flag overrides an earlier one: the file's words go first.
    let command = Cli::command().args_override_self(true);
    let given = command
        .clone()
        .try_get_matches_from(&raw)
        .map_err(SettingsError::Usage)?;
    let config = given.get_one::<PathBuf>("config").cloned();
    let (matches, file) = match &config {
        None => (given.clone(), FileArgs::default()),
        Some(path) => {
            let file = config::file_args(path, &command, &|var| std::env::var_os(var))
                .map_err(anyhow::Error::from)?;
            let mut words: Vec<OsString> = raw.first().cloned().into_iter().collect();
            words.extend(file.words.iter().cloned());
            words.extend(raw.iter().skip(1).cloned());
            // What the flags alone passed, the file's words made fail: name the file.
            let matches = command.clone().try_get_matches_from(words).map_err(|e| {
                let text = e.to_string();
                let first = text.lines().next().unwrap_or_default();
                anyhow!(
                    "config file {}: {}",
                    path.display(),
                    first.trim_start_matches("error: ")
                )
            })?;
            (matches, file)
        }
    };
    let cli = Cli::from_arg_matches(&matches).map_err(SettingsError::Usage)?;
    let mut sources = BTreeMap::new();
    for arg in command.get_arguments() {
        let id = arg.get_id().as_str();
        let source = match given.value_source(id) {
            Some(ValueSource::CommandLine) => Source::Flag,
            Some(ValueSource::EnvVariable) => Source::Env(
                arg.get_env()
                    .map(|v| v.to_string_lossy().into_owned())
                    .unwrap_or_default(),
            ),
            _ if file.keys.contains(id) => Source::File,
            _ => Source::Default,
        };
        sources.insert(id.to_string(), source);
    }
    Ok((cli, sources))
}

fn main() -> ExitCode {
    let (cli, sources) = match settings() {
        Ok(s) => s,
        Err(SettingsError::Usage(e)) => e.exit(),
        Err(SettingsError::Other(e)) => {
            let _ = writeln!(std::io::stderr(), "error: {}", one_line(&e));
            return ExitCode::FAILURE;
        }
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let logs = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    match cli.log_format {
        LogFormat::Text => logs.with_ansi(std::io::stderr().is_terminal()).init(),
        LogFormat::Json => logs.json().with_current_span(false).init(),
    }
    if cli.print_config {
        return match print_config(&cli, &sources) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                let _ = writeln!(std::io::stderr(), "error: {}", one_line(&e));
                ExitCode::FAILURE
            }
        };
    }
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            // Not eprintln!: it panics when stderr cannot be written (a full disk).
            let _ = writeln!(
                std::io::stderr(),
                "error: cannot start the async runtime: {e}"
            );
            return ExitCode::FAILURE;
        }
    };
    let result = runtime.block_on(run(cli));
    // Do not wait for a build still running on the blocking pool: it is rebuilt next time.
    runtime.shutdown_timeout(EXIT_GRACE);
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "error: {}", one_line(&e));
            ExitCode::FAILURE
        }
    }
}

/// What every start checks before it opens anything: the scenario is named, the addresses
/// resolve and may be served as configured, TLS files and tokens read.
struct Checked {
    scenario: PathBuf,
    options: ServeOptions,
    metrics: Option<SocketAddr>,
}

fn check(cli: &Cli) -> anyhow::Result<Checked> {
    let scenario = cli.scenario.clone().ok_or_else(|| {
        anyhow!("no scenario: give --scenario FILE, RLGP_SCENARIO or `scenario` in the config file")
    })?;
    let options = cli.serve_options()?;
    let targets = cli
        .listen
        .to_socket_addrs()
        .map_err(|e| anyhow!("cannot listen on {}: {e}", cli.listen))?;
    for target in targets {
        check_exposure(target, &options, cli.insecure)?;
    }
    let metrics = match &cli.metrics_listen {
        None => None,
        Some(text) => Some(
            text.to_socket_addrs()
                .map_err(|e| anyhow!("--metrics-listen {text}: {e}"))?
                .next()
                .ok_or_else(|| anyhow!("--metrics-listen {text}: names no address"))?,
        ),
    };
    Ok(Checked {
        scenario,
        options,
        metrics,
    })
}

/// `--print-config`: the checks of a start and the workspace loaded, then the settings.
fn print_config(cli: &Cli, sources: &BTreeMap<String, Source>) -> anyhow::Result<()> {
    let checked = check(cli)?;
    let ws = Workspace::load(&checked.scenario)?;
    let values = toml::Table::try_from(cli)
        .map_err(|e| anyhow!("cannot write the settings as TOML: {e}"))?;
    let text = config::render(&Cli::command(), &values, &|id| {
        sources.get(id).cloned().unwrap_or(Source::Default)
    });
    let mut out = std::io::stdout().lock();
    write!(out, "{text}")
        .and_then(|()| {
            writeln!(
                out,
                "# workspace {} (robot {}), signature {}",
                ws.scene().name,
                ws.model().name(),
                ws.signature()
            )
        })
        .and_then(|()| out.flush())
        .or_else(|e| {
            // `reach-server --print-config | head` is not an error.
            if e.kind() == std::io::ErrorKind::BrokenPipe {
                Ok(())
            } else {
                Err(anyhow!("cannot write to stdout: {e}"))
            }
        })
}

async fn run(cli: Cli) -> anyhow::Result<()> {
    // Signals first, so that one arriving right after "listening on" is not lost.
    let mut sigterm =
        signal(SignalKind::terminate()).map_err(|e| anyhow!("cannot watch SIGTERM: {e}"))?;
    let mut sigint =
        signal(SignalKind::interrupt()).map_err(|e| anyhow!("cannot watch SIGINT: {e}"))?;
    // A file-size limit (`ulimit -f`) reached would kill the process with SIGXFSZ; with the
    // signal caught the write fails with EFBIG instead, which the store reports like a full
    // disk (health NOT_SERVING, then reopened and back once writes succeed).
    let _file_size_limit = signal(SignalKind::from_raw(rustix::process::Signal::XFSZ.as_raw()))
        .map_err(|e| anyhow!("cannot watch SIGXFSZ: {e}"))?;

    // Before anything is opened or bound.
    let Checked {
        scenario,
        mut options,
        metrics,
    } = check(&cli)?;
    let engine = open_engine(&cli, scenario).await?;
    let engine = Arc::new(engine);

    let listener = tokio::net::TcpListener::bind(&cli.listen)
        .await
        .map_err(|e| anyhow!("cannot listen on {}: {e}", cli.listen))?;
    let addr = listener
        .local_addr()
        .map_err(|e| anyhow!("cannot read the bound address: {e}"))?;
    {
        let mut out = std::io::stdout().lock();
        writeln!(out, "listening on {addr}")
            .and_then(|()| out.flush())
            .map_err(|e| anyhow!("cannot write to stdout: {e}"))?;
    }
    let (cap, lowered) = reach_server::connections::fit_to_open_file_limit(
        options.max_connections,
        reach_server::connections::open_file_limit(),
    );
    if let Some(why) = lowered {
        tracing::warn!("{why}");
    }
    options.max_connections = cap;
    // Metrics on their own port, stopped with the server.
    let (metrics_stop, metrics_stopped) = tokio::sync::watch::channel(false);
    let metrics_task = match metrics {
        None => None,
        Some(at) => {
            let handle = reach_server::metrics::install()?;
            let metrics_listener = tokio::net::TcpListener::bind(at)
                .await
                .map_err(|e| anyhow!("cannot listen on --metrics-listen {at}: {e}"))?;
            let bound = metrics_listener
                .local_addr()
                .map_err(|e| anyhow!("cannot read the metrics address: {e}"))?;
            {
                let mut out = std::io::stdout().lock();
                writeln!(out, "metrics on http://{bound}/metrics")
                    .and_then(|()| out.flush())
                    .map_err(|e| anyhow!("cannot write to stdout: {e}"))?;
            }
            let mut stopped = metrics_stopped;
            Some(tokio::spawn(reach_server::metrics::serve_metrics(
                metrics_listener,
                handle,
                async move {
                    let _ = stopped.wait_for(|s| *s).await;
                },
            )))
        }
    };
    tracing::info!(
        %addr,
        db = %cli.db.display(),
        max_connections = options.max_connections,
        max_concurrent_streams = cli.max_concurrent_streams,
        reflection = cli.reflection,
        durability = ?engine.durability(),
        tls = options.tls.is_some(),
        tokens = ?options.tokens,
        "serving"
    );

    let svc = ReachService::new(Arc::clone(&engine)).await;
    let svc_for_server = svc.clone();
    let shutdown = async move {
        let name = tokio::select! {
            _ = sigterm.recv() => "SIGTERM",
            _ = sigint.recv() => "SIGINT",
        };
        tracing::info!("{name} received");
    };
    let server = tokio::spawn(async move {
        service::serve_with(svc_for_server, listener, &options, shutdown).await
    });

    let flusher = spawn_flusher(
        Arc::clone(&engine),
        svc.clone(),
        cli.db.clone(),
        metrics_task.is_some(),
    );

    start_graph(&svc, &engine, cli.no_build).await?;

    let served = server.await;
    flusher.abort();
    let _ = metrics_stop.send(true);
    if let Some(task) = metrics_task {
        let _ = task.await;
    }
    let flushed = {
        let engine = Arc::clone(&engine);
        tokio::task::spawn_blocking(move || engine.flush()).await
    };
    match flushed {
        Ok(Ok(())) => tracing::info!("solution library flushed"),
        Ok(Err(e)) => tracing::error!("final flush failed: {e}"),
        Err(e) => tracing::error!("final flush task failed: {e}"),
    }
    served.map_err(|e| anyhow!("server task failed: {e}"))??;
    tracing::info!("stopped");
    Ok(())
}

/// Loads the workspace and opens the store (recovering it with `--recover`), off the async
/// threads.
async fn open_engine(cli: &Cli, scenario: PathBuf) -> anyhow::Result<Engine> {
    let db = cli.db.clone();
    let recover = cli.recover;
    let durability = Durability::from(cli.durability);
    let (max_nodes, max_library_paths) = (cli.max_nodes, cli.max_library_paths);
    tokio::task::spawn_blocking(move || -> anyhow::Result<Engine> {
        let ws = Workspace::load(&scenario)?;
        let limits = server_limits(ws.params().n_nodes, max_nodes, max_library_paths);
        tracing::info!(
            scenario = %scenario.display(),
            robot = ws.model().name(),
            signature = ws.signature(),
            "workspace loaded"
        );
        let store = if recover {
            let (store, recovery) = SledStore::open_recovering(&db)?;
            if recovery.is_none() {
                tracing::info!(db = %db.display(), "--recover: the database is not damaged");
            }
            store
        } else {
            SledStore::open(&db)?
        };
        let store: Arc<dyn Store> = Arc::new(store);
        let engine = Engine::open(Arc::new(ws), store)?
            .with_durability(durability)
            .with_limits(limits)?;
        tracing::info!(
            max_nodes = limits.graph.max_nodes,
            max_library_paths = limits.max_library_paths,
            "limits"
        );
        Ok(engine)
    })
    .await
    .map_err(|e| anyhow!("startup task failed: {e}"))?
}

/// Removed edges a server's graph remembers (GetGraph lists them; the counter keeps the total).
const MAX_REMOVED_LOG: usize = 10_000;

/// The caps of a server's engine: `--max-nodes` (default 4 x `n_nodes`, at least `n_nodes` +
/// 2000) and `--max-library-paths`.
fn server_limits(n_nodes: usize, max_nodes: Option<u64>, max_library_paths: u64) -> EngineLimits {
    let nodes = max_nodes
        .map(|n| usize::try_from(n).unwrap_or(usize::MAX))
        .unwrap_or_else(|| (4 * n_nodes).max(n_nodes + 2000));
    EngineLimits {
        graph: GraphLimits {
            max_nodes: Some(nodes),
            max_removed_log: MAX_REMOVED_LOG,
        },
        max_library_paths: Some(usize::try_from(max_library_paths).unwrap_or(usize::MAX)),
    }
}

/// Flushes the solution library every [`FLUSH_EVERY`] until aborted; with `metrics`, copies
/// the engine's counters into them at the same beat.
fn spawn_flusher(
    engine: Arc<Engine>,
    svc: ReachService,
    db: PathBuf,
    metrics: bool,
) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(FLUSH_EVERY);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        tick.tick().await;
        // After a failed flush the store is reopened before each try: sled fails every write
        // once one failed (a full disk, a file-size limit), until it is opened again.
        let mut failing = false;
        loop {
            tick.tick().await;
            let (flushing, db) = (Arc::clone(&engine), db.clone());
            let reopen = failing;
            let flushed = tokio::task::spawn_blocking(move || {
                if reopen {
                    flushing.reopen_store(|| {
                        SledStore::open(&db).map(|s| Arc::new(s) as Arc<dyn Store>)
                    })?;
                }
                flushing.flush()
            })
            .await;
            match flushed {
                Ok(Ok(())) if failing => {
                    failing = false;
                    svc.set_storage_ok(true).await;
                    tracing::info!("the solution library takes writes again: health SERVING");
                }
                Ok(Ok(())) => {}
                Ok(Err(e)) if failing => tracing::debug!("the store still fails: {e}"),
                Ok(Err(e)) => {
                    failing = true;
                    svc.set_storage_ok(false).await;
                    tracing::error!(
                        "{e}; health NOT_SERVING until a flush succeeds (library answers are \
                         still given; tried again every {} s)",
                        FLUSH_EVERY.as_secs()
                    );
                }
                Err(e) => tracing::error!("flush task failed: {e}"),
            }
            if metrics {
                reach_server::metrics::record_engine(
                    &engine.stats(),
                    engine.library_paths(),
                    svc.is_ready() && !failing,
                );
            }
        }
    })
}

/// The graph: restored from the db (said), left to BuildGraph (`--no-build`), or built in the
/// background while the service answers health NOT_SERVING.
async fn start_graph(
    svc: &ReachService,
    engine: &Arc<Engine>,
    no_build: bool,
) -> anyhow::Result<()> {
    if svc.is_ready() {
        let engine = Arc::clone(engine);
        let stats = tokio::task::spawn_blocking(move || engine.stats())
            .await
            .map_err(|e| anyhow!("stats task failed: {e}"))?;
        tracing::info!(
            "graph restored from the db: {} nodes, {} edges",
            stats.nodes,
            stats.edges
        );
    } else if no_build {
        tracing::info!("graph not built (--no-build): clients call BuildGraph");
    } else {
        let builder = svc.clone();
        tokio::spawn(async move {
            tracing::info!("building the graph");
            let result = builder
                .build(|p| {
                    if !p.done {
                        tracing::info!(
                            "building: {}/{} nodes validated, {} rejected, {:.1} s",
                            p.validated,
                            p.target,
                            p.rejected,
                            p.elapsed.as_secs_f64()
                        );
                    }
                })
                .await;
            match result {
                Ok(r) => tracing::info!(
                    "graph ready: {} nodes, {} edges, built in {} ms",
                    r.nodes,
                    r.edges,
                    r.elapsed.as_millis()
                ),
                Err(status) => tracing::error!(
                    "graph build failed: {}; still serving (health NOT_SERVING, queries \
                     refused); BuildGraph retries",
                    status.message()
                ),
            }
        });
    }

    Ok(())
}

/// The error and its causes on one line, leaving out causes whose text the message already
/// holds (most of our errors name their cause in their own text).
fn one_line(e: &anyhow::Error) -> String {
    let mut text = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !text.contains(&c) {
            text.push_str(": ");
            text.push_str(&c);
        }
    }
    text.replace('\n', " ")
}
