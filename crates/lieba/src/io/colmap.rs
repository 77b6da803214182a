//! COLMAP sparse models, text and binary (colmap/doc/format.rst and
//! src/colmap/scene/reconstruction_io.cc). A model is a directory holding
//! `cameras`, `images` and `points3D`, each `.txt` or `.bin`.
//!
//! ```text
//! cameras.txt    CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]
//! images.txt     IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME
//!                X Y POINT3D_ID ...            (next line, −1 = no 3-D point)
//! points3D.txt   POINT3D_ID X Y Z R G B ERROR (IMAGE_ID POINT2D_IDX)...
//! ```
//!
//! The binary files are little-endian:
//!
//! ```text
//! cameras.bin    u64 n; n × (i32 id, i32 model_id, u64 width, u64 height, f64 params[])
//! images.bin     u64 n; n × (i32 id, f64 qw qx qy qz, f64 tx ty tz, i32 camera_id,
//!                        name NUL-terminated, u64 m, m × (f64 x, f64 y, i64 point3D_id))
//! points3D.bin   u64 n; n × (u64 id, f64 xyz, u8 rgb, f64 error, u64 m,
//!                        m × (i32 image_id, i32 point2D_idx))
//! ```
//!
//! The readers check what COLMAP leaves to luck: every number finite,
//! every count backed by the bytes that remain (so a hostile count fails
//! before anything is allocated for it), ids unique, and every reference
//! resolved both ways (an image's camera, a keypoint's 3-D point, a track
//! element's image and keypoint, which must name that point). Errors name
//! the file and the line (text) or byte offset (binary).
//!
//! Text numbers are written in Rust's shortest round-trip form, so a model
//! read from text and written again, or converted between text and binary,
//! keeps every f64 bit for bit.

use super::atomic;
use super::scene::{
    ColmapModel, Keypoint, Scene, SceneCamera, SceneImage, ScenePoint, TrackElement,
};
use super::text::{agree, count, truncate};
use crate::error::{Error, Location, Result};
use std::collections::HashMap;
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// Where the writers put a keypoint whose position the scene does not know
/// (a Bundler key that no view uses), so that the keypoints after it keep
/// their POINT2D_IDX; `format::write_scene` says how many.
pub(crate) const UNPLACED: [f64; 2] = [0.0, 0.0];

/// The three file names of a model, without extension.
const FILES: [&str; 3] = ["cameras", "images", "points3D"];

/// Whether `dir` holds a COLMAP model with extension `ext` ("txt" or "bin").
pub fn is_colmap_dir(dir: &Path, ext: &str) -> bool {
    FILES
        .iter()
        .all(|f| dir.join(format!("{f}.{ext}")).is_file())
}

/// Where each record of a model was read, for the cross-file checks.
struct Locations {
    paths: [PathBuf; 3],
    cameras: Vec<Location>,
    images: Vec<Location>,
    points: Vec<Location>,
}

impl Locations {
    fn camera(&self, i: usize, message: String) -> Error {
        Error::parse(&self.paths[0], self.cameras[i].clone(), message)
    }
    fn image(&self, i: usize, message: String) -> Error {
        Error::parse(&self.paths[1], self.images[i].clone(), message)
    }
    fn point(&self, i: usize, message: String) -> Error {
        Error::parse(&self.paths[2], self.points[i].clone(), message)
    }
}

/// Reads a text model (`cameras.txt`, `images.txt`, `points3D.txt`).
pub fn read_colmap_text(dir: &Path) -> Result<Scene> {
    let paths = FILES.map(|f| dir.join(format!("{f}.txt")));
    let texts = [
        super::text::read_to_string(&paths[0])?,
        super::text::read_to_string(&paths[1])?,
        super::text::read_to_string(&paths[2])?,
    ];
    parse_colmap_text(dir, [&texts[0], &texts[1], &texts[2]])
}

/// Parses a text model from the contents of its three files; `dir` names
/// them in errors.
pub(crate) fn parse_colmap_text(dir: &Path, texts: [&str; 3]) -> Result<Scene> {
    let paths = FILES.map(|f| dir.join(format!("{f}.txt")));
    let text = |i: usize| Text::new(&paths[i], texts[i]);
    checked(
        paths.clone(),
        read_records(&mut text(0))?,
        read_records(&mut text(1))?,
        read_records(&mut text(2))?,
    )
}

/// Reads a binary model (`cameras.bin`, `images.bin`, `points3D.bin`).
pub fn read_colmap_binary(dir: &Path) -> Result<Scene> {
    let paths = FILES.map(|f| dir.join(format!("{f}.bin")));
    let mut bytes = Vec::with_capacity(3);
    for p in &paths {
        bytes.push(std::fs::read(p).map_err(|e| Error::io(p, e))?);
    }
    parse_colmap_binary(dir, [&bytes[0], &bytes[1], &bytes[2]])
}

/// Parses a binary model from the contents of its three files; `dir` names
/// them in errors.
pub(crate) fn parse_colmap_binary(dir: &Path, bytes: [&[u8]; 3]) -> Result<Scene> {
    let paths = FILES.map(|f| dir.join(format!("{f}.bin")));
    checked(
        paths.clone(),
        parse_cameras_binary(&paths[0], bytes[0])?,
        parse_images_binary(&paths[1], bytes[1])?,
        parse_points_binary(&paths[2], bytes[2])?,
    )
}

/// The scene of three parsed files, after the cross-file checks.
fn checked(
    paths: [PathBuf; 3],
    (cameras, cam_locs): (Vec<SceneCamera>, Vec<Location>),
    (images, image_locs): (Vec<SceneImage>, Vec<Location>),
    (points, point_locs): (Vec<ScenePoint>, Vec<Location>),
) -> Result<Scene> {
    let scene = Scene {
        cameras,
        images,
        points,
        invented: Default::default(),
        rigs: None,
    };
    check(
        &scene,
        &Locations {
            paths,
            cameras: cam_locs,
            images: image_locs,
            points: point_locs,
        },
    )?;
    Ok(scene)
}

/// A directory that holds a model in the other encoding would end up with
/// two models, and readers (lieba's among them) prefer the binary one.
pub(crate) fn refuse_other_model(dir: &Path, other: &str) -> Result<()> {
    if FILES
        .iter()
        .any(|f| dir.join(format!("{f}.{other}")).exists())
    {
        return Err(Error::InvalidOption(format!(
            "{}: holds a COLMAP model in .{other} files; writing the other encoding \
             beside it would leave two models: choose another directory",
            dir.display()
        )));
    }
    Ok(())
}

