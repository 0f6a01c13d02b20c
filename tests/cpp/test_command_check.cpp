// check_commands (rangeguard/command_check.hpp): hand-made streams with known violations, streams built at
// the Panda's limits, input errors, and seeded random streams against an independent reference.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <random>
#include <set>
#include <stdexcept>
#include <string>
#include <tuple>
#include <vector>

#include "rangeguard/command_check.hpp"
#include "test_support.hpp"

using Eigen::MatrixXd;
using Eigen::VectorXd;
using rangeguard::check_commands;
using rangeguard::CommandCheckResult;
using rangeguard::CommandCheckSettings;
using rangeguard::CommandLimitKind;
using rangeguard::CommandViolation;
using rangeguard::JointCommandLimits;

namespace {

const double kInf = std::numeric_limits<double>::infinity();

JointCommandLimits one_joint(double v, double a, double j) {
  JointCommandLimits l;
  l.velocity = VectorXd::Constant(1, v);
  l.acceleration = VectorXd::Constant(1, a);
  l.jerk = VectorXd::Constant(1, j);
  return l;
}

MatrixXd column(std::initializer_list<double> values) {
  MatrixXd m(static_cast<Eigen::Index>(values.size()), 1);
  Eigen::Index k = 0;
  for (double v : values) m(k++, 0) = v;
  return m;
}

using Key = std::tuple<std::int64_t, int, int>;  // sample, joint, kind
std::vector<Key> keys(const CommandCheckResult& r) {
  std::vector<Key> out;
  for (const CommandViolation& v : r.violations) out.emplace_back(v.sample, v.joint, static_cast<int>(v.kind));
  return out;
}

std::string error_of(const MatrixXd& qdot, double dt, const JointCommandLimits& l, const VectorXd& v0 = VectorXd(),
                     const CommandCheckSettings& s = {}) {
  try {
    check_commands(qdot, dt, l, v0, s);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

// The Panda's published limits (python/rangeguard/data/panda_joint_limits.yaml).
JointCommandLimits panda() {
  JointCommandLimits l;
  l.velocity.resize(7);
  l.acceleration.resize(7);
  l.jerk.resize(7);
  l.velocity << 2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61;
  l.acceleration << 15, 7.5, 10, 12.5, 15, 20, 20;
  l.jerk << 7500, 3750, 5000, 6250, 7500, 10000, 10000;
  return l;
}

// Per joint: jerk +J for r samples, 0 while the acceleration stays at A = r dt J, −J for 2r samples, 0, +J for r
// samples (the acceleration back to 0), integrated with the checker's own definitions (a_k = a_{k−1} + dt j_k,
// q̇_k = q̇_{k−1} + dt a_k), from rest: every jerk sample of the ramps and every acceleration sample of the
// plateaus is exactly at a limit.
MatrixXd jerk_limited_stream(const JointCommandLimits& l, double dt, int r, int hold) {
  const int n = static_cast<int>(l.jerk.size());
  std::vector<int> sign;
  for (int phase : {1, 0, -1, 0, 1}) {
    const int len = phase == 0 ? hold : (phase < 0 ? 2 * r : r);
    for (int i = 0; i < len; ++i) sign.push_back(phase);
  }
  MatrixXd q(static_cast<Eigen::Index>(sign.size()), n);
  for (int i = 0; i < n; ++i) {
    const double J = l.acceleration[i] / (r * dt);  // so that r dt J = A exactly at the plateau
    double a = 0.0, v = 0.0;
    for (std::size_t k = 0; k < sign.size(); ++k) {
      a += dt * J * sign[k];
      v += dt * a;
      q(static_cast<Eigen::Index>(k), i) = v;
    }
  }
  return q;
}

}  // namespace

TEST(CommandLimitKind, NamesRoundTrip) {
  std::set<std::string> names;
  for (CommandLimitKind k : rangeguard::kAllCommandLimitKinds) {
    const std::string name = rangeguard::to_string(k);
    EXPECT_TRUE(names.insert(name).second);
    EXPECT_EQ(rangeguard::command_limit_kind_from_string(name), k);
  }
  EXPECT_EQ(names, (std::set<std::string>{"velocity", "acceleration", "jerk"}));
  EXPECT_THROW(rangeguard::command_limit_kind_from_string("snap"), std::invalid_argument);
}

TEST(CheckCommands, ExactlyAtEveryLimitPasses) {
  // dt = 0.5 s and dyadic values: every difference is exact. v = [1 2 2 0], a = [2 2 0 −4], j = [4 0 −4 −8].
  const CommandCheckResult r = check_commands(column({1, 2, 2, 0}), 0.5, one_joint(2, 4, 8));
  EXPECT_TRUE(r.ok());
  EXPECT_EQ(r.samples, 4);
  EXPECT_EQ(r.joints, 1);
  EXPECT_TRUE(r.violations.empty());
  EXPECT_DOUBLE_EQ(r.max_ratio[0], 1.0);  // v = 2 at samples 1, 2: the first
  EXPECT_EQ(r.max_ratio_sample[0], 1);
  EXPECT_DOUBLE_EQ(r.max_ratio[1], 1.0);  // a = −4 at sample 3
  EXPECT_EQ(r.max_ratio_sample[1], 3);
  EXPECT_DOUBLE_EQ(r.max_ratio[2], 1.0);  // j = −8 at sample 3
  EXPECT_EQ(r.max_ratio_sample[2], 3);
  EXPECT_EQ(r.max_ratio_joint[2], 0);
}

TEST(CheckCommands, JustBeyondEachLimitFailsAtThatSampleAndKind) {
  // v = [1 2.5 2 0]: a = [2 3 −1 −4], j = [4 2 −8 −6] — the velocity at sample 1 is over, j_2 = −8 is at the limit.
  CommandCheckResult r = check_commands(column({1, 2.5, 2, 0}), 0.5, one_joint(2, 4, 8));
  ASSERT_EQ(r.violations.size(), 1u);
  EXPECT_EQ(keys(r), (std::vector<Key>{{1, 0, 0}}));
  EXPECT_EQ(r.violations[0].value, 2.5);
  EXPECT_EQ(r.violations[0].limit, 2.0);
  EXPECT_EQ(r.count(CommandLimitKind::Velocity), 1);
  EXPECT_EQ(r.count(CommandLimitKind::Acceleration), 0);
  EXPECT_EQ(r.count(CommandLimitKind::Jerk), 0);
  EXPECT_DOUBLE_EQ(r.max_ratio[0], 1.25);

  // A relative excess of 2e-9 fails, 0.5e-9 passes (tolerance 1e-9), and fails without tolerance.
  const double over = 2.0 * (1.0 + 2e-9), within = 2.0 * (1.0 + 0.5e-9);
  r = check_commands(column({1, over, over, 0}), 0.5, one_joint(over, 4 * over, 8 * over));
  EXPECT_TRUE(r.ok());
  r = check_commands(column({1, over, over}), 0.5, one_joint(2, kInf, kInf));
  EXPECT_EQ(keys(r), (std::vector<Key>{{1, 0, 0}, {2, 0, 0}}));
  r = check_commands(column({1, within, within}), 0.5, one_joint(2, kInf, kInf));
  EXPECT_TRUE(r.ok());
  CommandCheckSettings exact;
  exact.relative_tolerance = 0.0;
  r = check_commands(column({1, within, within}), 0.5, one_joint(2, kInf, kInf), VectorXd(), exact);
  EXPECT_EQ(r.count(CommandLimitKind::Velocity), 2);

  // Acceleration −4.5 at sample 3 (v 2 → −0.25), and with it jerk −9.
  r = check_commands(column({1, 2, 2, -0.25}), 0.5, one_joint(2, 4, 8));
  EXPECT_EQ(keys(r), (std::vector<Key>{{3, 0, 1}, {3, 0, 2}}));
  EXPECT_EQ(r.violations[0].value, -4.5);
  EXPECT_EQ(r.violations[1].value, -9.0);
  EXPECT_EQ(r.violations[1].limit, 8.0);
}

TEST(CheckCommands, TheFirstSampleStartsFromTheInitialVelocity) {
  // At rest before the first sample (default): a_0 = q̇_0 / dt, j_0 = a_0 / dt.
  const MatrixXd q = column({1, 1, 1});
  CommandCheckResult r = check_commands(q, 0.5, one_joint(kInf, 1, 1));
  EXPECT_EQ(keys(r), (std::vector<Key>{{0, 0, 1}, {0, 0, 2}, {1, 0, 2}}));  // a = [2 0 0], j = [4 −4 0]
  // Already moving at 1: nothing changes.
  r = check_commands(q, 0.5, one_joint(kInf, 1, 1), VectorXd::Constant(1, 1.0));
  EXPECT_TRUE(r.ok());
  EXPECT_EQ(r.max_ratio[1], 0.0);
}

TEST(CheckCommands, EmptyAndInfiniteLimitsAreNotChecked) {
  JointCommandLimits l;
  l.velocity = VectorXd::Constant(2, kInf);
  l.velocity[1] = 1.0;
  MatrixXd q(2, 2);
  q << 100, 3, -100, -3;
  const CommandCheckResult r = check_commands(q, 0.01, l);
  EXPECT_EQ(keys(r), (std::vector<Key>{{0, 1, 0}, {1, 1, 0}}));
  EXPECT_TRUE(r.checked[0]);
  EXPECT_FALSE(r.checked[1]);
  EXPECT_FALSE(r.checked[2]);
  EXPECT_EQ(r.max_ratio[1], 0.0);
  EXPECT_EQ(r.max_ratio_sample[1], -1);
  EXPECT_EQ(r.max_ratio_joint[1], -1);
  // No samples: nothing to check.
  EXPECT_TRUE(check_commands(MatrixXd(0, 2), 0.01, l).ok());
}

TEST(CheckCommands, PandaStreamBuiltAtTheLimitsPassesAndScaledUpFails) {
  const JointCommandLimits l = panda();
  const double dt = 1e-3;  // the Panda's 1 kHz period; not a binary fraction
  const int r = 2, hold = 3;
  const MatrixXd q = jerk_limited_stream(l, dt, r, hold);  // jerk A/(r dt) ≤ the published jerk limit
  JointCommandLimits at = l;
  for (int i = 0; i < 7; ++i) at.jerk[i] = l.acceleration[i] / (r * dt);
  ASSERT_TRUE((at.jerk.array() <= l.jerk.array()).all());
  CommandCheckResult res = check_commands(q, dt, at);
  EXPECT_TRUE(res.ok()) << res.total() << " violations, first at sample " << res.violations[0].sample;
  EXPECT_NEAR(res.max_ratio[1], 1.0, 1e-12);
  EXPECT_NEAR(res.max_ratio[2], 1.0, 1e-12);
  // Scaled by 1 + 1e-7: every jerk sample of the ramps (4r per joint) and every plateau sample of the
  // acceleration (its last ramp-up sample, the hold, and the same on the way back) is over; the velocity is not.
  const CommandCheckResult up = check_commands(q * (1 + 1e-7), dt, at);
  EXPECT_EQ(up.count(CommandLimitKind::Velocity), 0);
  EXPECT_EQ(up.count(CommandLimitKind::Jerk), 7 * 4 * r);
  EXPECT_EQ(up.count(CommandLimitKind::Acceleration), 7 * 2 * (hold + 1));
  EXPECT_LT(res.max_ratio[0], 1.0);
}

TEST(CheckCommands, MaxListedKeepsTheCountsComplete) {
  CommandCheckSettings s;
  s.max_listed = 2;
  const CommandCheckResult r = check_commands(column({5, -5, 5, -5}), 1.0, one_joint(1, kInf, kInf), VectorXd(), s);
  EXPECT_EQ(r.violations.size(), 2u);
  EXPECT_EQ(r.count(CommandLimitKind::Velocity), 4);
  EXPECT_TRUE(r.truncated());
  s.max_listed = 0;
  EXPECT_TRUE(check_commands(column({5}), 1.0, one_joint(1, kInf, kInf), VectorXd(), s).violations.empty());
}

TEST(CheckCommands, BadInputNamesWhatIsWrongAndWhatIsAllowed) {
  const JointCommandLimits l = one_joint(1, 1, 1);
  const MatrixXd q = column({0.1, 0.2});
  EXPECT_NE(error_of(q, 0.0, l).find("dt = 0 s: allowed are finite numbers > 0"), std::string::npos);
  EXPECT_NE(error_of(q, std::nan(""), l).find("dt = nan"), std::string::npos);
  EXPECT_NE(error_of(q, kInf, l).find("dt = inf"), std::string::npos);
  MatrixXd bad = q;
  bad(1, 0) = std::nan("");
  EXPECT_NE(error_of(bad, 0.1, l).find("qdot[1, 0] (sample 1, joint 0) is not finite"), std::string::npos);
  EXPECT_NE(error_of(MatrixXd(3, 0), 0.1, l).find("qdot has 0 columns"), std::string::npos);
  EXPECT_NE(error_of(MatrixXd::Zero(3, 2), 0.1, l).find("velocity has 1 entries, expected 2"), std::string::npos);
  EXPECT_NE(error_of(q, 0.1, l, VectorXd::Zero(3)).find("initial_velocity has 3 entries, expected 1"),
            std::string::npos);
  EXPECT_NE(error_of(q, 0.1, l, VectorXd::Constant(1, kInf)).find("initial_velocity[0] is not finite"),
            std::string::npos);
  JointCommandLimits zero = l;
  zero.jerk[0] = 0.0;
  EXPECT_NE(error_of(q, 0.1, zero).find("jerk[0] = 0: allowed are numbers > 0, or +inf"), std::string::npos);
  CommandCheckSettings s;
  s.relative_tolerance = -1.0;
  EXPECT_NE(error_of(q, 0.1, l, VectorXd(), s).find("relative_tolerance = -1: allowed are finite numbers >= 0"),
            std::string::npos);
  s = CommandCheckSettings{};
  s.max_listed = -2;
  EXPECT_NE(error_of(q, 0.1, l, VectorXd(), s).find("max_listed = -2"), std::string::npos);
}

TEST(CheckCommands, OverflowingDifferencesAreViolations) {
  // Finite inputs whose differences overflow (a, j = ±inf) are violations, never missed.
  const double big = std::numeric_limits<double>::max();
  const CommandCheckResult r = check_commands(column({big, -big, big}), 0.5, one_joint(kInf, 1, 1));
  EXPECT_EQ(r.count(CommandLimitKind::Acceleration), 3);
  EXPECT_EQ(r.count(CommandLimitKind::Jerk), 3);
}

TEST(CheckCommands, RandomStreamsAgreeWithAReference) {
  std::mt19937_64 rng(rangeguard_test::seed());
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  const int cases = rangeguard_test::count(200);
  std::int64_t total = 0;
  for (int c = 0; c < cases; ++c) {
    const int T = 1 + static_cast<int>(uni(rng) * 60), n = 1 + static_cast<int>(uni(rng) * 7);
    const double dt = std::pow(10.0, -3.0 + 2.0 * uni(rng));
    // A smooth-ish random stream: a random walk in acceleration.
    MatrixXd q(T, n);
    VectorXd v0 = uni(rng) < 0.5 ? VectorXd() : VectorXd::NullaryExpr(n, [&] { return uni(rng) - 0.5; });
    for (int i = 0; i < n; ++i) {
      double v = v0.size() ? v0[i] : 0.0, a = 0.0;
      for (int k = 0; k < T; ++k) {
        a += (uni(rng) - 0.5) * 20.0 * dt * 500.0;
        v += dt * a;
        q(k, i) = v;
      }
    }
    // Reference: whole-matrix differences, then one pass per kind.
    MatrixXd prev(T, n), V = q, A(T, n), Jk(T, n);
    prev.row(0) = v0.size() ? Eigen::RowVectorXd(v0.transpose()) : Eigen::RowVectorXd::Zero(n);
    if (T > 1) prev.bottomRows(T - 1) = q.topRows(T - 1);
    A = (q - prev) / dt;
    MatrixXd Aprev = MatrixXd::Zero(T, n);
    if (T > 1) Aprev.bottomRows(T - 1) = A.topRows(T - 1);
    Jk = (A - Aprev) / dt;
    // Limits around the stream's own magnitudes, some joints unlimited, some kinds not checked.
    JointCommandLimits l;
    auto limits = [&](const MatrixXd& X) {
      VectorXd L(n);
      for (int i = 0; i < n; ++i) L[i] = uni(rng) < 0.15 ? kInf : X.cwiseAbs().maxCoeff() * (0.3 + 0.9 * uni(rng)) + 1e-9;
      return L;
    };
    if (uni(rng) < 0.8) l.velocity = limits(V);
    if (uni(rng) < 0.8) l.acceleration = limits(A);
    if (uni(rng) < 0.8) l.jerk = limits(Jk);
    const CommandCheckResult r = check_commands(q, dt, l, v0);

    const MatrixXd* val[3] = {&V, &A, &Jk};
    const VectorXd* lim[3] = {&l.velocity, &l.acceleration, &l.jerk};
    std::vector<Key> expected;
    std::array<std::int64_t, 3> counts{};
    for (int k = 0; k < T; ++k)
      for (int i = 0; i < n; ++i)
        for (int kind = 0; kind < 3; ++kind) {
          if (lim[kind]->size() == 0) continue;
          const double L = (*lim[kind])[i];
          if (std::abs((*val[kind])(k, i)) > L * (1 + rangeguard::kCommandCheckTolerance)) {
            expected.emplace_back(k, i, kind);
            ++counts[kind];
          }
        }
    ASSERT_EQ(keys(r), expected) << "case " << c;
    EXPECT_EQ(r.counts, counts);
    for (const CommandViolation& v : r.violations) {
      const int kind = static_cast<int>(v.kind);
      EXPECT_EQ(v.value, (*val[kind])(v.sample, v.joint));
      EXPECT_EQ(v.limit, (*lim[kind])[v.joint]);
    }
    total += r.total();
  }
  EXPECT_GT(total, 0);  // the limits were chosen so that some streams violate them
}
