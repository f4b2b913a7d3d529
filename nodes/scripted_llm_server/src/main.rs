//! `scripted_llm_server` — TEST FIXTURE. Serves a scripted OpenAI-compatible API on
//! 127.0.0.1 for Python and end-to-end tests. Prints `LISTENING <base_url>` on stdout
//! once ready; recorded requests are at `GET /_fixture/requests`.

use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;

use agent_driver_scripted_llm::{Script, ScriptedServer};

/// Scripted OpenAI-compatible chat-completions server (test fixture, loopback only).
#[derive(Parser)]
#[command(version)]
struct Args {
    /// Script file, YAML or JSON (`.json`).
    #[arg(long)]
    script: PathBuf,
    /// Loopback address to listen on.
    #[arg(long, default_value_t = IpAddr::V4(Ipv4Addr::LOCALHOST))]
    host: IpAddr,
    /// Port (0 = any free port).
    #[arg(long, default_value_t = 0)]
    port: u16,
    /// Also write the base URL to this file once listening.
    #[arg(long)]
    url_file: Option<PathBuf>,
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    let args = Args::parse();
    let script = Script::from_path(&args.script)
        .with_context(|| format!("loading script {}", args.script.display()))?;
    let server = ScriptedServer::start_on(script, SocketAddr::new(args.host, args.port)).await?;
    if let Some(path) = &args.url_file {
        std::fs::write(path, server.base_url())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    println!("LISTENING {}", server.base_url());
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term.recv() => {}
    }
    server.shutdown().await;
    Ok(())
}