/// Writes a text model to `dir` (created if needed), each file atomically.
pub fn write_colmap_text(dir: &Path, scene: &Scene) -> Result<()> {
    refuse_other_model(dir, "bin")?;
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let mut cams = format!(
        "# Camera list with one line of data per camera:\n\
         #   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n\
         # Number of cameras: {}\n",
        scene.cameras.len()
    );
    for c in &scene.cameras {
        let _ = write!(cams, "{} {} {} {}", c.id, c.model.name(), c.width, c.height);
        for p in &c.params {
            let _ = write!(cams, " {}", num(*p));
        }
        cams.push('\n');
    }
    let num_obs: usize = scene
        .images
        .iter()
        .map(|i| i.keypoints.iter().filter(|k| k.point3d().is_some()).count())
        .sum();
    let mut images = format!(
        "# Image list with two lines of data per image:\n\
         #   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n\
         #   POINTS2D[] as (X, Y, POINT3D_ID)\n\
         # Number of images: {}, mean observations per image: {}\n",
        scene.images.len(),
        num_obs as f64 / scene.images.len().max(1) as f64
    );
    for im in &scene.images {
        let _ = write!(images, "{}", im.id);
        for v in im.q.iter().chain(&im.t) {
            let _ = write!(images, " {}", num(*v));
        }
        let _ = writeln!(images, " {} {}", im.camera_id, im.name);
        for (k, kp) in im.keypoints.iter().enumerate() {
            if k > 0 {
                images.push(' ');
            }
            let id = kp.point3d().map_or(-1i128, |p| p as i128);
            let [x, y] = kp.xy().unwrap_or(UNPLACED);
            let _ = write!(images, "{} {} {id}", num(x), num(y));
        }
        images.push('\n');
    }
    let track: usize = scene.points.iter().map(|p| p.track.len()).sum();
    let mut points = format!(
        "# 3D point list with one line of data per point:\n\
         #   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n\
         # Number of points: {}, mean track length: {}\n",
        scene.points.len(),
        track as f64 / scene.points.len().max(1) as f64
    );
    for p in &scene.points {
        let rgb = p.rgb.unwrap_or([0, 0, 0]);
        let _ = write!(
            points,
            "{} {} {} {} {} {} {} {}",
            p.id,
            num(p.xyz[0]),
            num(p.xyz[1]),
            num(p.xyz[2]),
            rgb[0],
            rgb[1],
            rgb[2],
            num(p.error)
        );
        for t in &p.track {
            let _ = write!(points, " {} {}", t.image_id, t.keypoint);
        }
        points.push('\n');
    }
    atomic::write(&dir.join("cameras.txt"), cams.as_bytes())?;
    atomic::write(&dir.join("images.txt"), images.as_bytes())?;
    atomic::write(&dir.join("points3D.txt"), points.as_bytes())?;
    match &scene.rigs {
        Some(rigs) => super::rigs::write(dir, rigs, false, num),
        None => Ok(()),
    }
}

/// Writes a binary model to `dir` (created if needed), each file atomically.
pub fn write_colmap_binary(dir: &Path, scene: &Scene) -> Result<()> {
    refuse_other_model(dir, "txt")?;
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let mut cams = Vec::new();
    put_u64(&mut cams, scene.cameras.len() as u64);
    for c in &scene.cameras {
        cams.extend_from_slice(&c.id.to_le_bytes());
        cams.extend_from_slice(&c.model.id().to_le_bytes());
        put_u64(&mut cams, c.width);
        put_u64(&mut cams, c.height);
        for p in &c.params {
            cams.extend_from_slice(&p.to_le_bytes());
        }
    }
    let mut images = Vec::new();
    put_u64(&mut images, scene.images.len() as u64);
    for im in &scene.images {
        if im.name.as_bytes().contains(&0) {
            return Err(Error::InvalidProblem(format!(
                "image {}: its name contains a NUL byte, which images.bin cannot hold",
                im.id
            )));
        }
        images.extend_from_slice(&im.id.to_le_bytes());
        for v in im.q.iter().chain(&im.t) {
            images.extend_from_slice(&v.to_le_bytes());
        }
        images.extend_from_slice(&im.camera_id.to_le_bytes());
        images.extend_from_slice(im.name.as_bytes());
        images.push(0);
        put_u64(&mut images, im.keypoints.len() as u64);
        for kp in &im.keypoints {
            let [x, y] = kp.xy().unwrap_or(UNPLACED);
            images.extend_from_slice(&x.to_le_bytes());
            images.extend_from_slice(&y.to_le_bytes());
            let id = kp.point3d().map_or(-1i64, |p| p as i64);
            images.extend_from_slice(&id.to_le_bytes());
        }
    }
    let mut points = Vec::new();
    put_u64(&mut points, scene.points.len() as u64);
    for p in &scene.points {
        put_u64(&mut points, p.id);
        for v in &p.xyz {
            points.extend_from_slice(&v.to_le_bytes());
        }
        points.extend_from_slice(&p.rgb.unwrap_or([0, 0, 0]));
        points.extend_from_slice(&p.error.to_le_bytes());
        put_u64(&mut points, p.track.len() as u64);
        for t in &p.track {
            points.extend_from_slice(&t.image_id.to_le_bytes());
            points.extend_from_slice(&t.keypoint.to_le_bytes());
        }
    }
    atomic::write(&dir.join("cameras.bin"), &cams)?;
    atomic::write(&dir.join("images.bin"), &images)?;
    atomic::write(&dir.join("points3D.bin"), &points)?;
    match &scene.rigs {
        Some(rigs) => super::rigs::write(dir, rigs, true, num),
        None => Ok(()),
    }
}

fn put_u64(out: &mut Vec<u8>, v: u64) {
    out.extend_from_slice(&v.to_le_bytes());
}

