//! PyO3 glue for lieba: conversions between NumPy arrays and
//! `lieba::Problem`, the readers and writers, and `solve` with the GIL
//! released. No mathematics here; validation with friendly messages is in
//! python/lieba/__init__.py, and every problem is checked again by
//! `lieba::Problem::new`.

use lieba::option_specs::{Kind, Value, SPECS};
use lieba::{BalCamera, CameraModel, IterationRecord, KanataniCamera, Options};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::{PyKeyboardInterrupt, PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Mutex};
use std::time::Duration;

mod distributed;

/// lieba's errors as Python exceptions: file errors are OSError, the rest
/// ValueError, each with lieba's message (file, line, what is wrong).
pub(crate) fn to_py(e: lieba::Error) -> PyErr {
    match e {
        lieba::Error::Io { .. } => PyOSError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}

#[derive(Clone)]
pub(crate) enum Inner {
    Kanatani(lieba::Problem<KanataniCamera>),
    Bal(lieba::Problem<BalCamera>),
}

/// A problem held by lieba (see `lieba.Problem` for the Python face).
#[pyclass(module = "lieba._lieba", name = "_Problem")]
#[derive(Clone)]
pub(crate) struct PyProblem {
    pub(crate) inner: Inner,
    /// The tracks-file row of each point, for VGG sequences.
    track_rows: Option<Vec<usize>>,
    /// JSON of the initial-value report and warnings, for VGG sequences.
    init_json: Option<String>,
}

pub(crate) fn camera_rows_kanatani(c: &KanataniCamera) -> [f64; 15] {
    let mut row = [0.0; 15];
    row[..6].copy_from_slice(&[c.f, c.u0, c.v0, c.t[0], c.t[1], c.t[2]]);
    for i in 0..3 {
        row[6 + 3 * i..9 + 3 * i].copy_from_slice(&c.r[i]);
    }
    row
}

fn observations_of<C: CameraModel>(obs: &[lieba::Observation]) -> Vec<f64> {
    obs.iter()
        .flat_map(|o| [o.camera as f64, o.point as f64, o.xy[0], o.xy[1]])
        .collect()
}

fn build<C: CameraModel>(
    cameras: Vec<C>,
    points: &PyReadonlyArray2<f64>,
    observations: &PyReadonlyArray2<f64>,
    fixed_cameras: Option<PyReadonlyArray2<bool>>,
    fixed_points: Option<PyReadonlyArray1<bool>>,
) -> PyResult<lieba::Problem<C>> {
    let pts: Vec<[f64; 3]> = points
        .as_array()
        .rows()
        .into_iter()
        .map(|r| [r[0], r[1], r[2]])
        .collect();
    let obs: Vec<lieba::Observation> = observations
        .as_array()
        .rows()
        .into_iter()
        .map(|r| lieba::Observation {
            camera: r[0] as u32,
            point: r[1] as u32,
            xy: [r[2], r[3]],
        })
        .collect();
    let mut p = lieba::Problem::new(cameras, pts, obs).map_err(to_py)?;
    if let Some(mask) = fixed_cameras {
        for (c, row) in mask.as_array().rows().into_iter().enumerate() {
            for (k, &f) in row.iter().enumerate() {
                if f {
                    p.fix(c, k).map_err(to_py)?;
                }
            }
        }
    }
    if let Some(mask) = fixed_points {
        for (a, &f) in mask.as_array().iter().enumerate() {
            if f {
                p.fix_point(a).map_err(to_py)?;
            }
        }
    }
    Ok(p)
}

pub(crate) fn array2<'py>(
    py: Python<'py>,
    data: Vec<f64>,
    cols: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let rows = if cols == 0 { 0 } else { data.len() / cols };
    Array2::from_shape_vec((rows, cols), data)
        .map(|a| a.into_pyarray(py))
        .map_err(|e| PyValueError::new_err(e.to_string()))
}

