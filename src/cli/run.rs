//! `livehps run [--config FILE]`: the daemon (see `crate::daemon`). The config file (default
//! /etc/livehps/livehps.toml) is documented by config/livehps.example.toml.

use super::CliError;
use std::io::IsTerminal;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct RunArgs {
    /// The daemon's TOML config.
    #[arg(long, default_value = crate::daemon::config::DEFAULT_PATH)]
    pub config: PathBuf,
    /// Load and validate the config, print it, and exit.
    #[arg(long)]
    pub check: bool,
}

/// The daemon's logger: its filter comes from the config's `log.level` and is swapped on
/// SIGHUP, so it cannot be the fixed one the other commands install. No colours off a
/// terminal: journald stores the text as written.
fn init_logging() -> crate::daemon::worker::SetLogLevel {
    use tracing_subscriber::prelude::*;
    use tracing_subscriber::{EnvFilter, fmt, reload};
    let (filter, handle) = reload::Layer::new(EnvFilter::new("info"));
    let fmt = fmt::layer()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal());
    // Fails only if a subscriber is already installed (a test harness): keep that one.
    let _ = tracing_subscriber::registry()
        .with(filter)
        .with(fmt)
        .try_init();
    Box::new(move |level: &str| {
        let f = EnvFilter::try_new(level).map_err(|e| e.to_string())?;
        handle.reload(f).map_err(|e| e.to_string())
    })
}

pub fn run(args: RunArgs) -> Result<(), CliError> {
    if args.check {
        let cfg = crate::daemon::config::Config::load(&args.config)?;
        println!("{}: ok\n{cfg:#?}", args.config.display());
        return Ok(());
    }
    let set_level = init_logging();
    crate::daemon::run(&args.config, set_level)?;
    Ok(())
}
