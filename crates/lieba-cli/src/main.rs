//! The `lieba` command: argument parsing and printing only; the work is in
//! the `lieba` crate.

mod alloc;
mod convert;
mod options;

/// A failed allocation is an error message and exit status 1 (alloc.rs).
#[global_allocator]
static ALLOCATOR: alloc::Reporting = alloc::Reporting;

use clap::{Args, Parser, Subcommand};
use lieba::init::Sequence;
use lieba::refine::AnyProblem;
use lieba::{GaugeAxis, IterationRecord, Options, Strategy, Summary};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use terminal::{Phase, Table, Verbosity};

mod terminal;

/// The Oxford dinosaur, bundled (Oxford Visual Geometry Group, A. Fitzgibbon
/// and A. Zisserman; see data/README.md).
const DINO_TRACKS: &str = include_str!("../../../data/viff.xy");
const DINO_PS: &[u8] = include_bytes!("../../../data/dino_Ps.mat");

#[derive(Parser)]
#[command(
    name = "lieba",
    version,
    about = "Bundle adjustment in the Kanatani–Sugaya formulation"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Bundle-adjust a problem: a BAL file, a COLMAP model, a bundle.out or a
    /// VGG sequence (the bundled Oxford dinosaur by default).
    Solve(SolveArgs),
    /// Two views: from correspondences (x y x' y' per line) to the optimal
    /// reconstruction.
    TwoView(TwoViewArgs),
    /// Simulations of the paper's experiments.
    #[command(subcommand)]
    Experiment(ExperimentCommand),
    /// Write a seeded synthetic BAL problem (cameras on a ring, noisy views).
    Synthetic(SyntheticArgs),
    /// Convert between BAL, COLMAP (text, binary), Bundler and PLY (write only).
    Convert(convert::ConvertArgs),
    /// Time the paper's and the default strategy on the bundled dinosaur
    /// (reading and initial values excluded) and print the per-phase split.
    Bench(BenchArgs),
    /// COLMAP's incremental mapper with lieba's bundle adjustments, from a
    /// COLMAP database of features and matches to models in DIR/0, DIR/1, …
    /// (`lieba map DATABASE --images DIR --output DIR`; `lieba map --help`
    /// lists the options). Runs `python3 -m lieba.mapping` (or the Python
    /// that LIEBA_PYTHON names), which needs the lieba Python package and
    /// pycolmap 4.2.1.
    #[command(disable_help_flag = true)]
    Map(MapArgs),
}

#[derive(Args)]
struct MapArgs {
    /// DATABASE --images DIR --output DIR [options]: passed to
    /// `python -m lieba.mapping` as they are.
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, num_args = 0..)]
    args: Vec<std::ffi::OsString>,
}

#[derive(Args)]
struct InputArgs {
    /// A problem: a BAL file, a COLMAP model directory or a bundle.out;
    /// without it, --tracks/--projections or the bundled dinosaur.
    #[arg(conflicts_with_all = ["tracks", "projections"])]
    problem: Option<PathBuf>,
    /// Format of the problem: bal, colmap, colmap-bin or bundler (guessed
    /// from the content or the directory's files when omitted).
    #[arg(long)]
    format: Option<lieba::io::Format>,
    /// Tracks file (x y pairs per frame, -1 -1 = missing), e.g. viff.xy.
    #[arg(long, requires = "projections")]
    tracks: Option<PathBuf>,
    /// Projection matrices: a MAT file, stacked 3x4 text, or a directory of *.P files.
    #[arg(long, requires = "tracks")]
    projections: Option<PathBuf>,
}

#[derive(Args)]
struct SolveArgs {
    #[command(flatten)]
    input: InputArgs,
    #[command(flatten)]
    solver: options::SolverArgs,
    /// Camera parameters held constant in every camera, comma separated:
    /// the paper's camera (VGG input) f, u0, v0, tx, ty, tz, wx, wy, wz;
    /// the BAL camera (BAL, Bundler input) wx, wy, wz, tx, ty, tz, f, k1,
    /// k2; a COLMAP image wx, wy, wz, tx, ty, tz, p0, p1, … (p its camera
    /// model's parameters in COLMAP's order; --refine and --constant-*
    /// say the same in COLMAP's terms). E.g. u0,v0 or k1,k2.
    #[arg(long, value_delimiter = ',')]
    fix: Vec<String>,
    /// Write the summary as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write refined cameras, projection matrices and points (text + PLY).
    #[arg(long)]
    output: Option<PathBuf>,
    /// Write a self-contained HTML report (convergence, sparsity, 3-D view,
    /// residuals, summary) that opens offline.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Write the covariance of every camera's and every point's parameters
    /// at the solution (JSON, or NumPy's .npz when PATH ends in .npz;
    /// docs/method.md §10), in --covariance-gauge,
    /// scaled by σ̂ = e of Eq. 33 or by --sigma.
    #[arg(long)]
    covariance: Option<PathBuf>,
    /// The gauge of --covariance: minimum-trace (nothing held, the least
    /// trace), lieba (camera 1's pose and one centre component of camera 2
    /// held) or two-cams-from-world (COLMAP's).
    #[arg(long, default_value = "minimum-trace", requires = "covariance",
          value_parser = ["minimum-trace", "lieba", "two-cams-from-world"])]
    covariance_gauge: String,
    /// The pixel noise σ that scales --covariance (default: σ̂ = e).
    #[arg(long, requires = "covariance", allow_negative_numbers = true)]
    sigma: Option<f64>,
    /// Cross-covariances for --covariance, comma separated pairs A:B of
    /// blocks cN (camera N) or pN (point N), 0-based: e.g. c0:c1,c0:p12.
    #[arg(long, value_delimiter = ',', requires = "covariance")]
    cross: Vec<String>,
    /// Print only the summary.
    #[arg(long, conflicts_with = "verbose")]
    quiet: bool,
    /// Also print the options, every warning and per-trial times.
    #[arg(long, short)]
    verbose: bool,
}

