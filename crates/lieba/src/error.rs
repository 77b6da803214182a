//! Errors. Every failure on user input is one of these, carrying where it
//! happened; nothing on user input panics.

use std::path::PathBuf;

/// Where in an input a problem was found.
#[derive(Debug, Clone, PartialEq)]
pub enum Location {
    /// A line of a text file (1-based).
    Line(usize),
    /// A byte offset into a binary file.
    Byte(usize),
    /// The file as a whole.
    File,
}

impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Location::Line(l) => write!(f, "line {l}"),
            Location::Byte(b) => write!(f, "byte {b}"),
            Location::File => write!(f, "file"),
        }
    }
}

/// Why no gauge of Eq. 27 can be applied to the problem as given.
#[derive(Debug, Clone, PartialEq)]
pub enum GaugeFailure {
    /// Fewer than two cameras.
    TooFewCameras,
    /// Cameras 1 and 2 share their optical centre: their baseline gives no
    /// scale.
    SameCentre,
    /// Camera 2 is not displaced from camera 1 along the chosen axis
    /// (`axis` 0, 1, 2; `displacement` in camera 1's frame).
    NotDisplaced { axis: usize, displacement: [f64; 3] },
    /// None of camera 2's centre parameters is far enough from 0 to hold.
    NoComponent { values: [f64; 3] },
    /// An axis was named while constant points or pose parameters already
    /// fix the frame.
    FrameFixedByConstants { axis: &'static str },
}

impl std::fmt::Display for GaugeFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        const AXES: [&str; 3] = ["x", "y", "z"];
        match self {
            GaugeFailure::TooFewCameras => {
                write!(
                    f,
                    "the gauge needs at least two cameras (or gauge axis none)"
                )
            }
            GaugeFailure::SameCentre => write!(
                f,
                "cameras 1 and 2 have the same optical centre, so the scale is not \
                 observable from them; reorder the cameras or use gauge axis none"
            ),
            GaugeFailure::NotDisplaced { axis, displacement } => write!(
                f,
                "camera 2 is not displaced from camera 1 along axis {} (displacement in \
                 camera 1's frame {displacement:?}); choose another gauge axis",
                AXES[*axis]
            ),
            GaugeFailure::NoComponent { values } => write!(
                f,
                "camera 2's parameters {values:?} have no usable component to hold; use \
                 gauge axis none"
            ),
            GaugeFailure::FrameFixedByConstants { axis } => write!(
                f,
                "gauge axis {axis} with constant points or pose parameters: they already fix \
                 the frame; use gauge axis auto or none"
            ),
        }
    }
}

/// Why a projection matrix P = (Q | q) cannot be decomposed into K, R, t
/// (Appendix A).
#[derive(Debug, Clone, PartialEq)]
pub enum ProjectionFailure {
    /// An entry is NaN or infinite.
    NonFinite,
    /// Every entry is 0.
    Zero,
    /// Q is singular: `det` is det Q of P scaled to max |P_ij| = 1.
    Singular { det: f64 },
    /// Q passed the determinant test but could not be inverted.
    NotInvertible,
    /// Q Qᵀ, numerically, is not positive definite.
    NotPositiveDefinite,
    /// The Cholesky factor of (Q Qᵀ)⁻¹ could not be inverted.
    SingularCholesky,
}

