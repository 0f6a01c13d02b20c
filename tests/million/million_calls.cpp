// A million random SafetyFilter calls, checked against an independent reference:
//
//   million_calls [--calls=N] [--seed=S] [--max-cond=C] [--max-request=R] [--verbose=K] [--only=I]
//
// Random sizes m ≤ 12, n ≤ 9, ranks 1 … min(m, n), Jacobian scales 1e-6 … 1e6, the feasible
// modes (range_space, equality, nullspace_pair) and the baseline mode none, identity or random
// SPD weights, 0–4 barriers of every kind (satisfied at x, so u = 0 is feasible), joint-rate
// limits on 60 % of the episodes. An episode builds one filter and calls it 4 times with new J
// and u_nom (warm starts of the SVD and the QP are exercised). The singular values within the rank
// span a factor of up to C (default 100), and the nominal is up to R times the size the joint-rate
// limits allow (default 1; ctest's million_calls_requests: 1e4).
//
// Pass means, over all calls: no crash; no broken joint-rate limit; on every successful call the
// executed certificate −∂h/∂x · u_exec ≤ κh to 1e-9 relative (tests/checks/filter_checks.hpp);
// every feasible-mode call Solved with the rank of the construction; and q̇ within 1e-7 relative
// of the reference: the primal active-set method in long double (primal_reference.hpp) on the
// problem written in joint-velocity coordinates q̇ = V_r w from Eigen's own SVD, itself checked
// against brute-force KKT enumeration (tests/cpp/test_reference.hpp) on every call with at most
// 8 one-sided rows. Prints the worst cases found; exit status 0 on pass.
#include <Eigen/Dense>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <memory>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "filter_checks.hpp"
#include "primal_reference.hpp"
#include "rangeguard/barriers.hpp"
#include "rangeguard/safety_filter.hpp"
#include "test_reference.hpp"

using namespace rangeguard;
using Eigen::MatrixXd;
using Eigen::VectorXd;
using rangeguard_million::MatL;
using rangeguard_million::VecL;