/// Shortest round-trip text of a finite f64, in exponent form only for
/// very large or small magnitudes (both parse back to the same bits).
fn num(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 || (1e-5..1e16).contains(&a) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

// ------------------------------------------------------------- records
//
// Each record is described once, in its `Record::read`: the fields in
// order and the checks on them. A `Reader` is one encoding of the fields,
// text or binary; it names a bad field in its own terms (text: COLMAP's
// column name, the line locating it; binary: the record and its id, the
// byte offset locating it). The cross-file checks are in `check`, below.

/// One kind of record: its name in binary messages and the fewest bytes one
/// takes (so that a binary count is checked against the bytes that remain
/// before anything is allocated for it).
struct Kind {
    name: &'static str,
    min_bytes: usize,
}

trait Record: Sized {
    const KIND: &'static Kind;
    fn read(r: &mut impl Reader) -> Result<Self>;
}

/// A field as messages name it.
#[derive(Clone, Copy)]
enum Field {
    /// A column of the record, as COLMAP's text header spells it (binary
    /// messages use it in lower case).
    Column(&'static str),
    /// A column of the j-th keypoint or track element of the record.
    Element(&'static str, &'static str, usize),
    /// Parameter j (from 0) of the n of a camera model.
    Param(usize, usize, ColmapModel),
}

/// A number as either encoding holds it: a text token, or N little-endian
/// bytes.
trait Value: std::str::FromStr + std::fmt::Display + Copy {
    /// What a text token of this type must be, for messages.
    const KIND: &'static str;
    const BYTES: usize;
    fn from_le(bytes: &[u8]) -> Self;
}

macro_rules! value {
    ($($t:ty: $kind:literal),*) => {$(
        impl Value for $t {
            const KIND: &'static str = $kind;
            const BYTES: usize = std::mem::size_of::<$t>();
            fn from_le(bytes: &[u8]) -> Self {
                <$t>::from_le_bytes(bytes.try_into().expect("BYTES bytes"))
            }
        }
    )*};
}
value!(u8: "an integer from 0 to 255", u32: "an integer from 0 to 2³²−1",
       u64: "an integer from 0 to 2⁶⁴−1", i32: "an integer", i64: "an integer",
       f64: "a number");

/// A noun in the singular and the plural.
type Noun = (&'static str, &'static str);

/// The list of keypoints or track elements of a record: the count a binary
/// file declares, or the fields to the end of the line in a text file.
enum List {
    Count(usize),
    /// With the number of elements the line's fields make, as a capacity.
    ToLineEnd(usize),
}

impl List {
    /// The elements to allocate for: exactly the list's length when it is
    /// well-formed, so that a long list is allocated once (a `Vec` grown
    /// by doubling held up to twice its size: issue 15).
    fn capacity(&self) -> usize {
        match self {
            List::Count(n) | List::ToLineEnd(n) => *n,
        }
    }
}

/// A camera model as a file names it: by name (text) or id (binary).
enum ModelKey<'a> {
    Name(&'a str),
    Id(i32),
}

/// Where an error is located: at the start of the record, or at the field
/// last read.
#[derive(Clone, Copy)]
enum At {
    Record,
    Field,
}

/// The fields of one encoding.
trait Reader {
    /// Moves to the next record of kind `kind`: where it starts, or `None`
    /// after the last one.
    fn next_record(&mut self, kind: &'static Kind) -> Result<Option<Location>>;
    /// The id of the current record, for the messages that follow.
    fn identify(&mut self, _id: u64) {}
    fn value<T: Value>(&mut self, field: &Field) -> Result<T>;
    fn model_key(&mut self, field: &Field) -> Result<ModelKey<'_>>;
    /// The image name: the rest of the line (text), NUL-terminated (binary).
    fn name(&mut self, field: &Field) -> Result<String>;
    /// Starts a list of `what` whose elements take at least `min_bytes`
    /// (binary) or `fields` fields (text); in text the list is the rest of
    /// the line, or all of the next line when `own_line`.
    fn list(&mut self, what: Noun, min_bytes: usize, fields: usize, own_line: bool)
        -> Result<List>;
    /// Whether the list has another element (and counts it off).
    fn more(&mut self, list: &mut List) -> bool;
    /// Nothing may follow the record on its line (text).
    fn end_record(&mut self, _after: &str) -> Result<()> {
        Ok(())
    }
    /// "`field` `message`", located at the field last read.
    fn invalid(&self, field: &Field, message: &str) -> Error;
    /// `message` about the current record (binary names it).
    fn error(&self, at: At, message: &str) -> Error;

    fn f64(&mut self, field: &Field) -> Result<f64> {
        let v: f64 = self.value(field)?;
        if !v.is_finite() {
            return Err(self.invalid(field, &format!("is {v}, not a finite number")));
        }
        Ok(v)
    }

    fn model(&mut self, field: &Field) -> Result<ColmapModel> {
        let (model, key) = match self.model_key(field)? {
            ModelKey::Name(n) => (ColmapModel::from_name(n).ok(), format!("'{}'", truncate(n))),
            ModelKey::Id(i) => (ColmapModel::from_id(i), format!("id {i}")),
        };
        model.ok_or_else(|| {
            let known: Vec<String> = ColmapModel::ALL
                .iter()
                .map(|m| format!("{} {}", m.id(), m.name()))
                .collect();
            let known = known.join(", ");
            self.error(
                At::Field,
                &format!("unknown camera model {key} (COLMAP's models: {known})"),
            )
        })
    }

    /// A 3-D point id, −1 for none.
    fn point3d(&mut self, field: &Field) -> Result<Option<u64>> {
        match self.value::<i64>(field)? {
            -1 => Ok(None),
            p if p >= 0 => Ok(Some(p as u64)),
            p => Err(self.invalid(field, &format!("is {p}: expected -1 (none) or an id ≥ 0"))),
        }
    }
}

/// Every record of a file, with where each starts.
fn read_records<T: Record>(r: &mut impl Reader) -> Result<(Vec<T>, Vec<Location>)> {
    let (mut records, mut locations) = (Vec::new(), Vec::new());
    while let Some(at) = r.next_record(T::KIND)? {
        records.push(T::read(r)?);
        locations.push(at);
    }
    Ok((records, locations))
}

/// How far from 1 an image's quaternion's norm may be: text models round
/// each component (COLMAP writes 17 digits, others fewer; the Maupertuis
/// model's are off by 3.9e-7).
pub(crate) const QUATERNION_TOLERANCE: f64 = 1e-3;

impl Record for SceneCamera {
    // id, model, width, height and at least 2 parameters.
    const KIND: &'static Kind = &Kind {
        name: "camera",
        min_bytes: 4 + 4 + 8 + 8 + 2 * 8, // EQUIRECTANGULAR has 2 parameters
    };

    fn read(r: &mut impl Reader) -> Result<Self> {
        use Field::Column;
        let id = r.value(&Column("CAMERA_ID"))?;
        r.identify(u64::from(id));
        let model = r.model(&Column("MODEL"))?;
        let width = r.value(&Column("WIDTH"))?;
        let height = r.value(&Column("HEIGHT"))?;
        let n = model.num_params();
        let params: Vec<f64> = (0..n)
            .map(|j| r.f64(&Field::Param(j, n, model)))
            .collect::<Result<_>>()?;
        r.end_record(&format!("the {n} parameters of {}", model.name()))?;
        // Not a camera: an image without size, a focal length that is not
        // positive (COLMAP's models image nothing then).
        if width == 0 || height == 0 {
            return Err(r.error(
                At::Record,
                &format!("camera {id}: image size {width} x {height}; a camera's width and height are positive"),
            ));
        }
        if let Some(&k) = model
            .focal_length_idxs()
            .iter()
            .find(|&&k| !(params[k] > 0.0))
        {
            return Err(r.error(
                At::Record,
                &format!(
                    "camera {id}: focal length {} ({} parameter {k}); a focal length is positive",
                    params[k],
                    model.name()
                ),
            ));
        }
        Ok(SceneCamera {
            id,
            model,
            width,
            height,
            params,
        })
    }
}

impl Record for SceneImage {
    // id, pose, camera id, NUL and the keypoint count.
    const KIND: &'static Kind = &Kind {
        name: "image",
        min_bytes: 4 + 7 * 8 + 4 + 1 + 8,
    };

    fn read(r: &mut impl Reader) -> Result<Self> {
        use Field::{Column, Element};
        let id = r.value(&Column("IMAGE_ID"))?;
        r.identify(u64::from(id));
        let mut q = [0.0; 4];
        for (v, name) in q.iter_mut().zip(["QW", "QX", "QY", "QZ"]) {
            *v = r.f64(&Column(name))?;
        }
        if q.iter().all(|v| *v == 0.0) {
            return Err(r.error(At::Record, "the quaternion is zero, not a rotation"));
        }
        // A rotation's quaternion has norm 1; a text model rounds it (to
        // 1e-7 or so), which is normalised away. Beyond QUATERNION_TOLERANCE
        // it is not a rotation that was rounded.
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !((norm - 1.0).abs() <= QUATERNION_TOLERANCE) {
            return Err(r.error(
                At::Record,
                &format!(
                    "image {id}: the quaternion ({}, {}, {}, {}) has norm {norm}, not 1 (to \
                     {QUATERNION_TOLERANCE}): not the rotation of an image",
                    q[0], q[1], q[2], q[3]
                ),
            ));
        }
        let mut t = [0.0; 3];
        for (v, name) in t.iter_mut().zip(["TX", "TY", "TZ"]) {
            *v = r.f64(&Column(name))?;
        }
        let camera_id = r.value(&Column("CAMERA_ID"))?;
        let name = r.name(&Column("NAME"))?;
        // In text the keypoints are all of the next line.
        let mut list = r.list(("keypoint", "keypoints"), 8 + 8 + 8, 3, true)?;
        let mut keypoints = Vec::with_capacity(list.capacity());
        while r.more(&mut list) {
            let j = keypoints.len();
            let x = r.f64(&Element("X", "keypoint", j))?;
            let y = r.f64(&Element("Y", "keypoint", j))?;
            let point3d = r.point3d(&Element("POINT3D_ID", "keypoint", j))?;
            keypoints.push(Keypoint::new(Some([x, y]), point3d));
        }
        Ok(SceneImage {
            id,
            name,
            camera_id,
            q,
            t,
            keypoints,
        })
    }
}

impl Record for ScenePoint {
    // id, xyz, rgb, error and the track length.
    const KIND: &'static Kind = &Kind {
        name: "point",
        min_bytes: 8 + 24 + 3 + 8 + 8,
    };

    fn read(r: &mut impl Reader) -> Result<Self> {
        use Field::{Column, Element};
        let id = r.value(&Column("POINT3D_ID"))?;
        r.identify(id);
        let mut xyz = [0.0; 3];
        for (v, name) in xyz.iter_mut().zip(["X", "Y", "Z"]) {
            *v = r.f64(&Column(name))?;
        }
        let mut rgb = [0u8; 3];
        for (v, name) in rgb.iter_mut().zip(["R", "G", "B"]) {
            *v = r.value(&Column(name))?;
        }
        let error = r.f64(&Column("ERROR"))?;
        let mut list = r.list(("track element", "track elements"), 4 + 4, 2, false)?;
        let mut track = Vec::with_capacity(list.capacity());
        while r.more(&mut list) {
            let j = track.len();
            let image_id = r.value(&Element("IMAGE_ID", "track element", j))?;
            let keypoint = r.value(&Element("POINT2D_IDX", "track element", j))?;
            track.push(TrackElement { image_id, keypoint });
        }
        Ok(ScenePoint {
            id,
            xyz,
            rgb: Some(rgb),
            error,
            track,
        })
    }
}

