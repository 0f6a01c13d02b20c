#include "urdf_log.hpp"

#include <mutex>
#include <utility>
#include <vector>

#if RANGEGUARD_HAVE_CONSOLE_BRIDGE
#include <console_bridge/console.h>
#endif

namespace rangeguard::robot::detail {

#if RANGEGUARD_HAVE_CONSOLE_BRIDGE
namespace {
std::mutex& capture_mutex() {
  static std::mutex m;
  return m;
}

struct Message {
  std::string text;
  console_bridge::LogLevel level;
  std::string file;
  int line;
};

class Collector final : public console_bridge::OutputHandler {
 public:
  void log(const std::string& text, console_bridge::LogLevel level, const char* filename, int line) override {
    messages.push_back({text, level, filename ? filename : "", line});
  }
  std::vector<Message> messages;
};
}  // namespace

struct UrdfLogCapture::Impl {
  std::lock_guard<std::mutex> lock{capture_mutex()};
  console_bridge::OutputHandler* previous = console_bridge::getOutputHandler();
  Collector collector;
};

UrdfLogCapture::UrdfLogCapture() : impl_(std::make_unique<Impl>()) {
  console_bridge::useOutputHandler(&impl_->collector);
}

UrdfLogCapture::~UrdfLogCapture() { console_bridge::restorePreviousOutputHandler(); }

std::string UrdfLogCapture::messages() const {
  std::string out;
  for (const Message& m : impl_->collector.messages) {
    if (m.level < console_bridge::CONSOLE_BRIDGE_LOG_WARN) continue;
    std::string text = m.text;
    while (!text.empty() && (text.back() == '\n' || text.back() == ' ')) text.pop_back();
    if (text.empty()) continue;
    if (!out.empty()) out += "; ";
    out += text;
  }
  return out;
}

void UrdfLogCapture::forward() const {
  if (impl_->previous == nullptr) return;
  for (const Message& m : impl_->collector.messages)
    impl_->previous->log(m.text, m.level, m.file.c_str(), m.line);
}
#else
// Built without console_bridge's headers: urdfdom prints as it always does.
struct UrdfLogCapture::Impl {};
UrdfLogCapture::UrdfLogCapture() = default;
UrdfLogCapture::~UrdfLogCapture() = default;
std::string UrdfLogCapture::messages() const { return {}; }
void UrdfLogCapture::forward() const {}
#endif

}  // namespace rangeguard::robot::detail