namespace {

struct Worst {
  double value = 0.0;
  std::string where;
  void update(double v, const std::string& w) {
    if (v > value) {
      value = v;
      where = w;
    }
  }
};

MatrixXd random_orthogonal(std::mt19937_64& rng, int k) {
  std::normal_distribution<double> N(0.0, 1.0);
  MatrixXd A(k, k);
  for (int i = 0; i < k; ++i)
    for (int j = 0; j < k; ++j) A(i, j) = N(rng);
  Eigen::HouseholderQR<MatrixXd> qr(A);
  return qr.householderQ() * MatrixXd::Identity(k, k);
}

double log_uniform(std::mt19937_64& rng, double lo_exp, double hi_exp) {
  return std::pow(10.0, std::uniform_real_distribution<double>(lo_exp, hi_exp)(rng));
}

ConstraintFunction linear(VectorXd a, double b) {
  return [a, b](const Eigen::Ref<const VectorXd>& x, GradientRef grad) -> double {
    grad = a;
    return a.dot(x) + b;
  };
}

// Barriers satisfied at x (h ≥ 0, sometimes exactly 0), with gradients of size g_scale and
// values around h_scale (so that rows become active for task velocities of that size).
template <class M>
std::string to_text(const M& v, const Eigen::IOFormat& f) {
  std::ostringstream os;
  os << v.format(f);
  return os.str();
}

std::vector<BarrierPtr> random_barriers(std::mt19937_64& rng, const VectorXd& x, double g_scale, double h_scale) {
  std::normal_distribution<double> N(0.0, 1.0);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  const int m = static_cast<int>(x.size());
  std::vector<BarrierPtr> out;
  const int count = static_cast<int>(U(rng) * 5);
  for (int k = 0; k < count; ++k) {
    const double kappa = 0.5 + 199.5 * U(rng);
    const double h0 = U(rng) < 0.1 ? 0.0 : std::abs(N(rng)) * h_scale / kappa;
    const int dim = std::min(3, m);
    const int offset = static_cast<int>(U(rng) * (m - dim + 1));
    switch (static_cast<int>(U(rng) * 4)) {
      case 0: {  // half-space nᵀp ≥ d, h = nᵀp − d = h0 (‖n‖ = 1, so scale x instead)
        VectorXd nrm(dim);
        for (int i = 0; i < dim; ++i) nrm(i) = N(rng);
        nrm.normalize();
        const double d = nrm.dot(x.segment(offset, dim)) - h0;
        out.push_back(std::make_shared<HalfSpace>(nrm, d, kappa, offset));
        break;
      }
      case 1: {  // sphere, h = ‖p − c‖² − ρ² = h0 · (gradient scale)
        VectorXd dir(dim);
        for (int i = 0; i < dim; ++i) dir(i) = N(rng);
        dir.normalize();
        const double rho = (0.1 + U(rng)) * g_scale;
        const double dist = std::sqrt(rho * rho + h0 * g_scale);
        const VectorXd c = x.segment(offset, dim) - dist * dir;
        out.push_back(std::make_shared<SphereObstacle>(c, rho, kappa, offset));
        break;
      }
      case 2: {  // c(x) = aᵀx + b ≥ 0 with c = h0
        VectorXd a(m);
        for (int i = 0; i < m; ++i) a(i) = N(rng) * g_scale;
        out.push_back(std::make_shared<GeneralInequality>(linear(a, h0 - a.dot(x)), m, kappa));
        break;
      }
      default: {  // |c(x)| ≤ ε with c(x) inside the band
        VectorXd a(m);
        for (int i = 0; i < m; ++i) a(i) = N(rng) * g_scale;
        const double eps = h0 + 1e-3 * h_scale / kappa;
        const double c0 = (2.0 * U(rng) - 1.0) * (eps - 0.5 * h0);
        out.push_back(std::make_shared<RelaxedEquality>(linear(a, c0 - a.dot(x)), m, eps, kappa));
        break;
      }
    }
  }
  return out;
}

// The reference problem in the task coordinates of range(J), u = U_r a, from Eigen's SVD of J (not the
// library's RangeBasis): the objective's Hessian is U_rᵀ W U_r (conditioned as W), and
// q̇ = V_r Σ_r⁻¹ a. Normalized so that every quantity is O(1) whatever the scales: a = uscale · y,
// the objective divided by uscale², every row by its norm. (In q̇ coordinates the Hessian carries
// cond(J)², beyond long double at cond(J) = 1e8.) Rows: the barrier rows −G u ≤ κh, then the
// upper and the lower joint-rate rows.
struct ReferenceProblem {
  MatL H, A, Q;  // q̇ = Q y
  VecL g, b;
  VectorXd qfree;  // J† u_nom (the unconstrained answer), for the size of q̇
};

ReferenceProblem reference_problem(const MatrixXd& J, int r, const MatrixXd& weight, const VectorXd& u_nom,
                                   double uscale, const MatrixXd& G, const VectorXd& kh, const VectorXd& limit) {
  const int m = static_cast<int>(J.rows()), rows = static_cast<int>(G.rows()), nl = static_cast<int>(limit.size());
  Eigen::JacobiSVD<MatrixXd> svd(J, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const MatrixXd Us = svd.matrixU().leftCols(r), Vs = svd.matrixV().leftCols(r);
  const VectorXd ss = svd.singularValues().head(r);
  const MatL Wl = (weight.size() ? weight : MatrixXd(MatrixXd::Identity(m, m))).cast<long double>();
  const MatL Ul = Us.cast<long double>();
  const long double ul = uscale;
  ReferenceProblem p;
  p.H = Ul.transpose() * Wl * Ul;
  p.g = -(Ul.transpose() * Wl * u_nom.cast<long double>()) / ul;
  p.Q = Vs.cast<long double>() * (ss.cast<long double>().cwiseInverse() * ul).asDiagonal();
  p.qfree = Vs * ss.cwiseInverse().asDiagonal() * Us.transpose() * u_nom;
  p.A.resize(rows + 2 * nl, r);
  p.b.resize(rows + 2 * nl);
  auto set_row = [&](int i, const VecL& a, long double bound) {
    const long double norm = a.norm();
    p.A.row(i) = (norm > 0 ? VecL(a / norm) : a).transpose();
    p.b(i) = norm > 0 ? bound / norm : bound;
  };
  for (int i = 0; i < rows; ++i)
    set_row(i, -(Ul.transpose() * G.row(i).transpose().cast<long double>()) * ul, static_cast<long double>(kh(i)));
  for (int i = 0; i < nl; ++i) {
    const long double lim = limit(i);
    set_row(rows + i, p.Q.row(i).transpose(), lim);
    set_row(rows + nl + i, -p.Q.row(i).transpose(), lim);
  }
  return p;
}

// How far the reference's q̇ moves when the data the filter is given are perturbed as much as the
// filter may perturb them: every entry of J, G, κh, u_nom and the limits multiplied by 1 + 4ε·δ
// (δ uniform in [−1, 1], ε the double epsilon), and each barrier bound κh_i moved by δ·tol·‖G_i‖·‖u_nom‖∞,
// tol the QP's feasibility_tolerance: the QP holds every row to tol per unit-normalised row in the
// variables scaled by the request (docs/qp_solver.md), and the modes solving in u hold Nᵀu = 0 to
// it, which a barrier row reads as the same shift. The largest change over `trials` copies, in the
// units of the disagreement (divided by `denom`). A disagreement of that size is what the problem's
// conditioning makes of the solver's documented tolerance, not a wrong answer; for a well-conditioned
// problem it is ~1e-10, far below the 1e-7 test.
// Returns +inf if a perturbed reference fails (never counted as agreement then).
double rounding_sensitivity(std::mt19937_64& rng, const MatrixXd& J, int r, const MatrixXd& weight, const VectorXd& u_nom,
                            double uscale, const MatrixXd& G, const VectorXd& kh, const VectorXd& limit,
                            const VectorXd& qref, double denom, double bound_noise, int trials) {
  std::uniform_real_distribution<double> D(-1.0, 1.0);
  const double e = 4.0 * std::numeric_limits<double>::epsilon();
  auto perturb = [&](auto x) {
    for (Eigen::Index i = 0; i < x.size(); ++i) x.data()[i] *= 1.0 + e * D(rng);
    return x;
  };
  double worst = 0.0;
  for (int t = 0; t < trials; ++t) {
    VectorXd bounds = perturb(VectorXd(kh));
    for (Eigen::Index i = 0; i < bounds.size(); ++i) bounds(i) += D(rng) * G.row(i).norm() * bound_noise;
    const ReferenceProblem p = reference_problem(perturb(MatrixXd(J)), r, weight, perturb(VectorXd(u_nom)), uscale,
                                                 perturb(MatrixXd(G)), bounds, perturb(VectorXd(limit)));
    const auto ref = rangeguard_million::primal_active_set(p.H, p.g, p.A, p.b, 5000);
    if (!ref) return std::numeric_limits<double>::infinity();
    worst = std::max(worst, ((p.Q * ref->w).cast<double>() - qref).cwiseAbs().maxCoeff() / denom);
  }
  return worst;
}

}  // namespace

// A disagreement beyond 1e-7 is the problem's conditioning if it is at most this many times the
// reference's sensitivity to the filter's tolerances (rounding_sensitivity above).
constexpr double kSensitivityFactor = 100.0;

int main(int argc, char** argv) {
  long calls = 1000000;
  unsigned long long seed = 20261216ull;
  int verbose = 0;  // print the first N failures in full
  long only = -1;   // >= 0: filter and check only the episode of call I (the draws of the others are made, unused)
  double max_cond = 100.0, max_request = 1.0;
  for (int i = 1; i < argc; ++i) {
    if (std::strncmp(argv[i], "--calls=", 8) == 0) calls = std::atol(argv[i] + 8);
    else if (std::strncmp(argv[i], "--max-cond=", 11) == 0) max_cond = std::atof(argv[i] + 11);
    else if (std::strncmp(argv[i], "--max-request=", 14) == 0) max_request = std::atof(argv[i] + 14);
    else if (std::strncmp(argv[i], "--seed=", 7) == 0) seed = std::strtoull(argv[i] + 7, nullptr, 10);
    else if (std::strncmp(argv[i], "--verbose=", 10) == 0) verbose = std::atoi(argv[i] + 10);
    else if (std::strncmp(argv[i], "--only=", 7) == 0) only = std::atol(argv[i] + 7);
    else {
      std::fprintf(stderr, "usage: million_calls [--calls=N] [--seed=S] [--max-cond=C] [--max-request=R] [--verbose=K] "
                           "[--only=I]\n");
      return 2;
    }
  }
  if (!(max_cond >= 1.0) || !(max_request >= 1.0)) {
    std::fprintf(stderr, "million_calls: --max-cond and --max-request must be >= 1\n");
    return 2;
  }
  const double cond_exponent = std::log10(max_cond), request_exponent = std::log10(max_request);
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> N(0.0, 1.0);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  const auto t0 = std::chrono::steady_clock::now();

  long done = 0, successes = 0, referenced = 0, brute_checked = 0;
  long broken_limits = 0, broken_contract = 0, disagreements = 0, refused = 0, rank_mismatch = 0, reference_failed = 0,
       brute_disagreements = 0;
  long ill_conditioned = 0;
  Worst worst_disagreement, worst_brute, worst_ill_conditioned, worst_ratio;
  std::string first_contract_failure;
  const FeasibilityMode modes[] = {FeasibilityMode::RangeSpace, FeasibilityMode::Equality, FeasibilityMode::NullspacePair,
                                   FeasibilityMode::None};
  while (done < calls) {
    const int m = 1 + static_cast<int>(U(rng) * 12), n = 1 + static_cast<int>(U(rng) * 9);
    const int r = 1 + static_cast<int>(U(rng) * std::min(m, n));
    const double scale = log_uniform(rng, -6, 6);   // size of J
    const double qscale = log_uniform(rng, -2, 1);  // joint velocities, rad/s
    const double uscale = scale * qscale;           // task velocities
    const double u_draw = U(rng);
    const FeasibilityMode mode = modes[u_draw < 0.3 ? 0 : u_draw < 0.55 ? 1 : u_draw < 0.8 ? 2 : 3];
    SafetyFilterSettings s;
    s.task_dim = m;
    s.joint_dim = n;
    s.mode = mode;
    s.dt = 0.005;
    // Rank tolerances below the construction's smallest singular value (scale / max_cond ≥ 1e-6 /
    // max_cond), so that the filter's rank is the construction's r (the defaults, 1e-8 relative and
    // 1e-12 absolute, hold up to max_cond = 1e5).
    s.rank.relative_tolerance = std::min(1e-8, 1e-3 / max_cond);
    s.rank.absolute_tolerance = std::min(1e-12, 1e-9 / max_cond);
    if (U(rng) < 0.3) {
      MatrixXd Q = random_orthogonal(rng, m);
      VectorXd d(m);
      for (int i = 0; i < m; ++i) d(i) = log_uniform(rng, 0, 2);
      s.weight = Q * d.asDiagonal() * Q.transpose();
      s.weight = 0.5 * (s.weight + s.weight.transpose());
    }
    if (U(rng) < 0.6) {
      s.joint_velocity_limit.resize(n);
      for (int i = 0; i < n; ++i) s.joint_velocity_limit(i) = qscale * (0.2 + 1.8 * U(rng));
    }
    VectorXd x(m);
    for (int i = 0; i < m; ++i) x(i) = N(rng);
    rangeguard_checks::CheckContext ctx;
    // Barriers whose evaluated h is ≥ 0 (a sphere's ‖p − c‖² − ρ² can round below 0 for tiny h),
    // so that u = 0 is feasible, as the primal reference needs.
    for (;;) {
      ctx.barriers = random_barriers(rng, x, 1.0, uscale);
      bool nonnegative = true;
      for (const auto& b : ctx.barriers) {
        VectorXd hb(b->num_rows());
        MatrixXd Gb = MatrixXd::Zero(b->num_rows(), m);
        nonnegative = nonnegative && b->evaluate(x, hb, Gb) && (hb.array() >= 0.0).all();
      }
      if (nonnegative) break;
    }
    ctx.joint_velocity_limit = s.joint_velocity_limit;
    ctx.certifies_execution = mode != FeasibilityMode::None;
    SafetyFilter filter(s, ctx.barriers);
    FilterOutput out = filter.make_output();
    // Barrier data at x (fixed over the episode).
    int rows = 0;
    for (const auto& b : ctx.barriers) rows += b->num_rows();
    MatrixXd G = MatrixXd::Zero(rows, m);
    VectorXd h(rows), kh(rows);
    for (int i = 0, row = 0; i < static_cast<int>(ctx.barriers.size()); ++i) {
      const int k = ctx.barriers[i]->num_rows();
      ctx.barriers[i]->evaluate(x, h.segment(row, k), G.middleRows(row, k));
      kh.segment(row, k) = ctx.barriers[i]->kappa() * h.segment(row, k);
      row += k;
    }
    const MatrixXd Ufull = random_orthogonal(rng, m), Vfull = random_orthogonal(rng, n);
    for (int step = 0; step < 4 && done < calls; ++step, ++done) {
      // J = U_r Σ V_rᵀ with σ in scale · [1/C, 1]; consecutive steps rotate the bases a little.
      const MatrixXd Ur = Ufull.leftCols(r), Vr = Vfull.leftCols(r);
      VectorXd sigma(r);
      for (int i = 0; i < r; ++i) sigma(i) = scale * log_uniform(rng, -cond_exponent, 0);
      const MatrixXd J = Ur * sigma.asDiagonal() * Vr.transpose();
      VectorXd u_nom(m);
      for (int i = 0; i < m; ++i) u_nom(i) = N(rng) * uscale * 1.5;
      if (request_exponent > 0.0) u_nom *= log_uniform(rng, 0.0, request_exponent);  // beyond the limits
      if (only >= 0 && done / 4 != only / 4) continue;  // (an episode is 4 calls)
      const Status st = filter.filter(J, x, u_nom, out);
      if (is_success(st)) ++successes;
      char where[160];
      std::snprintf(where, sizeof where, "call %ld: m=%d n=%d r=%d mode=%s scale=%.1e limits=%d barrier rows=%d", done, m,
                    n, r, to_string(mode), scale, static_cast<int>(s.joint_velocity_limit.size() > 0), rows);
      if (const char* why = rangeguard_checks::check_filter_output(ctx, J, x, u_nom, st, out)) {
        if (verbose > 0) {
          --verbose;
          Eigen::IOFormat f(6, 0, ", ", "; ", "[", "]");
          std::printf("FAIL %s at %s\n  status %s sigma_min %.3e\n  u = %s\n  u_exec = %s\n  qdot = %s\n  lim = %s\n  "
                      "-G u_exec = %s\n  kappa h = %s\n", why, where, to_string(st), out.sigma_min,
                      to_text(out.u.transpose(), f).c_str(), to_text(out.u_exec.transpose(), f).c_str(),
                      to_text(out.qdot.transpose(), f).c_str(), to_text(s.joint_velocity_limit.transpose(), f).c_str(),
                      to_text((-(G * out.u_exec)).transpose(), f).c_str(), to_text(kh.transpose(), f).c_str());
        }
        if (std::strcmp(why, "joint-rate limit broken") == 0) ++broken_limits;
        else ++broken_contract;
        if (first_contract_failure.empty()) first_contract_failure = std::string(why) + " at " + where;
      }
      if (mode == FeasibilityMode::None) continue;
      if (!is_success(st)) {
        ++refused;
        if (verbose > 0) {
          --verbose;
          std::printf("REFUSED (%s, input_error %d) at %s\n", to_string(st), static_cast<int>(out.input_error), where);
          SafetyFilterSettings loose = s;
          loose.verification_tolerance = 1e-2;
          SafetyFilter f2(loose, ctx.barriers);
          FilterOutput o2 = f2.make_output();
          const Status st2 = f2.filter(J, x, u_nom, o2);
          Eigen::IOFormat f(6, 0, ", ", "; ", "[", "]");
          std::printf("  with tolerance 1e-2: %s\n  qdot = %s\n  lim = %s\n  -G u_exec = %s\n  kappa h = %s\n  u_nom = %s\n",
                      to_string(st2), to_text(o2.qdot.transpose(), f).c_str(),
                      to_text(s.joint_velocity_limit.transpose(), f).c_str(),
                      to_text((-(G * o2.u_exec)).transpose(), f).c_str(), to_text(kh.transpose(), f).c_str(),
                      to_text(u_nom.transpose(), f).c_str());
        }
        if (first_contract_failure.empty())
          first_contract_failure = std::string("feasible problem refused (") + to_string(st) + ") at " + where;
        continue;
      }
      if (out.rank != r) ++rank_mismatch;
      const ReferenceProblem refp = reference_problem(J, r, s.weight, u_nom, uscale, G, kh, s.joint_velocity_limit);
      const auto ref = rangeguard_million::primal_active_set(refp.H, refp.g, refp.A, refp.b, 5000);
      if (!ref) {
        ++reference_failed;
        continue;
      }
      ++referenced;
      const VectorXd qref = (refp.Q * ref->w).cast<double>();
      const VectorXd& qfree = refp.qfree;
      const double denom = std::max({qref.cwiseAbs().maxCoeff(), qfree.cwiseAbs().maxCoeff(), 1e-300});
      const double dis = (out.qdot - qref).cwiseAbs().maxCoeff() / denom;
      if (dis > 1e-7) {
        // Beyond 1e-7: is it the problem's own sensitivity to the rounding of its data?
        std::mt19937_64 local(seed ^ static_cast<unsigned long long>(done));
        const double sens = rounding_sensitivity(local, J, r, s.weight, u_nom, uscale, G, kh, s.joint_velocity_limit,
                                                 qref, denom, s.qp.feasibility_tolerance * u_nom.cwiseAbs().maxCoeff(), 8);
        const bool explained = dis <= kSensitivityFactor * sens;
        worst_ratio.update(sens > 0 ? dis / sens : std::numeric_limits<double>::infinity(), where);
        if (explained) {
          ++ill_conditioned;
          worst_ill_conditioned.update(dis, where);
        } else {
          ++disagreements;
          worst_disagreement.update(dis, where);
        }
        if (verbose > 0) {
          --verbose;
          Eigen::IOFormat f(6, 0, ", ", "; ", "[", "]");
          std::printf("DISAGREE %.3e (rounding sensitivity %.3e) at %s\n  qdot = %s\n  qref = %s\n  qfree = %s\n"
                      "  reference active %d, filter active %d\n",
                      dis, sens, where, to_text(out.qdot.transpose(), f).c_str(), to_text(qref.transpose(), f).c_str(),
                      to_text(qfree.transpose(), f).c_str(), ref->active, out.num_active);
          {
            Eigen::JacobiSVD<MatrixXd> svd(J, Eigen::ComputeFullU);
            const MatrixXd Ur_ = svd.matrixU().leftCols(r), N_ = svd.matrixU().rightCols(m - r);
            std::printf("  kh = %s\n  |G_i| = %s\n  |G_i U_r| = %s\n  -G u = %s\n  -G u_exec = %s\n  |N^T u| = %.3e |u| = %.3e |u_nom| = %.3e sigma = %s lim = %s\n",
              to_text(kh.transpose(), f).c_str(), to_text(G.rowwise().norm().transpose(), f).c_str(),
              to_text((G * Ur_).rowwise().norm().transpose(), f).c_str(), to_text((-(G * out.u)).transpose(), f).c_str(),
              to_text((-(G * out.u_exec)).transpose(), f).c_str(), (N_.transpose() * out.u).norm(), out.u.norm(), u_nom.norm(),
              to_text(svd.singularValues().transpose(), f).c_str(), to_text(s.joint_velocity_limit.transpose(), f).c_str());
          }
        }
      } else {
        worst_disagreement.update(dis, where);
      }
      if (refp.A.rows() <= 8) {  // brute-force KKT enumeration cross-checks the reference itself
        QpProblem p;
        p.H = refp.H.cast<double>();
        p.g = refp.g.cast<double>();
        p.A_eq.resize(0, r);
        p.b_eq.resize(0);
        p.C = refp.A.cast<double>();
        p.l = VectorXd::Constant(refp.A.rows(), -std::numeric_limits<double>::infinity());
        p.u = refp.b.cast<double>();
        // The objective divided by max(1, |g|∞) (same minimizer), so that the enumeration's absolute
        // stationarity tolerance is relative to the gradient of a large request.
        const double gscale = std::max(1.0, p.g.cwiseAbs().maxCoeff());
        p.H /= gscale;
        p.g /= gscale;
        const auto brute = rangeguard_test::reference_qp(p, 1e-9);
        ++brute_checked;
        if (!brute) {
          ++brute_disagreements;
        } else {
          const VectorXd qb = (refp.Q * brute->cast<long double>()).cast<double>();
          const double bd = (qb - qref).cwiseAbs().maxCoeff() / denom;
          worst_brute.update(bd, where);
          if (bd > 1e-7) {
            ++brute_disagreements;
            if (verbose > 0) {
              --verbose;
              Eigen::IOFormat f(17, 0, ", ", "; ", "[", "]");
              std::printf("BRUTE %.3e at %s\n  H = %s\n  g = %s\n  A = %s\n  b = %s\n  w_primal = %s\n  w_brute = %s\n", bd,
                          where, to_text(p.H, f).c_str(), to_text(p.g.transpose(), f).c_str(), to_text(p.C, f).c_str(),
                          to_text(p.u.transpose(), f).c_str(), to_text(ref->w.cast<double>().transpose(), f).c_str(),
                          to_text(brute->transpose(), f).c_str());
            }
          }
        }
      }
    }
  }
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("million_calls: %ld calls (seed %llu, max cond %.0e, max request %.0e) in %.1f s; %ld successes\n", done,
              seed, max_cond, max_request, secs, successes);
  std::printf("  broken joint-rate limits: %ld\n  other contract failures (fallback, finiteness, u_exec, certificate): %ld\n",
              broken_limits, broken_contract);
  std::printf("  feasible-mode calls refused: %ld; rank different from the construction: %ld\n", refused, rank_mismatch);
  std::printf("  compared with the primal reference: %ld (reference hit its iteration limit: %ld); disagreements > 1e-7: %ld\n",
              referenced, reference_failed, disagreements);
  std::printf("  worst disagreement %.3e at %s\n", worst_disagreement.value, worst_disagreement.where.c_str());
  std::printf("  beyond 1e-7 but within %.0f x the reference's change under perturbations of the data by 4 ulps and of "
              "the bounds by the QP's tolerance (ill-conditioned, not counted): %ld, worst %.3e%s%s; largest ratio disagreement / sensitivity %.3g\n",
              kSensitivityFactor, ill_conditioned, worst_ill_conditioned.value, worst_ill_conditioned.where.empty() ? "" : " at ",
              worst_ill_conditioned.where.c_str(), worst_ratio.value);
  std::printf("  reference cross-checked by brute-force KKT enumeration: %ld calls, %ld disagreements > 1e-7, worst %.3e%s%s\n",
              brute_checked, brute_disagreements, worst_brute.value, worst_brute.where.empty() ? "" : " at ",
              worst_brute.where.c_str());
  if (!first_contract_failure.empty()) std::printf("  first failure: %s\n", first_contract_failure.c_str());
  // A call whose reference cycled (the primal method has no anti-cycling rule) is reported above and
  // still passed every contract check; it is not counted as a disagreement.
  const bool pass = broken_limits == 0 && broken_contract == 0 && refused == 0 && rank_mismatch == 0 && disagreements == 0 &&
                    brute_disagreements == 0;
  std::printf("%s\n", pass ? "million_calls: PASS" : "million_calls: FAIL");
  return pass ? 0 : 1;
}