#[pymethods]
impl PyProblem {
    /// Arrays already validated by the Python layer: cameras (M, 15) for
    /// "kanatani" (f u0 v0 tx ty tz r11 … r33) or (M, 9) for "bal" (the
    /// file's angle-axis, t, f, k1, k2); points (N, 3); observations (n, 4)
    /// of camera, point, x, y.
    #[new]
    #[pyo3(signature = (camera_model, cameras, points, observations, fixed_cameras=None, fixed_points=None))]
    fn new(
        camera_model: &str,
        cameras: PyReadonlyArray2<f64>,
        points: PyReadonlyArray2<f64>,
        observations: PyReadonlyArray2<f64>,
        fixed_cameras: Option<PyReadonlyArray2<bool>>,
        fixed_points: Option<PyReadonlyArray1<bool>>,
    ) -> PyResult<Self> {
        let cams = cameras.as_array();
        let inner = match camera_model {
            "kanatani" => {
                let cs = cams
                    .rows()
                    .into_iter()
                    .map(|r| KanataniCamera {
                        f: r[0],
                        u0: r[1],
                        v0: r[2],
                        t: [r[3], r[4], r[5]],
                        r: [
                            [r[6], r[7], r[8]],
                            [r[9], r[10], r[11]],
                            [r[12], r[13], r[14]],
                        ],
                    })
                    .collect();
                Inner::Kanatani(build(
                    cs,
                    &points,
                    &observations,
                    fixed_cameras,
                    fixed_points,
                )?)
            }
            "bal" => {
                let cs = cams
                    .rows()
                    .into_iter()
                    .map(|r| BalCamera::from_params(&std::array::from_fn(|k| r[k])))
                    .collect();
                Inner::Bal(build(
                    cs,
                    &points,
                    &observations,
                    fixed_cameras,
                    fixed_points,
                )?)
            }
            other => {
                return Err(PyValueError::new_err(format!(
                    "camera_model {other:?}: expected \"kanatani\" or \"bal\""
                )))
            }
        };
        Ok(PyProblem {
            inner,
            track_rows: None,
            init_json: None,
        })
    }

    #[getter]
    fn camera_model(&self) -> &'static str {
        match self.inner {
            Inner::Kanatani(_) => "kanatani",
            Inner::Bal(_) => "bal",
        }
    }

    #[getter]
    fn cameras<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        match &self.inner {
            Inner::Kanatani(p) => array2(
                py,
                p.cameras.iter().flat_map(camera_rows_kanatani).collect(),
                15,
            ),
            Inner::Bal(p) => array2(
                py,
                p.cameras.iter().flat_map(|c| c.to_params()).collect(),
                9,
            ),
        }
    }

    #[getter]
    fn points<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let pts: Vec<f64> = match &self.inner {
            Inner::Kanatani(p) => p.points.iter().flatten().copied().collect(),
            Inner::Bal(p) => p.points.iter().flatten().copied().collect(),
        };
        array2(py, pts, 3)
    }

    #[getter]
    fn observations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let o = match &self.inner {
            Inner::Kanatani(p) => observations_of::<KanataniCamera>(&p.all_observations()),
            Inner::Bal(p) => observations_of::<BalCamera>(&p.all_observations()),
        };
        array2(py, o, 4)
    }

    #[getter]
    fn track_rows(&self) -> Option<Vec<usize>> {
        self.track_rows.clone()
    }

    #[getter]
    fn init_json(&self) -> Option<String> {
        self.init_json.clone()
    }

    /// ½ Σ squared pixel residuals, or None when a point is behind a camera.
    fn cost_px2(&self) -> Option<f64> {
        match &self.inner {
            Inner::Kanatani(p) => p.sum_squared_residuals(),
            Inner::Bal(p) => p.sum_squared_residuals(),
        }
        .map(|s| 0.5 * s)
    }
}

