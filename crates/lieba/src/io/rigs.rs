//! COLMAP 4's rigs and frames (`rigs.txt`/`rigs.bin`, `frames.txt`/
//! `frames.bin`), read and written whole, so that a model with rigs comes
//! back with them.
//!
//! A rig is a set of sensors with fixed relative poses: one reference
//! sensor, and for every other its `sensor_from_rig`. A frame is one
//! capture by a rig: its pose `rig_from_world` and, per sensor, the data it
//! took (for a camera, an image). An image of sensor s in frame f has
//! cam_from_world = sensor_from_rig(s) ∘ rig_from_world(f), the pose
//! images.txt also lists.
//!
//! Layout (COLMAP's writers; text, one record per line):
//!
//! ```text
//! rigs.txt    RIG_ID NUM_SENSORS REF_SENSOR_TYPE REF_SENSOR_ID
//!             [SENSOR_TYPE SENSOR_ID HAS_POSE [QW QX QY QZ TX TY TZ]]…
//! frames.txt  FRAME_ID RIG_ID QW QX QY QZ TX TY TZ NUM_DATA_IDS
//!             [SENSOR_TYPE SENSOR_ID DATA_ID]…
//! rigs.bin    u64 n; n × (u32 id, u32 sensors, i32 ref type, u32 ref id,
//!             (sensors − 1) × (i32 type, u32 id, u8 has_pose, [7 × f64]))
//! frames.bin  u64 n; n × (u32 id, u32 rig id, 7 × f64, u32 m,
//!             m × (i32 type, u32 sensor id, u64 data id))
//! ```
//!
//! Sensor types are COLMAP's: CAMERA (0), IMU (1). The readers check what
//! the solver relies on and name the file and line or byte when it fails:
//! every number finite, ids unique, a rig's camera sensors cameras of the
//! model, a frame's rig a rig of the file, its camera data images of the
//! model that use that camera.

use super::atomic;
use super::text::{data_lines, truncate};
use crate::error::{Error, Location, Result};
use std::collections::{HashMap, HashSet};
use std::fmt::Write;
use std::path::Path;

/// A pose x_out = R(q) x_in + t, q = (w, x, y, z) as COLMAP stores it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub q: [f64; 4],
    pub t: [f64; 3],
}

/// A sensor of a rig: COLMAP's `sensor_t` (type, id); a camera's id is its
/// camera id.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Sensor {
    /// 0 = CAMERA, 1 = IMU (COLMAP's `SensorType`).
    pub kind: i32,
    pub id: u32,
}

/// COLMAP's sensor type for cameras.
pub const CAMERA: i32 = 0;

/// A rig: its reference sensor and the others with their `sensor_from_rig`
/// (None: not known, COLMAP's HAS_POSE 0).
#[derive(Clone, Debug, PartialEq)]
pub struct Rig {
    pub id: u32,
    pub reference: Sensor,
    pub sensors: Vec<(Sensor, Option<Pose>)>,
}

/// A frame: one capture of a rig, its `rig_from_world` and the data each
/// sensor took (an image id for a camera).
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub id: u32,
    pub rig_id: u32,
    pub rig_from_world: Pose,
    pub data: Vec<(Sensor, u64)>,
}

/// The rigs and frames of a model.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Rigs {
    pub rigs: Vec<Rig>,
    pub frames: Vec<Frame>,
}

impl Rigs {
    /// Whether some rig has more than one sensor (then poses are tied).
    pub fn has_multi_sensor_rig(&self) -> bool {
        self.rigs.iter().any(|r| !r.sensors.is_empty())
    }
}

fn sensor_word(kind: i32) -> String {
    match kind {
        0 => "CAMERA".into(),
        1 => "IMU".into(),
        k => k.to_string(),
    }
}

