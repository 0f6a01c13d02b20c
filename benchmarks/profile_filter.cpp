// Profiling driver: CALLS consecutive SafetyFilter::filter calls on the bench_filter case (range_space,
// wall + sphere + |q̇| ≤ 0.5, the smooth or random Jacobian sequence of filter_cases.hpp). Meant for
// instruction counts, which a loaded machine does not disturb (docs/bench.md):
//
//   valgrind --tool=callgrind --toggle-collect='rangeguard::SafetyFilter::filter*' build/tests/benchmarks/profile_filter smooth 3000
//
// Usage: profile_filter smooth|random [CALLS=3000] [M=9 N=7] [--qr] [--dump-qps FILE] [--results FILE]
// --dump-qps also writes the QP of every call (build_problem, in the format of qp_dump.hpp) for
// profile_qp; --results writes every call's status and u, qdot, u_exec as doubles, so that two
// builds can be compared bit for bit (cmp); --qr sets RankSettings::decomposition = Qr. Prints the median times and the failure count; exits 1
// on a failed call.
#include <algorithm>
#include <cstdio>
#include <cstring>
#include <vector>

#include "cli_args.hpp"
#include "filter_cases.hpp"
#include "qp_dump.hpp"

using namespace rangeguard;
using bench::parse_int;

int main(int argc, char** argv) {
  std::vector<const char*> pos;
  const char* dump = nullptr;
  const char* results_path = nullptr;
  Decomposition decomposition = Decomposition::Svd;
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--qr") == 0) decomposition = Decomposition::Qr;
    else if (std::strcmp(argv[i], "--dump-qps") == 0 && i + 1 < argc) dump = argv[++i];
    else if (std::strcmp(argv[i], "--results") == 0 && i + 1 < argc) results_path = argv[++i];
    else pos.push_back(argv[i]);
  }
  if (pos.empty() || (std::strcmp(pos[0], "smooth") != 0 && std::strcmp(pos[0], "random") != 0)) {
    std::fprintf(stderr, "usage: profile_filter smooth|random [CALLS=3000] [M=9 N=7] [--qr] [--dump-qps FILE] [--results FILE]\n");
    return 2;
  }
  const bool smooth = std::strcmp(pos[0], "smooth") == 0;
  long calls_arg = 3000, m_arg = 9, n_arg = 7;
  if (pos.size() > 4 || (pos.size() > 1 && !parse_int(pos[1], 1, 10000000, calls_arg)) ||
      (pos.size() > 2 && !parse_int(pos[2], 3, 100, m_arg)) || (pos.size() > 3 && !parse_int(pos[3], 1, 100, n_arg))) {
    std::fprintf(stderr, "profile_filter: CALLS in 1..10000000, M in 3..100 and N in 1..100 are required (integers)\n");
    return 2;
  }
  const int calls = static_cast<int>(calls_arg), m = static_cast<int>(m_arg), n = static_cast<int>(n_arg);
  const bench::FilterCase c = bench::make_filter_case(m, n, smooth);
  SafetyFilter f = bench::make_benchmark_filter(m, n, FeasibilityMode::RangeSpace, decomposition);
  FilterOutput out = f.make_output();
  std::FILE* results = nullptr;
  if (results_path != nullptr && (results = std::fopen(results_path, "wb")) == nullptr) {
    std::fprintf(stderr, "profile_filter: cannot write %s\n", results_path);
    return 2;
  }
  auto put = [results](const Eigen::VectorXd& v) { std::fwrite(v.data(), sizeof(double), static_cast<std::size_t>(v.size()), results); };
  std::vector<double> total(calls), solve(calls);
  long failures = 0, iterations = 0;
  for (int k = 0; k < calls; ++k) {
    const int i = k % bench::kSamples;
    const Status status = f.filter(c.J[i], c.x[i], c.u_nom[i], out);
    if (!is_success(status)) ++failures;
    if (results != nullptr) {
      const double st = static_cast<double>(static_cast<int>(status));
      std::fwrite(&st, sizeof st, 1, results);
      put(out.u);
      put(out.qdot);
      put(out.u_exec);
    }
    total[k] = out.total_time_us;
    solve[k] = out.solve_time_us;
    iterations += out.iterations;
  }
  if (results != nullptr) std::fclose(results);
  if (dump) {
    std::FILE* file = std::fopen(dump, "wb");
    if (!file) {
      std::fprintf(stderr, "profile_filter: cannot write %s\n", dump);
      return 2;
    }
    const std::int64_t count = calls;
    std::fwrite(&count, sizeof count, 1, file);
    SafetyFilter g = bench::make_benchmark_filter(m, n, FeasibilityMode::RangeSpace, decomposition);
    for (int k = 0; k < calls; ++k) {
      const int i = k % bench::kSamples;
      bench::write_qp(file, g.build_problem(c.J[i], c.x[i], c.u_nom[i]));
    }
    std::fclose(file);
  }
  auto median = [](std::vector<double> v) {
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    return v[v.size() / 2];
  };
  std::printf("%s %dx%d, %d calls: median call %.3f us, median QP %.3f us, mean iterations %.2f, failures %ld\n",
              smooth ? "smooth" : "random", m, n, calls, median(total), median(solve),
              static_cast<double>(iterations) / calls, failures);
  return failures == 0 ? 0 : 1;
}
