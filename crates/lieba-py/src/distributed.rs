//! PyO3 glue of the distributed solve (python/lieba/distributed.py runs
//! the shards as Ray actors): a shard answers requests as bytes, and the
//! driver's LM loop calls a Python transport for each request.

use crate::{array2, camera_rows_kanatani, options_from, to_py, with_signals, Inner, PyProblem};
use lieba::distributed::{self, Shard, Transport};
use lieba::{BalCamera, CameraModel, KanataniCamera};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

/// Little-endian f64s of a bytes object.
fn f64s(b: &[u8]) -> PyResult<Vec<f64>> {
    if b.len() % 8 != 0 {
        return Err(PyValueError::new_err(format!(
            "{} bytes is no whole number of float64s",
            b.len()
        )));
    }
    Ok(b.chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect())
}

fn bytes<'py>(py: Python<'py>, v: &[f64]) -> PyResult<Bound<'py, PyBytes>> {
    PyBytes::new_with(py, 8 * v.len(), |out| {
        for (o, x) in out.chunks_exact_mut(8).zip(v) {
            o.copy_from_slice(&x.to_le_bytes());
        }
        Ok(())
    })
}

/// One shard, held by a Ray actor.
#[pyclass(module = "lieba._lieba", name = "_Shard")]
pub struct PyShard {
    shard: Shard,
    warnings: Vec<String>,
}

#[pymethods]
impl PyShard {
    /// Shard `index` of `count` of the BAL file or COLMAP model at `path`,
    /// read by itself.
    #[staticmethod]
    fn from_path(
        py: Python<'_>,
        path: PathBuf,
        index: usize,
        count: usize,
        options: &Bound<'_, PyDict>,
    ) -> PyResult<Self> {
        let options = options_from(options)?;
        let (shard, warnings) = py
            .detach(|| Shard::from_path(&path, index, count, &options))
            .map_err(to_py)?;
        Ok(PyShard { shard, warnings })
    }

    /// The camera model's name (`kanatani`, `bal`, `colmap:MODEL`, `rig:MODEL`).
    fn model(&self) -> String {
        self.shard.model()
    }

    /// A shard from a part made by `split`.
    #[staticmethod]
    fn from_part(
        py: Python<'_>,
        model: &str,
        part: &[u8],
        options: &Bound<'_, PyDict>,
    ) -> PyResult<Self> {
        let options = options_from(options)?;
        let part = f64s(part)?;
        let shard = py
            .detach(|| Shard::from_part(model, &part, &options))
            .map_err(to_py)?;
        Ok(PyShard {
            shard,
            warnings: Vec::new(),
        })
    }

    /// Answers one request (bytes of float64), with the GIL released.
    fn handle<'py>(&mut self, py: Python<'py>, request: &[u8]) -> PyResult<Bound<'py, PyBytes>> {
        let request = f64s(request)?;
        let shard = &mut self.shard;
        let reply = py.detach(|| shard.handle(&request));
        bytes(py, &reply)
    }

    fn warnings(&self) -> Vec<String> {
        self.warnings.clone()
    }

    /// (points, observations) of the shard.
    fn counts(&self) -> (usize, usize) {
        self.shard.counts()
    }

    /// (index in the whole problem (uint64), coordinates (N, 3)).
    fn points<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyArray1<u64>>, Bound<'py, PyArray2<f64>>)> {
        let (ids, xs) = self.shard.points();
        let flat: Vec<f64> = xs.iter().flatten().copied().collect();
        Ok((ids.to_vec().into_pyarray(py), array2(py, flat, 3)?))
    }

    /// Writes the shard's observations as a part file for `write_bal_parts`.
    fn write_observations(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        let shard = &self.shard;
        py.detach(|| distributed::output::write_observations(&path, &shard.observations()))
            .map_err(to_py)
    }
}

/// The parts of `count` shards of `problem`, as bytes for `_Shard.from_part`.
#[pyfunction]
pub fn split<'py>(
    py: Python<'py>,
    problem: &PyProblem,
    count: usize,
) -> PyResult<Vec<Bound<'py, PyBytes>>> {
    let parts = py
        .detach(|| match &problem.inner {
            Inner::Kanatani(p) => distributed::split(p, count),
            Inner::Bal(p) => distributed::split(p, count),
        })
        .map_err(to_py)?;
    parts.iter().map(|p| bytes(py, p)).collect()
}

/// The Python transport: `callable(request: bytes) -> list[bytes]`. A
/// Python exception is kept, to be raised again when the solve returns.
struct PyTransport {
    callable: Py<PyAny>,
    error: Arc<Mutex<Option<PyErr>>>,
}

impl Transport for PyTransport {
    fn call(&mut self, request: &[f64]) -> Result<Vec<Vec<f64>>, String> {
        Python::attach(|py| {
            let result = (|| {
                let out = self.callable.call1(py, (bytes(py, request)?,))?;
                let replies: Vec<Vec<u8>> = out.extract(py)?;
                replies
                    .iter()
                    .map(|r| f64s(r))
                    .collect::<PyResult<Vec<_>>>()
            })();
            result.map_err(|e| {
                let text = e.to_string();
                if let Ok(mut slot) = self.error.lock() {
                    slot.get_or_insert(e);
                }
                text
            })
        })
    }
}