// ---------------------------------------------------------------- text

/// The whitespace-separated fields of a text file, line by line.
struct Text<'a> {
    path: &'a Path,
    lines: std::iter::Enumerate<std::str::Lines<'a>>,
    /// The line of the current record, the line being read, what is left
    /// of it.
    record: usize,
    line: usize,
    rest: &'a str,
}

impl<'a> Text<'a> {
    fn new(path: &'a Path, text: &'a str) -> Self {
        Text {
            path,
            lines: text.lines().enumerate(),
            record: 0,
            line: 0,
            rest: "",
        }
    }

    fn next_token(&mut self) -> Option<&'a str> {
        let s = self.rest.trim_start();
        let end = s.find(char::is_whitespace).unwrap_or(s.len());
        self.rest = &s[end..];
        (end > 0).then(|| &s[..end])
    }

    fn token(&mut self, field: &Field) -> Result<&'a str> {
        self.next_token().ok_or_else(|| self.ends(field))
    }

    fn ends(&self, field: &Field) -> Error {
        let what = describe_text(field);
        self.error(At::Field, &format!("the line ends where {what} should be"))
    }
}

fn describe_text(field: &Field) -> String {
    match *field {
        Field::Column(name) => name.to_string(),
        Field::Element(name, of, j) => format!("{name} of {of} {j}"),
        Field::Param(j, n, model) => format!("parameter {} of the {n} of {}", j + 1, model.name()),
    }
}

