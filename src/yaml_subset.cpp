#include "yaml_subset.hpp"

#include <map>
#include <stdexcept>
#include <string>
#include <vector>

namespace rangeguard::detail {

std::string yaml_where(const std::string& source, int line) {
  return line > 0 ? source + ":" + std::to_string(line) + ": " : source + ": ";
}

namespace {

constexpr const char* kSubset =
    "(the subset read: block mappings indented with spaces, `key: value` scalars, plain or quoted, # comments)";

class LineParser {
 public:
  LineParser(const std::string& source, int line, const std::string& text) : source_(source), line_(line), s_(text) {}

  [[noreturn]] void fail(const std::string& what) const {
    throw std::invalid_argument(yaml_where(source_, line_) + what);
  }

  bool at_end() const { return pos_ >= s_.size(); }
  char peek() const { return at_end() ? '\0' : s_[pos_]; }
  void skip_spaces() {
    while (!at_end() && (s_[pos_] == ' ' || s_[pos_] == '\t')) ++pos_;
  }
  // After a scalar: only spaces and an optional comment (preceded by a space) may follow.
  void expect_line_end(const char* after) {
    const std::size_t before = pos_;
    skip_spaces();
    if (at_end()) return;
    if (s_[pos_] == '#' && pos_ > before) {
      pos_ = s_.size();
      return;
    }
    fail(std::string("unexpected text after ") + after + ": '" + s_.substr(pos_) + "'");
  }

  // A scalar starting with an indicator YAML gives a meaning this reader does not support.
  void refuse_indicator(const char* role) const {
    const char c = peek();
    const char next = pos_ + 1 < s_.size() ? s_[pos_ + 1] : '\0';
    auto spaced = [&] { return next == '\0' || next == ' ' || next == '\t'; };
    std::string what;
    if (c == '-' && spaced()) what = "a sequence ('- item'): sequences are not supported";
    else if (c == '?' && spaced()) what = "a complex key ('? '): not supported";
    else if (c == ':' && spaced()) what = "a mapping without a key";
    else if (c == '[' || c == '{') what = "a flow collection ('[...]' or '{...}'): not supported; write one key per line";
    else if (c == ']' || c == '}' || c == ',') what = std::string("'") + c + "' cannot start a scalar";
    else if (c == '&' || c == '*') what = "an anchor or alias ('&', '*'): not supported";
    else if (c == '!') what = "a tag ('!'): not supported";
    else if (c == '|' || c == '>') what = "a block scalar ('|' or '>'): not supported";
    else if (c == '%') what = "a directive ('%'): not supported";
    else if (c == '@' || c == '`') what = std::string("'") + c + "' is reserved in YAML and cannot start a scalar";
    if (!what.empty()) fail(std::string("the ") + role + " is " + what + " " + kSubset);
  }

  // A quoted scalar at pos_ (pos_ on the opening quote); single-line only.
  std::string quoted() {
    const char q = s_[pos_++];
    std::string out;
    while (true) {
      if (at_end())
        fail(std::string("unterminated ") + (q == '"' ? "double" : "single") +
             "-quoted string (quoted strings must end on the line they start)");
      const char c = s_[pos_++];
      if (q == '\'') {
        if (c == '\'') {
          if (peek() == '\'') {
            out += '\'';
            ++pos_;
            continue;
          }
          return out;
        }
        out += c;
        continue;
      }
      if (c == '"') return out;
      if (c != '\\') {
        out += c;
        continue;
      }
      if (at_end()) fail("unterminated double-quoted string (a '\\' at the end of the line)");
      const char e = s_[pos_++];
      switch (e) {
        case '\\': out += '\\'; break;
        case '"': out += '"'; break;
        case '/': out += '/'; break;
        case 't': out += '\t'; break;
        case 'n': out += '\n'; break;
        case ' ': out += ' '; break;
        default:
          fail(std::string("unsupported escape '\\") + e + "' in a double-quoted string (supported: \\\\ \\\" \\/ \\t \\n)");
      }
    }
  }

  // The key of `key: ...` and moves past the ':'.
  std::string key(bool& was_quoted) {
    was_quoted = false;
    std::string k;
    if (peek() == '"' || peek() == '\'') {
      k = quoted();
      was_quoted = true;
      skip_spaces();
      if (peek() != ':') fail("expected ':' after the quoted key \"" + k + "\"");
      ++pos_;
      if (!at_end() && s_[pos_] != ' ' && s_[pos_] != '\t') fail("expected a space after ':'");
      return k;
    }
    refuse_indicator("key");
    const std::size_t start = pos_;
    while (!at_end()) {
      const char c = s_[pos_];
      if (c == ':' && (pos_ + 1 == s_.size() || s_[pos_ + 1] == ' ' || s_[pos_ + 1] == '\t')) break;
      if (c == '#' && pos_ > start && (s_[pos_ - 1] == ' ' || s_[pos_ - 1] == '\t')) break;
      ++pos_;
    }
    if (at_end() || s_[pos_] != ':')
      fail("expected 'key: value' or 'key:', got '" + s_.substr(start) + "' (values continued on another line are "
           "not supported) " + kSubset);
    k = s_.substr(start, pos_ - start);
    while (!k.empty() && (k.back() == ' ' || k.back() == '\t')) k.pop_back();
    ++pos_;  // the ':'
    return k;
  }