/// Reads the rigs and frames of the model in `dir` (`ext` "txt" or "bin"),
/// `None` when it has neither file; checks them against the model's
/// cameras and images.
pub(crate) fn read(dir: &Path, ext: &str, model: &Model) -> Result<Option<Rigs>> {
    let rigs_path = dir.join(format!("rigs.{ext}"));
    let frames_path = dir.join(format!("frames.{ext}"));
    match (rigs_path.exists(), frames_path.exists()) {
        (false, false) => return Ok(None),
        (true, false) | (false, true) => {
            let (have, missing) = if rigs_path.exists() {
                (&rigs_path, &frames_path)
            } else {
                (&frames_path, &rigs_path)
            };
            return Err(Error::InvalidProblem(format!(
                "{}: there is {} but no {}; COLMAP writes both",
                dir.display(),
                have.display(),
                missing.display()
            )));
        }
        _ => {}
    }
    let (rigs, rig_at) = if ext == "txt" {
        let text = super::text::read_to_string(&rigs_path)?;
        parse_rigs_text(&rigs_path, &text)?
    } else {
        let b = std::fs::read(&rigs_path).map_err(|e| Error::io(&rigs_path, e))?;
        parse_rigs_binary(&rigs_path, &b)?
    };
    let (frames, frame_at) = if ext == "txt" {
        let text = super::text::read_to_string(&frames_path)?;
        parse_frames_text(&frames_path, &text)?
    } else {
        let b = std::fs::read(&frames_path).map_err(|e| Error::io(&frames_path, e))?;
        parse_frames_binary(&frames_path, &b)?
    };
    let out = Rigs { rigs, frames };
    check(
        &out,
        model,
        (&rigs_path, &rig_at),
        (&frames_path, &frame_at),
    )?;
    Ok(Some(out))
}

/// What the checks need of the model the rigs belong to.
pub(crate) struct Model {
    /// Camera ids.
    pub cameras: HashSet<u32>,
    /// Image id → its camera id.
    pub image_camera: HashMap<u64, u32>,
}

/// The cross-file checks (see the module documentation).
fn check(
    r: &Rigs,
    model: &Model,
    (rigs_path, rig_at): (&Path, &[Location]),
    (frames_path, frame_at): (&Path, &[Location]),
) -> Result<()> {
    let (cameras, image_camera) = (&model.cameras, &model.image_camera);
    let mut rig_sensors: HashMap<u32, HashSet<Sensor>> = HashMap::new();
    for (k, rig) in r.rigs.iter().enumerate() {
        let bad = |m: String| Error::parse(rigs_path, rig_at[k].clone(), m);
        let mut sensors = HashSet::new();
        for s in std::iter::once(rig.reference).chain(rig.sensors.iter().map(|s| s.0)) {
            if s.kind == CAMERA && !cameras.contains(&s.id) {
                return Err(bad(format!(
                    "rig {}: sensor CAMERA {} is not a camera of the model",
                    rig.id, s.id
                )));
            }
            if !sensors.insert(s) {
                return Err(bad(format!(
                    "rig {}: sensor {} {} is listed twice",
                    rig.id,
                    sensor_word(s.kind),
                    s.id
                )));
            }
        }
        if rig_sensors.insert(rig.id, sensors).is_some() {
            return Err(bad(format!("rig id {} is used twice", rig.id)));
        }
    }
    let mut frame_ids = HashSet::new();
    let mut image_frame: HashMap<u64, u32> = HashMap::new();
    for (k, f) in r.frames.iter().enumerate() {
        let bad = |m: String| Error::parse(frames_path, frame_at[k].clone(), m);
        if !frame_ids.insert(f.id) {
            return Err(bad(format!("frame id {} is used twice", f.id)));
        }
        let Some(sensors) = rig_sensors.get(&f.rig_id) else {
            return Err(bad(format!(
                "frame {}: rig {} is not in the rigs file",
                f.id, f.rig_id
            )));
        };
        for (s, data) in &f.data {
            if !sensors.contains(s) {
                return Err(bad(format!(
                    "frame {}: sensor {} {} is not a sensor of rig {}",
                    f.id,
                    sensor_word(s.kind),
                    s.id,
                    f.rig_id
                )));
            }
            if s.kind != CAMERA {
                continue;
            }
            match image_camera.get(data) {
                None => {
                    return Err(bad(format!(
                        "frame {}: data {data} of camera {} is not an image of the model",
                        f.id, s.id
                    )))
                }
                Some(&c) if c != s.id => {
                    return Err(bad(format!(
                        "frame {}: image {data} is listed for camera {} but uses camera {c}",
                        f.id, s.id
                    )))
                }
                _ => {}
            }
            if let Some(other) = image_frame.insert(*data, f.id) {
                return Err(bad(format!(
                    "image {data} is in frame {other} and in frame {}",
                    f.id
                )));
            }
        }
    }
    Ok(())
}

