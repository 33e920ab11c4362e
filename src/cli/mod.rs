//! The command line: parses arguments, calls the engine, prints. Data goes to stdout,
//! messages and progress to stderr. Exit status: 0 success, 1 a node or a check failed,
//! 2 bad input (a recipe error, a missing file, a wrong flag).

mod camera;
mod common;
mod departures;
mod diff;
mod environment;
mod episode;
mod executor;
mod export;
mod gc;
mod ops;
mod plan;
mod robot;
mod run;
mod schema;
mod show;
mod slurm_job;
mod store;
mod verify;
mod world;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

/// Regenerate the GRA paper's tables from hashed, cached recipe nodes.
#[derive(Debug, Parser)]
#[command(name = "gra-repro", version, about, long_about = None)]
pub struct Cli {
    /// The store (default: `artifacts/` of the project, or $GRA_REPRO_STORE).
    #[arg(long, global = true, env = "GRA_REPRO_STORE")]
    pub store: Option<PathBuf>,
    /// No progress output.
    #[arg(long, short, global = true)]
    pub quiet: bool,
    /// Nodes to run at once.
    #[arg(long, short, global = true, default_value_t = 2)]
    pub jobs: usize,
    #[command(subcommand)]
    pub command: Command,
}

/// What to resolve: the scale and the overrides.
#[derive(Debug, Clone, clap::Args)]
pub struct ResolveArgs {
    /// The scale profile, a file in recipes/scales/ (default: the table's, else `mini`).
    #[arg(long)]
    pub scale: Option<String>,
    /// Override a parameter: `--set n_real=100`, `--set node.policy.anchor_weight=0`.
    #[arg(long = "set", value_name = "PATH=VALUE")]
    pub sets: Vec<String>,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Build a table (or a recipe) and print the result.
    Run {
        /// A table (`tables/*.toml`), a figure or a recipe (`recipes/*.toml`).
        file: PathBuf,
        #[command(flatten)]
        resolve: ResolveArgs,
        /// Print one JSON object: counts, the table, the nodes.
        #[arg(long)]
        json: bool,
        /// Re-hash every object a cache hit names (by default presence and size are checked).
        #[arg(long)]
        paranoid: bool,
        /// How `source` files enter the store: `auto` (reflink, else copy), `copy`, or `link`
        /// (reflink, else a read-only hard link to your file, else copy). Default: `[store]
        /// source_mode` of gra-repro.toml, else `auto`. Keys are the same in every mode.
        #[arg(long, value_enum)]
        source_mode: Option<executor::SourceMode>,
        #[command(flatten)]
        executor: executor::ExecutorArgs,
    },
    /// Show what would run, what is cached, and why.
    Plan {
        /// A table (`tables/*.toml`), a figure or a recipe (`recipes/*.toml`).
        file: PathBuf,
        #[command(flatten)]
        resolve: ResolveArgs,
        #[arg(long)]
        json: bool,
    },
    /// What two recipes, two tables or two points of tables (`TABLE:ROW/COLUMN`) differ in
    /// after resolution.
    Diff {
        a: PathBuf,
        b: PathBuf,
        #[command(flatten)]
        resolve: ResolveArgs,
        #[arg(long)]
        json: bool,
    },
    /// Rebuild from an empty store; compare with the store and artifacts/lock.toml.
    Verify {
        #[arg(required = true)]
        files: Vec<PathBuf>,
        #[command(flatten)]
        resolve: ResolveArgs,
        /// Rewrite the lock with the rebuilt cells.
        #[arg(long)]
        update_lock: bool,
        /// The lock file (default: artifacts/lock.toml of the project).
        #[arg(long)]
        lock: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Provenance of a node (`FILE:NODE`), a cell (`TABLE:ROW/COLUMN`) or a key prefix.
    Show {
        target: String,
        #[command(flatten)]
        resolve: ResolveArgs,
        #[arg(long)]
        json: bool,
    },
    /// Copy one output of a built node out of the store under its real name, with a
    /// provenance file beside it (`export recipe.toml teleop.episodes --to out/`).
    Export {
        /// The recipe or table whose node's output is exported.
        file: PathBuf,
        /// `NODE.OUTPUT` of a recipe, `ROW/COLUMN.OUTPUT` or `table.OUTPUT` of a table.
        node_output: String,
        /// The folder to write into (created if absent).
        #[arg(long)]
        to: PathBuf,
        /// Replace files that already exist.
        #[arg(long)]
        force: bool,
        #[command(flatten)]
        resolve: ResolveArgs,
    },
    /// Write or check the JSON Schemas in schemas/.
    Schema {
        #[arg(long, conflicts_with = "check", required_unless_present = "check")]
        write: bool,
        #[arg(long)]
        check: bool,
        /// The folder (default: schemas/ of the current directory).
        #[arg(long, default_value = "schemas")]
        dir: PathBuf,
    },
    /// Remove store entries no table, lock or recent run references.
    Gc {
        /// Say what would go without removing it.
        #[arg(long)]
        dry_run: bool,
        /// How many recent runs keep what they used.
        #[arg(long, default_value_t = 5)]
        keep_runs: usize,
        #[arg(long)]
        json: bool,
    },
    /// Check the store itself: every object re-hashed, every record and run read.
    Store {
        #[command(subcommand)]
        command: store::StoreCommand,
    },
    /// List the ops.
    Ops {
        #[arg(long)]
        json: bool,
    },
    /// The departures ledger: every default that differs from the paper, why, and what
    /// measures it (docs/departures.toml).
    Departures {
        #[arg(long)]
        json: bool,
    },
    /// Inspect a URDF: chain and limits, forward and inverse kinematics.
    Robot {
        #[command(subcommand)]
        command: robot::RobotCommand,
    },
    /// Project points through a camera file.
    Camera {
        #[command(subcommand)]
        command: camera::CameraCommand,
    },
    /// Inspect and validate MCAP episode files.
    Episode {
        #[command(subcommand)]
        command: episode::EpisodeCommand,
    },
    /// Pictures of the embedded world.
    World {
        #[command(subcommand)]
        command: world::WorldCommand,
    },
    /// What a Slurm job of `run --executor slurm` runs: builds one node of the store's jobs/,
    /// the one whose specification is named by the digest `spec`.
    #[command(hide = true)]
    SlurmJob { spec: String },
}

/// Entry point of the binary.
/// Sizes the numerical kernels' process-wide thread pools to one node's share of the cores
/// (`--jobs` nodes run at once, each on `threads_per_node` threads), unless the user set them.
/// candle 0.11 runs every large elementwise op on one process-wide pool of spinning workers
/// (`CANDLE_NUM_THREADS`, default all cores) whose calls are serialised, and asks gemm for
/// `RAYON_NUM_THREADS` threads (same default) in every matmul; with two trainings at once on
/// two cores, each then waits on the other's op and on workers that spin for the core it needs.
/// The tables do not change (each kernel's result is independent of its thread count). Measured
/// on the main table at a 1,000-step scale, `--jobs 2`, 2 cores: 169 s with candle's defaults,
/// 148 s with `CANDLE_NUM_THREADS=1`, 130 s with both at 1 (README.md, "Where the main table's
/// time goes").
fn size_kernel_pools(threads: usize) {
    for name in ["CANDLE_NUM_THREADS", "RAYON_NUM_THREADS"] {
        if std::env::var_os(name).is_none() {
            // SAFETY: called at the start of `main`, before this process starts any thread
            // (the pools read these variables when first used, inside a node).
            unsafe { std::env::set_var(name, threads.to_string()) };
        }
    }
}

pub fn main() -> ExitCode {
    // First, while this process has one thread: no program may read its environment.
    environment::protect();
    exit_quietly_on_closed_pipe();
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(error) => {
            let code = if error.use_stderr() { 2 } else { 0 };
            let _ = error.print();
            return ExitCode::from(code);
        }
    };
    size_kernel_pools(crate::engine::execute::threads_per_node(cli.jobs));
    crate::engine::process_groups::install_termination_handler();
    let result = match cli.command {
        Command::Run {
            ref file,
            ref resolve,
            json,
            paranoid,
            source_mode,
            ref executor,
        } => run::run(&cli, file, resolve, executor, json, paranoid, source_mode),
        Command::Plan {
            ref file,
            ref resolve,
            json,
        } => plan::plan(&cli, file, resolve, json),
        Command::Diff {
            ref a,
            ref b,
            ref resolve,
            json,
        } => diff::diff(a, b, resolve, json),
        Command::Verify {
            ref files,
            ref resolve,
            update_lock,
            ref lock,
            json,
        } => verify::verify(
            &cli,
            files,
            resolve,
            update_lock,
            lock.as_deref(),
            cli.jobs,
            json,
        ),
        Command::Show {
            ref target,
            ref resolve,
            json,
        } => show::show(&cli, target, resolve, json),
        Command::Export {
            ref file,
            ref node_output,
            ref to,
            force,
            ref resolve,
        } => export::export(&cli, file, node_output, resolve, to, force),
        Command::Schema {
            write,
            check,
            ref dir,
        } => schema::schema(write, check, dir),
        Command::Gc {
            dry_run,
            keep_runs,
            json,
        } => gc::gc(&cli, dry_run, keep_runs, json),
        Command::Store { ref command } => store::store(&cli, command),
        Command::Ops { json } => ops::ops(json),
        Command::Departures { json } => departures::print(json),
        Command::Robot { ref command } => robot::robot(command),
        Command::Camera { ref command } => camera::camera(command),
        Command::Episode { ref command } => episode::episode(command),
        Command::World { ref command } => world::world(command),
        Command::SlurmJob { ref spec } => slurm_job::slurm_job(&cli, spec),
    };
    match result {
        Ok(code) => code,
        Err(failure) => failure.report(),
    }
}

/// `gra-repro plan … | head` closes stdout early; printing then panics with "Broken pipe".
/// That is the reader's choice, not an error: end quietly, as ripgrep does.
fn exit_quietly_on_closed_pipe() {
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let payload = info.payload();
        let message = payload
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| payload.downcast_ref::<&str>().copied())
            .unwrap_or("");
        if message.contains("failed printing to stdout") && message.contains("Broken pipe") {
            std::process::exit(0);
        }
        default_hook(info);
    }));
}
