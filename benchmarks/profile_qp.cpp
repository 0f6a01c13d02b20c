// Profiling driver: solves every QP of a dump (qp_dump.hpp; written by dump_qps.py from the
// `rangeguard bench` sequences, or by profile_filter --dump-qps) PASSES times, each with a fresh
// QpSolver as rangeguard.solve_qp does. Meant for instruction counts (docs/bench.md):
//
//   python benchmarks/dump_qps.py S3 300 build/qp_S3.bin
//   valgrind --tool=callgrind --toggle-collect='rangeguard::QpSolver::solve(*' build/tests/benchmarks/profile_qp build/qp_S3.bin 1
//
// Prints the QP count, the median solve_time_us, the total iterations and the statuses; exits 1
// if the file is not a dump or a QP was not solved.
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "qp_dump.hpp"

using namespace rangeguard;

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: profile_qp DUMP [PASSES=1]\n");
    return 2;
  }
  const int passes = argc > 2 ? std::atoi(argv[2]) : 1;
  std::vector<QpProblem> qps;
  if (!bench::read_qps(argv[1], qps) || passes < 1) return 2;
  std::vector<double> times;
  long iterations = 0, not_solved = 0;
  for (int pass = 0; pass < passes; ++pass)
    for (const QpProblem& p : qps) {
      QpSolver solver(p.num_variables(), p.num_equalities(), p.num_inequalities());
      QpResult r = solver.make_result();
      // The eight-argument overload (the QpProblem one calls it, and callgrind's --toggle-collect
      // would switch off again on entering the inner call).
      if (solver.solve(p.H, p.g, p.A_eq, p.b_eq, p.C, p.l, p.u, r) != Status::Solved) ++not_solved;
      times.push_back(r.solve_time_us);
      iterations += r.iterations;
    }
  if (times.empty()) {
    std::printf("%s: 0 QPs\n", argv[1]);
    return 0;
  }
  std::nth_element(times.begin(), times.begin() + times.size() / 2, times.end());
  std::printf("%s: %zu QPs x %d passes, median solve_time_us %.3f, iterations %ld, not solved %ld\n", argv[1],
              qps.size(), passes, times[times.size() / 2], iterations, not_solved);
  return not_solved == 0 ? 0 : 1;
}
