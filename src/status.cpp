#include "rangeguard/status.hpp"

namespace rangeguard {

const char* to_string(Status status) noexcept {
  switch (status) {
    case Status::Solved: return "solved";
    case Status::SolvedRegularized: return "solved_regularized";
    case Status::InvalidInput: return "invalid_input";
    case Status::Infeasible: return "infeasible";
    case Status::NotPositiveDefinite: return "not_positive_definite";
    case Status::MaxIterations: return "max_iterations";
  }
  return "unknown";
}

}  // namespace rangeguard
