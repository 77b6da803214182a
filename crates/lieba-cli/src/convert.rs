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

/// The files a model in `dir` may be read from (either encoding).
const MODEL_FILES: [&str; 6] = [
    "cameras.txt",
    "images.txt",
    "points3D.txt",
    "cameras.bin",
    "images.bin",
    "points3D.bin",
];

/// Where `path` resolves to: itself canonicalised, or when it does not
/// exist yet its parent canonicalised with its name (a new output).
fn resolve(path: &Path) -> Option<PathBuf> {
    if let Ok(p) = path.canonicalize() {
        return Some(p);
    }
    let name = path.file_name()?;
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    Some(parent.canonicalize().ok()?.join(name))
}

/// Refuses an output that is, or would write over, one of the inputs:
/// `OUT` the same file or directory as an input, or (a COLMAP output) a
/// directory holding an input's file. Checked before anything is read.
fn refuse_overwriting(inputs: &[&Path], output: &Path, to: Format) -> lieba::Result<()> {
    let mut read = Vec::new();
    for input in inputs {
        let Some(p) = resolve(input) else { continue };
        if p.is_dir() {
            read.extend(MODEL_FILES.iter().map(|f| p.join(f)));
            // A directory of *.P projection files.
            if let Ok(entries) = std::fs::read_dir(&p) {
                read.extend(
                    entries
                        .flatten()
                        .map(|e| e.path())
                        .filter(|f| f.extension().is_some_and(|x| x.eq_ignore_ascii_case("p"))),
                );
            }
        }
        read.push(p);
    }
    let Some(out) = resolve(output) else {
        return Ok(());
    };
    let mut written = vec![out.clone()];
    if to.is_directory() {
        let ext = if to == Format::ColmapBin {
            "bin"
        } else {
            "txt"
        };
        written.extend(
            ["cameras", "images", "points3D"]
                .iter()
                .map(|f| out.join(format!("{f}.{ext}"))),
        );
    }
    for w in &written {
        let w = w.canonicalize().unwrap_or_else(|_| w.clone());
        if let Some(r) = read.iter().find(|r| **r == w) {
            let input = inputs
                .iter()
                .find(|i| resolve(i).is_some_and(|p| r.starts_with(p)))
                .unwrap_or(&inputs[0]);
            return Err(lieba::Error::InvalidOption(format!(
                "{} is the input {}: writing it would overwrite what is read; choose another \
                 output",
                output.display(),
                input.display()
            )));
        }
    }
    Ok(())
}

/// The files `lieba solve --output DIR` writes in `DIR` beside a model's
/// own ([`lieba::io::MODEL_FILES`]), by input format.
const OTHER_OUTPUT_FILES: [&str; 4] =
    ["problem.txt", "bundle.out", "projections.txt", "points.txt"];

/// Where `path` would be: its deepest existing ancestor canonicalised,
/// with the rest of the path after it (`..` taken lexically).
fn resolve_new(path: &Path) -> Option<PathBuf> {
    let mut rest = Vec::new();
    let mut at = path.to_path_buf();
    loop {
        if let Ok(p) = at.canonicalize() {
            let mut out = p;
            for c in rest.iter().rev() {
                if *c == std::ffi::OsStr::new("..") {
                    out.pop();
                } else if *c != std::ffi::OsStr::new(".") {
                    out.push(c);
                }
            }
            return Some(out);
        }
        let name = at.file_name()?.to_os_string();
        rest.push(name);
        at = match at.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
    }
}

