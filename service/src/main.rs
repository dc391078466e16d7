//! The `facedit-service` binary: tracing, config, bind, load the bundle in the background, serve
//! until SIGINT or SIGTERM. Everything else lives in the library.

use anyhow::Context;
use clap::Parser;
use facedit_service::config::Config;
use facedit_service::rig::Rig;
use facedit_service::AppState;
use tokio::net::TcpListener;
use tracing::{error, info};

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let config = Config::parse();
    facedit_service::init_tracing(config.log_json);
    // The rig is small (milliseconds) and a bad one is a configuration error: fail before binding.
    let rig = Rig::discover(config.rig_dir.as_deref(), &config.data_dir).context("loading the rig (--rig-dir)")?;
    let listener = TcpListener::bind(config.bind)
        .await
        .with_context(|| format!("binding {}", config.bind))?;
    info!(addr = %listener.local_addr()?, bundle = %config.bundle.display(), "listening");
    let mut state = AppState::new(config);
    if let Some(rig) = &rig {
        info!(
            vertices = rig.neutral.len(),
            shapes = rig.shapes.len(),
            "rig loaded"
        );
        state = state.with_rig(rig);
    }
    // Serve health checks while the networks load; /readyz turns 200 when they are in.
    let loader = tokio::spawn({
        let state = state.clone();
        async move {
            let loaded = state.load().await;
            if let Err(err) = &loaded {
                error!(cause = %err, "cannot load the bundle; stopping");
                state.shutdown.cancel();
            }
            loaded
        }
    });
    facedit_service::run(listener, state, shutdown_signal()).await?;
    if !loader.is_finished() {
        // Stopped by a signal while the networks were still loading.
        loader.abort();
        return Ok(());
    }
    match loader.await {
        Ok(Err(err)) => Err(err).context("loading the bundle"),
        _ => Ok(()),
    }
}

/// Completes on SIGINT (Ctrl-C) or SIGTERM.
async fn shutdown_signal() {
    let ctrl_c = async {
        if let Err(err) = tokio::signal::ctrl_c().await {
            error!(cause = %err, "cannot listen for Ctrl-C");
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut sigterm) => {
                sigterm.recv().await;
            }
            Err(err) => {
                error!(cause = %err, "cannot listen for SIGTERM");
                std::future::pending::<()>().await;
            }
        }
    };
    #[cfg(not(unix))]
    let terminate = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = terminate => {}
    }
}
