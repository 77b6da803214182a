// bal_ceres.cc — a Ceres Solver peer for lieba on BAL (Bundle Adjustment in
// the Large) problems. Modelled on Ceres' examples/bundle_adjuster.cc,
// examples/simple_bundle_adjuster.cc and examples/snavely_reprojection_error.h.
//
// BAL file: header "nc np no"; no lines "cam pt x y"; 9*nc camera parameters
// (angle-axis r[3], translation t[3], f, k1, k2); 3*np point coordinates.
//
// Model (Ceres' SnavelyReprojectionError):
//   P = R(r) X + t;  p = -P.xy / P.z;  d = 1 + k1 |p|^2 + k2 |p|^4;
//   predicted = f d p;  residual = predicted - observed.
//
// Observations of points behind a camera (P.z >= 0 under the BAL convention,
// a camera looks down -z) are NOT removed by default: Ceres' example does not
// check for them and neither does this driver, so every observation in the
// file contributes a residual. --drop-behind-camera (off by default) skips
// them, evaluated at the initial parameters, to mimic lieba's reader; points
// left with no observation then simply get no residual block.
//
// Cost reported by Ceres is 0.5 * sum rho(|r_i|^2). The RESULT line also
// prints the sum of squared residuals (2*cost, px^2) when no loss is used.
//
// Usage: bal_ceres FILE [--linear-solver dense_schur|sparse_schur|iterative_schur]
//                       [--threads N] [--max-iterations N]
//                       [--loss none|huber:A|cauchy:A|soft_l1:A]
//                       [--drop-behind-camera] [--function-tolerance X]
// All other Solver::Options are Ceres' defaults (function_tolerance 1e-6
// unless --function-tolerance is given).

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "ceres/ceres.h"
#include "ceres/rotation.h"

namespace {

struct BALProblem {
  int num_cameras = 0, num_points = 0, num_observations = 0;
  std::vector<int> camera_index, point_index;
  std::vector<double> observations;  // 2 per observation
  std::vector<double> parameters;    // 9*nc cameras then 3*np points
  double* mutable_cameras() { return parameters.data(); }
  double* mutable_points() { return parameters.data() + 9 * num_cameras; }

  bool Load(const char* path) {
    FILE* f = std::fopen(path, "r");
    if (!f) { std::perror(path); return false; }
    if (std::fscanf(f, "%d %d %d", &num_cameras, &num_points, &num_observations) != 3) {
      std::fclose(f); return false;
    }
    camera_index.resize(num_observations);
    point_index.resize(num_observations);
    observations.resize(2 * num_observations);
    for (int i = 0; i < num_observations; ++i) {
      if (std::fscanf(f, "%d %d %lf %lf", &camera_index[i], &point_index[i],
                      &observations[2 * i], &observations[2 * i + 1]) != 4) {
        std::fclose(f); return false;
      }
    }
    parameters.resize(9 * num_cameras + 3 * num_points);
    for (auto& p : parameters) {
      if (std::fscanf(f, "%lf", &p) != 1) { std::fclose(f); return false; }
    }
    std::fclose(f);
    return true;
  }
};

// Ceres' examples/snavely_reprojection_error.h (SnavelyReprojectionError).
struct SnavelyReprojectionError {
  SnavelyReprojectionError(double observed_x, double observed_y)
      : observed_x(observed_x), observed_y(observed_y) {}

  template <typename T>
  bool operator()(const T* const camera, const T* const point, T* residuals) const {
    T p[3];
    ceres::AngleAxisRotatePoint(camera, point, p);
    p[0] += camera[3]; p[1] += camera[4]; p[2] += camera[5];
    const T xp = -p[0] / p[2];
    const T yp = -p[1] / p[2];
    const T& l1 = camera[7];
    const T& l2 = camera[8];
    const T r2 = xp * xp + yp * yp;
    const T distortion = 1.0 + r2 * (l1 + l2 * r2);
    const T& focal = camera[6];
    residuals[0] = focal * distortion * xp - observed_x;
    residuals[1] = focal * distortion * yp - observed_y;
    return true;
  }

  static ceres::CostFunction* Create(double x, double y) {
    return new ceres::AutoDiffCostFunction<SnavelyReprojectionError, 2, 9, 3>(
        new SnavelyReprojectionError(x, y));
  }
  double observed_x, observed_y;
};

class PrintIteration : public ceres::IterationCallback {
 public:
  ceres::CallbackReturnType operator()(const ceres::IterationSummary& s) override {
    std::printf("ITER %d cost=%.10e cumulative_time=%.6f\n", s.iteration, s.cost,
                s.cumulative_time_in_seconds);
    std::fflush(stdout);
    return ceres::SOLVER_CONTINUE;
  }
};

ceres::LossFunction* MakeLoss(const std::string& spec) {
  if (spec.empty() || spec == "none") return nullptr;
  const auto colon = spec.find(':');
  if (colon == std::string::npos) {
    std::fprintf(stderr, "bad --loss %s (want huber:A|cauchy:A|soft_l1:A)\n", spec.c_str());
    std::exit(2);
  }
  const std::string kind = spec.substr(0, colon);
  const double a = std::atof(spec.c_str() + colon + 1);
  if (kind == "huber") return new ceres::HuberLoss(a);
  if (kind == "cauchy") return new ceres::CauchyLoss(a);
  if (kind == "soft_l1") return new ceres::SoftLOneLoss(a);
  std::fprintf(stderr, "unknown loss %s\n", kind.c_str());
  std::exit(2);
}

}  // namespace

