//! `eval`: the chapter's experiment from one configuration file, and the
//! `pose`, `fabmap` and `import` commands for people who want one piece.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Image similarity for view-based mapping: the chapter's experiment, end to end.
#[derive(Parser)]
#[command(version, args_conflicts_with_subcommands = true)]
struct Cli {
    /// The configuration of the run (e.g. configs/homes.toml).
    config: Option<PathBuf>,
    /// The folder of every cache (rendered images, features, matches, tables).
    #[arg(long, default_value = "cache")]
    cache_dir: PathBuf,
    /// The folder the report goes to (as <reports-dir>/<name>/).
    #[arg(long, default_value = "reports")]
    reports_dir: PathBuf,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Planar relative pose (RANSAC, and the LUT with --lut) from bearing correspondences in CSV.
    Pose(eval::commands::PoseArgs),
    /// FAB-MAP on bag-of-words files, like openFABMAP's command-line tool.
    Fabmap(eval::commands::FabmapArgs),
    /// Write another dataset's layout (ZInD, a pose table) as a dataset folder.
    #[command(subcommand)]
    Import(eval::commands::ImportCommand),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match (cli.command, cli.config) {
        (Some(Command::Pose(args)), _) => eval::commands::pose(&args),
        (Some(Command::Fabmap(args)), _) => eval::commands::fabmap(&args),
        (Some(Command::Import(command)), _) => eval::commands::import(&command),
        (None, Some(config)) => eval::config::load(&config).and_then(|loaded| {
            if loaded.config.sweep.is_some() {
                eval::sweep::run(&loaded, &cli.cache_dir, &cli.reports_dir).map(|_| ())
            } else {
                eval::pipeline::run_loaded(&loaded, &cli.cache_dir, &cli.reports_dir).map(|_| ())
            }
        }),
        (None, None) => {
            eprintln!(
                "error: give a configuration file (e.g. configs/homes.toml) or a command; see --help"
            );
            return ExitCode::from(2);
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::FAILURE
        }
    }
}
