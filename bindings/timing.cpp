// rangeguard._core.time_filter_calls: the C++ end-to-end filter timing loop of
// benchmarks/filter_cases.hpp, so that the installed package measures SafetyFilter::filter
// itself (`rangeguard bench`, `rangeguard reproduce`) without a separately built binary.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>

#include <Eigen/Core>

#include "filter_cases.hpp"

namespace nb = nanobind;
using namespace nb::literals;

void bind_timing(nb::module_& m) {
  m.def(
      "time_filter_calls",
      [](int m_, int n, rangeguard::FeasibilityMode mode, bool smooth, int calls, unsigned seed,
         rangeguard::Decomposition decomposition) {
        rangeguard::bench::FilterTiming t;
        {
          nb::gil_scoped_release release;
          t = rangeguard::bench::time_filter_calls(m_, n, mode, smooth, calls, seed, decomposition);
        }
        nb::dict d;
        d["call_us"] = Eigen::VectorXd(Eigen::Map<const Eigen::VectorXd>(t.call_us.data(), static_cast<Eigen::Index>(t.call_us.size())));
        d["loop_us_per_call"] = t.loop_us_per_call;
        d["failures"] = t.failures;
        return d;
      },
      "task_dim"_a, "joint_dim"_a, "mode"_a, "smooth"_a, "calls"_a, "seed"_a = 7u,
      "decomposition"_a = rangeguard::Decomposition::Qr,
      "Times `calls` consecutive SafetyFilter.filter calls in C++ on the benchmark case of bench_filter\n"
      "(m x n, wall z >= 0 and sphere |p| >= 0.3 on x[0:3], |qdot| <= 0.5, dt = 5 ms; J from the\n"
      "smooth or the random seeded sequence; decomposition: the RangeBasis's, Qr (default) or Svd). Returns {'call_us': each call's own total_time_us\n"
      "(numpy, µs), 'loop_us_per_call': loop wall time / calls (µs), 'failures': calls not solved}.\n"
      "Raises ValueError for m < 3, n < 1 or calls < 1.");
}
