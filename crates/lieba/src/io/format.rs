//! Which format a path holds, and reading or writing a [`Scene`] in any of
//! them: `bal` (a file), `colmap` (a directory of .txt files), `colmap-bin`
//! (a directory of .bin files), `bundler` (bundle.out v0.3) and `ply`
//! (points, write only).

use super::scene::{ColmapModel, Scene};
use super::text::count;
use super::{bal, bundler, colmap, output, rigs};
use crate::error::{Error, Result};
use std::path::Path;

words! {
    /// A file format of a reconstruction.
    pub enum Format as "format" {
        Bal = "bal",
        Colmap = "colmap",
        ColmapBin = "colmap-bin",
        Bundler = "bundler",
        Ply = "ply",
    }
}

impl Format {
    /// Whether the format is a directory of files (COLMAP's).
    pub fn is_directory(self) -> bool {
        matches!(self, Format::Colmap | Format::ColmapBin)
    }

    /// The format of an existing input: a directory by the model files it
    /// holds (binary first, as COLMAP), a file by its content (a bundle
    /// header, a BAL header and first observation) or its `.ply`
    /// extension.
    pub fn guess_input(path: &Path) -> Result<Format> {
        if path.is_dir() {
            if colmap::is_colmap_dir(path, "bin") {
                return Ok(Format::ColmapBin);
            }
            if colmap::is_colmap_dir(path, "txt") {
                return Ok(Format::Colmap);
            }
            return Err(Error::InvalidOption(format!(
                "{}: a directory without cameras, images and points3D (.bin or .txt): not a \
                 COLMAP model",
                path.display()
            )));
        }
        if path.extension().is_some_and(|e| e == "ply") {
            return Ok(Format::Ply);
        }
        // The first two lines suffice for either test.
        let mut bytes = Vec::with_capacity(4096);
        std::fs::File::open(path)
            .and_then(|f| std::io::Read::read_to_end(&mut std::io::Read::take(f, 4096), &mut bytes))
            .map_err(|e| Error::io(path, e))?;
        if bytes.iter().all(u8::is_ascii_whitespace) {
            return Err(Error::InvalidOption(format!(
                "{}: empty file{}",
                path.display(),
                if bytes.is_empty() {
                    ""
                } else {
                    " (only white space)"
                }
            )));
        }
        let head = String::from_utf8_lossy(&bytes);
        if bundler::looks_like_bundler(&head) {
            return Ok(Format::Bundler);
        }
        if bal::looks_like_bal(&head) {
            return Ok(Format::Bal);
        }
        Err(Error::InvalidOption(format!(
            "{}: cannot tell the format (not a bundle file, BAL file or COLMAP model \
             directory); name it with {}",
            path.display(),
            crate::words::one_of(Format::WORDS)
        )))
    }

    /// The format an output path asks for: `.ply`, `.out` (bundler) and
    /// `.txt` (BAL) by extension, an existing COLMAP model directory by its
    /// files; `None` when the path does not say.
    pub fn guess_output(path: &Path) -> Option<Format> {
        if path.is_dir() {
            if colmap::is_colmap_dir(path, "bin") {
                return Some(Format::ColmapBin);
            }
            if colmap::is_colmap_dir(path, "txt") {
                return Some(Format::Colmap);
            }
            return None;
        }
        match path.extension()?.to_str()? {
            "ply" => Some(Format::Ply),
            "out" => Some(Format::Bundler),
            "txt" | "bal" => Some(Format::Bal),
            _ => None,
        }
    }
}

/// The cameras and images of `scene` that its rigs are checked against.
fn rig_model(scene: &Scene) -> rigs::Model {
    rigs::Model {
        cameras: scene.cameras.iter().map(|c| c.id).collect(),
        image_camera: scene
            .images
            .iter()
            .map(|i| (i.id as u64, i.camera_id))
            .collect(),
    }
}

/// Reads a scene in `format`; returns warnings for the user with it.
pub fn read_scene(path: &Path, format: Format) -> Result<(Scene, Vec<String>)> {
    match format {
        Format::Bal => {
            let (problem, warnings) = bal::read_bal(path)?;
            let (scene, more) = Scene::from_bal_with_warnings(&problem);
            let mut warnings = warnings;
            warnings.extend(more);
            Ok((scene, warnings))
        }
        Format::Colmap => {
            let mut scene = colmap::read_colmap_text(path)?;
            scene.rigs = rigs::read(path, "txt", &rig_model(&scene))?;
            Ok((scene, Vec::new()))
        }
        Format::ColmapBin => {
            let mut scene = colmap::read_colmap_binary(path)?;
            scene.rigs = rigs::read(path, "bin", &rig_model(&scene))?;
            Ok((scene, Vec::new()))
        }
        Format::Bundler => bundler::read_bundler(path),
        Format::Ply => Err(Error::InvalidOption(format!(
            "{}: PLY holds only points; it can be written, not read",
            path.display()
        ))),
    }
}

