//! `lieba convert IN OUT`, and the reading and writing `lieba solve` does
//! for scene formats (COLMAP models, bundle files): argument handling and
//! printing only; the formats are in `lieba::io`.

use crate::terminal::{Phase, Verbosity};
use clap::Args;
use lieba::io::{BalMapping, Format, Scene};
use lieba::{BalCamera, Problem};
use std::path::{Path, PathBuf};

#[derive(Args)]
pub struct ConvertArgs {
    /// Input: a BAL file, a COLMAP model directory (text or binary), a
    /// Bundler bundle.out, or with --projections a VGG tracks file.
    pub input: PathBuf,
    /// Output: a file (bal, bundler, ply) or a directory (colmap, colmap-bin).
    pub output: PathBuf,
    /// Input format: bal, colmap, colmap-bin or bundler (guessed from the
    /// content or the directory's files when omitted).
    #[arg(long)]
    pub from: Option<Format>,
    /// Output format: bal, colmap, colmap-bin, bundler or ply (guessed from
    /// the extension — .txt bal, .out bundler, .ply — or an existing
    /// model directory when omitted).
    #[arg(long)]
    pub to: Option<Format>,
    /// The input is a VGG tracks file (e.g. viff.xy) with these projection
    /// matrices (MAT, stacked text or a directory of *.P): the scene is the
    /// initial reconstruction (Appendix A and B), one SIMPLE_PINHOLE camera
    /// per frame.
    #[arg(long, conflicts_with = "from")]
    pub projections: Option<PathBuf>,
    /// Scale constant f0 of the VGG initial values, pixels.
    #[arg(long, default_value_t = 600.0, requires = "projections")]
    pub f0: f64,
}

fn warn(warnings: &[String]) {
    crate::terminal::warnings(warnings, Verbosity::Normal);
}

pub fn convert(args: ConvertArgs) -> lieba::Result<()> {
    let to = args
        .to
        .or_else(|| Format::guess_output(&args.output))
        .ok_or_else(|| {
            lieba::Error::InvalidOption(format!(
                "{}: cannot tell the output format from the name; pass --to with one of bal, \
                 colmap, colmap-bin, bundler, ply",
                args.output.display()
            ))
        })?;
    let reading = Phase::start("reading", Verbosity::Normal);
    let (from, scene) = if let Some(projections) = &args.projections {
        let tracks = lieba::io::read_tracks(&args.input)?;
        let ps = lieba::io::read_projections(projections)?;
        let seq = lieba::init::from_vgg(&tracks, &ps, args.f0)?;
        warn(&seq.warnings);
        ("vgg".to_string(), Scene::from_kanatani(&seq.problem))
    } else {
        let from = match args.from {
            Some(f) => f,
            None => Format::guess_input(&args.input)?,
        };
        let (scene, warnings) = lieba::io::read_scene(&args.input, from)?;
        warn(&warnings);
        (from.to_string(), scene)
    };
    drop(reading);
    let _writing = Phase::start("writing", Verbosity::Normal);
    let warnings = lieba::io::write_scene(&args.output, to, &scene)?;
    warn(&warnings);
    println!(
        "{} ({from}) -> {} ({to}): {} cameras, {} images, {} points",
        args.input.display(),
        args.output.display(),
        scene.cameras.len(),
        scene.images.len(),
        scene.points.len()
    );
    Ok(())
}

/// The format `lieba solve` reads `path` as: the one named, or the one
/// its content or files show. PLY is refused (points only).
pub fn input_format(path: &Path, format: Option<Format>) -> lieba::Result<Format> {
    let format = match format {
        Some(f) => f,
        None => Format::guess_input(path)?,
    };
    if format == Format::Ply {
        return Err(lieba::Error::InvalidOption(format!(
            "{}: PLY holds only points, there is nothing to adjust",
            path.display()
        )));
    }
    Ok(format)
}

/// A scene read for solving: the scene, its BAL problem and which camera
/// and point stand for which image and 3-D point. Prints the warnings.
pub fn load_for_solve(
    path: &Path,
    format: Format,
    verbosity: Verbosity,
) -> lieba::Result<(Scene, Problem<BalCamera>, BalMapping)> {
    let (scene, warnings) = lieba::io::read_scene(path, format)?;
    crate::terminal::warnings(&warnings, verbosity);
    let (problem, mapping, warnings) = scene.to_bal_problem()?;
    crate::terminal::warnings(&warnings, verbosity);
    Ok((scene, problem, mapping))
}

/// Writes the solved scene to `dir` in the input's format (a COLMAP model
/// in `dir` itself, or `dir/bundle.out`), with `dir/points.ply`.
pub fn write_solved(
    dir: &Path,
    format: Format,
    mut scene: Scene,
    problem: &Problem<BalCamera>,
    mapping: &BalMapping,
) -> lieba::Result<()> {
    scene.apply_bal_solution(problem, mapping)?;
    std::fs::create_dir_all(dir).map_err(|e| lieba::Error::Io {
        path: dir.to_path_buf(),
        source: e,
    })?;
    let out = match format {
        Format::Bundler => dir.join("bundle.out"),
        _ => dir.to_path_buf(),
    };
    lieba::io::write_scene(&out, format, &scene)?;
    lieba::io::write_ply(&dir.join("points.ply"), &scene)?;
    println!("wrote {} ({format}) and points.ply", out.display());
    Ok(())
}