impl SolveArgs {
    fn verbosity(&self) -> Verbosity {
        if self.quiet {
            Verbosity::Quiet
        } else if self.verbose {
            Verbosity::Verbose
        } else {
            Verbosity::Normal
        }
    }
}

#[derive(Args)]
struct TwoViewArgs {
    /// Correspondences: one per line, x y x' y' in pixels.
    matches: PathBuf,
    /// Image width and height, pixels (the default principal points are the centre).
    #[arg(long, num_args = 2, value_names = ["W", "H"], default_values_t = [600.0, 600.0])]
    image_size: Vec<f64>,
    /// Principal point of camera 1 (default: image centre).
    #[arg(long, num_args = 2, value_names = ["U0", "V0"])]
    principal_point: Option<Vec<f64>>,
    /// Principal point of camera 2 (default: that of camera 1).
    #[arg(long, num_args = 2, value_names = ["U0", "V0"])]
    principal_point2: Option<Vec<f64>>,
    /// Focal length used when the one from F is imaginary, pixels.
    #[arg(long, default_value_t = 600.0)]
    focal_guess: f64,
    #[arg(long, default_value = "default")]
    strategy: Strategy,
    #[arg(long, default_value_t = 600.0)]
    f0: f64,
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Write the summary as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write refined cameras, projection matrices and points (text + PLY).
    #[arg(long)]
    output: Option<PathBuf>,
    #[arg(long)]
    quiet: bool,
}

#[derive(Subcommand)]
enum ExperimentCommand {
    /// The two-view experiment: 91 points on a curved grid, two 600 × 600
    /// cameras with f = 600 px, Gaussian noise.
    TwoView(ExperimentArgs),
    /// Is the predicted covariance right? Solves noisy copies of a scene with
    /// known σ and compares the scatter with the covariance (NEES, trace
    /// ratios) and with the KCR lower bound (efficiency).
    Covariance(CovarianceExperimentArgs),
}

#[derive(Args)]
struct CovarianceExperimentArgs {
    /// Noisy copies solved.
    #[arg(long, default_value_t = 200)]
    trials: usize,
    /// Pixel noise σ.
    #[arg(long, default_value_t = 0.1)]
    sigma: f64,
    #[arg(long, default_value_t = 6)]
    cameras: usize,
    #[arg(long, default_value_t = 40)]
    points: usize,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The gauge: lieba, two-cams-from-world or minimum-trace.
    #[arg(long, default_value = "lieba",
          value_parser = ["minimum-trace", "lieba", "two-cams-from-world"])]
    gauge: String,
    /// Worker threads (the figures depend only on the seed).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Write the figures as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
}

#[derive(Args)]
struct ExperimentArgs {
    /// Noise standard deviation, pixels.
    #[arg(long, default_value_t = 0.1)]
    sigma: f64,
    #[arg(long, default_value_t = 200)]
    trials: usize,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// LM strategy of the bundle adjustment.
    #[arg(long, default_value = "paper")]
    strategy: Strategy,
    /// Write every trial's figures as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
}

#[derive(Args)]
struct SyntheticArgs {
    #[arg(long, default_value_t = 1000)]
    cameras: usize,
    #[arg(long, default_value_t = 200_000)]
    points: usize,
    /// Observations per point.
    #[arg(long, default_value_t = 6)]
    views: usize,
    /// Pixel noise σ.
    #[arg(long, default_value_t = 1.0)]
    noise: f64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The BAL file to write.
    output: PathBuf,
}