int main(int argc, char** argv) {
  google::InitGoogleLogging(argv[0]);
  std::string file, solver = "sparse_schur", loss;
  int threads = 1, max_iterations = 50;
  bool drop_behind = false;
  double function_tolerance = -1;  // < 0: Ceres' default
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) { std::fprintf(stderr, "%s needs a value\n", a.c_str()); std::exit(2); }
      return argv[++i];
    };
    if (a == "--linear-solver") solver = next();
    else if (a == "--threads") threads = std::atoi(next().c_str());
    else if (a == "--max-iterations") max_iterations = std::atoi(next().c_str());
    else if (a == "--loss") loss = next();
    else if (a == "--drop-behind-camera") drop_behind = true;
    else if (a == "--function-tolerance") function_tolerance = std::atof(next().c_str());
    else if (!a.empty() && a[0] == '-') { std::fprintf(stderr, "unknown option %s\n", a.c_str()); return 2; }
    else file = a;
  }
  if (file.empty()) {
    std::fprintf(stderr, "usage: %s FILE [--linear-solver dense_schur|sparse_schur|iterative_schur] "
                         "[--threads N] [--max-iterations N] [--loss huber:A|cauchy:A|soft_l1:A]\n", argv[0]);
    return 2;
  }

  BALProblem bal;
  if (!bal.Load(file.c_str())) { std::fprintf(stderr, "failed to read %s\n", file.c_str()); return 1; }
  std::printf("PROBLEM %s cameras=%d points=%d observations=%d ceres=%s\n", file.c_str(),
              bal.num_cameras, bal.num_points, bal.num_observations, CERES_VERSION_STRING);

  ceres::Problem problem;
  ceres::LossFunction* loss_function = MakeLoss(loss);  // shared; Problem owns it
  double* cameras = bal.mutable_cameras();
  double* points = bal.mutable_points();
  int dropped = 0;
  for (int i = 0; i < bal.num_observations; ++i) {
    if (drop_behind) {
      const double* cam = cameras + 9 * bal.camera_index[i];
      double P[3];
      ceres::AngleAxisRotatePoint(cam, points + 3 * bal.point_index[i], P);
      if (P[2] + cam[5] >= 0.0) { ++dropped; continue; }
    }
    problem.AddResidualBlock(
        SnavelyReprojectionError::Create(bal.observations[2 * i], bal.observations[2 * i + 1]),
        loss_function, cameras + 9 * bal.camera_index[i], points + 3 * bal.point_index[i]);
  }

  if (drop_behind) std::printf("DROPPED %d observations behind their camera\n", dropped);

  ceres::Solver::Options options;
  if (function_tolerance >= 0) options.function_tolerance = function_tolerance;
  if (solver == "dense_schur") options.linear_solver_type = ceres::DENSE_SCHUR;
  else if (solver == "sparse_schur") options.linear_solver_type = ceres::SPARSE_SCHUR;
  else if (solver == "iterative_schur") {
    options.linear_solver_type = ceres::ITERATIVE_SCHUR;
    options.preconditioner_type = ceres::SCHUR_JACOBI;
  } else { std::fprintf(stderr, "unknown --linear-solver %s\n", solver.c_str()); return 2; }
  options.num_threads = threads;
  options.max_num_iterations = max_iterations;
  options.minimizer_progress_to_stdout = false;

  // Points in elimination group 0, cameras in group 1.
  auto* ordering = new ceres::ParameterBlockOrdering;
  for (int j = 0; j < bal.num_points; ++j) {
    if (problem.HasParameterBlock(points + 3 * j)) ordering->AddElementToGroup(points + 3 * j, 0);
  }
  for (int c = 0; c < bal.num_cameras; ++c) ordering->AddElementToGroup(cameras + 9 * c, 1);
  options.linear_solver_ordering.reset(ordering);

  PrintIteration callback;
  options.callbacks.push_back(&callback);

  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  std::cout << summary.FullReport() << "\n";
  std::printf("RESULT initial_cost=%.10e final_cost=%.10e initial_sumsq_px2=%.10e "
              "final_sumsq_px2=%.10e iterations=%d successful=%d "
              "total_seconds=%.6f minimizer_seconds=%.6f preprocessor_seconds=%.6f "
              "termination=%s\n",
              summary.initial_cost, summary.final_cost, 2 * summary.initial_cost,
              2 * summary.final_cost, static_cast<int>(summary.iterations.size()) - 1,
              summary.num_successful_steps, summary.total_time_in_seconds,
              summary.minimizer_time_in_seconds, summary.preprocessor_time_in_seconds,
              ceres::TerminationTypeToString(summary.termination_type));
  return summary.IsSolutionUsable() ? 0 : 1;
}
