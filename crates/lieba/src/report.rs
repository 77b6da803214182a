//! The HTML report of a solve: one self-contained file with the paper's own
//! figures — the convergence curve, the sparsity pattern of the normal
//! equations and of the reduced camera system, the points and cameras
//! before and after — plus residual histograms, the worst observations and
//! the summary.
//!
//! The figures are drawn by plotly.js (v4.1.2, MIT, `assets/`), embedded
//! so that the file opens offline: a partial bundle of plotly's core and
//! the trace types used here (scatter, scattergl, bar, heatmap, scatter3d),
//! 2.0 MB instead of the whole 4.8 MB, built by `scripts/build-plotly` from
//! `assets/plotly-build/` — a trace type new here must be added there. The
//! module is the crate's `report` feature (lieba-cli and lieba-py turn it
//! on), so that the numeric core does not carry it.
//!
//! Why plotly.js: it is maintained, draws every figure needed here (log
//! axes, heatmaps, WebGL 3-D scatter with orbit controls, toggles between
//! traces) from a plain JSON description, and that JSON is easy to write
//! from Rust with serde_json — so no plotting crate (whose job would be to
//! produce the same JSON) and no hand-drawn SVG or WebGL. The page records
//! every script error and `console.error` and shows them, so a broken
//! figure is visible (and the test that renders it in headless Chromium
//! fails).

use crate::camera::CameraModel;
use crate::covariance::{symmetric_eigen, worst_sigma, Covariance};
use crate::error::Result;
use crate::problem::{Observation, Problem, Tracks};
use crate::summary::Summary;
use serde_json::{json, Value};
use std::fmt::Write;
use std::path::Path;

const PLOTLY_JS: &str = include_str!("../assets/plotly-4.1.2-report.min.js");

/// At most this many points per state are drawn in the 3-D view (evenly
/// strided); the pattern plots bin larger matrices into this many cells a
/// side.
const MAX_POINTS_3D: usize = 60_000;
const MAX_PATTERN_CELLS: usize = 300;
const HISTOGRAM_BINS: usize = 50;
const WORST_LISTED: usize = 25;

/// The figures' element ids, in page order (the test checks each).
pub const FIGURE_IDS: [&str; 5] = [
    "fig-convergence",
    "fig-sparsity",
    "fig-scene",
    "fig-residuals",
    "fig-residuals-per-camera",
];

/// Writes the report of a solve that went from `initial` to `solved`
/// (the same problem, in the same frame) to `path`, atomically.
/// With `covariance` (of `solved`), the report also has an "Uncertainty"
/// section: 3σ ellipsoids and the least determined directions.
pub fn write_report<C: CameraModel>(
    path: &Path,
    title: &str,
    initial: &Problem<C>,
    solved: &Problem<C>,
    summary: &Summary,
    covariance: Option<&Covariance>,
) -> Result<()> {
    let html = report_html(title, initial, solved, summary, covariance);
    crate::io::write_atomic(path, html.as_bytes())
}

/// The report as one HTML string.
pub fn report_html<C: CameraModel>(
    title: &str,
    initial: &Problem<C>,
    solved: &Problem<C>,
    summary: &Summary,
    covariance: Option<&Covariance>,
) -> String {
    html_of(
        title,
        &State::of(initial),
        &State::of(solved),
        summary,
        covariance,
    )
}

/// What the report draws of one state of a problem, without its camera
/// model: the page is compiled once, not per camera type.
struct State<'a> {
    tracks: Tracks<'a>,
    /// Per camera, its centre and its rotation (rows: the camera's axes).
    centres: Vec<[f64; 3]>,
    rotations: Vec<crate::so3::Mat3>,
    /// One per residual, a camera's repeats included
    /// ([`Problem::all_observations`]).
    residuals: Vec<Observation>,
    /// ‖predicted − observed‖ in pixels per residual, NaN where the point
    /// is behind the camera.
    norms: Vec<f64>,
}

impl<'a> State<'a> {
    fn of<C: CameraModel>(p: &'a Problem<C>) -> Self {
        let residuals = p.all_observations();
        let norms = residuals
            .iter()
            .map(|o| {
                p.cameras[o.camera as usize]
                    .project(&p.points[o.point as usize])
                    .map_or(f64::NAN, |q| (q[0] - o.xy[0]).hypot(q[1] - o.xy[1]))
            })
            .collect();
        State {
            tracks: p.tracks(),
            centres: p.cameras.iter().map(|c| c.centre()).collect(),
            rotations: p.cameras.iter().map(|c| c.rotation()).collect(),
            residuals,
            norms,
        }
    }