#[derive(Args)]
struct BenchArgs {
    /// Worker threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Runs per strategy; the table shows the median and the fastest.
    #[arg(long, default_value_t = 5)]
    repeat: usize,
    /// Write the figures as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// Set by the first Ctrl-C of a solve.
static INTERRUPTED: AtomicBool = AtomicBool::new(false);

/// Set when a finished solve doubts its result (`Summary::doubts`: a stop
/// at max_iterations, a fit far beyond pixel noise,
/// collapsed focal lengths, receding points): the outputs are written and
/// the exit status is 3.
static DOUBTFUL: AtomicBool = AtomicBool::new(false);

/// The exit status of a run that wrote its outputs but whose result the
/// summary doubts (docs/cli.md, "Exit status and honest stops").
const EXIT_DOUBTFUL: u8 = 3;

fn main() -> ExitCode {
    // Output piped into `head` and the like: end quietly when the reader
    // goes away (SIGPIPE's default), instead of failing on every print.
    #[cfg(unix)]
    // SAFETY: called first thing in main, before any thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Solve(args) => solve(args),
        Command::Bench(args) => bench(args),
        Command::Map(args) => return map(args),
        Command::TwoView(args) => two_view(args),
        Command::Synthetic(args) => synthetic(args),
        Command::Convert(args) => convert::convert(args),
        Command::Experiment(ExperimentCommand::TwoView(args)) => experiment_two_view(args),
        Command::Experiment(ExperimentCommand::Covariance(args)) => experiment_covariance(args),
    };
    match result {
        // Interrupted runs wrote their results; the exit code says they
        // did not finish (128 + SIGINT, as shells do).
        Ok(()) if INTERRUPTED.load(Ordering::SeqCst) => ExitCode::from(130),
        Ok(()) if DOUBTFUL.load(Ordering::SeqCst) => ExitCode::from(EXIT_DOUBTFUL),
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            match alloc::threads_under_limit(&e) {
                Some(message) => eprintln!("lieba: error: {message}"),
                None => eprintln!("lieba: error: {}", options::in_flags(&e)),
            }
            // A bad option is a usage error, as clap's own (exit code 2).
            if options::is_usage(&e) {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

/// What `lieba map` runs in Python: the mapper's module, once it is known
/// to import (else a message naming what to install, exit status 2, as the
/// module's own usage errors).
const MAP_BOOTSTRAP: &str = r#"
import sys
try:
    import lieba.mapping
except Exception as e:
    sys.stderr.write("lieba map: error: this Python (" + sys.executable + ") cannot import "
                     "lieba.mapping (" + type(e).__name__ + ": " + str(e) + "): pip install "
                     "./crates/lieba-py pycolmap==4.2.1, or name a Python that has them in "
                     "LIEBA_PYTHON\n")
    sys.exit(2)
sys.argv[0] = "lieba map"
sys.exit(lieba.mapping.main(sys.argv[1:]))
"#;

/// `lieba map`: becomes the mapper in Python (`exec`), with the arguments
/// as given: its exit status, Ctrl-C (it writes the models so far and
/// exits 130) and any other signal are the mapper's own.
fn map(args: MapArgs) -> ExitCode {
    let python = std::env::var_os("LIEBA_PYTHON").unwrap_or_else(|| "python3".into());
    let mut command = std::process::Command::new(&python);
    command.arg("-c").arg(MAP_BOOTSTRAP).args(&args.args);
    #[cfg(unix)]
    let error = {
        use std::os::unix::process::CommandExt;
        command.exec()
    };
    #[cfg(not(unix))]
    let error = match command.status() {
        Ok(status) => return ExitCode::from(status.code().unwrap_or(1).clamp(0, 255) as u8),
        Err(e) => e,
    };
    eprintln!(
        "lieba: error: lieba map runs COLMAP's mapper in Python, and {} cannot be started: \
         {error} (install Python 3 with the lieba package and pycolmap, or name one in \
         LIEBA_PYTHON)",
        std::path::Path::new(&python).display()
    );
    ExitCode::from(2)
}

fn load(input: &InputArgs, f0: f64) -> lieba::Result<Sequence> {
    let (tracks, projections) = match (&input.tracks, &input.projections) {
        (Some(t), Some(p)) => (lieba::io::read_tracks(t)?, lieba::io::read_projections(p)?),
        _ => (
            lieba::io::parse_tracks(Path::new("<bundled>/viff.xy"), DINO_TRACKS)?,
            lieba::io::parse_projections(Path::new("<bundled>/dino_Ps.mat"), DINO_PS)?,
        ),
    };
    lieba::init::from_vgg(&tracks, &projections, f0)
}

/// Errors of the outputs written after the solve (`--json`, `--covariance`,
/// `--report`): each is said when it happens and the other outputs,
/// `--output` among them, are still written; the run then fails with the
/// first (a failed report never costs the solve).
static DEFERRED: std::sync::Mutex<Vec<lieba::Error>> = std::sync::Mutex::new(Vec::new());

/// Runs an output's write; a failure is said and deferred ([`DEFERRED`]).
fn deferred(what: &str, write: impl FnOnce() -> lieba::Result<()>) {
    if let Err(e) = write() {
        eprintln!("lieba: error: {what}: {e} (the other outputs are still written)");
        DEFERRED.lock().unwrap_or_else(|p| p.into_inner()).push(e);
    }
}

fn solve(args: SolveArgs) -> lieba::Result<()> {
    let result = solve_and_write(args);
    let mut failed = std::mem::take(&mut *DEFERRED.lock().unwrap_or_else(|p| p.into_inner()));
    result?;
    match failed.is_empty() {
        true => Ok(()),
        false => Err(failed.swap_remove(0)),
    }
}

fn solve_and_write(args: SolveArgs) -> lieba::Result<()> {
    let options = args.solver.options.clone();
    if let Some(w) = options.threads_warning() {
        eprintln!(
            "lieba: warning: {}",
            w.replace("threads_exact", "--threads-exact")
        );
    }
    // Refuse an output that would replace an input, that another output
    // names, or that cannot be written, before spending the solve: a file
    // is created and removed beside each.
    let inputs: Vec<&Path> = [
        &args.input.problem,
        &args.input.tracks,
        &args.input.projections,
    ]
    .into_iter()
    .flatten()
    .map(PathBuf::as_path)
    .collect();
    let files: Vec<(&str, &Path)> = [
        ("--json", &args.json),
        ("--report", &args.report),
        ("--covariance", &args.covariance),
    ]
    .into_iter()
    .filter_map(|(flag, p)| p.as_deref().map(|p| (flag, p)))
    .collect();
    convert::refuse_outputs_over_inputs(&inputs, &files, args.output.as_deref())?;
    for (_, path) in &files {
        lieba::io::probe_output(path, false)?;
    }
    if let Some(dir) = &args.output {
        lieba::io::probe_output(dir, true)?;
    }
    let verbosity = args.verbosity();
    if let Some(path) = &args.input.problem {
        let format = convert::input_format(path, args.input.format)?;
        if let Some(dir) = &args.output {
            convert::refuse_solving_over_input(path, dir, format)?;
        }
        if format.is_directory() {
            let reading = Phase::start("reading", verbosity);
            let (scene, warnings) = lieba::io::read_scene(path, format)?;
            drop(reading);
            terminal::warnings(&warnings, verbosity);
            let mut scene = scene;
            let mut solver = ColmapSolve {
                args: &args,
                options: &options,
            };
            lieba::refine::refine_scene(&mut scene, &options, &mut solver)?;
            if let Some(dir) = &args.output {
                convert::write_scene_to(dir, format, &scene)?;
            }
            return Ok(());
        }
        refuse_colmap_only_options(&options)?;
        if format != lieba::io::Format::Bal {
            let reading = Phase::start("reading", verbosity);
            let (scene, mut problem, mapping) = convert::load_for_solve(path, format, verbosity)?;
            drop(reading);
            solve_reported(&mut problem, &args, &options, None, Vec::new())?;
            if let Some(dir) = &args.output {
                convert::write_solved(dir, format, scene, &problem, &mapping)?;
            }
            return Ok(());
        }
        let (mut problem, warnings) = terminal::read_bal(path, verbosity)?;
        terminal::warnings(&warnings, verbosity);
        solve_reported(&mut problem, &args, &options, None, Vec::new())?;
        if let Some(dir) = &args.output {
            std::fs::create_dir_all(dir).map_err(|e| lieba::Error::Io {
                path: dir.clone(),
                source: e,
            })?;
            let out = dir.join("problem.txt");
            lieba::io::write_bal(&out, &problem)?;
            println!("wrote {}", out.display());
        }
        return Ok(());
    }
    let loading = Phase::start("reading and computing initial values", verbosity);
    let mut seq = load(&args.input, options.f0)?;
    drop(loading);
    terminal::warnings(&seq.warnings, verbosity);
    let init = Some(seq.report.clone());
    solve_reported(&mut seq.problem, &args, &options, init, Vec::new())?;
    if let Some(dir) = &args.output {
        lieba::io::write_reconstruction(dir, &seq.problem, &seq.track_rows)?;
        println!("wrote {}", dir.display());
    }
    Ok(())
}

/// The CLI's solve of a COLMAP model's problem (lieba::refine::refine_scene):
/// the table, the summary and the report, with what was held.
struct ColmapSolve<'a> {
    args: &'a SolveArgs,
    options: &'a Options,
}

impl lieba::refine::SolveColmap for ColmapSolve<'_> {
    fn solve(
        &mut self,
        problem: &mut dyn AnyProblem,
        held: &[String],
        warnings: &[String],
    ) -> lieba::Result<Summary> {
        terminal::warnings(warnings, self.args.verbosity());
        solve_reported(problem, self.args, self.options, None, held.to_vec())
    }
}

/// --refine, --constant-* and --gauge are COLMAP's options (for now).
fn refuse_colmap_only_options(options: &Options) -> lieba::Result<()> {
    match options.colmap_only_set() {
        Some(name) => Err(lieba::Error::InvalidOption(format!(
            "{name} applies to COLMAP models (this input's parameters are held with --fix)"
        ))),
        None => Ok(()),
    }
}

/// The constants of --fix, the solve with its table, the summary (printed
/// and --json) and the --report, for every input. `held`: what the input's
/// setup held and why, for the summary. The problem is erased
/// (lieba::refine): this crate compiles no solver of its own per camera
/// model.
fn solve_reported(
    problem: &mut dyn AnyProblem,
    args: &SolveArgs,
    options: &Options,
    initialisation: Option<lieba::InitReport>,
    held: Vec<String>,
) -> lieba::Result<Summary> {
    let verbosity = args.verbosity();
    fix_all(problem, &args.fix)?;
    let initial = args.report.is_some().then(|| problem.boxed_clone());
    // --covariance's own arguments are checked before the solve is spent.
    let cross = covariance_cross(&args.cross)?;
    if let Some(s) = args.sigma {
        if !(s > 0.0) || !s.is_finite() {
            return Err(lieba::Error::Option {
                name: "sigma",
                value: s.to_string(),
                expected: "a positive number of pixels".into(),
            });
        }
    }
    for &(a, b) in &cross {
        for x in [a, b] {
            let (kind, i, n) = match x {
                lieba::covariance::Block::Camera(c) => ("camera", c, problem.num_cameras()),
                lieba::covariance::Block::Point(p) => ("point", p, problem.num_points()),
            };
            if i >= n {
                return Err(lieba::Error::Option {
                    name: "cross",
                    value: format!("{kind} {i}"),
                    expected: format!("{kind}s 0 to {} (the problem has {n})", n.saturating_sub(1)),
                });
            }
        }
    }
    let mut summary = run_solve(problem, options, verbosity)?;
    summary.initialisation = initialisation;
    summary.held = held;
    // Before anything is written: a covariance that cannot be computed
    // fails the run whole.
    let covariance = match &args.covariance {
        Some(_) => {
            let _phase = Phase::start("computing the covariance", verbosity);
            Some(
                problem.covariance(&lieba::CovarianceOptions {
                    gauge: lieba::CovarianceGauge::parse(&args.covariance_gauge)
                        .expect("clap checks the gauge"),
                    sigma: args.sigma,
                    cross,
                    loss: options.loss,
                    threads: options.resolved_threads(),
                    selected_inverse: None,
                })?,
            )
        }
        None => None,
    };
    finish(args, &summary)?;
    if let (Some(path), Some(cov)) = (&args.covariance, &covariance) {
        println!("{}", cov.summary_line());
        deferred("--covariance", || {
            if path
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("npz"))
            {
                cov.write_npz(path)?;
            } else {
                write_json(path, &cov.to_json())?;
            }
            if verbosity != Verbosity::Quiet {
                println!("wrote {}", path.display());
            }
            Ok(())
        });
    }
    if let (Some(path), Some(initial)) = (&args.report, &initial) {
        deferred("--report", || {
            write_report(
                path,
                initial.as_ref(),
                problem,
                &summary,
                covariance.as_ref(),
                verbosity,
            )
        });
    }
    Ok(summary)
}

