#pragma once
// Python exceptions raised inside constraint callbacks, shared by the bindings of the filters
// (rangeguard_bindings.cpp) and of the controller (robot_bindings.cpp).
//
// A callback runs inside a noexcept C++ step, which cannot propagate exceptions. The callback stores the
// Python exception in the ErrorSlot of the binding call that runs the step (one slot per call, on its
// stack; t_slot points at the innermost one of this thread), throws a C++ exception that the barrier
// turns into InputError::BarrierCallbackFailed, and the binding re-raises the stored exception once the
// step has returned. Every BaseException is kept, KeyboardInterrupt and SystemExit included; only the
// first one of a step is kept.
#include <nanobind/nanobind.h>

#include <exception>
#include <optional>
#include <string>
#include <type_traits>
#include <utility>

namespace rangeguard_bindings {

namespace nb = nanobind;

struct ErrorSlot {
  std::optional<nb::python_error> error;
};
// One per thread for the whole extension module (inline: the same variable in every translation unit).
inline thread_local ErrorSlot* t_slot = nullptr;

class SlotScope {
 public:
  explicit SlotScope(ErrorSlot& slot) noexcept : previous_(t_slot) { t_slot = &slot; }
  ~SlotScope() { t_slot = previous_; }
  SlotScope(const SlotScope&) = delete;
  SlotScope& operator=(const SlotScope&) = delete;

 private:
  ErrorSlot* previous_;
};

struct CallbackFailed : std::exception {
  const char* what() const noexcept override { return "constraint callback failed"; }
};

// Stores the Python error currently set (the GIL is held) in the active slot.
inline void keep_current_python_error() {
  nb::python_error error;  // fetches and clears the error indicator
  if (t_slot && !t_slot->error) t_slot->error.emplace(std::move(error));
}

inline void keep_error(PyObject* type, const std::string& message) {
  PyErr_SetString(type, message.c_str());
  keep_current_python_error();
}

// Runs f (a C++ call that may run callbacks) and re-raises the first Python exception a callback
// raised. With release_gil, the GIL is released around f (callbacks take it back).
template <class Fn>
auto run_with_callbacks(bool release_gil, Fn&& f) {
  ErrorSlot slot;
  SlotScope scope(slot);
  auto call = [&] {
    if (release_gil) {
      nb::gil_scoped_release release;
      return f();
    }
    return f();
  };
  try {
    if constexpr (std::is_void_v<decltype(f())>) {
      call();
      if (slot.error) throw std::move(*slot.error);
    } else {
      auto result = call();
      if (slot.error) throw std::move(*slot.error);
      return result;
    }
  } catch (nb::python_error&) {
    throw;
  } catch (...) {
    // A C++ error caused by a failed callback (e.g. build_problem's invalid_argument): the callback's
    // Python exception is the one to raise.
    if (slot.error) throw std::move(*slot.error);
    throw;
  }
}

// tp_traverse helper: visits the Python instance bound to a C++ object p (nb::find: the registered
// instance of p's dynamic type), if there is one. Only for objects the visiting instance owns a Python
// reference to (a shared_ptr cast from Python holds one). Returns visit's nonzero result to propagate.
template <class T>
int visit_instance(const T* p, visitproc visit, void* arg) {
  if (!p) return 0;
  nb::handle h = nb::find(p);
  if (h.is_valid()) Py_VISIT(h.ptr());
  return 0;
}

}  // namespace rangeguard_bindings