impl Reader for Text<'_> {
    fn next_record(&mut self, _: &'static Kind) -> Result<Option<Location>> {
        let Some((i, line)) = self.lines.find(|(_, l)| super::text::is_data(l)) else {
            return Ok(None);
        };
        (self.record, self.line, self.rest) = (i + 1, i + 1, line);
        Ok(Some(Location::Line(i + 1)))
    }

    fn value<T: Value>(&mut self, field: &Field) -> Result<T> {
        let t = self.token(field)?;
        t.parse()
            .map_err(|_| self.invalid(field, &format!("'{}' is not {}", truncate(t), T::KIND)))
    }

    fn model_key(&mut self, field: &Field) -> Result<ModelKey<'_>> {
        Ok(ModelKey::Name(self.token(field)?))
    }

    fn name(&mut self, field: &Field) -> Result<String> {
        let name = self.rest.trim();
        self.rest = "";
        if name.is_empty() {
            return Err(self.ends(field));
        }
        Ok(name.to_string())
    }

    fn list(&mut self, _: Noun, _: usize, fields: usize, own_line: bool) -> Result<List> {
        if own_line {
            // None at the end of the file: no keypoints.
            let (i, line) = self.lines.next().unwrap_or((self.line - 1, ""));
            (self.line, self.rest) = (i + 1, line);
        }
        Ok(List::ToLineEnd(
            self.rest.split_ascii_whitespace().count() / fields,
        ))
    }

    fn more(&mut self, _: &mut List) -> bool {
        !self.rest.trim_start().is_empty()
    }

    fn end_record(&mut self, after: &str) -> Result<()> {
        match self.next_token() {
            None => Ok(()),
            Some(t) => Err(self.error(
                At::Field,
                &format!("extra field '{}' after {after}", truncate(t)),
            )),
        }
    }

    fn invalid(&self, field: &Field, message: &str) -> Error {
        self.error(At::Field, &format!("{} {message}", describe_text(field)))
    }

    fn error(&self, at: At, message: &str) -> Error {
        let line = match at {
            At::Record => self.record,
            At::Field => self.line,
        };
        Error::parse(self.path, Location::Line(line), message)
    }
}

// -------------------------------------------------------------- binary

/// The little-endian fields of a binary file: a count, then the records.
struct Bytes<'a> {
    path: &'a Path,
    data: &'a [u8],
    pos: usize,
    /// The records left after the current one (`None` before the count),
    /// the kind, index and id of the current one, and where it and the
    /// field last read start.
    left: Option<usize>,
    kind: &'static Kind,
    index: usize,
    id: Option<u64>,
    record: usize,
    field: usize,
}

impl<'a> Bytes<'a> {
    fn new(path: &'a Path, data: &'a [u8]) -> Self {
        Bytes {
            path,
            data,
            pos: 0,
            left: None,
            kind: SceneCamera::KIND, // until next_record
            index: 0,
            id: None,
            record: 0,
            field: 0,
        }
    }

    fn err_at(&self, pos: usize, message: String) -> Error {
        Error::parse(self.path, Location::Byte(pos), message)
    }

    fn remaining(&self) -> usize {
        self.data.len() - self.pos
    }

    /// "camera 3 (id 7)", or "camera 3" before its id is read.
    fn current(&self) -> String {
        match self.id {
            Some(id) => format!("{} {} (id {id})", self.kind.name, self.index),
            None => format!("{} {}", self.kind.name, self.index),
        }
    }

    fn describe(&self, field: &Field) -> String {
        match *field {
            Field::Column(name) => format!("the {} of {}", name.to_lowercase(), self.current()),
            // Elements follow the id.
            Field::Element(name, of, j) => format!(
                "{} of {of} {j} of {} {}",
                name.to_lowercase(),
                self.kind.name,
                self.id.unwrap_or_default()
            ),
            Field::Param(j, n, _) => {
                format!("parameter {} of the {n} of {}", j + 1, self.current())
            }
        }
    }

    /// The next `n` bytes; `what` names them if the file ends first.
    fn take(&mut self, n: usize, what: &dyn Fn(&Self) -> String) -> Result<&'a [u8]> {
        self.field = self.pos;
        let Some(b) = self.data.get(self.pos..self.pos + n) else {
            return Err(self.err_at(
                self.pos,
                format!(
                    "the file ends inside {} ({n} bytes needed, {} left)",
                    what(self),
                    self.remaining()
                ),
            ));
        };
        self.pos += n;
        Ok(b)
    }

    /// A count of elements of at least `min` bytes each, checked against
    /// the bytes that remain before anything is allocated for it.
    fn count(&mut self, what: &dyn Fn(&Self, usize) -> String, min: usize) -> Result<usize> {
        let at = self.pos;
        let n =
            <u64 as Value>::from_le(self.take(8, &|b| format!("the number of {}", what(b, 2)))?);
        let fits = self.remaining() / min;
        if n > fits as u64 {
            return Err(self.err_at(
                at,
                format!(
                    "the file declares {n} {}, but the {} bytes left hold at most {fits} \
                     (each needs at least {min} bytes)",
                    what(self, usize::try_from(n).unwrap_or(usize::MAX)),
                    self.remaining()
                ),
            ));
        }
        Ok(n as usize)
    }
}