/// The --cross pairs.
fn covariance_cross(
    pairs: &[String],
) -> lieba::Result<Vec<(lieba::covariance::Block, lieba::covariance::Block)>> {
    pairs
        .iter()
        .map(|p| {
            let parsed = p.split_once(':').and_then(|(a, b)| {
                Some((
                    lieba::covariance::parse_block(a)?,
                    lieba::covariance::parse_block(b)?,
                ))
            });
            parsed.ok_or_else(|| lieba::Error::Option {
                name: "cross",
                value: p.clone(),
                expected: "pairs A:B of cN (camera N) or pN (point N), e.g. c0:c1,c0:p12".into(),
            })
        })
        .collect()
}

/// Holds the named parameters constant in every camera.
fn fix_all(problem: &mut dyn AnyProblem, names: &[String]) -> lieba::Result<()> {
    let params = problem.param_names();
    for name in names {
        let k = params
            .iter()
            .position(|p| p == name)
            .ok_or_else(|| lieba::Error::Option {
                name: "fix",
                value: name.clone(),
                expected: format!("one of {}", params.join(", ")),
            })?;
        for c in 0..problem.num_cameras() {
            problem.fix(c, k)?;
        }
    }
    Ok(())
}

/// Solves with the live iteration table (unless quiet).
fn run_solve(
    problem: &mut dyn AnyProblem,
    options: &Options,
    verbosity: Verbosity,
) -> lieba::Result<Summary> {
    let quiet = verbosity == Verbosity::Quiet;
    let mut table = Table::new(verbosity);
    if !quiet {
        println!(
            "{}, {}, {}; strategy {}",
            lieba::counted(problem.num_cameras(), "camera"),
            lieba::counted(problem.num_points(), "point"),
            lieba::counted(problem.num_observations(), "observation"),
            options.strategy
        );
        if verbosity == Verbosity::Verbose {
            println!(
                "options: loss {}, linear solver {:?}, gauge axis {}, threads {}, epsilon {} px, function tolerance {:e}, f0 {}, max iterations {}, exact Hessian {}, geodesic acceleration {}, extrapolation {}",
                options.loss,
                options.linear_solver,
                options.gauge_axis,
                options.threads,
                options.epsilon_px,
                options.function_tolerance,
                options.f0,
                options.max_iterations,
                options.exact_hessian,
                options.geodesic_acceleration,
                options.step_extrapolation
            );
        }
        println!("{}", table.header());
    }
    // Ctrl-C stops the solve after the current trial: the best state
    // reached is kept, reported as `interrupted`, and written like a
    // finished run (--json, --output). A second Ctrl-C ends the process.
    let _ = ctrlc::set_handler(|| {
        if INTERRUPTED.swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
        eprintln!("lieba: interrupted: stopping after this step (Ctrl-C again to abort)");
    });
    let mut out = std::io::stdout();
    // Ordering, symbolic analysis, the first evaluation and the first trial
    // come before the first row: a spinner covers them on large problems.
    let mut first = Some(Phase::start("preparing and evaluating", verbosity));
    problem.solve(options, &mut |r: &IterationRecord| {
        first.take();
        if !quiet {
            let _ = writeln!(out, "{}", table.row(r));
        }
        !INTERRUPTED.load(Ordering::SeqCst)
    })
}

