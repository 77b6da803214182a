//! Writing a distributed solve's result without the driver holding the
//! observations. A BAL file: each shard writes its observations, sorted by
//! point, to a part file beside the output ([`write_observations`]); the
//! driver merges the parts as it writes ([`write_bal`]), giving the file
//! that `lieba solve --output` writes for the same values. A COLMAP model:
//! a writer (a Ray task, not the driver) reads the model again and writes
//! it back with the refined values ([`write_colmap`]).

use crate::camera::BalCamera;
use crate::error::{Error, Result};
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::io::{BufRead, Read};
use std::path::{Path, PathBuf};

/// camera u32, point u64, x f64, y f64, little-endian.
const RECORD: usize = 28;

/// Writes observations (camera, point's index in the whole problem, xy),
/// already by point then camera, as a part file.
pub fn write_observations(path: &Path, observations: &[(u32, u64, [f64; 2])]) -> Result<()> {
    super::super::io::atomic::write_with(path, |w| {
        for (c, p, xy) in observations {
            w.write_all(&c.to_le_bytes())?;
            w.write_all(&p.to_le_bytes())?;
            w.write_all(&xy[0].to_le_bytes())?;
            w.write_all(&xy[1].to_le_bytes())?;
        }
        Ok(())
    })
}

/// One part being merged.
struct Part {
    reader: std::io::BufReader<std::fs::File>,
    path: PathBuf,
}

impl Part {
    fn next(&mut self) -> Result<Option<(u64, u32, [f64; 2])>> {
        let mut b = [0u8; RECORD];
        if self
            .reader
            .fill_buf()
            .map_err(|e| Error::io(&self.path, e))?
            .is_empty()
        {
            return Ok(None);
        }
        self.reader
            .read_exact(&mut b)
            .map_err(|e| Error::io(&self.path, e))?;
        let u = |r: std::ops::Range<usize>| -> [u8; 8] { b[r].try_into().unwrap() };
        let camera = u32::from_le_bytes(b[0..4].try_into().unwrap());
        let point = u64::from_le_bytes(u(4..12));
        let xy = [f64::from_le_bytes(u(12..20)), f64::from_le_bytes(u(20..28))];
        Ok(Some((point, camera, xy)))
    }
}

/// Writes the BAL file `path` (atomically): the cameras, the points by
/// their index in the whole problem (`ids` ascending, `points` in that
/// order; renumbered from 0 as the file reader numbers them) and the
/// observations merged from the shards' `parts`.
pub fn write_bal(
    path: &Path,
    cameras: &[BalCamera],
    ids: &[u64],
    points: &[[f64; 3]],
    parts: &[PathBuf],
) -> Result<()> {
    let mut readers = Vec::with_capacity(parts.len());
    let mut total = 0u64;
    for p in parts {
        let f = std::fs::File::open(p).map_err(|e| Error::io(p, e))?;
        let len = f.metadata().map_err(|e| Error::io(p, e))?.len();
        if len % RECORD as u64 != 0 {
            return Err(Error::Distributed(format!(
                "{}: {len} bytes is no whole number of observations",
                p.display()
            )));
        }
        total += len / RECORD as u64;
        readers.push(Part {
            reader: std::io::BufReader::with_capacity(1 << 20, f),
            path: p.clone(),
        });
    }
    super::super::io::atomic::write_with(path, |w| {
        writeln!(w, "{} {} {}", cameras.len(), ids.len(), total)?;
        // A k-way merge by (point, camera), as the single-machine file.
        let mut heap = BinaryHeap::new();
        let pull = |k: usize, heap: &mut BinaryHeap<_>, readers: &mut [Part]| {
            let next = readers[k]
                .next()
                .map_err(|e| std::io::Error::other(e.to_string()))?;
            if let Some((p, c, xy)) = next {
                heap.push(Reverse((p, c, k, xy[0].to_bits(), xy[1].to_bits())));
            }
            std::io::Result::Ok(())
        };
        for k in 0..readers.len() {
            pull(k, &mut heap, &mut readers)?;
        }
        while let Some(Reverse((p, c, k, x, y))) = heap.pop() {
            let Ok(new) = ids.binary_search(&p) else {
                return Err(std::io::Error::other(format!(
                    "observation of point {p}, which no shard holds"
                )));
            };
            writeln!(
                w,
                "{c} {new} {:e} {:e}",
                f64::from_bits(x),
                f64::from_bits(y)
            )?;
            pull(k, &mut heap, &mut readers)?;
        }
        for c in cameras {
            for v in c.to_params() {
                writeln!(w, "{v:e}")?;
            }
        }
        for x in points {
            for v in x {
                writeln!(w, "{v:e}")?;
            }
        }
        Ok(())
    })
}

/// Writes the COLMAP model `input`, refined by a distributed solve with
/// `options`, to the directory `output` in `input`'s format: the model is
/// read again and its problem made again (the same one the shards made),
/// given the solve's cameras (`cameras`: [`crate::CameraModel::to_wire`]
/// of each) and points (`points[i]` is the problem's point `ids[i]`; the
/// others keep their values), and written back as `lieba solve` writes it.
/// Returns the warnings of reading and writing.
pub fn write_colmap(
    input: &Path,
    output: &Path,
    options: &crate::options::Options,
    cameras: &[f64],
    ids: &[u64],
    points: &[[f64; 3]],
) -> Result<Vec<String>> {
    use crate::io::{ColmapKind, ColmapProblem, Format, ImageCamera, VisitColmap};
    let format = Format::guess_input(input)?;
    let (mut scene, mut warnings) = crate::io::read_scene(input, format)?;
    struct Apply<'a> {
        scene: &'a mut crate::io::Scene,
        options: &'a crate::options::Options,
        cameras: &'a [f64],
        ids: &'a [u64],
        points: &'a [[f64; 3]],
    }
    impl VisitColmap for Apply<'_> {
        type Output = Result<()>;
        fn visit<C: ImageCamera>(self) -> Result<()> {
            let mut cp = ColmapProblem::<C>::new(self.scene, self.options)?;
            let p = &mut cp.problem;
            if self.cameras.len() != p.num_cameras() * C::WIRE_LEN {
                return Err(Error::Distributed(format!(
                    "{} camera numbers for a problem of {} cameras of {} numbers",
                    self.cameras.len(),
                    p.num_cameras(),
                    C::WIRE_LEN
                )));
            }
            for (c, v) in p
                .cameras
                .iter_mut()
                .zip(self.cameras.chunks_exact(C::WIRE_LEN))
            {
                *c = C::from_wire(v);
            }
            for (&i, x) in self.ids.iter().zip(self.points) {
                let Some(slot) = p.points.get_mut(i as usize) else {
                    return Err(Error::Distributed(format!(
                        "point {i} is beyond the problem's {}",
                        p.num_points()
                    )));
                };
                *slot = *x;
            }
            cp.write_back(self.scene)
        }
    }
    ColmapKind::of(&scene)?.visit(Apply {
        scene: &mut scene,
        options,
        cameras,
        ids,
        points,
    })?;
    std::fs::create_dir_all(output).map_err(|e| Error::io(output, e))?;
    warnings.extend(crate::io::write_scene(output, format, &scene)?);
    Ok(warnings)
}