impl Reader for Bytes<'_> {
    fn next_record(&mut self, kind: &'static Kind) -> Result<Option<Location>> {
        self.kind = kind;
        let left = match self.left {
            None => self.count(
                &|b, n| format!("{}{}", b.kind.name, agree(n, "", "s")),
                kind.min_bytes,
            )?,
            Some(n) => {
                self.index += 1;
                n
            }
        };
        if left == 0 {
            if self.remaining() > 0 {
                return Err(self.err_at(
                    self.pos,
                    format!(
                        "{} after the last record the file declares",
                        count(self.remaining(), "byte", "bytes")
                    ),
                ));
            }
            return Ok(None);
        }
        (self.left, self.id, self.record) = (Some(left - 1), None, self.pos);
        Ok(Some(Location::Byte(self.pos)))
    }

    fn identify(&mut self, id: u64) {
        self.id = Some(id);
    }

    fn value<T: Value>(&mut self, field: &Field) -> Result<T> {
        Ok(T::from_le(self.take(T::BYTES, &|b| b.describe(field))?))
    }

    fn model_key(&mut self, field: &Field) -> Result<ModelKey<'_>> {
        Ok(ModelKey::Id(self.value(field)?))
    }

    fn name(&mut self, field: &Field) -> Result<String> {
        self.field = self.pos;
        let rest = &self.data[self.pos..];
        let Some(end) = rest.iter().position(|&b| b == 0) else {
            return Err(self.invalid(field, "has no terminating NUL before the end of the file"));
        };
        let s =
            std::str::from_utf8(&rest[..end]).map_err(|_| self.invalid(field, "is not UTF-8"))?;
        self.pos += end + 1;
        Ok(s.to_string())
    }

    fn list(&mut self, (one, many): Noun, min_bytes: usize, _: usize, _: bool) -> Result<List> {
        let n = self.count(
            &|b, n| format!("{} of {}", agree(n, one, many), b.current()),
            min_bytes,
        )?;
        Ok(List::Count(n))
    }

    fn more(&mut self, list: &mut List) -> bool {
        match list {
            List::Count(n) if *n > 0 => {
                *n -= 1;
                true
            }
            _ => false,
        }
    }

    fn invalid(&self, field: &Field, message: &str) -> Error {
        self.err_at(self.field, format!("{} {message}", self.describe(field)))
    }

    fn error(&self, at: At, message: &str) -> Error {
        let pos = match at {
            At::Record => self.record,
            At::Field => self.field,
        };
        self.err_at(pos, format!("{}: {message}", self.current()))
    }
}

fn parse_cameras_binary(path: &Path, data: &[u8]) -> Result<(Vec<SceneCamera>, Vec<Location>)> {
    read_records(&mut Bytes::new(path, data))
}
fn parse_images_binary(path: &Path, data: &[u8]) -> Result<(Vec<SceneImage>, Vec<Location>)> {
    read_records(&mut Bytes::new(path, data))
}
fn parse_points_binary(path: &Path, data: &[u8]) -> Result<(Vec<ScenePoint>, Vec<Location>)> {
    read_records(&mut Bytes::new(path, data))
}

// -------------------------------------------------------------- checks

/// The record index of each id, refusing an id that appears twice.
fn index_ids<K: std::hash::Hash + Eq + Copy + std::fmt::Display>(
    ids: impl ExactSizeIterator<Item = K>,
    what: &str,
    locations: &[Location],
    error: impl Fn(usize, String) -> Error,
) -> Result<HashMap<K, usize>> {
    let mut index = HashMap::with_capacity(ids.len());
    for (i, id) in ids.enumerate() {
        if let Some(first) = index.insert(id, i) {
            return Err(error(
                i,
                format!(
                    "{what} id {id} appears twice (first at {})",
                    locations[first]
                ),
            ));
        }
    }
    Ok(index)
}