fn write_report(
    path: &Path,
    initial: &dyn AnyProblem,
    solved: &dyn AnyProblem,
    summary: &Summary,
    covariance: Option<&lieba::Covariance>,
    verbosity: Verbosity,
) -> lieba::Result<()> {
    let _phase = Phase::start("writing the report", verbosity);
    let title = format!(
        "{}, {}, {}",
        lieba::counted(summary.num_cameras, "camera"),
        lieba::counted(summary.num_points, "point"),
        lieba::counted(summary.num_observations, "observation")
    );
    solved.write_report(path, &title, initial, summary, covariance)?;
    if verbosity != Verbosity::Quiet {
        println!("wrote {}", path.display());
    }
    Ok(())
}

fn finish(args: &SolveArgs, summary: &Summary) -> lieba::Result<()> {
    print!("{}", summary.full());
    warn_of(summary);
    if let Some(path) = &args.json {
        deferred("--json", || write_json(path, summary));
    }
    Ok(())
}

/// Says the summary's warnings on stderr; with doubts about the result,
/// the run ends with [`EXIT_DOUBTFUL`].
fn warn_of(summary: &Summary) {
    for w in summary.warnings() {
        eprintln!("lieba: warning: {w}");
    }
    if !summary.doubts().is_empty() {
        DOUBTFUL.store(true, Ordering::SeqCst);
        eprintln!(
            "lieba: the result is doubtful ({}); the outputs are written, exit status {EXIT_DOUBTFUL}",
            lieba::counted(summary.doubts().len(), "doubt")
        );
    }
}