/// Writes a scene in `format` (a file atomically; a COLMAP directory as one
/// unit, io/unit.rs: after a crash it holds the old model or the new one);
/// returns warnings: what the format carries that the scene's source did
/// not, and so was invented ([`Scene::invented`], colours, keypoint
/// positions), what the scene has that the format cannot carry, and (BAL)
/// what the conversion to a BAL problem left out. See
/// [`conversion_warnings`].
pub fn write_scene(path: &Path, format: Format, scene: &Scene) -> Result<Vec<String>> {
    write_scene_with(path, format, scene, false)
}

/// As [`write_scene`]; with `ply`, a directory format also holds
/// `points.ply`, written in the same unit.
pub fn write_scene_with(
    path: &Path,
    format: Format,
    scene: &Scene,
    ply: bool,
) -> Result<Vec<String>> {
    // A model in the other encoding is not replaced (the unit's write would
    // replace it): refused by name before anything is written.
    match format {
        Format::Colmap => colmap::refuse_other_model(path, "bin")?,
        Format::ColmapBin => colmap::refuse_other_model(path, "txt")?,
        _ => {}
    }
    if ply && format.is_directory() {
        let mut warnings = conversion_warnings(scene, format);
        warnings.extend(super::unit::write_dir(path, |d| {
            match format {
                Format::Colmap => colmap::write_colmap_text(d, scene)?,
                _ => colmap::write_colmap_binary(d, scene)?,
            }
            write_ply(&d.join("points.ply"), scene)
        })?);
        return Ok(warnings);
    }
    let mut warnings = conversion_warnings(scene, format);
    match format {
        Format::Bal => {
            let (problem, _, more) = scene.to_bal_problem()?;
            bal::write_bal(path, &problem)?;
            warnings.extend(more);
        }
        Format::Colmap => warnings.extend(super::unit::write_dir(path, |d| {
            colmap::write_colmap_text(d, scene)
        })?),
        Format::ColmapBin => warnings.extend(super::unit::write_dir(path, |d| {
            colmap::write_colmap_binary(d, scene)
        })?),
        Format::Bundler => bundler::write_bundler(path, scene)?,
        Format::Ply => write_ply(path, scene)?,
    }
    Ok(warnings)
}

/// The warnings of writing `scene` as `format`, one line each:
///
/// * a field the format carries that the scene's source invented
///   ([`Scene::invented`]) or lacks (colours, keypoint positions), with
///   how it was made — a COLMAP model written from a BAL file, for one,
///   has invented image sizes, names, keypoint indices, colours, camera
///   models and ids;
/// * fields the scene really has that the format cannot hold (BAL and
///   Bundler: image names, sizes, camera models; BAL also ids, colours and
///   keypoint indices), in one line.
///
/// PLY is asked for as points only: nothing is said.
pub fn conversion_warnings(scene: &Scene, format: Format) -> Vec<String> {
    let inv = &scene.invented;
    let source = if inv.source.is_empty() {
        "the input"
    } else {
        inv.source.as_str()
    };
    let mut warnings = Vec::new();
    let target = match format {
        Format::Bundler => "bundle file",
        _ => "COLMAP model",
    };
    let mut invented = |what: &str, how: &str| {
        warnings.push(format!(
            "{what} invented for the {target} ({source} has none): {how}"
        ))
    };
    let no_colour = scene.points.iter().filter(|p| p.rgb.is_none()).count();
    let colours = format!(
        "0 0 0 for {}",
        if no_colour == scene.points.len() {
            format!("all {}", count(no_colour, "3-D point", "3-D points"))
        } else {
            count(no_colour, "3-D point", "3-D points")
        }
    );
    let unplaced: usize = scene
        .images
        .iter()
        .map(|im| im.keypoints.iter().filter(|k| k.xy().is_none()).count())
        .sum();
    // Keypoints whose position the scene has but no 3-D point: a bundle
    // file lists only views.
    let unobserving: usize = scene
        .images
        .iter()
        .map(|im| {
            im.keypoints
                .iter()
                .filter(|k| k.xy().is_some() && k.point3d().is_none())
                .count()
        })
        .sum();
    let mut invented_positions = Vec::new();
    let mut lost = None;
    match format {
        Format::Colmap | Format::ColmapBin => {
            if let Some(how) = &inv.image_sizes {
                invented("image sizes", how);
            }
            if let Some(how) = &inv.image_names {
                invented("image names", how);
            }
            if let Some(how) = &inv.keypoint_ids {
                invented("keypoint indices (POINT2D_IDX)", how);
            }
            match (&inv.cameras, &inv.ids) {
                (Some(c), Some(i)) => invented("camera models and ids", &format!("{c}; {i}")),
                (Some(c), None) => invented("camera models", c),
                (None, Some(i)) => invented("ids", i),
                (None, None) => {}
            }
            if no_colour > 0 {
                invented("colours", &colours);
            }
            if unplaced > 0 {
                invented_positions.push(format!(
                    "{} invented for the COLMAP model ({source} lists only the keys its views \
                     use): the keys between are written at ({}, {}) with no 3-D point, so that \
                     every key stays its keypoint's POINT2D_IDX",
                    count(unplaced, "keypoint position", "keypoint positions"),
                    colmap::UNPLACED[0],
                    colmap::UNPLACED[1]
                ));
            }
        }
        Format::Bundler => {
            if let Some(how) = &inv.keypoint_ids {
                invented("keys", how);
            }
            if no_colour > 0 {
                invented("colours", &colours);
            }
            let mut lost_parts = lost_by_bal_and_bundler(scene);
            if !sequential(scene.points.iter().map(|p| p.id)) && inv.ids.is_none() {
                lost_parts.push("the 3-D point ids (read back as 1, 2, … in file order)".into());
            }
            if unobserving > 0 {
                lost_parts.push(format!(
                    "the positions of {} without a 3-D point (a bundle file lists views \
                     only; their keys stay unused)",
                    count(unobserving, "keypoint", "keypoints")
                ));
            }
            if !lost_parts.is_empty() {
                lost = Some(format!(
                    "a bundle file cannot hold {}: not written",
                    lost_parts.join("; ")
                ));
            }
        }
        Format::Bal => {
            let mut lost_parts = lost_by_bal_and_bundler(scene);
            if inv.ids.is_none()
                && !(sequential(scene.images.iter().map(|im| u64::from(im.id)))
                    && sequential(scene.points.iter().map(|p| p.id)))
            {
                lost_parts
                    .push("the image and 3-D point ids (read back as 1, 2, … in order)".into());
            }
            let coloured = scene.points.len() - no_colour;
            if coloured > 0 {
                lost_parts.push(format!(
                    "the colours of {}",
                    count(coloured, "3-D point", "3-D points")
                ));
            }
            if inv.keypoint_ids.is_none() && scene.images.iter().any(|im| !im.keypoints.is_empty())
            {
                lost_parts
                    .push("the keypoint indices (read back numbered from 0 per image)".into());
            }
            if unobserving > 0 {
                lost_parts.push(format!(
                    "{} without a 3-D point",
                    count(unobserving, "keypoint", "keypoints")
                ));
            }
            if !lost_parts.is_empty() {
                lost = Some(format!(
                    "a BAL file cannot hold {}: not written",
                    lost_parts.join("; ")
                ));
            }
        }
        Format::Ply => {}
    }
    warnings.extend(invented_positions);
    warnings.extend(lost);
    warnings
}