/// Fields of one text line, with errors that name the line.
struct Fields<'a> {
    path: &'a Path,
    line: usize,
    it: std::str::SplitWhitespace<'a>,
}

impl<'a> Fields<'a> {
    fn err(&self, m: String) -> Error {
        Error::parse(self.path, Location::Line(self.line), m)
    }
    fn next(&mut self, what: &str) -> Result<&'a str> {
        let f = self.it.next();
        f.ok_or_else(|| self.err(format!("the line ends before {what}")))
    }
    fn int<T: std::str::FromStr>(&mut self, what: &str) -> Result<T> {
        let f = self.next(what)?;
        f.parse().map_err(|_| {
            self.err(format!(
                "{what} '{}' is not a valid id or count",
                truncate(f)
            ))
        })
    }
    fn real(&mut self, what: &str) -> Result<f64> {
        let f = self.next(what)?;
        match f.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(self.err(format!("{what} '{}' is not a finite number", truncate(f)))),
        }
    }
    fn pose(&mut self) -> Result<Pose> {
        let mut q = [0.0; 4];
        for (v, w) in q.iter_mut().zip(["QW", "QX", "QY", "QZ"]) {
            *v = self.real(w)?;
        }
        let mut t = [0.0; 3];
        for (v, w) in t.iter_mut().zip(["TX", "TY", "TZ"]) {
            *v = self.real(w)?;
        }
        Ok(Pose { q, t })
    }
    fn sensor(&mut self, what: &str) -> Result<Sensor> {
        let word = self.next(what)?;
        let kind = match word {
            "CAMERA" => 0,
            "IMU" => 1,
            other => {
                return Err(self.err(format!(
                    "{what} type '{}' is not CAMERA or IMU",
                    truncate(other)
                )))
            }
        };
        Ok(Sensor {
            kind,
            id: self.int(&format!("{what} id"))?,
        })
    }
    fn end(&mut self) -> Result<()> {
        match self.it.next() {
            None => Ok(()),
            Some(f) => Err(self.err(format!("unexpected '{}' after the last field", truncate(f)))),
        }
    }
}

fn parse_rigs_text(path: &Path, text: &str) -> Result<(Vec<Rig>, Vec<Location>)> {
    let (mut rigs, mut at) = (Vec::new(), Vec::new());
    for (line, l) in data_lines(text) {
        let mut f = Fields {
            path,
            line,
            it: l.split_whitespace(),
        };
        let id = f.int("RIG_ID")?;
        let n: u32 = f.int("NUM_SENSORS")?;
        if n == 0 {
            return Err(f.err(format!("rig {id} has no sensor")));
        }
        let reference = f.sensor("the reference sensor")?;
        let mut sensors = Vec::new();
        for _ in 1..n {
            let s = f.sensor("a sensor")?;
            let has: u8 = f.int("HAS_POSE")?;
            let pose = match has {
                0 => None,
                1 => Some(f.pose()?),
                _ => return Err(f.err(format!("HAS_POSE '{has}' is not 0 or 1"))),
            };
            sensors.push((s, pose));
        }
        f.end()?;
        rigs.push(Rig {
            id,
            reference,
            sensors,
        });
        at.push(Location::Line(line));
    }
    Ok((rigs, at))
}