fn two_view(args: TwoViewArgs) -> lieba::Result<()> {
    if let Some(json) = &args.json {
        convert::refuse_outputs_over_inputs(&[&args.matches], &[("--json", json)], None)?;
        lieba::io::probe_output(json, false)?;
    }
    let (matches, _lines) = lieba::io::read_matches(&args.matches)?;
    let pair = |v: &Option<Vec<f64>>| v.as_ref().map(|v| [v[0], v[1]]);
    let centre = [args.image_size[0] / 2.0, args.image_size[1] / 2.0];
    let pp1 = pair(&args.principal_point).unwrap_or(centre);
    let pp2 = pair(&args.principal_point2).unwrap_or(pp1);
    let options = lieba::paper::two_view::TwoViewOptions {
        principal_points: Some([pp1, pp2]),
        image_size: [args.image_size[0], args.image_size[1]],
        focal_guess: args.focal_guess,
        solve: Options {
            strategy: args.strategy,
            f0: args.f0,
            threads: args.threads,
            ..Options::default()
        },
    };
    if !(args.focal_guess > 0.0) || !args.focal_guess.is_finite() {
        return Err(lieba::Error::InvalidOption(format!(
            "--focal-guess {}: must be > 0",
            args.focal_guess
        )));
    }
    let r = lieba::paper::two_view::two_view(&matches, &options)?;
    for w in &r.warnings {
        eprintln!("lieba: warning: {w}");
    }
    if !args.quiet {
        println!("{} correspondences", matches.len());
        println!(
            "focal lengths from the 8-point F: {}, {} px (started from {:.4}, {:.4})",
            focal_or_imaginary(r.focal_from_f[0]),
            focal_or_imaginary(r.focal_from_f[1]),
            r.focal_initial[0],
            r.focal_initial[1]
        );
        let mut table = Table::new(Verbosity::Normal);
        println!("{}", table.header());
        for h in &r.summary.history {
            println!("{}", table.row(h));
        }
    }
    print!("{}", r.summary.full());
    warn_of(&r.summary);
    let cams = &r.problem.cameras;
    println!(
        "  focal        {:.6}, {:.6} px after bundle adjustment",
        cams[0].f, cams[1].f
    );
    println!(
        "  optimal F    e {:.6} px after {} + {} iterations (Sampson, geometric); |F_BA - F_opt| = {:.3e}",
        r.optimal.e_px, r.optimal.sampson_iterations, r.optimal.iterations, r.f_distance
    );
    if let Some(path) = &args.json {
        let mut v = serde_json::to_value(&r.summary)
            .map_err(|e| lieba::Error::InvalidOption(format!("cannot encode JSON: {e}")))?;
        v["two_view"] = serde_json::json!({
            "focal_from_f": r.focal_from_f,
            "focal_initial": r.focal_initial,
            "focal_final": [cams[0].f, cams[1].f],
            "optimal_f": r.optimal.f,
            "optimal_f_e_px": r.optimal.e_px,
            "optimal_f_e_px_history": r.optimal.e_px_history,
            "optimal_f_iterations": r.optimal.iterations,
            "sampson_iterations": r.optimal.sampson_iterations,
            "f_bundle": r.f_bundle,
            "f_distance": r.f_distance,
            "warnings": r.warnings,
        });
        write_json(path, &v)?;
    }
    if let Some(dir) = &args.output {
        let rows: Vec<usize> = (0..r.problem.num_points()).collect();
        lieba::io::write_reconstruction(dir, &r.problem, &rows)?;
        println!("wrote {}", dir.display());
    }
    Ok(())
}

