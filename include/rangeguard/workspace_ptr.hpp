#pragma once
/// \file workspace_ptr.hpp
/// Owning pointer to a class's work memory, whose type is defined only in the class's .cpp files.

#include <memory>
#include <utility>

namespace rangeguard::detail {

/// Holds the work memory of RangeBasis and SafetyFilter (an opaque type, complete only where those
/// classes are implemented). A copy copies the pointee; a move moves the pointer. The members are
/// templates, instantiated by the owner's special members, which are defined (defaulted) where T is
/// complete.
template <typename T>
class WorkspacePtr {
 public:
  WorkspacePtr() = default;
  explicit WorkspacePtr(std::unique_ptr<T> p) noexcept : p_(std::move(p)) {}
  WorkspacePtr(const WorkspacePtr& other) : p_(other.p_ ? std::make_unique<T>(*other.p_) : nullptr) {}
  WorkspacePtr(WorkspacePtr&&) noexcept = default;
  WorkspacePtr& operator=(const WorkspacePtr& other) {
    if (this != &other) p_ = other.p_ ? std::make_unique<T>(*other.p_) : nullptr;
    return *this;
  }
  WorkspacePtr& operator=(WorkspacePtr&&) noexcept = default;
  ~WorkspacePtr() = default;

  T* operator->() const noexcept { return p_.get(); }
  T& operator*() const noexcept { return *p_; }

 private:
  std::unique_ptr<T> p_;
};

/// Copy assignment through a copy of `other` (a copy that throws leaves `self` as it was).
template <typename T>
T& assign_copy(T& self, const T& other) {
  if (&self != &other) self = T(other);
  return self;
}

}  // namespace rangeguard::detail
