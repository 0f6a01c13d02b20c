#pragma once
// The QP dump format of the profiling tools (profile_filter --dump-qps, dump_qps.py, profile_qp):
// little-endian int64 count N, then per QP int64 n, n_eq, n_in and the doubles of H (n x n),
// g (n), A_eq (n_eq x n), b_eq (n_eq), C (n_in x n), l (n_in), u (n_in), matrices column-major.
#include <cstdint>
#include <cstdio>
#include <vector>

#include "rangeguard/qp.hpp"

namespace rangeguard::bench {

inline void write_qp(std::FILE* f, const QpProblem& p) {
  const std::int64_t d[3] = {p.num_variables(), p.num_equalities(), p.num_inequalities()};
  std::fwrite(d, sizeof d[0], 3, f);
  auto put = [f](const double* v, Eigen::Index k) { std::fwrite(v, sizeof(double), static_cast<std::size_t>(k), f); };
  put(p.H.data(), p.H.size());
  put(p.g.data(), p.g.size());
  put(p.A_eq.data(), p.A_eq.size());
  put(p.b_eq.data(), p.b_eq.size());
  put(p.C.data(), p.C.size());
  put(p.l.data(), p.l.size());
  put(p.u.data(), p.u.size());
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
  auto get = [f, &ok](Eigen::Index k, double* v) {
    ok = ok && std::fread(v, sizeof(double), static_cast<std::size_t>(k), f) == static_cast<std::size_t>(k);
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
    get(p.H.size(), p.H.data());
    get(p.g.size(), p.g.data());
    get(p.A_eq.size(), p.A_eq.data());
    get(p.b_eq.size(), p.b_eq.data());
    get(p.C.size(), p.C.data());
    get(p.l.size(), p.l.data());
    get(p.u.size(), p.u.data());
    out.push_back(std::move(p));
  }
  std::fclose(f);
  if (!ok) std::fprintf(stderr, "%s is not a QP dump (truncated or bad sizes)\n", path);
  return ok;
}

}  // namespace rangeguard::bench