/// A focal length from F, or "imaginary" where Bougnoux's formula has none.
fn focal_or_imaginary(f: Option<f64>) -> String {
    f.map_or("imaginary".to_string(), |v| format!("{v:.6}"))
}

fn experiment_two_view(args: ExperimentArgs) -> lieba::Result<()> {
    let options = lieba::paper::experiment::ExperimentOptions {
        sigma: args.sigma,
        trials: args.trials,
        seed: args.seed,
        strategy: args.strategy,
    };
    let rep = lieba::paper::experiment::two_view_experiment(&options)?;
    let first = &rep.results[0];
    println!(
        "two-view experiment: {} points, sigma {} px, {} trials from seed {}, BA strategy {}",
        rep.num_points, rep.sigma, rep.trials, rep.seed, args.strategy
    );
    println!("trial 1 (seed {}): e per iteration [px]", first.seed);
    let fmt = |v: &[f64]| {
        v.iter()
            .map(|e| format!("{e:.8}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    println!(
        "  bundle adjustment ({} iterations): {}",
        first.ba_iterations,
        fmt(&first.ba_e_px)
    );
    println!(
        "  optimal F ({} Sampson + {} geometric iterations): {}",
        first.sampson_iterations,
        first.optimal_f_iterations,
        fmt(&first.optimal_f_e_px)
    );
    println!(
        "  |e_BA - e_F|/e_F = {:.3e}, |F_BA - F_opt| = {:.3e}, focal BA {:.6} {:.6}, from F {} {}, rotation diff {:.3e} rad, translation diff {:.3e} rad",
        first.e_relative_difference,
        first.f_distance,
        first.focal_ba[0],
        first.focal_ba[1],
        focal_or_imaginary(first.focal_optimal_f[0]),
        focal_or_imaginary(first.focal_optimal_f[1]),
        first.rotation_difference,
        first.translation_difference
    );
    println!("over {} trials:", rep.trials);
    println!(
        "  mean e^2/sigma^2 = {:.5} +- {:.5} (standard error); |mean - 1| = {:.2} SE",
        rep.mean_e2_over_sigma2,
        rep.standard_error,
        (rep.mean_e2_over_sigma2 - 1.0).abs() / rep.standard_error
    );
    println!(
        "  mean focal-length error {:.4} px (truth 600)",
        rep.mean_focal_error_px
    );
    println!(
        "  mean iterations: BA {:.2}, optimal F {:.2}; max |e_BA - e_F|/e_F {:.3e}",
        rep.mean_ba_iterations, rep.mean_optimal_f_iterations, rep.max_e_relative_difference
    );
    if let Some(path) = &args.json {
        write_json(path, &rep)?;
    }
    Ok(())
}

fn experiment_covariance(args: CovarianceExperimentArgs) -> lieba::Result<()> {
    if let Some(path) = &args.json {
        lieba::io::probe_output(path, false)?;
    }
    let options = lieba::paper::accuracy::AccuracyOptions {
        cameras: args.cameras,
        points: args.points,
        sigma: args.sigma,
        trials: args.trials,
        seed: args.seed,
        gauge: lieba::CovarianceGauge::parse(&args.gauge).expect("clap checks the gauge"),
        threads: args.threads,
    };
    let r = lieba::paper::accuracy::run(&options)?;
    println!(
        "covariance experiment: {} cameras, {} points, σ {} px, {} trials from seed {}, gauge {}",
        r.cameras, r.points, r.sigma_px, r.trials, args.seed, r.gauge
    );
    let verdict = |nees: f64, se: f64| {
        let k = (nees - 1.0).abs() / se;
        format!("{nees:.4} ± {se:.4} (|NEES − 1| = {k:.2} SE)")
    };
    println!(
        "  NEES cameras {}",
        verdict(r.nees_cameras, r.nees_cameras_se)
    );
    println!(
        "  NEES points  {}",
        verdict(r.nees_points, r.nees_points_se)
    );
    println!(
        "  trace predicted / empirical: cameras {:.4}, points {:.4}",
        r.trace_ratio_cameras, r.trace_ratio_points
    );
    println!(
        "  efficiency tr(KCR)/tr(MSE) = {:.4} (tr KCR {:.6e}, tr MSE {:.6e}); mean σ̂ {:.5} px",
        r.efficiency, r.trace_kcr, r.trace_mse, r.mean_sigma_hat_px
    );
    if let Some(path) = &args.json {
        write_json(path, &r)?;
    }
    Ok(())
}

fn synthetic(args: SyntheticArgs) -> lieba::Result<()> {
    let (problem, _, _) =
        lieba::paper::synthetic::synthetic_bal(&lieba::paper::synthetic::SyntheticOptions {
            cameras: args.cameras,
            points: args.points,
            views: args.views,
            noise_px: args.noise,
            seed: args.seed,
        })?;
    lieba::io::write_bal(&args.output, &problem)?;
    println!(
        "wrote {}: {} cameras, {} points, {} observations",
        args.output.display(),
        problem.num_cameras(),
        problem.num_points(),
        problem.num_observations()
    );
    Ok(())
}

fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> lieba::Result<()> {
    let text = serde_json::to_string_pretty(value)
        .map_err(|e| lieba::Error::InvalidOption(format!("cannot encode JSON: {e}")))?;
    lieba::io::write_atomic(path, text.as_bytes())
}

fn bench(args: BenchArgs) -> lieba::Result<()> {
    let input = InputArgs {
        problem: None,
        format: None,
        tracks: None,
        projections: None,
    };
    let seq = load(&input, Options::default().f0)?;
    let configs = [
        ("paper", Strategy::Paper, GaugeAxis::Y),
        ("default", Strategy::Default, GaugeAxis::Auto),
    ];
    println!(
        "Oxford dinosaur: {} cameras, {} points, {} observations; {}, {} each (reading excluded); {} kernels",
        seq.problem.num_cameras(),
        seq.problem.num_points(),
        seq.problem.num_observations(),
        lieba::counted(args.threads, "thread"),
        lieba::counted(args.repeat, "run"),
        lieba::simd_level()
    );
    println!(
        "{:<8} {:>5} {:>6} {:>11} {:>10} {:>10} {:>9} {:>9} {:>9} {:>9}",
        "strategy",
        "iter",
        "solves",
        "final e",
        "median s",
        "min s",
        "evaluate",
        "schur",
        "solve",
        "update"
    );
    let mut results = Vec::new();
    for (name, strategy, axis) in configs {
        let options = Options {
            strategy,
            gauge_axis: axis,
            threads: args.threads,
            ..Options::default()
        };
        let mut runs: Vec<Summary> = Vec::new();
        for _ in 0..args.repeat.max(1) {
            let mut p = seq.problem.clone();
            runs.push(lieba::solve(&mut p, &options)?);
        }
        runs.sort_by(|a, b| a.seconds.total.total_cmp(&b.seconds.total));
        let med = &runs[runs.len() / 2];
        let s = &med.seconds;
        println!(
            "{:<8} {:>5} {:>6} {:>11.6} {:>10.4} {:>10.4} {:>9.4} {:>9.4} {:>9.4} {:>9.4}",
            name,
            med.iterations,
            med.linear_solves,
            med.final_e_px,
            s.total,
            runs[0].seconds.total,
            s.evaluate,
            s.schur,
            s.solve,
            s.update
        );
        results.push(serde_json::json!({
            "strategy": name,
            "threads": args.threads,
            "iterations": med.iterations,
            "linear_solves": med.linear_solves,
            "final_e_px": med.final_e_px,
            "median_seconds": s,
            "min_total_seconds": runs[0].seconds.total,
            // (e after each accepted iteration, seconds since the start).
            "history": med.history.iter().filter(|h| h.accepted)
                .map(|h| (h.e_px, h.seconds)).collect::<Vec<_>>(),
        }));
    }
    if let Some(path) = &args.json {
        write_json(path, &results)?;
    }
    Ok(())
}