/// Reads a VGG sequence and computes the initial values (Appendix A, B).
#[pyfunction]
#[pyo3(signature = (tracks, projections, f0=600.0))]
fn read_vgg(tracks: PathBuf, projections: PathBuf, f0: f64) -> PyResult<PyProblem> {
    let t = lieba::io::read_tracks(&tracks).map_err(to_py)?;
    let ps = lieba::io::read_projections(&projections).map_err(to_py)?;
    let seq = lieba::init::from_vgg(&t, &ps, f0).map_err(to_py)?;
    let init = serde_json::json!({ "report": seq.report, "warnings": seq.warnings });
    Ok(PyProblem {
        inner: Inner::Kanatani(seq.problem),
        track_rows: Some(seq.track_rows),
        init_json: Some(init.to_string()),
    })
}

/// Reads a BAL problem; returns it and the reader's warnings.
#[pyfunction]
fn read_bal(path: PathBuf) -> PyResult<(PyProblem, Vec<String>)> {
    let (p, warnings) = lieba::io::read_bal(&path).map_err(to_py)?;
    Ok((
        PyProblem {
            inner: Inner::Bal(p),
            track_rows: None,
            init_json: None,
        },
        warnings,
    ))
}

/// Writes a "bal" problem as a BAL file, atomically.
#[pyfunction]
fn write_bal(problem: &PyProblem, path: PathBuf) -> PyResult<()> {
    match &problem.inner {
        Inner::Bal(p) => lieba::io::write_bal(&path, p).map_err(to_py),
        Inner::Kanatani(_) => Err(PyValueError::new_err(
            "write_bal writes BAL problems; this one has the paper's camera model",
        )),
    }
}

/// Writes cameras, projection matrices and points of a "kanatani" problem.
#[pyfunction]
fn write_reconstruction(problem: &PyProblem, directory: PathBuf) -> PyResult<()> {
    match &problem.inner {
        Inner::Kanatani(p) => {
            let rows: Vec<usize> = problem
                .track_rows
                .clone()
                .unwrap_or_else(|| (0..p.num_points()).collect());
            lieba::io::write_reconstruction(&directory, p, &rows).map_err(to_py)
        }
        Inner::Bal(_) => Err(PyValueError::new_err(
            "write_reconstruction writes the paper's camera model; use write_bal for BAL problems",
        )),
    }
}