/// Unique ids and references resolved both ways; see the module doc.
fn check(scene: &Scene, at: &Locations) -> Result<()> {
    let cameras = index_ids(
        scene.cameras.iter().map(|c| c.id),
        "camera",
        &at.cameras,
        |i, m| at.camera(i, m),
    )?;
    let points = index_ids(
        scene.points.iter().map(|p| p.id),
        "point",
        &at.points,
        |i, m| at.point(i, m),
    )?;
    let images = index_ids(
        scene.images.iter().map(|im| im.id),
        "image",
        &at.images,
        |i, m| at.image(i, m),
    )?;
    for (i, im) in scene.images.iter().enumerate() {
        if !cameras.contains_key(&im.camera_id) {
            return Err(at.image(
                i,
                format!(
                    "image {} uses camera {}, which {} does not have",
                    im.id,
                    im.camera_id,
                    at.paths[0].display()
                ),
            ));
        }
        for (k, kp) in im.keypoints.iter().enumerate() {
            if let Some(p) = kp.point3d() {
                if !points.contains_key(&p) {
                    return Err(at.image(
                        i,
                        format!(
                            "keypoint {k} of image {} observes 3-D point {p}, which {} does \
                             not have",
                            im.id,
                            at.paths[2].display()
                        ),
                    ));
                }
            }
        }
    }
    // Each track element names a keypoint on this point, once.
    let mut claimed: Vec<Vec<bool>> = scene
        .images
        .iter()
        .map(|im| vec![false; im.keypoints.len()])
        .collect();
    for (i, p) in scene.points.iter().enumerate() {
        for (j, el) in p.track.iter().enumerate() {
            let Some(&ii) = images.get(&el.image_id) else {
                return Err(at.point(
                    i,
                    format!(
                        "track element {j} of point {} names image {}, which {} does not have",
                        p.id,
                        el.image_id,
                        at.paths[1].display()
                    ),
                ));
            };
            let im = &scene.images[ii];
            let Some(kp) = im.keypoints.get(el.keypoint as usize) else {
                return Err(at.point(
                    i,
                    format!(
                        "track element {j} of point {} names keypoint {} of image {}, which \
                         has {}",
                        p.id,
                        el.keypoint,
                        im.id,
                        count(im.keypoints.len(), "keypoint", "keypoints")
                    ),
                ));
            };
            if kp.point3d() != Some(p.id) {
                return Err(at.point(
                    i,
                    format!(
                        "track element {j} of point {} names keypoint {} of image {}, which \
                         observes {} in {}",
                        p.id,
                        el.keypoint,
                        im.id,
                        kp.point3d()
                            .map_or("no 3-D point".to_string(), |q| format!("point {q}")),
                        at.paths[1].display()
                    ),
                ));
            }
            let slot = &mut claimed[ii][el.keypoint as usize];
            if *slot {
                return Err(at.point(
                    i,
                    format!(
                        "track element {j} of point {} repeats keypoint {} of image {}",
                        p.id, el.keypoint, im.id
                    ),
                ));
            }
            *slot = true;
        }
    }
    for (ii, im) in scene.images.iter().enumerate() {
        for (k, kp) in im.keypoints.iter().enumerate() {
            if let (Some(p), false) = (kp.point3d(), claimed[ii][k]) {
                return Err(at.image(
                    ii,
                    format!(
                        "keypoint {k} of image {} observes 3-D point {p}, but that point's \
                         track in {} does not list it",
                        im.id,
                        at.paths[2].display()
                    ),
                ));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    // The workspace's scratch directories for tests (removed when a test
    // passes).
    mod scratch {
        include!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/common/scratch.rs"
        ));
    }
    use scratch::{scratch_dir, Scratch};

    const CAMERAS: &str =
        "# c\n1 SIMPLE_RADIAL 640 480 500 320 240 0.01\n2 PINHOLE 640 480 400 400 320 240\n";
    const IMAGES: &str = "# i\n\
        5 1 0 0 0 0 0 2 1 a.jpg\n\
        100 200 7 300 100 -1 310 120 8\n\
        6 1 0 0 0 0.5 0 2 2 b c.jpg\n\
        \n";
    const POINTS: &str = "# p\n7 0.1 0.2 1 10 20 30 0.5 5 0\n8 -0.1 0 1.5 1 2 3 0.25 5 2\n";

    fn dir_with(name: &str, files: [&str; 3]) -> Scratch {
        let d = scratch_dir("lieba-colmap", name);
        for (f, text) in FILES.iter().zip(files) {
            std::fs::write(d.join(format!("{f}.txt")), text).unwrap();
        }
        d
    }

    /// The file name, location and message of reading a broken model.
    fn text_err(name: &str, files: [&str; 3]) -> (String, Location, String) {
        match read_colmap_text(&dir_with(name, files)) {
            Err(Error::Parse { path, at, message }) => (
                path.file_name().unwrap().to_string_lossy().into_owned(),
                at,
                message,
            ),
            Err(e) => panic!("expected a parse error, got {e}"),
            Ok(_) => panic!("expected a parse error"),
        }
    }

    fn assert_text_err(files: [&str; 3], file: &str, line: usize, fragment: &str) {
        let (f, at, m) = text_err(&format!("{file}{line}"), files);
        assert_eq!((f.as_str(), at), (file, Location::Line(line)), "{m}");
        assert!(m.contains(fragment), "'{m}' does not contain '{fragment}'");
    }

    #[test]
    fn reads_a_small_text_model() {
        let s = read_colmap_text(&dir_with("good", [CAMERAS, IMAGES, POINTS])).unwrap();
        assert_eq!(s.cameras.len(), 2);
        assert_eq!(s.images[1].name, "b c.jpg");
        // The empty line is image 6's (empty) keypoint list.
        assert!(s.images[1].keypoints.is_empty());
        assert_eq!(
            s.images[0].keypoints[1],
            Keypoint::new(Some([300.0, 100.0]), None)
        );
        assert_eq!(s.points[1].rgb, Some([1, 2, 3]));
        assert_eq!(
            s.points[1].track,
            vec![TrackElement {
                image_id: 5,
                keypoint: 2
            }]
        );
    }

    #[test]
    fn bad_text_names_file_and_line() {
        let swap = |text: &str, from: &str, to: &str| {
            assert!(text.contains(from), "{from}");
            text.replacen(from, to, 1)
        };
        let c = |from, to| [swap(CAMERAS, from, to), IMAGES.into(), POINTS.into()];
        let i = |from, to| [CAMERAS.into(), swap(IMAGES, from, to), POINTS.into()];
        let p = |from, to| [CAMERAS.into(), IMAGES.into(), swap(POINTS, from, to)];
        let r = |v: [String; 3]| [v[0].clone(), v[1].clone(), v[2].clone()];
        let check = |v: [String; 3], file, line, frag| {
            let v = r(v);
            assert_text_err([&v[0], &v[1], &v[2]], file, line, frag)
        };
        check(
            c("SIMPLE_RADIAL", "OPENCV_WHATEVER"),
            "cameras.txt",
            2,
            "unknown camera model 'OPENCV_WHATEVER'",
        );
        check(
            c(" 0.01", ""),
            "cameras.txt",
            2,
            "parameter 4 of the 4 of SIMPLE_RADIAL",
        );
        check(c(" 0.01", " 0.01 7"), "cameras.txt", 2, "extra field '7'");
        check(c("500", "nan"), "cameras.txt", 2, "not a finite number");
        check(
            c("640 480 400", "640 -480 400"),
            "cameras.txt",
            3,
            "HEIGHT '-480'",
        );
        check(
            c("\n2 PINHOLE", "\n1 PINHOLE"),
            "cameras.txt",
            3,
            "camera id 1 appears twice (first at line 2)",
        );
        check(
            i("0 2 1 a.jpg", "0 inf 1 a.jpg"),
            "images.txt",
            2,
            "TZ is inf",
        );
        check(
            i("5 1 0 0 0", "5 0 0 0 0"),
            "images.txt",
            2,
            "quaternion is zero",
        );
        check(
            i("0 2 1 a.jpg", "0 2 9 a.jpg"),
            "images.txt",
            2,
            "uses camera 9",
        );
        check(i("0 2 1 a.jpg", "0 2 1"), "images.txt", 2, "NAME");
        check(
            i("310 120 8", "310 120"),
            "images.txt",
            3,
            "POINT3D_ID of keypoint 2",
        );
        check(
            i("310 120 8", "310 1x0 8"),
            "images.txt",
            3,
            "Y of keypoint 2 '1x0'",
        );
        check(i("300 100 -1", "300 100 -2"), "images.txt", 3, "is -2");
        check(
            i("300 100 -1", "300 100 9"),
            "images.txt",
            2,
            "observes 3-D point 9, which",
        );
        check(p("10 20 30", "10 256 30"), "points3D.txt", 2, "G '256'");
        check(
            p("5 0\n", "5\n"),
            "points3D.txt",
            2,
            "POINT2D_IDX of track element 0",
        );
        check(p("5 0\n", "4 0\n"), "points3D.txt", 2, "names image 4");
        check(
            p("5 0\n", "5 9\n"),
            "points3D.txt",
            2,
            "keypoint 9 of image 5, which has 3",
        );
        check(
            p("5 0\n", "5 1\n"),
            "points3D.txt",
            2,
            "observes no 3-D point",
        );
        check(
            p("5 0\n", "5 0 5 0\n"),
            "points3D.txt",
            2,
            "repeats keypoint 0",
        );
        check(
            p("5 2\n", "\n"),
            "images.txt",
            2,
            "keypoint 2 of image 5 observes 3-D point 8, but",
        );
        check(
            p("\n8 ", "\n7 "),
            "points3D.txt",
            3,
            "point id 7 appears twice",
        );
    }

    fn binary_model() -> [Vec<u8>; 3] {
        let s = read_colmap_text(&dir_with("bin-src", [CAMERAS, IMAGES, POINTS])).unwrap();
        let d = scratch_dir("lieba-colmap", "bin");
        write_colmap_binary(&d, &s).unwrap();
        assert_eq!(read_colmap_binary(&d).unwrap(), s);
        FILES.map(|f| std::fs::read(d.join(format!("{f}.bin"))).unwrap())
    }

    fn binary_err(which: usize, bytes: &[u8]) -> (Location, String) {
        let path = Path::new("x.bin");
        let r = match which {
            0 => parse_cameras_binary(path, bytes).map(|_| ()),
            1 => parse_images_binary(path, bytes).map(|_| ()),
            _ => parse_points_binary(path, bytes).map(|_| ()),
        };
        match r {
            Err(Error::Parse {
                path: p,
                at,
                message,
            }) => {
                assert_eq!(p, path);
                (at, message)
            }
            Err(e) => panic!("expected a parse error, got {e}"),
            Ok(()) => panic!("expected a parse error"),
        }
    }

    #[test]
    fn bad_binary_names_the_byte() {
        let [cams, images, points] = binary_model();
        // Layout of cameras.bin: count (8), then id (4), model (4) at 12.
        let mut c = cams.clone();
        c[12..16].copy_from_slice(&42i32.to_le_bytes());
        let (at, m) = binary_err(0, &c);
        assert_eq!(at, Location::Byte(12), "{m}");
        assert!(m.contains("unknown camera model id 42"), "{m}");
        // Too short for the 2 cameras it declares (40 bytes each at least).
        let (at, m) = binary_err(0, &cams[..52]);
        assert_eq!(at, Location::Byte(0), "{m}");
        assert!(
            m.contains("declares 2 cameras, but the 44 bytes left hold at most 1"),
            "{m}"
        );
        // Truncated inside camera 1's 3rd parameter (at 8 + 56 + 24 + 16).
        let (at, m) = binary_err(0, &cams[..108]);
        assert_eq!(at, Location::Byte(104), "{m}");
        assert!(
            m.contains("ends inside parameter 3 of the 4 of camera 1"),
            "{m}"
        );
        // A hostile count fails before allocating.
        let mut c = cams.clone();
        c[..8].copy_from_slice(&u64::MAX.to_le_bytes());
        let (at, m) = binary_err(0, &c);
        assert_eq!(at, Location::Byte(0), "{m}");
        assert!(m.contains("declares 18446744073709551615 cameras"), "{m}");
        // Trailing bytes.
        let mut c = cams.clone();
        c.push(0);
        let (at, m) = binary_err(0, &c);
        assert_eq!(at, Location::Byte(cams.len()), "{m}");
        // NaN in images.bin: qw of image 0 at 8 + 4.
        let mut i = images.clone();
        i[12..20].copy_from_slice(&f64::NAN.to_le_bytes());
        let (at, m) = binary_err(1, &i);
        assert_eq!(at, Location::Byte(12), "{m}");
        assert!(m.contains("qw of image 0 (id 5) is NaN"), "{m}");
        // Keypoint count of image 0 after id, pose, camera and "a.jpg\0".
        let kp = 8 + 4 + 56 + 4 + 6;
        let mut i = images.clone();
        i[kp..kp + 8].copy_from_slice(&(1u64 << 40).to_le_bytes());
        let (at, m) = binary_err(1, &i);
        assert_eq!(at, Location::Byte(kp), "{m}");
        assert!(m.contains("keypoints of image 0 (id 5)"), "{m}");
        // One image whose name has no NUL before the end.
        let mut i = 1u64.to_le_bytes().to_vec();
        i.extend_from_slice(&images[8..72]);
        i.extend_from_slice(b"a.jpgxxxx");
        let (at, m) = binary_err(1, &i);
        assert_eq!(at, Location::Byte(72), "{m}");
        assert!(
            m.contains("the name of image 0 (id 5) has no terminating NUL"),
            "{m}"
        );
        // points3D.bin: track length of point 0 at 8 + 43.
        let mut p = points.clone();
        p[51..59].copy_from_slice(&(1u64 << 40).to_le_bytes());
        let (at, m) = binary_err(2, &p);
        assert_eq!(at, Location::Byte(51), "{m}");
        assert!(m.contains("track elements of point 0 (id 7)"), "{m}");
        // Truncated in the last track: its length (at 8 + 59 + 43) fails.
        let (at, m) = binary_err(2, &points[..points.len() - 3]);
        assert_eq!(at, Location::Byte(110), "{m}");
        assert!(
            m.contains("declares 1 track element of point 1 (id 8), but the 5 bytes"),
            "{m}"
        );
        // Trailing bytes after the last point.
        let mut p = points.clone();
        p.extend_from_slice(&[1, 0, 0]);
        let (at, m) = binary_err(2, &p);
        assert_eq!(at, Location::Byte(points.len()), "{m}");
        assert!(m.contains("3 bytes after the last record"), "{m}");
    }

    #[test]
    fn dangling_binary_ids_name_the_record() {
        let [cams, images, points] = binary_model();
        let d = scratch_dir("lieba-colmap", "dangling");
        // Point 8's track names image 5 at 8 + 59 (point 7) + 43 + 8.
        let mut p = points.clone();
        let at = 8 + 59 + 51;
        p[at..at + 4].copy_from_slice(&9u32.to_le_bytes());
        for (f, b) in FILES.iter().zip([&cams, &images, &p]) {
            std::fs::write(d.join(format!("{f}.bin")), b).unwrap();
        }
        match read_colmap_binary(&d) {
            Err(Error::Parse { path, at, message }) => {
                assert!(path.ends_with("points3D.bin"));
                assert_eq!(at, Location::Byte(8 + 59), "{message}");
                assert!(message.contains("names image 9"), "{message}");
            }
            other => panic!("expected a parse error, got {other:?}"),
        }
    }
}
