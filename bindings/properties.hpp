#pragma once
// Properties of bound classes that cannot write behind the object's validation: a getter of an Eigen
// member returns a new array (a copy), so `a = obj.field; a[...] = x` changes only a. nanobind's default
// for an Eigen reference (def_ro, or a getter returning const T&) is a writable view into the object.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>

namespace rangeguard_bindings {

// Getter of the member `member` of C returning a copy (pass nb::rv_policy::move with it: the copy is
// handed to numpy, never a view of a temporary).
template <class C, class T>
auto copy_of(T C::*member) {
  return [member](const C& c) { return T(c.*member); };
}

}  // namespace rangeguard_bindings