/// Runs `solve` on its own thread (the solver's LM loop lives in its thread
/// pool) while this thread, the caller's, waits with the GIL released and
/// looks for Ctrl-C every 20 ms — only the main thread can see signals. A
/// KeyboardInterrupt sets a flag that the per-trial callback handed to
/// `solve` reads, and the solve returns the best state reached. The
/// callback also calls `callback(record: dict)`; an explicit False stops.
/// Returns the solve's result and why it was stopped early, if it was.
pub(crate) fn with_signals<S, T: Send>(
    py: Python<'_>,
    callback: Option<Py<PyAny>>,
    solve: S,
) -> PyResult<(lieba::Result<T>, Option<&'static str>)>
where
    S: FnOnce(&mut (dyn FnMut(&IterationRecord) -> bool + Send)) -> lieba::Result<T> + Send,
{
    let interrupt = AtomicBool::new(false);
    let stop: Mutex<Option<&'static str>> = Mutex::new(None);
    let failure: Mutex<Option<PyErr>> = Mutex::new(None);
    let mut on_trial = |r: &IterationRecord| -> bool {
        if interrupt.load(Ordering::Relaxed) {
            return false;
        }
        let Some(cb) = &callback else { return true };
        Python::attach(
            |py| match record_dict(py, r).and_then(|d| cb.call1(py, (d,))) {
                Ok(v) => {
                    // Only an explicit False stops; None and True go on.
                    let v = v.bind(py);
                    let stop_now =
                        v.is_instance_of::<pyo3::types::PyBool>() && !v.is_truthy().unwrap_or(true);
                    if stop_now {
                        *stop.lock().unwrap_or_else(|e| e.into_inner()) = Some("callback");
                    }
                    !stop_now
                }
                Err(e) => {
                    *failure.lock().unwrap_or_else(|e| e.into_inner()) = Some(e);
                    false
                }
            },
        )
    };
    let result = py.detach(|| {
        std::thread::scope(|scope| {
            let (done_tx, done_rx) = mpsc::channel::<()>();
            let on_trial = &mut on_trial;
            let worker = scope.spawn(move || {
                let r = solve(on_trial);
                let _ = done_tx.send(());
                r
            });
            while let Err(mpsc::RecvTimeoutError::Timeout) =
                done_rx.recv_timeout(Duration::from_millis(20))
            {
                let signalled = Python::attach(|py| match py.check_signals() {
                    Ok(()) => false,
                    Err(e) if e.is_instance_of::<PyKeyboardInterrupt>(py) => true,
                    Err(e) => {
                        *failure.lock().unwrap_or_else(|e| e.into_inner()) = Some(e);
                        true
                    }
                });
                if signalled {
                    let mut s = stop.lock().unwrap_or_else(|e| e.into_inner());
                    if s.is_none() {
                        *s = Some("keyboard_interrupt");
                    }
                    interrupt.store(true, Ordering::Relaxed);
                }
            }
            worker.join()
        })
    });
    let result = result.map_err(|_| PyValueError::new_err("the solver thread panicked"))?;
    let stop = stop.into_inner().unwrap_or_else(|e| e.into_inner());
    let failure = failure.into_inner().unwrap_or_else(|e| e.into_inner());
    if let Some(e) = failure {
        return Err(e);
    }
    Ok((result, stop))
}

/// Refines the COLMAP model in `input` (text or binary, `format` "colmap"
/// or "colmap-bin", or None to guess) the way COLMAP's bundle adjuster
/// would (lieba::refine::refine_scene) and writes it to `output` in the same
/// format. Returns (summary JSON, stop reason or None, warnings).
#[pyfunction]
#[pyo3(signature = (input, output, options, format=None, callback=None))]
fn solve_colmap(
    py: Python<'_>,
    input: PathBuf,
    output: PathBuf,
    options: &Bound<'_, PyDict>,
    format: Option<String>,
    callback: Option<Py<PyAny>>,
) -> PyResult<(String, Option<&'static str>, Vec<(String, bool)>)> {
    let options = options_from(options)?;
    let format = match format {
        Some(f) => f.parse::<lieba::io::Format>().map_err(to_py)?,
        None => lieba::io::Format::guess_input(&input).map_err(to_py)?,
    };
    if !format.is_directory() {
        return Err(PyValueError::new_err(format!(
            "{}: not a COLMAP model (format {format})",
            input.display()
        )));
    }
    // The refined model never replaces its input (through links and `..`).
    if let (Ok(a), Ok(b)) = (input.canonicalize(), output.canonicalize()) {
        if a == b {
            return Err(PyValueError::new_err(format!(
                "output {} is the input {}: writing it would replace what is read; choose \
                 another output",
                output.display(),
                input.display()
            )));
        }
    }
    lieba::io::probe_output(&output, true).map_err(to_py)?;
    let (mut scene, mut warnings) = py
        .detach(|| lieba::io::read_scene(&input, format))
        .map_err(to_py)?;
    warnings.extend(options.threads_warning());
    struct Solve<'a, 'b> {
        options: &'a Options,
        on_trial: &'a mut (dyn FnMut(&IterationRecord) -> bool + Send + 'b),
    }
    impl lieba::refine::SolveColmap for Solve<'_, '_> {
        fn solve(
            &mut self,
            problem: &mut dyn lieba::refine::AnyProblem,
            _held: &[String],
            _warnings: &[String],
        ) -> lieba::Result<lieba::Summary> {
            problem.solve(self.options, &mut *self.on_trial)
        }
    }
    let scene_ref = &mut scene;
    let opts = &options;
    let (result, stop) = with_signals(py, callback, move |on_trial| {
        lieba::refine::refine_scene(
            scene_ref,
            opts,
            &mut Solve {
                options: opts,
                on_trial,
            },
        )
    })?;
    let (summary, setup) = result.map_err(to_py)?;
    warnings.extend(setup);
    py.detach(|| {
        std::fs::create_dir_all(&output).map_err(|e| lieba::Error::Io {
            path: output.clone(),
            source: e,
        })?;
        lieba::io::write_scene(&output, format, &scene).map(|w| warnings.extend(w))
    })
    .map_err(to_py)?;
    let json = serde_json::to_string(&summary).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok((json, stop, notes(warnings, &summary)))
}