/// Runs the distributed solve whose shards `transport` reaches, for camera
/// model `model` (`_Shard.model()`). Returns (summary JSON, stop reason or
/// None, warnings, camera rows (`lieba.CAMERA_COLUMNS` for the paper's and
/// BAL's cameras, the wire numbers for COLMAP's), cameras as bytes for
/// `refined`/`write_bal_parts`/`write_colmap`, statistics).
#[pyfunction]
#[pyo3(signature = (model, transport, options, callback=None))]
#[allow(clippy::type_complexity)]
pub fn solve_distributed<'py>(
    py: Python<'py>,
    model: &str,
    transport: Py<PyAny>,
    options: &Bound<'py, PyDict>,
    callback: Option<Py<PyAny>>,
) -> PyResult<(
    String,
    Option<&'static str>,
    Vec<(String, bool)>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyBytes>,
    Bound<'py, PyDict>,
)> {
    let options = options_from(options)?;
    let error = Arc::new(Mutex::new(None));
    let mut t = PyTransport {
        callable: transport,
        error: Arc::clone(&error),
    };
    let (result, stop) = with_signals(py, callback, |cb| {
        distributed::solve_model(model, &mut t, &options, cb)
    })?;
    if let Some(e) = error.lock().ok().and_then(|mut e| e.take()) {
        return Err(e);
    }
    let d = result.map_err(to_py)?;
    let wire: Vec<f64> = d.cameras.concat();
    let (rows, width): (Vec<f64>, usize) = match model {
        "kanatani" => (
            d.cameras
                .iter()
                .flat_map(|w| camera_rows_kanatani(&KanataniCamera::from_wire(w)))
                .collect(),
            15,
        ),
        "bal" => (
            d.cameras
                .iter()
                .flat_map(|w| BalCamera::from_wire(w).to_params())
                .collect(),
            9,
        ),
        _ => (wire.clone(), d.cameras.first().map_or(0, Vec::len)),
    };
    let warnings = crate::notes(options.threads_warning().into_iter().collect(), &d.summary);
    let json =
        serde_json::to_string(&d.summary).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let stats = PyDict::new(py);
    stats.set_item("shards", d.shards)?;
    stats.set_item("bytes_sent", d.bytes_sent)?;
    stats.set_item("bytes_received", d.bytes_received)?;
    stats.set_item("requests", d.requests)?;
    stats.set_item("reduced_system_bytes", d.reduced_system_bytes)?;
    stats.set_item("shard_counts", d.shard_counts.clone())?;
    Ok((
        json,
        stop,
        warnings,
        array2(py, rows, width)?,
        bytes(py, &wire)?,
        stats,
    ))
}

/// Writes the COLMAP model `input` refined by a distributed solve to the
/// directory `output` (in `input`'s format): `cameras` as bytes from
/// `solve_distributed`, the points by the problem's indices `ids`.
/// Returns the warnings.
#[pyfunction]
pub fn write_colmap(
    py: Python<'_>,
    input: PathBuf,
    output: PathBuf,
    options: &Bound<'_, PyDict>,
    cameras: &[u8],
    ids: PyReadonlyArray1<u64>,
    points: PyReadonlyArray2<f64>,
) -> PyResult<Vec<String>> {
    let options = options_from(options)?;
    let cameras = f64s(cameras)?;
    let ids = ids.as_slice()?.to_vec();
    let xs = rows3(&points);
    py.detach(|| distributed::output::write_colmap(&input, &output, &options, &cameras, &ids, &xs))
        .map_err(to_py)
}

fn rows3(points: &PyReadonlyArray2<f64>) -> Vec<[f64; 3]> {
    points
        .as_array()
        .rows()
        .into_iter()
        .map(|r| [r[0], r[1], r[2]])
        .collect()
}

fn cameras_of<C: CameraModel>(wire: &[u8]) -> PyResult<Vec<C>> {
    let v = f64s(wire)?;
    if v.len() % C::WIRE_LEN != 0 {
        return Err(PyValueError::new_err(
            "cameras: not a whole number of cameras",
        ));
    }
    Ok(v.chunks_exact(C::WIRE_LEN).map(C::from_wire).collect())
}

/// Writes the BAL file of a distributed solve: its cameras (bytes from
/// `solve_distributed`), the points by ascending index and the shards'
/// observation part files.
#[pyfunction]
pub fn write_bal_parts(
    py: Python<'_>,
    path: PathBuf,
    cameras: &[u8],
    ids: PyReadonlyArray1<u64>,
    points: PyReadonlyArray2<f64>,
    parts: Vec<PathBuf>,
) -> PyResult<()> {
    let cameras = cameras_of::<BalCamera>(cameras)?;
    let ids = ids.as_slice()?.to_vec();
    let xs = rows3(&points);
    py.detach(|| distributed::output::write_bal(&path, &cameras, &ids, &xs, &parts))
        .map_err(to_py)
}

/// A copy of `problem` with the cameras (bytes from `solve_distributed`)
/// and points (N, 3) of a distributed solve.
#[pyfunction]
pub fn refined(
    problem: &PyProblem,
    cameras: &[u8],
    points: PyReadonlyArray2<f64>,
) -> PyResult<PyProblem> {
    let mut out = problem.clone();
    let pts = points.as_array();
    let set_points = |dst: &mut Vec<[f64; 3]>| -> PyResult<()> {
        if pts.nrows() != dst.len() || pts.ncols() != 3 {
            return Err(PyValueError::new_err("points: not the problem's shape"));
        }
        for (d, r) in dst.iter_mut().zip(pts.rows()) {
            *d = [r[0], r[1], r[2]];
        }
        Ok(())
    };
    match &mut out.inner {
        Inner::Kanatani(p) => {
            p.cameras = cameras_of::<KanataniCamera>(cameras)?;
            set_points(&mut p.points)?;
        }
        Inner::Bal(p) => {
            p.cameras = cameras_of::<BalCamera>(cameras)?;
            set_points(&mut p.points)?;
        }
    }
    Ok(out)
}