impl std::fmt::Display for ProjectionFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ProjectionFailure::NonFinite => write!(f, "projection matrix has a non-finite entry"),
            ProjectionFailure::Zero => write!(f, "the projection matrix is zero"),
            ProjectionFailure::Singular { det } => write!(
                f,
                "the left 3×3 part of the projection matrix is singular (det {det:.3e})"
            ),
            ProjectionFailure::NotInvertible => write!(f, "singular left 3×3 part"),
            ProjectionFailure::NotPositiveDefinite => write!(f, "Q Qᵀ is not positive definite"),
            ProjectionFailure::SingularCholesky => write!(f, "singular Cholesky factor"),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: {at}: {message}", path.display())]
    Parse {
        path: PathBuf,
        at: Location,
        message: String,
    },
    /// The problem as given cannot be solved (e.g. a frame without a
    /// camera), in words.
    #[error("invalid problem: {0}")]
    InvalidProblem(String),
    /// An option has a value outside its domain. `name` is the option's
    /// name in [`crate::options::SPECS`] (the Python keyword; the CLI maps
    /// it to its flag).
    #[error("{name} '{value}': expected {expected}")]
    Option {
        name: &'static str,
        value: String,
        expected: String,
    },
    /// A request that cannot be carried out as asked (a format that cannot
    /// be written, a conversion that is not defined), in words.
    #[error("{0}")]
    InvalidOption(String),
    /// An option name that [`crate::options::SPECS`] does not have.
    #[error("unknown option '{name}': the options are {known}")]
    UnknownOption { name: String, known: String },
    /// Options that cannot be used together.
    #[error("options {first} and {second}: {reason}")]
    Conflict {
        first: &'static str,
        second: &'static str,
        reason: String,
    },
    /// An observed point is not in front of the camera that observes it
    /// (0-based indices into the problem).
    #[error("invalid problem: point {point} is behind camera {camera} that observes it")]
    BehindCamera { point: usize, camera: usize },
    /// The residual of camera `camera`'s observation of point `point` is
    /// not finite at the initial values (a non-finite or huge parameter,
    /// coordinate or observation): there is no cost to minimise.
    #[error(
        "invalid problem: the reprojection error of point {point} in camera {camera} is not \
         finite at the initial values (a non-finite or huge camera parameter, point or \
         observation)"
    )]
    NonFiniteResidual { camera: usize, point: usize },
    /// The cost at the initial values is not finite although every
    /// residual is (their sum, or the robust loss of one, overflows).
    #[error("invalid problem: the cost at the initial values is not finite (it overflows)")]
    NonFiniteCost,
    /// Nothing to solve: no observations, or every parameter held constant.
    #[error(
        "invalid problem: nothing to solve ({observations} observations, {unknowns} free \
         parameters)"
    )]
    NothingToSolve {
        observations: usize,
        unknowns: usize,
    },
    /// A camera model name that COLMAP does not have.
    #[error("camera model {name:?} is not a COLMAP camera model (expected one of {known})")]
    UnknownCameraModel { name: String, known: String },
    /// A camera with free parameters and no observation.
    #[error(
        "invalid problem: camera {camera} has no observations, so its parameters are \
         undetermined (hold them constant or remove the camera)"
    )]
    UnobservedCamera { camera: usize },
    /// A free point seen fewer than twice: its depth is undetermined.
    #[error(
        "invalid problem: point {point} is observed {observations} time(s): its depth is \
         undetermined (hold it constant or remove it)"
    )]
    UnderdeterminedPoint { point: usize, observations: usize },
    /// The projection matrix of a frame (0-based) cannot be decomposed into
    /// the camera's K, R, t.
    #[error("invalid problem: projection matrix of frame {}: {reason}", .frame + 1)]
    Projection {
        frame: usize,
        reason: ProjectionFailure,
    },
    /// No gauge of Eq. 27 can be applied.
    #[error("invalid problem: gauge: {0}")]
    Gauge(GaugeFailure),
    /// The dense reduced camera system would not fit the memory lieba
    /// allows it.
    #[error(
        "invalid problem: {cameras} cameras: the dense reduced camera system would need \
         {gib:.1} GiB (at most {max_gib:.0} GiB); use the sparse or iterative linear solver"
    )]
    DenseTooLarge {
        cameras: usize,
        gib: f64,
        max_gib: f64,
    },
    /// The covariance cannot be computed (which parameters, and why).
    #[error("covariance: {0}")]
    Covariance(String),
    /// A distributed solve: a shard's or the transport's failure.
    #[error("distributed solve: {0}")]
    Distributed(String),
    /// The worker threads could not be started.
    #[error("cannot start {threads} thread{}: {message}", if *threads == 1 { "" } else { "s" })]
    Threads { threads: usize, message: String },
    /// Two views (`paper::two_view`) do not determine the fundamental
    /// matrix, the relative pose or the optimal F.
    #[error("invalid problem: two views: {0}")]
    TwoView(TwoViewFailure),
    /// The fundamental matrix does not give a focal length (Bougnoux's
    /// formula, `paper::two_view::focal_lengths`); the two-view pipeline
    /// falls back to a guess.
    #[error("{0}")]
    Focal(FocalFailure),
}

impl Error {
    pub(crate) fn parse(path: &std::path::Path, at: Location, message: impl Into<String>) -> Self {
        Error::Parse {
            path: path.to_path_buf(),
            at,
            message: message.into(),
        }
    }

    /// A [`Error::Parse`] at `at` in a file that the caller names later
    /// with [`Error::in_file`] (for readers that see only bytes).
    pub(crate) fn at(at: Location, message: impl Into<String>) -> Self {
        Error::Parse {
            path: PathBuf::new(),
            at,
            message: message.into(),
        }
    }

    /// Names the file of a [`Error::Parse`]; any other error is returned
    /// unchanged.
    pub(crate) fn in_file(self, path: &std::path::Path) -> Self {
        match self {
            Error::Parse { at, message, .. } => Error::Parse {
                path: path.to_path_buf(),
                at,
                message,
            },
            other => other,
        }
    }

    /// Puts `prefix: ` before the message of a [`Error::Parse`] (where in
    /// the file's structure it happened, e.g. `in cell 3`); any other error
    /// is returned unchanged.
    pub(crate) fn prefixed(self, prefix: impl std::fmt::Display) -> Self {
        match self {
            Error::Parse { path, at, message } => Error::Parse {
                path,
                at,
                message: format!("{prefix}: {message}"),
            },
            other => other,
        }
    }