fn parse_frames_text(path: &Path, text: &str) -> Result<(Vec<Frame>, Vec<Location>)> {
    let (mut frames, mut at) = (Vec::new(), Vec::new());
    for (line, l) in data_lines(text) {
        let mut f = Fields {
            path,
            line,
            it: l.split_whitespace(),
        };
        let id = f.int("FRAME_ID")?;
        let rig_id = f.int("RIG_ID")?;
        let rig_from_world = f.pose()?;
        let n: usize = f.int("NUM_DATA_IDS")?;
        // Each data id takes at least three fields: refuse a count the
        // line cannot hold before allocating for it.
        if n > l.len() / 6 + 1 {
            return Err(f.err(format!(
                "{n} data ids declared in a line of {} bytes",
                l.len()
            )));
        }
        let mut data = Vec::with_capacity(n);
        for _ in 0..n {
            let s = f.sensor("a sensor")?;
            data.push((s, f.int("DATA_ID")?));
        }
        f.end()?;
        frames.push(Frame {
            id,
            rig_id,
            rig_from_world,
            data,
        });
        at.push(Location::Line(line));
    }
    Ok((frames, at))
}

/// Little-endian reads that fail with the byte offset.
struct Bytes<'a> {
    path: &'a Path,
    b: &'a [u8],
    at: usize,
    what: &'static str,
}

