// urdfdom reports what is wrong with a URDF through console_bridge, which prints it to stderr,
// and then the parser throws a generic error. UrdfLogCapture collects those messages while it
// lives, so that the exception rangeguard throws says what urdfdom said and nothing is printed.
// Private to the robot layer; configuration time only (never on the real-time path).
#pragma once

#include <memory>
#include <string>

namespace rangeguard::robot::detail {

class UrdfLogCapture {
 public:
  UrdfLogCapture();   // installs the collecting handler (one capture at a time: a mutex is held)
  ~UrdfLogCapture();  // restores the previous handler
  UrdfLogCapture(const UrdfLogCapture&) = delete;
  UrdfLogCapture& operator=(const UrdfLogCapture&) = delete;

  /// The warnings and errors collected, "; "-separated ("" if none).
  std::string messages() const;
  /// Hands the collected messages to the handler that was installed before (a parse that
  /// succeeded keeps urdfdom's warnings where the user expects them).
  void forward() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace rangeguard::robot::detail
