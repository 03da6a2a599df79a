//! `reach-probe`: asks a reach-server's gRPC health service whether it is SERVING, for container
//! health checks, Kubernetes exec probes and scripts. Exit 0 when it is; 1 with one line saying
//! what it is instead (or why it could not be asked); 2 on bad arguments.
//!
//! ```sh
//! reach-probe --addr 127.0.0.1:50051
//! reach-probe --addr https://reach.lab:50051 --tls-ca ca.pem --service rlgp.reach.v1.Reachability
//! ```

use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use tonic::transport::{Certificate, ClientTlsConfig, Endpoint};
use tonic_health::pb::HealthCheckRequest;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;

#[derive(Debug, Parser)]
#[command(name = "reach-probe", version)]
struct Cli {
    /// The server: HOST:PORT as it prints it, http://HOST:PORT, or https://HOST:PORT (TLS).
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1:50051")]
    addr: String,
    /// The service whose status is asked for; empty: the server as a whole.
    #[arg(long, value_name = "NAME", default_value = "")]
    service: String,
    /// PEM file of the CA that signed the server's certificate (https:// only; default:
    /// RLGP_TLS_CA, else the system's roots).
    #[arg(long, value_name = "FILE")]
    tls_ca: Option<PathBuf>,
    /// Seconds to wait for the answer, connecting included.
    #[arg(long, value_name = "SECS", default_value_t = 5,
          value_parser = clap::value_parser!(u64).range(1..=300))]
    timeout: u64,
}

/// The status of `cli.service`, or why it could not be asked.
async fn probe(cli: &Cli) -> Result<ServingStatus, String> {
    let addr = cli.addr.trim();
    let url = if addr.contains("://") {
        addr.to_owned()
    } else {
        format!("http://{addr}")
    };
    let timeout = Duration::from_secs(cli.timeout);
    let mut endpoint = Endpoint::from_shared(url.clone())
        .map_err(|e| format!("bad address '{addr}': {e}"))?
        .connect_timeout(timeout)
        .timeout(timeout);
    if url.starts_with("https://") {
        let ca = cli.tls_ca.clone().or_else(|| {
            std::env::var_os("RLGP_TLS_CA")
                .filter(|v| !v.is_empty())
                .map(PathBuf::from)
        });
        let tls = match ca {
            Some(file) => {
                let pem = std::fs::read(&file)
                    .map_err(|e| format!("cannot read the TLS CA {}: {e}", file.display()))?;
                ClientTlsConfig::new().ca_certificate(Certificate::from_pem(pem))
            }
            None => ClientTlsConfig::new().with_enabled_roots(),
        };
        endpoint = endpoint
            .tls_config(tls)
            .map_err(|e| format!("TLS settings for '{addr}': {e}"))?;
    }
    let channel = endpoint
        .connect()
        .await
        .map_err(|e| format!("cannot reach {addr}: {e}"))?;
    let reply = HealthClient::new(channel)
        .check(HealthCheckRequest {
            service: cli.service.clone(),
        })
        .await
        .map_err(|s| format!("health check of {addr}: {:?}: {}", s.code(), s.message()))?;
    Ok(reply.into_inner().status())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let runtime = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            let _ = writeln!(
                std::io::stderr(),
                "error: cannot start the async runtime: {e}"
            );
            return ExitCode::FAILURE;
        }
    };
    let what = if cli.service.is_empty() {
        "the server".to_owned()
    } else {
        format!("service {}", cli.service)
    };
    // Not eprintln!: it panics when stderr cannot be written.
    match runtime.block_on(probe(&cli)) {
        Ok(ServingStatus::Serving) => ExitCode::SUCCESS,
        Ok(status) => {
            let _ = writeln!(
                std::io::stderr(),
                "error: {what} at {} is {}",
                cli.addr,
                status.as_str_name()
            );
            ExitCode::FAILURE
        }
        Err(why) => {
            let _ = writeln!(std::io::stderr(), "error: {why}");
            ExitCode::FAILURE
        }
    }
}