/// What the scene really has (not invented by its reader) that neither a
/// BAL nor a bundle file can hold: image names, sizes and principal
/// points, camera models and sharing.
fn lost_by_bal_and_bundler(scene: &Scene) -> Vec<String> {
    let inv = &scene.invented;
    let mut lost = Vec::new();
    if let Some(rigs) = &scene.rigs {
        lost.push(format!(
            "the model's {} and {} (each image's pose is written on its own)",
            crate::words::counted(rigs.rigs.len(), "rig"),
            crate::words::counted(rigs.frames.len(), "frame")
        ));
    }
    if inv.image_names.is_none() && !scene.images.is_empty() {
        let names: Vec<&str> = scene.images.iter().map(|im| im.name.as_str()).collect();
        lost.push(format!(
            "the image names ({}{})",
            names[..names.len().min(3)].join(", "),
            if names.len() > 3 { ", …" } else { "" }
        ));
    }
    if inv.image_sizes.is_none() && !scene.images.is_empty() {
        lost.push(
            "the image sizes and principal points (pixels are written relative to the \
             principal point; reading back puts it at the centre of a size made from the \
             observations)"
                .into(),
        );
    }
    let mut users = std::collections::HashMap::new();
    for im in &scene.images {
        *users.entry(im.camera_id).or_insert(0usize) += 1;
    }
    let own_radial = scene.images.iter().all(|im| im.camera_id == im.id)
        && users.values().all(|&n| n == 1)
        && scene.cameras.iter().all(|c| c.model == ColmapModel::Radial);
    if inv.cameras.is_none() && !own_radial {
        lost.push(
            "the camera models, ids and sharing (each image is written with its own f, k1, k2 \
             and read back as its own RADIAL camera)"
                .into(),
        );
    }
    lost
}

/// Whether the ids are 1, 2, 3, … in order.
fn sequential(ids: impl Iterator<Item = u64>) -> bool {
    ids.enumerate().all(|(i, id)| id == i as u64 + 1)
}

/// Writes the scene's points as an ASCII PLY cloud, with colours when
/// every point has one.
pub fn write_ply(path: &Path, scene: &Scene) -> Result<()> {
    let xyz: Vec<[f64; 3]> = scene.points.iter().map(|p| p.xyz).collect();
    let rgb: Option<Vec<[u8; 3]>> = scene.points.iter().map(|p| p.rgb).collect();
    let text = output::format_ply(&xyz, rgb.as_deref(), "lieba points");
    super::atomic::write(path, text.as_bytes())
}