/// What the Python wrapper says with `warnings.warn`: `setup`'s and the
/// summary's warnings as (text, false), the summary's doubts about the
/// result as (text, true) (issued as `lieba.ResultWarning`).
pub(crate) fn notes(setup: Vec<String>, summary: &lieba::Summary) -> Vec<(String, bool)> {
    let all = summary.warnings();
    let plain = all.len() - summary.doubts().len();
    setup
        .into_iter()
        .map(|w| (w, false))
        .chain(all.into_iter().enumerate().map(|(i, w)| (w, i >= plain)))
        .collect()
}

fn record_dict<'py>(py: Python<'py>, r: &IterationRecord) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("iteration", r.iteration)?;
    d.set_item("e_px", r.e_px)?;
    d.set_item("cost", r.cost)?;
    d.set_item("cost_px2", r.cost_px2)?;
    d.set_item("damping", r.damping)?;
    d.set_item("step_norm", r.step_norm)?;
    d.set_item("linear_iterations", r.linear_iterations)?;
    d.set_item("accepted", r.accepted)?;
    d.set_item("seconds", r.seconds)?;
    Ok(d)
}

/// Solves a copy of `problem`; returns (refined problem, summary JSON,
/// stop reason or None). The GIL is released while solving and taken back
/// for a moment after every LM trial to look for Ctrl-C and to call
/// `callback(record: dict)`; a callback returning False stops the solve.
#[pyfunction]
#[pyo3(signature = (problem, options, callback=None, report=None))]
fn solve(
    py: Python<'_>,
    problem: &PyProblem,
    options: &Bound<'_, PyDict>,
    callback: Option<Py<PyAny>>,
    report: Option<std::path::PathBuf>,
) -> PyResult<(PyProblem, String, Option<&'static str>, Vec<(String, bool)>)> {
    let options = options_from(options)?;
    if let Some(name) = options.colmap_only_set() {
        return Err(PyValueError::new_err(format!(
            "{name} applies to COLMAP models (lieba.colmap.bundle_adjustment or refine); this \
             problem's parameters are held with fixed_cameras and fixed_points"
        )));
    }
    let warnings: Vec<String> = options.threads_warning().into_iter().collect();
    let mut out = problem.clone();
    let inner = &mut out.inner;
    let (result, stop) = with_signals(py, callback, |on_trial| match inner {
        Inner::Kanatani(p) => lieba::solve_with_callback(p, &options, on_trial),
        Inner::Bal(p) => lieba::solve_with_callback(p, &options, on_trial),
    })?;
    let summary = result.map_err(to_py)?;
    if let Some(path) = &report {
        let title = format!(
            "{} cameras, {} points, {} observations",
            summary.num_cameras, summary.num_points, summary.num_observations
        );
        py.detach(|| match (&problem.inner, &out.inner) {
            (Inner::Kanatani(a), Inner::Kanatani(b)) => {
                lieba::report::write_report(path, &title, a, b, &summary, None)
            }
            (Inner::Bal(a), Inner::Bal(b)) => {
                lieba::report::write_report(path, &title, a, b, &summary, None)
            }
            _ => unreachable!("the solve keeps the camera model"),
        })
        .map_err(to_py)?;
    }
    let json = serde_json::to_string(&summary).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok((out, json, stop, notes(warnings, &summary)))
}

