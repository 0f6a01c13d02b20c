// rangeguard._timing: the C++ end-to-end filter timing loop of benchmarks/filter_cases.hpp, in its own
// small extension module so that the benchmark cases stay out of rangeguard._core, and the installed
// package still measures SafetyFilter::filter itself (`rangeguard bench`'s "C++ timing loop",
// `rangeguard reproduce`) without a separately built binary.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/stl/string.h>

#include <Eigen/Core>
#include <string>

#include "filter_cases.hpp"
#include "rangeguard/range_basis.hpp"
#include "rangeguard/safety_filter.hpp"

namespace nb = nanobind;
using namespace nb::literals;

NB_MODULE(_timing, m) {
  m.doc() = "The C++ end-to-end SafetyFilter timing loop of `rangeguard bench` (benchmark cases, not library API).";
  m.def(
      "time_filter_calls",
      [](int m_, int n, const std::string& mode, bool smooth, int calls, unsigned seed, const std::string& decomposition) {
        // Names as FeasibilityMode / Decomposition parse them (std::invalid_argument → ValueError).
        const rangeguard::FeasibilityMode feasibility = rangeguard::feasibility_mode_from_string(mode);
        const rangeguard::Decomposition dec = rangeguard::decomposition_from_string(decomposition);
        rangeguard::bench::FilterTiming t;
        {
          nb::gil_scoped_release release;
          t = rangeguard::bench::time_filter_calls(m_, n, feasibility, smooth, calls, seed, dec);
        }
        nb::dict d;
        d["call_us"] = Eigen::VectorXd(Eigen::Map<const Eigen::VectorXd>(t.call_us.data(), static_cast<Eigen::Index>(t.call_us.size())));
        d["loop_us_per_call"] = t.loop_us_per_call;
        d["failures"] = t.failures;
        return d;
      },
      "task_dim"_a, "joint_dim"_a, "mode"_a, "smooth"_a, "calls"_a, "seed"_a = 7u, "decomposition"_a = "qr",
      "Times `calls` consecutive SafetyFilter.filter calls in C++ on the benchmark case of bench_filter\n"
      "(m x n, wall z >= 0 and sphere |p| >= 0.3 on x[0:3], |qdot| <= 0.5, dt = 5 ms; J from the\n"
      "smooth or the random seeded sequence). mode: a FeasibilityMode name ('range_space', 'equality',\n"
      "'nullspace_pair', 'none'); decomposition: the RangeBasis's, 'qr' (default) or 'svd'. Returns\n"
      "{'call_us': each call's own total_time_us (numpy, µs), 'loop_us_per_call': loop wall time / calls (µs),\n"
      "'failures': calls not solved}. Raises ValueError for m < 3, n < 1, calls < 1 or an unknown name.");
}
