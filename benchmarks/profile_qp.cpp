// Profiling driver: solves every QP of a dump (qp_dump.hpp; written by dump_qps.py from the
// `rangeguard bench` sequences, or by profile_filter --dump-qps) PASSES times, each with a fresh
// QpSolver as rangeguard.solve_qp does. Meant for instruction counts (docs/bench.md):
//
//   python benchmarks/dump_qps.py S3 300 build/qp_S3.bin
//   valgrind --tool=callgrind --toggle-collect='rangeguard::QpSolver::solve(*' build/tests/benchmarks/profile_qp build/qp_S3.bin 1
//
// Prints the QP count, the median solve_time_us, the total iterations and how many QPs were not
// Solved; exits 1 if
// a QP was not solved, 2 on bad arguments or a file that is not a dump. With --results OUT it also
// writes every solve's output of the first pass (qp_dump.hpp, write_result), so that two builds can
// be compared bit for bit (cmp OUT1 OUT2). With --sweep BYTES it writes one byte per 64 of a buffer
// of that size before every solve, which evicts the solver's lines from the caches smaller than it
// (L1d with 256 KB, L2 with 2 MB here): the solve as it runs cold, between other work.
#include <algorithm>
#include <cstdio>
#include <cstring>
#include <vector>

#include "cli_args.hpp"
#include "qp_dump.hpp"

using namespace rangeguard;

int main(int argc, char** argv) {
  const char* results_path = nullptr;
  const char* sweep_text = nullptr;
  std::vector<const char*> args;
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--results") == 0 && i + 1 < argc)
      results_path = argv[++i];
    else if (std::strcmp(argv[i], "--sweep") == 0 && i + 1 < argc)
      sweep_text = argv[++i];
    else
      args.push_back(argv[i]);
  }
  long passes = 1, sweep = 0;
  if (args.empty() || args.size() > 2 || (args.size() > 1 && !bench::parse_int(args[1], 1, 100000, passes)) ||
      (sweep_text != nullptr && !bench::parse_int(sweep_text, 0, 1L << 30, sweep))) {
    std::fprintf(stderr, "usage: profile_qp DUMP [PASSES=1, 1..100000] [--results OUT] [--sweep BYTES, 0..2^30]\n");
    return 2;
  }
  std::vector<unsigned char> sweep_buffer(static_cast<std::size_t>(sweep));
  std::vector<QpProblem> qps;
  if (!bench::read_qps(args[0], qps)) return 2;
  std::FILE* out = nullptr;
  if (results_path != nullptr && (out = std::fopen(results_path, "wb")) == nullptr) {
    std::fprintf(stderr, "cannot write %s\n", results_path);
    return 2;
  }
  std::vector<double> times;
  long iterations = 0, not_solved = 0;
  for (long pass = 0; pass < passes; ++pass)
    for (const QpProblem& p : qps) {
      for (std::size_t b = 0; b < sweep_buffer.size(); b += 64) ++sweep_buffer[b];
      QpSolver solver(p.num_variables(), p.num_equalities(), p.num_inequalities());
      QpResult r = solver.make_result();
      // The eight-argument overload (the QpProblem one calls it, and callgrind's --toggle-collect
      // would switch off again on entering the inner call).
      if (solver.solve(p.H, p.g, p.A_eq, p.b_eq, p.C, p.l, p.u, r) != Status::Solved) ++not_solved;
      times.push_back(r.solve_time_us);
      if (out != nullptr && pass == 0) bench::write_result(out, r);
      iterations += r.iterations;
    }
  if (out != nullptr) std::fclose(out);
  if (times.empty()) {
    std::printf("%s: 0 QPs\n", args[0]);
    return 0;
  }
  std::nth_element(times.begin(), times.begin() + times.size() / 2, times.end());
  std::printf("%s: %zu QPs x %ld passes, median solve_time_us %.3f, iterations %ld, not solved %ld", args[0],
              qps.size(), passes, times[times.size() / 2], iterations, not_solved);
  if (sweep > 0) std::printf(", %ld bytes swept before each solve (checksum %d)", sweep, static_cast<int>(sweep_buffer[0]));
  std::printf("\n");
  return not_solved == 0 ? 0 : 1;
}
