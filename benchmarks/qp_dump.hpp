#pragma once
// The QP dump format of the profiling tools (profile_filter --dump-qps, dump_qps.py, profile_qp):
// little-endian int64 count N, then per QP int64 n, n_eq, n_in and the doubles of H (n x n),
// g (n), A_eq (n_eq x n), b_eq (n_eq), C (n_in x n), l (n_in), u (n_in), matrices column-major.
#include <cstdint>
#include <cstdio>
#include <vector>

#include "rangeguard/qp.hpp"

namespace rangeguard::bench {

/// The seven fields in file order (one list for the writer and the reader).
template <typename Problem, typename F>
void for_each_field(Problem& p, F&& f) {
  f(p.H);
  f(p.g);
  f(p.A_eq);
  f(p.b_eq);
  f(p.C);
  f(p.l);
  f(p.u);
}

inline void write_qp(std::FILE* f, const QpProblem& p) {
  const std::int64_t d[3] = {p.num_variables(), p.num_equalities(), p.num_inequalities()};
  std::fwrite(d, sizeof d[0], 3, f);
  for_each_field(p, [f](const auto& v) { std::fwrite(v.data(), sizeof(double), static_cast<std::size_t>(v.size()), f); });
}

/// One solve's output, for bitwise before/after comparisons (profile_qp --results): status,
/// iterations, num_active, objective, then x (n), y_eq (n_eq), z (n_in), active (n_in, as doubles)
/// and dependent_slack (n_in), all as doubles.
inline void write_result(std::FILE* f, const QpResult& r) {
  const double head[4] = {static_cast<double>(static_cast<int>(r.status)), static_cast<double>(r.iterations),
                          static_cast<double>(r.num_active), r.objective};
  std::fwrite(head, sizeof(double), 4, f);
  auto put = [f](const auto& v) {
    for (Eigen::Index i = 0; i < v.size(); ++i) {
      const double e = static_cast<double>(v[i]);
      std::fwrite(&e, sizeof e, 1, f);
    }
  };
  put(r.x());
  put(r.y_eq());
  put(r.z());
  put(r.active());
  put(r.dependent_slack());
}

/// Reads a whole dump; false (and a message on stderr) if the file is missing, truncated or has
/// sizes outside 0..10 000.
inline bool read_qps(const char* path, std::vector<QpProblem>& out) {
  std::FILE* f = std::fopen(path, "rb");
  if (!f) {
    std::fprintf(stderr, "cannot open %s\n", path);
    return false;
  }
  std::int64_t count = 0;
  bool ok = std::fread(&count, sizeof count, 1, f) == 1 && count >= 0;
  auto get = [f, &ok](auto& v) {
    const auto k = static_cast<std::size_t>(v.size());
    ok = ok && std::fread(v.data(), sizeof(double), k, f) == k;
  };
  for (std::int64_t i = 0; ok && i < count; ++i) {
    std::int64_t d[3];
    ok = std::fread(d, sizeof d[0], 3, f) == 3;
    for (std::int64_t v : d) ok = ok && v >= 0 && v <= 10000;
    if (!ok) break;
    QpProblem p;
    p.H.resize(d[0], d[0]);
    p.g.resize(d[0]);
    p.A_eq.resize(d[1], d[0]);
    p.b_eq.resize(d[1]);
    p.C.resize(d[2], d[0]);
    p.l.resize(d[2]);
    p.u.resize(d[2]);
    for_each_field(p, get);
    out.push_back(std::move(p));
  }
  std::fclose(f);
  if (!ok) std::fprintf(stderr, "%s is not a QP dump (truncated or bad sizes)\n", path);
  return ok;
}

}  // namespace rangeguard::bench
