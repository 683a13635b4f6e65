//! `evovis`: the command line of the evovis system.
//!
//! Only this crate knows the command line: it holds clap, printing (tables, progress bars) and
//! process spawning (`worker --concurrency N`), and nothing depends on it. What the commands
//! do is the library crates': the product (specs, strategies, the loop, the queue, reports) is
//! `orchestrator`'s. Each subcommand lives in its own module; files are written atomically (a
//! temporary file, then a rename), so an interrupted command never leaves a half-written
//! result where a good one stood.

mod detect;
mod discover;
mod discover_checks;
mod discover_paired;
mod evaluate;
mod evolve_command;
mod grasp;
mod inspect;
mod places;
mod queue_commands;
mod report_command;
mod self_identify;
mod serve;
mod simulate;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "evovis",
    version,
    about = "A simulated robot that learns to see by acting: CGP-IP object detectors evolved from images."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Evolve a CGP-IP detector on a dataset's train/ split and score it on test/.
    Evolve(evolve_command::EvolveArgs),
    /// Score detectors (evolved ones and baselines trained here) on a dataset's test/ split.
    Evaluate(evaluate::EvaluateArgs),
    /// Run evolved detectors over a folder of frames in parallel: masks, areas, centroids, boxes.
    Detect(detect::DetectArgs),
    /// Write an evolved detector as a self-contained Rust module (needs only the opencv crate).
    Export(inspect::ExportArgs),
    /// Draw an evolved detector's program: its graph (DOT) and every step's image on an input.
    Show(inspect::ShowArgs),
    /// Run an episode of actions in the MuJoCo scene and keep both eyes' frames with exact labels.
    Simulate(simulate::SimulateArgs),
    /// Discover objects by pushing them: Patten's F1 per clutter level and push strategy.
    Discover(discover::DiscoverArgs),
    /// Tell the robot's own body from other moving things by its joint angles (Lyubova).
    SelfIdentify(self_identify::SelfIdentifyArgs),
    /// Grasp every object of some scenes reactively, by touch (Schiebener): corrections and failures.
    Grasp(grasp::GraspArgs),
    /// Rebuild a dataset from an episode recording (MCAP), without simulating.
    Dataset(simulate::DatasetArgs),
    /// Queue an experiment spec's jobs (one per sweep combination) in the results database.
    Submit(queue_commands::SubmitArgs),
    /// Claim queued jobs and run the interaction loop on them (several with --concurrency).
    Worker(queue_commands::WorkerArgs),
    /// Show the queue, or one job's actions and scores.
    Status(queue_commands::StatusArgs),
    /// Cancel a job: queued ones never start, running ones stop at their next write.
    Cancel(queue_commands::CancelArgs),
    /// Submit a spec, work until its jobs are done, and print the report.
    Run(queue_commands::RunArgs),
    /// Run read-only SQL on the results database (views: job_results, action_gains).
    Query(queue_commands::QueryArgs),
    /// Per-action and per-strategy tables of an experiment, with plots.
    Report(report_command::ReportArgs),
    /// Pool jobs' finals from job_results CSV files (chunks of one question) and compare strategies.
    Compare(report_command::CompareArgs),
    /// Serve the HTTP API (/api/v1) and the live dashboard over the results database.
    Serve(serve::ServeArgs),
    /// Write a generated tabletop dataset (a mug among distractors) in the dataset layout.
    Generate {
        /// Folder to write (train/ and test/, each images/ and masks/).
        out: PathBuf,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, default_value_t = 160)]
        width: i32,
        #[arg(long, default_value_t = 120)]
        height: i32,
        /// The scene's colours.
        #[arg(long, value_enum, default_value_t = evolve_command::PaletteArg::RedMug)]
        palette: evolve_command::PaletteArg,
    },
}

/// A command that only prints what it reads ends quietly when the reader of its output goes
/// (`evovis status | head`), as a Unix filter does, instead of panicking at the next print:
/// Rust ignores SIGPIPE, so `println!` would meet a broken pipe. The commands that keep
/// connections open for long (workers, the service) keep ignoring it.
fn quiet_on_closed_output(command: &Command) {
    if matches!(
        command,
        Command::Status(_)
            | Command::Query(_)
            | Command::Report(_)
            | Command::Compare(_)
            | Command::Show(_)
            | Command::Export(_)
    ) {
        // SAFETY: set once, before any thread starts, to the default action.
        let _ = unsafe {
            nix::sys::signal::signal(
                nix::sys::signal::Signal::SIGPIPE,
                nix::sys::signal::SigHandler::SigDfl,
            )
        };
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    quiet_on_closed_output(&cli.command);
    let result = match cli.command {
        Command::Evolve(args) => evolve_command::run(args),
        Command::Evaluate(args) => evaluate::run(args),
        Command::Detect(args) => detect::run(args),
        Command::Export(args) => inspect::export(args),
        Command::Show(args) => inspect::show(args),
        Command::Simulate(args) => simulate::run(args),
        Command::Discover(args) => discover::run(args),
        Command::Dataset(args) => simulate::dataset(args),
        Command::SelfIdentify(args) => self_identify::run(args),
        Command::Grasp(args) => grasp::run(args),
        Command::Submit(args) => queue_commands::submit(args),
        Command::Worker(args) => queue_commands::worker(args),
        Command::Status(args) => queue_commands::status(args),
        Command::Cancel(args) => queue_commands::cancel(args),
        Command::Run(args) => queue_commands::run(args),
        Command::Query(args) => queue_commands::query(args),
        Command::Report(args) => report_command::run(args),
        Command::Compare(args) => report_command::compare(args),
        Command::Serve(args) => serve::run(args),
        Command::Generate {
            out,
            seed,
            width,
            height,
            palette,
        } => generate(out, seed, width, height, palette.into()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// A clap parser for one of the library crates' closed sets, by the names their files use (the
/// libraries know no clap; their enums name themselves through `strum`).
pub fn names<T>() -> impl clap::builder::TypedValueParser<Value = T>
where
    T: strum::VariantArray + Copy + Into<&'static str> + Send + Sync + 'static,
{
    use clap::builder::TypedValueParser;
    let name = |v: T| -> &'static str { v.into() };
    clap::builder::PossibleValuesParser::new(T::VARIANTS.iter().map(|v| name(*v))).map(
        move |given| {
            T::VARIANTS
                .iter()
                .copied()
                .find(|v| name(*v) == given)
                .expect("clap accepts only the possible values")
        },
    )
}

fn generate(
    out: PathBuf,
    seed: u64,
    width: i32,
    height: i32,
    palette: experiments::data::synthetic::Palette,
) -> anyhow::Result<()> {
    anyhow::ensure!(
        (16..=4096).contains(&width) && (16..=4096).contains(&height),
        "--width and --height must lie in 16..=4096 (got {width}x{height})"
    );
    let recipe = experiments::data::synthetic::Recipe {
        width,
        height,
        palette,
        ..Default::default()
    };
    let dataset = experiments::data::synthetic::dataset(recipe, seed)?;
    dataset.write(&out)?;
    println!(
        "wrote {} ({} train, {} test images of {width}x{height}, seed {seed})",
        out.display(),
        dataset.train.len(),
        dataset.test.len()
    );
    Ok(())
}