  // The value after `key:`; false when there is none (a nested mapping or null follows).
  bool value(YamlNode& node) {
    skip_spaces();
    if (at_end() || peek() == '#') return false;
    node.line = line_;
    node.kind = YamlNode::Kind::Scalar;
    if (peek() == '"' || peek() == '\'') {
      node.scalar = quoted();
      node.quoted = true;
      expect_line_end("the quoted value");
      return true;
    }
    refuse_indicator("value");
    const std::size_t start = pos_;
    while (!at_end()) {
      const char c = s_[pos_];
      if (c == '#' && (s_[pos_ - 1] == ' ' || s_[pos_ - 1] == '\t')) break;
      if (c == ':' && (pos_ + 1 == s_.size() || s_[pos_ + 1] == ' ' || s_[pos_ + 1] == '\t'))
        fail(std::string("a second ': ' on the line (a mapping as a value on the same line is not supported; quote the value ") +
             "if it contains ': ') " + kSubset);
      ++pos_;
    }
    std::string v = s_.substr(start, pos_ - start);
    while (!v.empty() && (v.back() == ' ' || v.back() == '\t')) v.pop_back();
    node.scalar = v;
    if (v == "~" || v == "null" || v == "Null" || v == "NULL") {
      node.kind = YamlNode::Kind::Null;
      node.scalar.clear();
    }
    return true;
  }

 private:
  const std::string& source_;
  int line_;
  const std::string& s_;
  std::size_t pos_ = 0;
};

struct Frame {
  int indent;
  YamlNode* map;
  std::map<std::string, int> keys;  // key -> line, for duplicates
};

// Deeper mappings are refused: no configuration file this reads nests more than a few levels.
constexpr std::size_t kMaxDepth = 32;

}  // namespace

YamlNode parse_yaml_subset(const std::string& text, const std::string& source) {
  YamlNode root;
  root.kind = YamlNode::Kind::Map;
  root.line = 1;
  std::vector<Frame> stack;
  YamlNode* pending = nullptr;  // the value of the last `key:` without a value: a nested map or null
  int pending_indent = -1;      // indentation of that key
  bool content = false;         // a key was read (a '---' may only come first)
  std::size_t begin = 0;
  int line = 0;
  while (begin <= text.size()) {
    std::size_t end = text.find('\n', begin);
    if (end == std::string::npos) end = text.size();
    std::string s = text.substr(begin, end - begin);
    begin = end + 1;
    ++line;
    if (!s.empty() && s.back() == '\r') s.pop_back();
    if (line == 1 && s.size() >= 3 && s.compare(0, 3, "\xEF\xBB\xBF") == 0) s.erase(0, 3);  // UTF-8 BOM
    LineParser p(source, line, s);
    std::size_t indent = 0;
    while (indent < s.size() && s[indent] == ' ') ++indent;
    std::size_t ws = indent;
    while (ws < s.size() && (s[ws] == ' ' || s[ws] == '\t')) ++ws;
    if (ws == s.size() || s[ws] == '#') {  // blank or comment line
      if (end == text.size()) break;
      continue;
    }
    if (ws != indent) p.fail("a tab in the indentation (YAML indents with spaces only)");
    if (s.compare(indent, 3, "---") == 0 && (s.size() == indent + 3 || s[indent + 3] == ' ' || s[indent + 3] == '\t')) {
      if (content || indent != 0) p.fail("'---' (a second document, or a marker not at the start): only one document "
                                         "is read, and '---' may only be its first line");
      std::string rest = s.substr(indent + 3);
      std::size_t r = rest.find_first_not_of(" \t");
      if (r != std::string::npos && rest[r] != '#') p.fail("text after '---' on the same line is not supported");
      content = true;  // at most one
      if (end == text.size()) break;
      continue;
    }
    if (indent == 0 && s.compare(0, 3, "...") == 0 && (s.size() == 3 || s[3] == ' ' || s[3] == '\t'))
      p.fail("'...' (a document end marker): not supported");
    const int ind = static_cast<int>(indent);
    if (stack.empty()) stack.push_back({ind, &root, {}});
    if (pending != nullptr) {
      if (ind > pending_indent) {
        if (stack.size() >= kMaxDepth)
          p.fail("mappings nested deeper than " + std::to_string(kMaxDepth) + " levels: not a configuration file");
        pending->kind = YamlNode::Kind::Map;
        stack.push_back({ind, pending, {}});
      }
      pending = nullptr;
    }
    if (ind > stack.back().indent) p.fail("unexpected indentation: the key above already has a value on its own line");
    while (ind < stack.back().indent && stack.size() > 1) stack.pop_back();
    if (ind < stack.back().indent) p.fail("this line is indented less than the first key of the document");
    if (ind != stack.back().indent)
      p.fail("the indentation matches no enclosing mapping (keys of one mapping must line up)");
    // `key: value` or `key:`
    std::string rest = s.substr(indent);
    LineParser q(source, line, rest);
    bool was_quoted = false;
    std::string key = q.key(was_quoted);
    if (key.empty() && !was_quoted) q.fail("an empty key");
    YamlNode* map = stack.back().map;
    const auto seen = stack.back().keys.emplace(key, line);
    if (!seen.second) q.fail("duplicate key '" + key + "' (first on line " + std::to_string(seen.first->second) + ")");
    map->entries.push_back(YamlEntry{key, line, YamlNode{}});
    YamlEntry& e = map->entries.back();
    e.value.line = line;
    content = true;
    if (!q.value(e.value)) {
      pending = &e.value;
      pending_indent = ind;
    }
    if (end == text.size()) break;
  }
  return root;
}

}  // namespace rangeguard::detail