/// The covariance of `problem`'s parameters at their values, as the CLI's
/// `--covariance` JSON. `cross`: pairs of blocks "cN"/"pN".
#[pyfunction]
#[pyo3(signature = (problem, gauge, sigma=None, cross=Vec::new(), threads=0, loss=None))]
fn covariance(
    py: Python<'_>,
    problem: &PyProblem,
    gauge: &str,
    sigma: Option<f64>,
    cross: Vec<(String, String)>,
    threads: usize,
    loss: Option<String>,
) -> PyResult<String> {
    let gauge = lieba::CovarianceGauge::parse(gauge).ok_or_else(|| {
        PyValueError::new_err(format!(
            "gauge {gauge:?}: expected one of {}",
            lieba::CovarianceGauge::WORDS.join(", ")
        ))
    })?;
    let block = |t: &str| {
        lieba::covariance::parse_block(t).ok_or_else(|| {
            PyValueError::new_err(format!(
                "cross block {t:?}: expected \"cN\" (camera N) or \"pN\" (point N)"
            ))
        })
    };
    let cross = cross
        .iter()
        .map(|(a, b)| Ok((block(a)?, block(b)?)))
        .collect::<PyResult<Vec<_>>>()?;
    let loss = match loss {
        Some(text) => text
            .parse::<lieba::Loss>()
            .map_err(|e| PyValueError::new_err(e.to_string()))?,
        None => lieba::Loss::Trivial,
    };
    let options = lieba::CovarianceOptions {
        gauge,
        sigma,
        cross,
        loss,
        threads,
        selected_inverse: None,
    };
    let cov = py
        .detach(|| match &problem.inner {
            Inner::Kanatani(p) => lieba::covariance(p, &options),
            Inner::Bal(p) => lieba::covariance(p, &options),
        })
        .map_err(to_py)?;
    serde_json::to_string(&cov.to_json()).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// Whether option `name` takes a list (ids, or words like `refine`'s).
fn takes_list(name: &str) -> bool {
    lieba::option_specs::spec(name).is_some_and(|s| matches!(s.kind, Kind::Ids | Kind::List(_)))
}

/// `Options` from Python keyword arguments, through the library's one
/// definition of them (`Options::set`): bools, ints, floats, strings and
/// None (the default) are passed as they are; anything else is refused.
pub(crate) fn options_from(kwargs: &Bound<'_, PyDict>) -> PyResult<Options> {
    let mut pairs = Vec::with_capacity(kwargs.len());
    for (k, v) in kwargs.iter() {
        let name: String = k.extract()?;
        let value = if v.is_none() {
            Value::Unset
        } else if let Ok(b) = v.cast::<pyo3::types::PyBool>() {
            Value::Bool(b.is_true())
        } else if let Ok(i) = v.extract::<i64>() {
            Value::Int(i)
        } else if let Ok(x) = v.extract::<f64>() {
            Value::Float(x)
        } else if let Ok(t) = v.extract::<String>() {
            Value::Text(t)
        } else if let (true, Ok(items)) = (takes_list(&name), v.extract::<Vec<i64>>()) {
            // constant_images=[1, 2]: the CLI's "1,2".
            Value::Text(
                items
                    .iter()
                    .map(|i| i.to_string())
                    .collect::<Vec<_>>()
                    .join(","),
            )
        } else if let (true, Ok(items)) = (takes_list(&name), v.extract::<Vec<String>>()) {
            // refine=["focal", "extra"]: the CLI's "focal,extra".
            Value::Text(items.join(","))
        } else {
            return Err(PyValueError::new_err(format!(
                "{name} {}: expected a bool, a number, a string or None",
                v.repr()?
            )));
        };
        pairs.push((name, value));
    }
    Options::from_pairs(pairs.iter().map(|(n, v)| (n.as_str(), v.clone()))).map_err(to_py)
}

/// The options `solve` takes, as (name, kind, default, help) tuples, in
/// the library's order.
#[pyfunction]
fn option_specs() -> Vec<(&'static str, String, &'static str, &'static str)> {
    SPECS
        .iter()
        .map(|s| {
            let kind = match s.kind {
                Kind::Choice(words) => format!("choice:{}", words.join("|")),
                Kind::Number => "number".into(),
                Kind::Count => "count".into(),
                Kind::Switch { .. } => "switch".into(),
                Kind::Loss => "loss".into(),
                Kind::List(words) => format!("list:{}", words.join("|")),
                Kind::Ids => "ids".into(),
            };
            (s.name, kind, s.default, s.help)
        })
        .collect()
}

/// Each option's command-line flag (without the dashes) and, for a switch,
/// the value its flag sets: what every front end's flags are built from
/// (`python -m lieba.distributed` has `lieba solve`'s).
#[pyfunction]
fn option_flags() -> Vec<(&'static str, &'static str, Option<bool>)> {
    SPECS
        .iter()
        .map(|s| match s.kind {
            Kind::Switch { cli_sets } => (s.name, s.flag, Some(cli_sets)),
            _ => (s.name, s.flag, None),
        })
        .collect()
}

/// Pixels of camera-frame points (N, 3) under COLMAP camera model
/// `model_name` with `params` in COLMAP's order (lieba::intrinsics): an
/// (N, 2) array, NaN rows where the model is undefined.
#[pyfunction]
fn img_from_cam<'py>(
    py: Python<'py>,
    model_name: &str,
    params: Vec<f64>,
    points: PyReadonlyArray2<f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let model = lieba::intrinsics::AnyModel::from_name(model_name)
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    if params.len() != model.num_params() {
        return Err(PyValueError::new_err(format!(
            "{model} has {} parameters ({}), got {}",
            model.num_params(),
            model.param_names().join(", "),
            params.len()
        )));
    }
    let pts = points.as_array();
    if pts.ncols() != 3 {
        return Err(PyValueError::new_err(format!(
            "points: expected shape (N, 3), got (N, {})",
            pts.ncols()
        )));
    }
    let xy: Vec<f64> = pts
        .rows()
        .into_iter()
        .flat_map(|r| {
            model
                .img_from_cam(&params, [r[0], r[1], r[2]])
                .unwrap_or([f64::NAN; 2])
        })
        .collect();
    array2(py, xy, 2)
}