impl Bytes<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8]> {
        let s = self.b.get(self.at..self.at + n).ok_or_else(|| {
            Error::parse(
                self.path,
                Location::Byte(self.at),
                format!("the file ends inside {}", self.what),
            )
        })?;
        self.at += n;
        Ok(s)
    }
    fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
    fn i32(&mut self) -> Result<i32> {
        Ok(i32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
    fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    fn pose(&mut self) -> Result<Pose> {
        let start = self.at;
        let mut v = [0.0; 7];
        for x in &mut v {
            *x = f64::from_le_bytes(self.take(8)?.try_into().unwrap());
        }
        if !v.iter().all(|x| x.is_finite()) {
            return Err(Error::parse(
                self.path,
                Location::Byte(start),
                "a pose that is not finite".to_string(),
            ));
        }
        Ok(Pose {
            q: [v[0], v[1], v[2], v[3]],
            t: [v[4], v[5], v[6]],
        })
    }
    fn sensor(&mut self) -> Result<Sensor> {
        Ok(Sensor {
            kind: self.i32()?,
            id: self.u32()?,
        })
    }
    /// A record count, refused when the remaining bytes cannot hold
    /// `count` records of at least `min` bytes.
    fn count(&mut self, min: usize, what: &str) -> Result<usize> {
        let start = self.at;
        let n = self.u64()?;
        if n > ((self.b.len() - self.at) / min) as u64 {
            return Err(Error::parse(
                self.path,
                Location::Byte(start),
                format!(
                    "{n} {what} declared with {} bytes left",
                    self.b.len() - self.at
                ),
            ));
        }
        Ok(n as usize)
    }
}

fn parse_rigs_binary(path: &Path, b: &[u8]) -> Result<(Vec<Rig>, Vec<Location>)> {
    let mut r = Bytes {
        path,
        b,
        at: 0,
        what: "a rig",
    };
    let n = r.count(16, "rigs")?;
    let (mut rigs, mut at) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for _ in 0..n {
        let start = r.at;
        let id = r.u32()?;
        let sensors = r.u32()?;
        if sensors == 0 {
            return Err(Error::parse(
                path,
                Location::Byte(start),
                format!("rig {id} has no sensor"),
            ));
        }
        let reference = r.sensor()?;
        let mut others = Vec::new();
        for _ in 1..sensors {
            let s = r.sensor()?;
            let has = r.take(1)?[0];
            let pose = if has != 0 { Some(r.pose()?) } else { None };
            others.push((s, pose));
        }
        rigs.push(Rig {
            id,
            reference,
            sensors: others,
        });
        at.push(Location::Byte(start));
    }
    Ok((rigs, at))
}

fn parse_frames_binary(path: &Path, b: &[u8]) -> Result<(Vec<Frame>, Vec<Location>)> {
    let mut r = Bytes {
        path,
        b,
        at: 0,
        what: "a frame",
    };
    let n = r.count(68, "frames")?;
    let (mut frames, mut at) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for _ in 0..n {
        let start = r.at;
        let id = r.u32()?;
        let rig_id = r.u32()?;
        let rig_from_world = r.pose()?;
        let m = r.u32()? as usize;
        if m > (b.len() - r.at) / 16 {
            return Err(Error::parse(
                path,
                Location::Byte(start),
                format!(
                    "frame {id}: {m} data ids declared with {} bytes left",
                    b.len() - r.at
                ),
            ));
        }
        let mut data = Vec::with_capacity(m);
        for _ in 0..m {
            let s = r.sensor()?;
            data.push((s, r.u64()?));
        }
        frames.push(Frame {
            id,
            rig_id,
            rig_from_world,
            data,
        });
        at.push(Location::Byte(start));
    }
    Ok((frames, at))
}

/// Writes `rigs.txt` and `frames.txt` (or `.bin` when `binary`) to `dir`,
/// each atomically; `num` formats a number as the text model does.
pub(crate) fn write(dir: &Path, rigs: &Rigs, binary: bool, num: fn(f64) -> String) -> Result<()> {
    if binary {
        let mut b = Vec::new();
        b.extend((rigs.rigs.len() as u64).to_le_bytes());
        for rig in &rigs.rigs {
            b.extend(rig.id.to_le_bytes());
            b.extend((rig.sensors.len() as u32 + 1).to_le_bytes());
            put_sensor(&mut b, rig.reference);
            for (s, pose) in &rig.sensors {
                put_sensor(&mut b, *s);
                b.push(u8::from(pose.is_some()));
                if let Some(p) = pose {
                    put_pose(&mut b, p);
                }
            }
        }
        atomic::write(&dir.join("rigs.bin"), &b)?;
        let mut b = Vec::new();
        b.extend((rigs.frames.len() as u64).to_le_bytes());
        for f in &rigs.frames {
            b.extend(f.id.to_le_bytes());
            b.extend(f.rig_id.to_le_bytes());
            put_pose(&mut b, &f.rig_from_world);
            b.extend((f.data.len() as u32).to_le_bytes());
            for (s, d) in &f.data {
                put_sensor(&mut b, *s);
                b.extend(d.to_le_bytes());
            }
        }
        return atomic::write(&dir.join("frames.bin"), &b);
    }
    let pose = |out: &mut String, p: &Pose| {
        for v in p.q.iter().chain(&p.t) {
            let _ = write!(out, " {}", num(*v));
        }
    };
    let mut text = format!(
        "# Rig calib list with one line of data per calib:\n\
         #   RIG_ID, NUM_SENSORS, REF_SENSOR_TYPE, REF_SENSOR_ID, SENSORS[] as (SENSOR_TYPE, \
         SENSOR_ID, HAS_POSE, [QW, QX, QY, QZ, TX, TY, TZ])\n\
         # Number of rigs: {}\n",
        rigs.rigs.len()
    );
    for rig in &rigs.rigs {
        let _ = write!(
            text,
            "{} {} {} {}",
            rig.id,
            rig.sensors.len() + 1,
            sensor_word(rig.reference.kind),
            rig.reference.id
        );
        for (s, p) in &rig.sensors {
            let _ = write!(
                text,
                " {} {} {}",
                sensor_word(s.kind),
                s.id,
                u8::from(p.is_some())
            );
            if let Some(p) = p {
                pose(&mut text, p);
            }
        }
        text.push('\n');
    }
    atomic::write(&dir.join("rigs.txt"), text.as_bytes())?;
    let mut text = format!(
        "# Frame list with one line of data per frame:\n\
         #   FRAME_ID, RIG_ID, RIG_FROM_WORLD[QW, QX, QY, QZ, TX, TY, TZ], NUM_DATA_IDS, \
         DATA_IDS[] as (SENSOR_TYPE, SENSOR_ID, DATA_ID)\n\
         # Number of frames: {}\n",
        rigs.frames.len()
    );
    for f in &rigs.frames {
        let _ = write!(text, "{} {}", f.id, f.rig_id);
        pose(&mut text, &f.rig_from_world);
        let _ = write!(text, " {}", f.data.len());
        for (s, d) in &f.data {
            let _ = write!(text, " {} {} {d}", sensor_word(s.kind), s.id);
        }
        text.push('\n');
    }
    atomic::write(&dir.join("frames.txt"), text.as_bytes())
}

fn put_sensor(b: &mut Vec<u8>, s: Sensor) {
    b.extend(s.kind.to_le_bytes());
    b.extend(s.id.to_le_bytes());
}

fn put_pose(b: &mut Vec<u8>, p: &Pose) {
    for v in p.q.iter().chain(&p.t) {
        b.extend(v.to_le_bytes());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_and_binary_round_trip_and_errors_name_the_record() {
        let rigs_txt = "# comment\n1 2 CAMERA 1 CAMERA 2 1 0.9 0 0 0.1 0.01 0 0.05\n2 1 CAMERA 3\n";
        let frames_txt =
            "1 1 1 0 0 0 0 0 5 2 CAMERA 1 1 CAMERA 2 2\n2 2 1 0 0 0 1 2 3 1 CAMERA 3 3\n";
        let p = Path::new("m/rigs.txt");
        let (rigs, _) = parse_rigs_text(p, rigs_txt).unwrap();
        let (frames, _) = parse_frames_text(Path::new("m/frames.txt"), frames_txt).unwrap();
        assert_eq!(rigs.len(), 2);
        assert_eq!(rigs[0].sensors[0].1.unwrap().t, [0.01, 0.0, 0.05]);
        assert_eq!(frames[0].data[1], (Sensor { kind: 0, id: 2 }, 2));
        let all = Rigs { rigs, frames };
        let d = std::env::temp_dir().join(format!("lieba-rigs-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        for binary in [false, true] {
            write(&d, &all, binary, |v| format!("{v}")).unwrap();
            let (r, f) = if binary {
                (
                    parse_rigs_binary(p, &std::fs::read(d.join("rigs.bin")).unwrap())
                        .unwrap()
                        .0,
                    parse_frames_binary(p, &std::fs::read(d.join("frames.bin")).unwrap())
                        .unwrap()
                        .0,
                )
            } else {
                (
                    parse_rigs_text(p, &std::fs::read_to_string(d.join("rigs.txt")).unwrap())
                        .unwrap()
                        .0,
                    parse_frames_text(p, &std::fs::read_to_string(d.join("frames.txt")).unwrap())
                        .unwrap()
                        .0,
                )
            };
            assert_eq!(Rigs { rigs: r, frames: f }, all);
        }
        let _ = std::fs::remove_dir_all(&d);
        let e = parse_rigs_text(p, "1 2 CAMERA 1 LIDAR 2 0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("rigs.txt: line 1: a sensor type 'LIDAR'"), "{e}");
        let e = parse_frames_text(p, "\n1 1 1 0 0 0 0 0 nan 0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2: TZ 'nan' is not a finite number"), "{e}");
        let e = parse_frames_binary(p, &u64::MAX.to_le_bytes())
            .unwrap_err()
            .to_string();
        assert!(e.contains("frames declared"), "{e}");
    }
}