    fn num_cameras(&self) -> usize {
        self.tracks.num_cameras
    }

    fn num_points(&self) -> usize {
        self.tracks.num_points()
    }
}

fn html_of(
    title: &str,
    initial: &State,
    solved: &State,
    summary: &Summary,
    covariance: Option<&Covariance>,
) -> String {
    let (before, after) = (&initial.norms[..], &solved.norms[..]);
    let (sparsity, sparsity_note) = sparsity(solved);
    let (scene, scene_note) = scene(initial, solved);
    let (hist, per_camera, range_note) = histograms(solved, before, after);
    let mut figures = json!({
        "fig-convergence": convergence(summary),
        "fig-sparsity": sparsity,
        "fig-scene": scene,
        "fig-residuals": hist,
        "fig-residuals-per-camera": per_camera,
    });
    let uncertainty = match covariance {
        Some(cov) => {
            let (figure, note) = ellipsoids(solved, cov);
            figures["fig-uncertainty"] = figure;
            format!(
                "<h2>Uncertainty</h2>\n<p class=\"note\">{}</p>\n<div id=\"fig-uncertainty\" class=\"fig\"></div>\n{}",
                escape(&note),
                directions_table(cov)
            )
        }
        None => String::new(),
    };
    let mut html = String::with_capacity(PLOTLY_JS.len() + (1 << 20));
    let title = escape(title);
    let _ = write!(
        html,
        r#"<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>{title} — lieba report</title>
<script>
window.liebaErrors = [];
window.addEventListener("error", function (e) {{ window.liebaErrors.push(String(e.message)); }});
window.addEventListener("unhandledrejection", function (e) {{ window.liebaErrors.push(String(e.reason)); }});
(function () {{
  var original = console.error;
  console.error = function () {{
    window.liebaErrors.push(Array.prototype.join.call(arguments, " "));
    original.apply(console, arguments);
  }};
}})();
</script>
<script>{PLOTLY_JS}</script>
<style>
body {{ font-family: system-ui, sans-serif; margin: 1.5em auto; max-width: 1200px; color: #222; }}
h1 {{ font-size: 1.5em; }} h2 {{ font-size: 1.15em; margin-top: 2em; border-bottom: 1px solid #ccc; }}
.fig {{ width: 100%; height: 480px; }} #fig-scene {{ height: 620px; }}
.note {{ color: #555; font-size: 0.9em; }}
table {{ border-collapse: collapse; font-size: 0.9em; }}
td, th {{ border: 1px solid #ddd; padding: 2px 8px; text-align: left; }}
td.num {{ text-align: right; font-variant-numeric: tabular-nums; }}
#errors:empty {{ display: none; }} #errors {{ color: #b00; }}
</style></head>
<body>
<h1>{title}</h1>
<p>{} cameras, {} points, {} observations; {} strategy, {} reduced camera system, {}.
RMS reprojection error <span id="rms">{:.6} → {:.6}</span> px, e (Eq. 33) {} → {} px, in {} ({}).</p>
<pre id="errors"></pre>
<h2>Convergence</h2>
<p class="note">e (Eq. 33) of every LM trial, accepted and rejected; below, the stopping rule's measure between accepted iterations and its threshold.</p>
<div id="fig-convergence" class="fig"></div>
<h2>Sparsity</h2>
<p class="note">{sparsity_note}</p>
<div id="fig-sparsity" class="fig"></div>
<h2>Points and cameras</h2>
<p class="note">{scene_note}</p>
<div id="fig-scene" class="fig"></div>
<h2>Residuals</h2>
<p class="note">{range_note}</p>
<div id="fig-residuals" class="fig"></div>
<div id="fig-residuals-per-camera" class="fig"></div>
<h3>Worst observations (final)</h3>
{}
{uncertainty}
<h2>Summary</h2>
{}
<script>
var FIGURES = {};
var ids = Object.keys(FIGURES);
Promise.all(ids.map(function (id) {{
  var f = FIGURES[id];
  return Plotly.newPlot(id, f.data, f.layout, {{responsive: true, displaylogo: false}});
}})).then(function () {{
  document.body.setAttribute("data-rendered", String(ids.length));
}}).catch(function (e) {{
  window.liebaErrors.push(String(e));
}}).finally(function () {{
  document.getElementById("errors").textContent = window.liebaErrors.join("\n");
  document.body.setAttribute("data-errors", String(window.liebaErrors.length));
}});
</script>
</body></html>
"#,
        summary.num_cameras,
        summary.num_points,
        summary.num_observations,
        summary.strategy,
        summary.linear_solver,
        crate::words::counted(summary.threads, "thread"),
        summary.initial_rms_px,
        summary.final_rms_px,
        px6(summary.initial_e_px),
        px6(summary.final_e_px),
        crate::words::counted(summary.iterations, "iteration"),
        escape(summary.termination.reason()),
        worst_table(solved, before, after),
        summary_table(summary),
        script_json(&figures),
    );
    html
}

/// Camera centres and points drawn at most, with their ellipsoids.
const MAX_ELLIPSOIDS: usize = 300;

/// The final scene with the 3σ ellipsoid of every seen camera centre and of
/// a sample of points, each drawn as its three principal ellipses; all
/// magnified by one factor so that the median is visible.
fn ellipsoids(p: &State, cov: &Covariance) -> (Value, String) {
    let centre: [f64; 3] =
        std::array::from_fn(|k| median(p.tracks.points.iter().map(|q| q[k]).collect()));
    let radius = percentile(p.tracks.points.iter().map(|q| distance(q, &centre)), 0.98)
        .unwrap_or(1.0)
        .max(1e-12);
    let stride = p.num_points().div_ceil(MAX_ELLIPSOIDS).max(1);
    let mut items: Vec<([f64; 3], [f64; 9], bool)> = Vec::new();
    for (k, centre) in p.centres.iter().enumerate() {
        if cov.cameras[k].iter().any(|&v| v != 0.0) {
            items.push((*centre, cov.centres[k], true));
        }
    }
    for (a, q) in p.tracks.points.iter().enumerate().step_by(stride) {
        if cov.points[a].iter().any(|&v| v != 0.0) && distance(q, &centre) <= 3.0 * radius {
            items.push((*q, cov.points[a], false));
        }
    }
    let mut sizes: Vec<f64> = items.iter().map(|(_, m, _)| 3.0 * worst_sigma(m)).collect();
    sizes.retain(|v| v.is_finite() && *v > 0.0);
    let typical = if sizes.is_empty() { 0.0 } else { median(sizes) };
    // Magnified so that the median 3σ ellipsoid is 2 % of the scene (never
    // shrunk).
    let magnify = if typical > 0.0 {
        (0.02 * radius / typical).max(1.0)
    } else {
        1.0
    };
    let decimals = (5.0 - radius.log10().floor()).clamp(0.0, 15.0) as usize;
    let mut traces = Vec::new();
    for (cameras, colour, label) in [
        (true, "#1f77b4", "camera centres"),
        (false, "#d62728", "points"),
    ] {
        let (mut x, mut y, mut z) = (Vec::<Option<f64>>::new(), Vec::new(), Vec::new());
        for (c, m, is_camera) in &items {
            if *is_camera != cameras {
                continue;
            }
            let (values, vectors) = symmetric_eigen(m, 3);
            let axis = |e: usize| -> [f64; 3] {
                let s = 3.0 * magnify * values[e].max(0.0).sqrt();
                std::array::from_fn(|i| s * vectors[i * 3 + e])
            };
            let axes = [axis(0), axis(1), axis(2)];
            for (a, b) in [(0, 1), (1, 2), (0, 2)] {
                for step in 0..=24 {
                    let t = std::f64::consts::TAU * step as f64 / 24.0;
                    let (ct, st) = (t.cos(), t.sin());
                    x.push(Some(round(
                        c[0] + ct * axes[a][0] + st * axes[b][0],
                        decimals,
                    )));
                    y.push(Some(round(
                        c[1] + ct * axes[a][1] + st * axes[b][1],
                        decimals,
                    )));
                    z.push(Some(round(
                        c[2] + ct * axes[a][2] + st * axes[b][2],
                        decimals,
                    )));
                }
                x.push(None);
                y.push(None);
                z.push(None);
            }
        }
        traces.push(json!({"type": "scatter3d", "mode": "lines", "name": label,
            "x": x, "y": y, "z": z, "line": {"color": colour, "width": 2}, "hoverinfo": "skip"}));
    }
    let [cm, cw, pm, pw] = cov.sigma_texts();
    let note = format!(
        "3σ ellipsoids of every camera centre and of {} points (gauge {}, σ {:.4} px{}), magnified ×{:.3} so that the median one is visible. σ along the least determined direction: camera centres median {}, worst {}; points median {}, worst {}.",
        items.iter().filter(|i| !i.2).count(),
        cov.gauge,
        cov.sigma,
        if cov.sigma_estimated { " = e" } else { ", given" },
        magnify,
        cm,
        cw,
        pm,
        pw
    );
    let figure = json!({"data": traces, "layout": {"margin": {"l": 0, "r": 0, "t": 30, "b": 0},
        "scene": {"aspectmode": "data"}, "legend": {"y": 0.9}}});
    (figure, note)
}

/// The least determined directions of the cameras' covariance, named by
/// parameter.
fn directions_table(cov: &Covariance) -> String {
    if cov.directions.is_empty() {
        return format!(
            "<p class=\"note\">Least determined directions: not computed (more than {} camera unknowns).</p>",
            crate::covariance::MAX_DIRECTIONS_UNKNOWNS
        );
    }
    let mut t = String::from(
        "<h3>Least determined directions</h3>\n<p class=\"note\">The eigenvectors of the cameras' joint covariance with the largest eigenvalues (mixed units: radians, scene lengths, pixels), by their largest components.</p>\n<table><tr><th>variance</th><th>σ</th><th>largest components (camera parameter weight)</th></tr>\n",
    );
    for d in &cov.directions {
        let comps: Vec<String> = d
            .components
            .iter()
            .map(|(c, p, w)| format!("camera {c} {p} {w:+.2}"))
            .collect();
        let _ = writeln!(
            t,
            "<tr><td class=\"num\">{:.4e}</td><td class=\"num\">{:.4e}</td><td>{}</td></tr>",
            d.variance,
            d.variance.sqrt(),
            escape(&comps.join(", "))
        );
    }
    t.push_str("</table>");
    t
}

/// JSON safe inside a `<script>` element.
fn script_json(v: &Value) -> String {
    v.to_string()
        .replace("</", "<\\/")
        .replace("<!--", "<\\!--")
}

/// A value in pixels to 6 decimals, "undefined" when it is not finite (e
/// without redundancy).
fn px6(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.6}")
    } else {
        "undefined".into()
    }
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn convergence(summary: &Summary) -> Value {
    let h = &summary.history;
    let pick = |accepted: bool| {
        let rows: Vec<_> = h
            .iter()
            .enumerate()
            .filter(|(_, r)| r.accepted == accepted && r.e_px.is_some())
            .collect();
        (
            rows.iter().map(|(i, _)| *i).collect::<Vec<_>>(),
            rows.iter().map(|(_, r)| r.e_px).collect::<Vec<_>>(),
            rows.iter()
                .map(|(_, r)| {
                    format!(
                        "iteration {}, damping {:.3e}, {:.3} s",
                        r.iteration, r.damping, r.seconds
                    )
                })
                .collect::<Vec<_>>(),
        )
    };
    let (xa, ya, ta) = pick(true);
    let (xr, yr, tr) = pick(false);
    // The stopping measure between consecutive accepted states.
    let mut xs = Vec::new();
    let mut ys = Vec::new();
    let mut last: Option<f64> = None;
    for (i, r) in h.iter().enumerate() {
        if !r.accepted {
            continue;
        }
        if let (Some(prev), Some(c)) = (last, r.cost) {
            let change = (prev - c).abs();
            xs.push(i);
            ys.push(
                if summary.stop_measure == crate::summary::StopMeasure::RelativeChange {
                    change / prev.max(f64::MIN_POSITIVE)
                } else {
                    change
                },
            );
        }
        last = r.cost.or(last);
    }
    let n = h.len().max(1);
    let measure = if summary.stop_measure == crate::summary::StopMeasure::RelativeChange {
        "|ΔE|/E"
    } else {
        "|ΔE|"
    };
    json!({
        "data": [
            {"type": "scatter", "mode": "lines+markers", "name": "accepted", "x": xa, "y": ya,
             "text": ta, "marker": {"color": "#1f77b4", "size": 5}, "line": {"width": 1}},
            {"type": "scatter", "mode": "markers", "name": "rejected", "x": xr, "y": yr,
             "text": tr, "marker": {"color": "#d62728", "symbol": "x", "size": 6}},
            {"type": "scatter", "mode": "lines+markers", "name": measure, "x": xs, "y": ys,
             "xaxis": "x", "yaxis": "y2", "marker": {"color": "#2ca02c", "size": 4}},
            {"type": "scatter", "mode": "lines", "name": format!("threshold {:.3e}", summary.stop_threshold),
             "x": [0, n - 1], "y": [summary.stop_threshold, summary.stop_threshold],
             "xaxis": "x", "yaxis": "y2", "line": {"color": "#ff7f0e", "dash": "dash"}},
        ],
        "layout": {
            "margin": {"t": 20},
            "xaxis": {"title": {"text": "LM trial"}, "anchor": "y2"},
            "yaxis": {"title": {"text": "e [px]"}, "type": "log", "domain": [0.42, 1.0]},
            "yaxis2": {"title": {"text": format!("{measure} (stop rule)")}, "type": "log", "domain": [0.0, 0.32]},
            "legend": {"orientation": "h", "y": 1.08},
        }
    })
}

/// One block-pattern subplot: the exact blocks as squares when the matrix
/// is small, otherwise the share of non-zero blocks per cell as a heatmap.
fn pattern_traces(n: usize, blocks: &[(usize, usize)], axis: (&str, &str), name: &str) -> Value {
    if n <= MAX_PATTERN_CELLS {
        let (x, y): (Vec<_>, Vec<_>) = blocks.iter().copied().unzip();
        return json!({"type": "scattergl", "mode": "markers", "name": name, "x": x, "y": y,
            "xaxis": axis.0, "yaxis": axis.1, "showlegend": false,
            "marker": {"symbol": "square", "size": (300.0 / n as f64).clamp(1.5, 12.0), "color": "#333"}});
    }
    let cells = MAX_PATTERN_CELLS;
    let cell = |i: usize| i * cells / n;
    let mut count = vec![0u64; cells * cells];
    for &(i, j) in blocks {
        count[cell(i) * cells + cell(j)] += 1;
    }
    // Blocks per cell side (the last cell may be smaller).
    let side = |c: usize| ((c + 1) * n).div_ceil(cells) - (c * n).div_ceil(cells);
    let z: Vec<Vec<f64>> = (0..cells)
        .map(|r| {
            (0..cells)
                .map(|c| {
                    let area = (side(r) * side(c)).max(1) as f64;
                    let v = round(count[r * cells + c] as f64 / area, 4);
                    if v > 0.0 {
                        v
                    } else {
                        f64::NAN
                    }
                })
                .collect()
        })
        .collect();
    let centre: Vec<f64> = (0..cells)
        .map(|c| (c as f64 + 0.5) * n as f64 / cells as f64)
        .collect();
    json!({"type": "heatmap", "name": name, "x": centre, "y": centre, "z": z,
        "xaxis": axis.0, "yaxis": axis.1, "colorscale": "Greys", "reversescale": false,
        "zmin": 0.0, "zmax": 1.0, "showscale": false,
        "hovertemplate": "block %{y:.0f}, %{x:.0f}: share non-zero %{z:.3f}<extra></extra>"})
}

fn sparsity(p: &State) -> (Value, String) {
    let (nc, np) = (p.num_cameras(), p.num_points());
    let pairs = crate::blocks::Pattern::of(p.tracks).pairs;
    // Normal equations: cameras first, then points; camera blocks and point
    // blocks on the diagonal, one camera-point block (and its transpose) per
    // observation.
    let n_h = nc + np;
    let mut h: Vec<(usize, usize)> = (0..n_h).map(|i| (i, i)).collect();
    for o in p.tracks.observations {
        let (c, a) = (o.camera as usize, nc + o.point as usize);
        h.push((c, a));
        h.push((a, c));
    }
    let mut s: Vec<(usize, usize)> = (0..nc).map(|i| (i, i)).collect();
    for &(a, b) in &pairs {
        s.push((a as usize, b as usize));
        s.push((b as usize, a as usize));
    }
    let share_h = h.len() as f64 / (n_h as f64).powi(2);
    let share_s = s.len() as f64 / (nc as f64).powi(2);
    let figure = json!({
        "data": [
            pattern_traces(n_h, &h, ("x", "y"), "normal equations"),
            pattern_traces(nc, &s, ("x2", "y2"), "reduced camera system"),
        ],
        "layout": {
            "margin": {"t": 40},
            "grid": {"rows": 1, "columns": 2},
            "xaxis": {"domain": [0.0, 0.46], "title": {"text": format!("normal equations: {n_h} × {n_h} blocks, {:.3} % non-zero", 100.0 * share_h)}, "side": "top"},
            "yaxis": {"autorange": "reversed", "scaleanchor": "x", "anchor": "x"},
            "xaxis2": {"domain": [0.54, 1.0], "title": {"text": format!("reduced camera system: {nc} × {nc} blocks, {:.2} % non-zero", 100.0 * share_s)}, "side": "top"},
            "yaxis2": {"autorange": "reversed", "scaleanchor": "x2", "anchor": "x2"},
        }
    });
    let note = format!(
        "Block patterns (one block per camera or point). Normal equations: {} camera and {} point blocks, {} non-zero blocks ({:.4} %). \
         Reduced camera system after eliminating the points: {} of {} camera blocks ({:.2} %): {} co-visible camera pairs. \
         Matrices over {MAX_PATTERN_CELLS} blocks a side are drawn as the share of non-zero blocks per cell.",
        nc, np, h.len(), 100.0 * share_h, s.len(), nc * nc, 100.0 * share_s, pairs.len()
    );
    (figure, note)
}

fn distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// The `q`-quantile (0 to 1) of the finite values, by rank.
fn percentile(values: impl IntoIterator<Item = f64>, q: f64) -> Option<f64> {
    let mut v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
    v.sort_unstable_by(|a, b| a.total_cmp(b));
    v.get(((v.len() as f64) * q) as usize).or(v.last()).copied()
}

/// `v` to `decimals` decimal places, so that its JSON is short.
fn round(v: f64, decimals: usize) -> f64 {
    format!("{v:.decimals$}").parse().unwrap_or(v)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return 0.0;
    }
    let m = v.len() / 2;
    *v.select_nth_unstable_by(m, |a, b| a.total_cmp(b)).1
}

/// Points (strided, the far 2 % left out so that outliers do not shrink the
/// view) and camera frusta as line segments, for one state.
fn scene_traces(
    p: &State,
    label: &str,
    colour: &str,
    centre: [f64; 3],
    radius: f64,
    depth: f64,
) -> (Value, Value, usize) {
    let stride = p.num_points().div_ceil(MAX_POINTS_3D).max(1);
    // Coordinates to 1e-5 of the scene's radius: ample for drawing, and a
    // third of the file that full precision would take.
    let decimals = (5.0 - radius.log10().floor()).clamp(0.0, 15.0) as usize;
    let (mut x, mut y, mut z) = (Vec::new(), Vec::new(), Vec::new());
    let mut hidden = 0;
    for (i, q) in p.tracks.points.iter().enumerate() {
        if distance(q, &centre) > radius {
            hidden += 1;
            continue;
        }
        if i % stride == 0 {
            x.push(round(q[0], decimals));
            y.push(round(q[1], decimals));
            z.push(round(q[2], decimals));
        }
    }
    let points = json!({"type": "scatter3d", "mode": "markers", "name": format!("points, {label}"),
        "x": x, "y": y, "z": z, "marker": {"size": 1.5, "color": colour, "opacity": 0.8},
        "hoverinfo": "skip"});
    // Frusta: the viewing direction is the camera axis that points towards
    // the points it sees (models differ in whether that is +z or −z).
    let mut toward = vec![[0.0f64; 3]; p.num_cameras()];
    for o in p.tracks.observations {
        let c = p.centres[o.camera as usize];
        let q = p.tracks.points[o.point as usize];
        for k in 0..3 {
            toward[o.camera as usize][k] += q[k] - c[k];
        }
    }
    let (mut fx, mut fy, mut fz) = (Vec::<Option<f64>>::new(), Vec::new(), Vec::new());
    for (k, (&c, r)) in p.centres.iter().zip(&p.rotations).enumerate() {
        let col = |j: usize| [r[0][j], r[1][j], r[2][j]];
        let (a, b, mut v) = (col(0), col(1), col(2));
        let dot: f64 = (0..3).map(|i| v[i] * toward[k][i]).sum();
        if dot < 0.0 {
            v = [-v[0], -v[1], -v[2]];
        }
        let corner = |sa: f64, sb: f64| -> [f64; 3] {
            std::array::from_fn(|i| c[i] + depth * (v[i] + 0.5 * sa * a[i] + 0.4 * sb * b[i]))
        };
        let q = [
            corner(1., 1.),
            corner(-1., 1.),
            corner(-1., -1.),
            corner(1., -1.),
        ];
        let mut seg = |u: [f64; 3], w: [f64; 3]| {
            for pnt in [u, w] {
                fx.push(Some(round(pnt[0], decimals)));
                fy.push(Some(round(pnt[1], decimals)));
                fz.push(Some(round(pnt[2], decimals)));
            }
            fx.push(None);
            fy.push(None);
            fz.push(None);
        };
        for i in 0..4 {
            seg(c, q[i]);
            seg(q[i], q[(i + 1) % 4]);
        }
    }
    let frusta = json!({"type": "scatter3d", "mode": "lines", "name": format!("cameras, {label}"),
        "x": fx, "y": fy, "z": fz, "line": {"color": colour, "width": 2}, "hoverinfo": "skip"});
    (points, frusta, hidden)
}

fn scene(initial: &State, solved: &State) -> (Value, String) {
    // One frame for both states: the median final point and the 98th
    // percentile of distances from it.
    let centre: [f64; 3] =
        std::array::from_fn(|k| median(solved.tracks.points.iter().map(|q| q[k]).collect()));
    let radius = percentile(
        solved.tracks.points.iter().map(|q| distance(q, &centre)),
        0.98,
    )
    .unwrap_or(1.0)
    .max(1e-12);
    let cam_dist = median(
        solved
            .centres
            .iter()
            .map(|c| distance(c, &centre))
            .collect(),
    );
    let depth = 0.08 * cam_dist.max(radius);
    // Cameras far from the scene are still drawn: the view includes them.
    let limit = 3.0 * radius.max(cam_dist);
    let (p0, f0, _) = scene_traces(initial, "initial", "#7f7f7f", centre, limit, depth);
    let (p1, f1, h1) = scene_traces(solved, "final", "#d62728", centre, limit, depth);
    let visible = |a: bool, b: bool| json!([a, a, b, b]);
    let figure = json!({
        "data": [p0, f0, p1, f1],
        "layout": {
            "margin": {"l": 0, "r": 0, "t": 30, "b": 0},
            "scene": {"aspectmode": "data"},
            "legend": {"y": 0.9},
            "updatemenus": [{
                "type": "buttons", "direction": "right", "x": 0.0, "y": 1.06, "xanchor": "left",
                "buttons": [
                    {"label": "final", "method": "restyle", "args": ["visible", visible(false, true)]},
                    {"label": "initial", "method": "restyle", "args": ["visible", visible(true, false)]},
                    {"label": "both", "method": "restyle", "args": ["visible", visible(true, true)]},
                ],
                "active": 2,
            }],
        }
    });
    let stride = solved.num_points().div_ceil(MAX_POINTS_3D).max(1);
    let mut note = format!(
        "{} points and {} cameras (frusta), initial in grey and final in red; the buttons switch between them. Drag to orbit, scroll to zoom.",
        solved.num_points(),
        solved.num_cameras()
    );
    if stride > 1 {
        let _ = write!(note, " Every {stride}th point is drawn.");
    }
    if h1 > 0 {
        let _ = write!(note, " {h1} final points far from the scene (beyond 3× the 98th-percentile radius) are not drawn.");
    }
    (figure, note)
}

/// The bin edges' upper end: the 99.5th percentile of both states (larger
/// residuals go in the last bin).
fn histograms(p: &State, before: &[f64], after: &[f64]) -> (Value, Value, String) {
    let pct = |v: &[f64]| percentile(v.iter().copied(), 0.995).unwrap_or(1.0);
    let hi = pct(before).max(pct(after)).max(1e-9);
    let width = hi / HISTOGRAM_BINS as f64;
    let bin = |r: f64| ((r / width) as usize).min(HISTOGRAM_BINS - 1);
    let count = |v: &[f64]| {
        let mut c = vec![0u64; HISTOGRAM_BINS];
        for &r in v.iter().filter(|r| r.is_finite()) {
            c[bin(r)] += 1;
        }
        c
    };
    let centres: Vec<f64> = (0..HISTOGRAM_BINS)
        .map(|i| (i as f64 + 0.5) * width)
        .collect();
    let overall = json!({
        "data": [
            {"type": "bar", "name": "initial", "x": centres, "y": count(before), "width": width,
             "marker": {"color": "#7f7f7f"}, "opacity": 0.6},
            {"type": "bar", "name": "final", "x": centres, "y": count(after), "width": width,
             "marker": {"color": "#d62728"}, "opacity": 0.6},
        ],
        "layout": {"barmode": "overlay", "margin": {"t": 30},
            "title": {"text": "all observations"},
            "xaxis": {"title": {"text": "‖residual‖ [px]"}},
            "yaxis": {"title": {"text": "observations"}}},
    });
    let nc = p.num_cameras();
    let mut per = vec![vec![0u64; HISTOGRAM_BINS]; nc];
    for (o, &r) in p.residuals.iter().zip(after) {
        if r.is_finite() {
            per[o.camera as usize][bin(r)] += 1;
        }
    }
    let z: Vec<Vec<Option<u64>>> = per
        .iter()
        .map(|row| row.iter().map(|&c| (c > 0).then_some(c)).collect())
        .collect();
    let per_camera = json!({
        "data": [{"type": "heatmap", "x": centres, "y": (0..nc).collect::<Vec<_>>(), "z": z,
            "colorscale": "Viridis", "colorbar": {"title": {"text": "observations"}},
            "hovertemplate": "camera %{y}, %{x:.3f} px: %{z}<extra></extra>"}],
        "layout": {"margin": {"t": 30}, "title": {"text": "final residuals per camera (one histogram per row)"},
            "xaxis": {"title": {"text": "‖residual‖ [px]"}},
            "yaxis": {"title": {"text": "camera"}, "autorange": "reversed"}},
    });
    let behind = after.iter().filter(|r| !r.is_finite()).count();
    let mut note = format!(
        "Norm of predicted − observed pixel per observation; {HISTOGRAM_BINS} bins of {width:.4} px up to the 99.5th percentile ({hi:.3} px), larger ones in the last bin."
    );
    if behind > 0 {
        let _ = write!(
            note,
            " {behind} observations are of points behind their camera (not counted)."
        );
    }
    (overall, per_camera, note)
}

fn worst_table(p: &State, before: &[f64], after: &[f64]) -> String {
    let mut idx: Vec<usize> = (0..after.len()).filter(|&i| after[i].is_finite()).collect();
    idx.sort_unstable_by(|&a, &b| after[b].total_cmp(&after[a]).then(a.cmp(&b)));
    let mut out = String::from(
        "<table id=\"worst\"><tr><th>camera</th><th>point</th><th>observed x</th><th>observed y</th><th>final residual [px]</th><th>initial residual [px]</th></tr>\n",
    );
    let all = &p.residuals;
    for &i in idx.iter().take(WORST_LISTED) {
        let o = &all[i];
        let _ = writeln!(
            out,
            "<tr><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{:.3}</td><td class=\"num\">{:.3}</td><td class=\"num\">{:.4}</td><td class=\"num\">{:.4}</td></tr>",
            o.camera, o.point, o.xy[0], o.xy[1], after[i], before[i]
        );
    }
    out.push_str("</table>");
    out
}

/// The summary's fields (as in its JSON, without the per-trial history),
/// nested objects flattened to dotted names.
fn summary_table(summary: &Summary) -> String {
    let mut v = serde_json::to_value(summary).unwrap_or(Value::Null);
    if let Some(o) = v.as_object_mut() {
        o.remove("history");
    }
    let mut rows = Vec::new();
    flatten("", &v, &mut rows);
    let mut out = String::from("<table id=\"summary\"><tr><th>field</th><th>value</th></tr>\n");
    for (k, val) in rows {
        let _ = writeln!(
            out,
            "<tr><td>{}</td><td class=\"num\">{}</td></tr>",
            escape(&k),
            escape(&val)
        );
    }
    out.push_str("</table>");
    out
}

fn flatten(prefix: &str, v: &Value, out: &mut Vec<(String, String)>) {
    match v {
        Value::Object(o) => {
            for (k, x) in o {
                let name = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&name, x, out);
            }
        }
        Value::String(s) => out.push((prefix.to_string(), s.clone())),
        Value::Null => out.push((prefix.to_string(), "null".to_string())),
        other => out.push((prefix.to_string(), other.to_string())),
    }
}