#[pymodule]
fn _lieba(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyProblem>()?;
    m.add_class::<distributed::PyShard>()?;
    m.add_function(wrap_pyfunction!(distributed::split, m)?)?;
    m.add_function(wrap_pyfunction!(distributed::solve_distributed, m)?)?;
    m.add_function(wrap_pyfunction!(distributed::write_bal_parts, m)?)?;
    m.add_function(wrap_pyfunction!(distributed::refined, m)?)?;
    m.add_function(wrap_pyfunction!(distributed::write_colmap, m)?)?;
    // The distributed solve's requests: name -> (code, changes the state).
    let ops = PyDict::new(m.py());
    for op in lieba::distributed::Op::ALL {
        ops.set_item(format!("{op:?}"), (op as u8, op.changes_state()))?;
    }
    m.add("_DISTRIBUTED_OPS", ops)?;
    m.add_function(wrap_pyfunction!(read_vgg, m)?)?;
    m.add_function(wrap_pyfunction!(read_bal, m)?)?;
    m.add_function(wrap_pyfunction!(write_bal, m)?)?;
    m.add_function(wrap_pyfunction!(write_reconstruction, m)?)?;
    m.add_function(wrap_pyfunction!(solve, m)?)?;
    m.add_function(wrap_pyfunction!(solve_colmap, m)?)?;
    m.add_function(wrap_pyfunction!(covariance, m)?)?;
    m.add_function(wrap_pyfunction!(option_specs, m)?)?;
    m.add_function(wrap_pyfunction!(option_flags, m)?)?;
    m.add_function(wrap_pyfunction!(img_from_cam, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