    pub(crate) fn option(
        name: &'static str,
        value: impl ToString,
        expected: impl Into<String>,
    ) -> Self {
        Error::Option {
            name,
            value: value.to_string(),
            expected: expected.into(),
        }
    }

    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        Error::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

pub type Result<T> = std::result::Result<T, Error>;

/// Why two views do not determine an answer ([`Error::TwoView`]).
/// Correspondences are numbered from 0.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TwoViewFailure {
    /// Fewer than the 8 correspondences the eight-point method needs.
    #[error("{count} correspondences were given, but the fundamental matrix needs at least 8")]
    TooFew { count: usize },
    /// A correspondence has a NaN or infinite coordinate.
    #[error("correspondence {index} has a coordinate that is not a finite number")]
    NonFinite { index: usize },
    /// Correspondences `first` < `second` are identical in both images.
    #[error(
        "correspondences {first} and {second} are the same pair of pixels; remove the duplicate"
    )]
    Repeated { first: usize, second: usize },
    /// The data do not determine the answer.
    #[error("degenerate configuration: {0}")]
    Degenerate(Degeneracy),
}

/// Why the data do not determine the fundamental matrix, the pose or the
/// optimal F ([`TwoViewFailure::Degenerate`]). Cameras and images are
/// numbered 1 and 2.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Degeneracy {
    #[error("all points coincide in image {image}")]
    Coincident { image: u8 },
    #[error("the SVD of the eight-point system did not converge")]
    EightPointSvd,
    #[error("the eight-point system is zero or not finite")]
    EightPointZero,
    /// σ8/σ1 of the normalised design matrix is at most `tolerance`: a
    /// plane under a homography, or a pure rotation.
    #[error(
        "the eight-point system has a null space of dimension above one \
         (σ8/σ1 = {ratio:.1e} ≤ {tolerance:.0e}): the points lie on a plane seen under a \
         homography, or the views differ by a pure rotation"
    )]
    NullSpace { ratio: f64, tolerance: f64 },
    #[error("the eight-point matrix has no singular value decomposition")]
    EightPointNotRankTwo,
    #[error("the fundamental matrix underflows or overflows in pixel coordinates")]
    PixelRange,
    #[error("the two images' coordinate ranges differ too much to share a scale")]
    ScalesApart,
    #[error("the Sampson error of the eight-point matrix is not finite")]
    SampsonNotFinite,
    #[error("the Sampson-optimal matrix has no singular value decomposition")]
    SampsonNotRankTwo,
    #[error("the focal length of camera {camera} must be finite and positive, got {focal}")]
    FocalLength { camera: u8, focal: f64 },
    #[error("the principal point of camera {camera} is not finite: {point:?}")]
    PrincipalPoint { camera: u8, point: [f64; 2] },
    #[error("the scale constant f0 must be finite and positive, got {f0}")]
    F0 { f0: f64 },
    #[error("no correspondences to decide which of the four poses is in front")]
    NoCorrespondences,
    #[error("the fundamental matrix is zero or not finite")]
    FundamentalZero,
    #[error("the essential matrix K′ᵀ F K is zero or not finite")]
    EssentialZero,
    #[error("the essential matrix has no singular value decomposition")]
    EssentialSvd,
    #[error("the essential matrix has rank below 2")]
    EssentialRank,
    #[error(
        "none of the four poses from the essential matrix has a point in front of both cameras"
    )]
    NoPoseInFront,
    /// Two of the four poses have the most points in front, `in_front`.
    #[error(
        "two of the four poses from the essential matrix put the same number of points \
         ({in_front}) in front of both cameras"
    )]
    PoseTie { in_front: usize },
}

/// A focal length the fundamental matrix does not give ([`Error::Focal`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FocalFailure {
    /// The right side of Bougnoux's formula (Eq. E8 of `paper::two_view`),
    /// f² for `camera` 1 or f′² for `camera` 2, is `square` ≤ 0: the focal
    /// length is imaginary (noise, or wrong principal points).
    #[error(
        "the focal length of camera {camera} is imaginary: its square from the \
         fundamental matrix is {square}, which is not positive"
    )]
    Imaginary { camera: u8, square: f64 },
    /// The formula's denominator vanishes (as a cosine, at most 1e-9) or its
    /// value is not finite: the optical axes meet (a known degeneracy of
    /// self-calibration from F; parallel axes meet at infinity), or F or a
    /// principal point is zero or not finite.
    #[error(
        "the fundamental matrix does not determine the focal length of camera {camera} \
         (the optical axes meet, or the matrix is zero or not finite)"
    )]
    Undetermined { camera: u8 },
}

impl From<TwoViewFailure> for Error {
    fn from(f: TwoViewFailure) -> Self {
        Error::TwoView(f)
    }
}

impl From<Degeneracy> for Error {
    fn from(d: Degeneracy) -> Self {
        Error::TwoView(TwoViewFailure::Degenerate(d))
    }
}

impl From<FocalFailure> for Error {
    fn from(f: FocalFailure) -> Self {
        Error::Focal(f)
    }
}