/// Refuses, before anything is read, an output file (`flag`, path) that
/// is or would write over an input (followed through symbolic links and
/// `..`), that another output names too, or that the `--output` directory
/// writes. The error names the flag and the input.
pub fn refuse_outputs_over_inputs(
    inputs: &[&Path],
    outputs: &[(&str, &Path)],
    output_dir: Option<&Path>,
) -> lieba::Result<()> {
    let named = |flag: &str, e: lieba::Error| match e {
        lieba::Error::InvalidOption(m) => lieba::Error::InvalidOption(format!("{flag} {m}")),
        e => e,
    };
    for (flag, path) in outputs {
        refuse_overwriting(inputs, path, Format::Bal).map_err(|e| named(flag, e))?;
    }
    let resolved: Vec<Option<PathBuf>> = outputs.iter().map(|(_, p)| resolve_new(p)).collect();
    for i in 0..outputs.len() {
        for j in i + 1..outputs.len() {
            if resolved[i].is_some() && resolved[i] == resolved[j] {
                return Err(lieba::Error::InvalidOption(format!(
                    "{} {} and {} {} are the same file: each output needs its own",
                    outputs[i].0,
                    outputs[i].1.display(),
                    outputs[j].0,
                    outputs[j].1.display()
                )));
            }
        }
    }
    if let Some(dir) = output_dir.and_then(resolve_new) {
        for ((flag, path), r) in outputs.iter().zip(&resolved) {
            let Some(r) = r else { continue };
            let inside = r.parent() == Some(dir.as_path())
                && r.file_name().is_some_and(|n| {
                    let ours = |f: &&str| n == *f;
                    lieba::io::MODEL_FILES.iter().any(ours) || OTHER_OUTPUT_FILES.iter().any(ours)
                });
            if inside || *r == dir {
                return Err(lieba::Error::InvalidOption(format!(
                    "{flag} {} is a file that --output {} writes: choose another name",
                    path.display(),
                    dir.display()
                )));
            }
        }
    }
    Ok(())
}

/// Refuses a `solve --output DIR` that would write the refined model over
/// its input (`DIR/bundle.out`, the COLMAP files in `DIR`, `DIR/problem.txt`),
/// before anything is read or solved.
pub fn refuse_solving_over_input(input: &Path, dir: &Path, format: Format) -> lieba::Result<()> {
    match format {
        Format::Bundler => refuse_overwriting(&[input], &dir.join("bundle.out"), format),
        Format::Bal => refuse_overwriting(&[input], &dir.join("problem.txt"), format),
        _ => refuse_overwriting(&[input], dir, format),
    }
}

/// "1 camera", "2 cameras".
fn count(n: usize, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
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
    let mut inputs = vec![args.input.as_path()];
    inputs.extend(args.projections.as_deref());
    refuse_overwriting(&inputs, &args.output, to)?;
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
        "{} ({from}) -> {} ({to}): {}, {}, {}",
        args.input.display(),
        args.output.display(),
        count(scene.cameras.len(), "camera", "cameras"),
        count(scene.images.len(), "image", "images"),
        count(scene.points.len(), "point", "points")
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
/// in `dir` itself, or `dir/bundle.out`), with `dir/points.ply`. Ids,
/// names, colours and keypoint indices (COLMAP's POINT2D_IDX, Bundler's
/// keys) are the input's.
pub fn write_solved(
    dir: &Path,
    format: Format,
    mut scene: Scene,
    problem: &Problem<BalCamera>,
    mapping: &BalMapping,
) -> lieba::Result<()> {
    scene.apply_bal_solution(problem, mapping)?;
    write_scene_to(dir, format, &scene)
}

/// Writes `scene` to `dir` in `format` (a COLMAP model in `dir` itself, or
/// `dir/bundle.out`), with `dir/points.ply`.
pub fn write_scene_to(dir: &Path, format: Format, scene: &Scene) -> lieba::Result<()> {
    // One unit (lieba::io::write_dir): after a crash the directory holds
    // the old files or the new ones, never a mix.
    let warnings = match format {
        Format::Bundler => {
            let mut warnings = Vec::new();
            let more = lieba::io::write_dir(dir, |d| {
                warnings = lieba::io::write_scene(&d.join("bundle.out"), format, scene)?;
                lieba::io::write_ply(&d.join("points.ply"), scene)
            })?;
            warnings.extend(more);
            warnings
        }
        _ => lieba::io::write_scene_with(dir, format, scene, true)?,
    };
    warn(&warnings);
    let out = match format {
        Format::Bundler => dir.join("bundle.out"),
        _ => dir.to_path_buf(),
    };
    println!("wrote {} ({format}) and points.ply", out.display());
    Ok(())
}
