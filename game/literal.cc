#include "game/literal.h"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>

#include "game/check.h"

namespace goat {

void CheckFailed(const char* file, int line, const char* cond, const std::string& msg) {
  std::fprintf(stderr, "%s:%d: check failed: %s: %s\n", file, line, cond, msg.c_str());
  std::abort();
}

Value Value::Bool(bool b) {
  Value v;
  v.kind_ = Kind::kBool;
  v.b_ = b;
  return v;
}
Value Value::Int(int64_t i) {
  Value v;
  v.kind_ = Kind::kInt;
  v.i_ = i;
  return v;
}
Value Value::Float(double f) {
  Value v;
  v.kind_ = Kind::kFloat;
  v.f_ = f;
  return v;
}
Value Value::String(std::string s) {
  Value v;
  v.kind_ = Kind::kString;
  v.s_ = std::move(s);
  return v;
}
Value Value::MakeList(List l) {
  Value v;
  v.kind_ = Kind::kList;
  v.list_ = std::move(l);
  return v;
}
Value Value::MakeDict(Dict d) {
  Value v;
  v.kind_ = Kind::kDict;
  v.dict_ = std::move(d);
  return v;
}

const Value* Value::Find(std::string_view key) const {
  if (kind_ != Kind::kDict) return nullptr;
  for (const auto& [k, v] : dict_)
    if (k == key) return &v;
  return nullptr;
}

const char* Value::KindName(Kind k) {
  switch (k) {
    case Kind::kNull:
      return "null";
    case Kind::kBool:
      return "a boolean";
    case Kind::kInt:
      return "an integer";
    case Kind::kFloat:
      return "a number";
    case Kind::kString:
      return "a string";
    case Kind::kList:
      return "a list";
    case Kind::kDict:
      return "an object";
  }
  return "?";
}

std::string Where(const Value& v) {
  if (v.line() == 0) return "";
  return "line " + std::to_string(v.line()) + ", column " + std::to_string(v.column());
}

namespace {

constexpr int kMaxDepth = 200;

class Parser {
 public:
  Parser(std::string_view text, Syntax syntax, std::string_view source)
      : text_(text), py_(syntax == Syntax::kPython), source_(source) {
    line_starts_.push_back(0);
    for (size_t i = 0; i < text_.size(); ++i)
      if (text_[i] == '\n') line_starts_.push_back(i + 1);
  }

  Value ParseDocument() {
    SkipSpace();
    Value v = ParseValue(0);
    SkipSpace();
    if (pos_ != text_.size()) Fail("unexpected text after the end of the value");
    return v;
  }

 private:
  [[noreturn]] void Fail(const std::string& what) const {
    Value at;
    Position(at, std::min(pos_, text_.size()));
    throw InputError(std::string(source_) + ":" + std::to_string(at.line()) + ":" +
                     std::to_string(at.column()) + ": " + what);
  }

  void Position(Value& v, size_t at) const {
    auto it = std::upper_bound(line_starts_.begin(), line_starts_.end(), at);
    size_t line = static_cast<size_t>(it - line_starts_.begin());
    v.set_position(static_cast<int>(line), static_cast<int>(at - line_starts_[line - 1] + 1));
  }

  bool AtEnd() const { return pos_ >= text_.size(); }
  char Peek() const { return AtEnd() ? '\0' : text_[pos_]; }

  void SkipSpace() {
    while (!AtEnd()) {
      char c = text_[pos_];
      if (c == ' ' || c == '\t' || c == '\n' || c == '\r') {
        ++pos_;
      } else if (py_ && c == '#') {
        while (!AtEnd() && text_[pos_] != '\n') ++pos_;
      } else if (py_ && c == '\\' && pos_ + 1 < text_.size() && text_[pos_ + 1] == '\n') {
        pos_ += 2;  // explicit line continuation
      } else {
        break;
      }
    }
  }

  bool StartsWith(std::string_view w) const { return text_.substr(pos_).starts_with(w); }

  bool IsIdentChar(char c) const {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_';
  }

  bool Keyword(std::string_view w) {
    if (!StartsWith(w)) return false;
    size_t end = pos_ + w.size();
    if (end < text_.size() && IsIdentChar(text_[end])) return false;
    pos_ = end;
    return true;
  }

  Value ParseValue(int depth) {
    if (depth > kMaxDepth) Fail("nesting deeper than " + std::to_string(kMaxDepth) + " levels");
    SkipSpace();
    if (AtEnd()) Fail("unexpected end of input, expected a value");
    size_t start = pos_;
    Value v;
    char c = Peek();
    if (c == '{') {
      v = ParseDict(depth);
    } else if (c == '[' || (py_ && c == '(')) {
      v = ParseList(depth);
    } else if (c == '"' || (py_ && c == '\'')) {
      v = Value::String(ParseString());
    } else if (c == '-' || c == '+' || (c >= '0' && c <= '9') || c == '.') {
      v = ParseNumber();
    } else if (Keyword("true") || (py_ && Keyword("True"))) {
      v = Value::Bool(true);
    } else if (Keyword("false") || (py_ && Keyword("False"))) {
      v = Value::Bool(false);
    } else if (Keyword("null") || (py_ && Keyword("None"))) {
      v = Value::Null();
    } else if (py_ && Keyword("float")) {
      v = ParseFloatCall();
    } else if (py_ && (Keyword("inf") || Keyword("Infinity"))) {
      v = Value::Float(std::numeric_limits<double>::infinity());
    } else {
      Fail(std::string("unexpected character '") + Printable(c) + "', expected a value");
    }
    Position(v, start);
    return v;
  }

  static std::string Printable(char c) {
    if (c >= 32 && c < 127) return std::string(1, c);
    char buf[8];
    std::snprintf(buf, sizeof buf, "\\x%02x", static_cast<unsigned char>(c));
    return buf;
  }

  Value ParseFloatCall() {
    SkipSpace();
    if (Peek() != '(') Fail("expected '(' after float");
    ++pos_;
    SkipSpace();
    Value arg = ParseValue(kMaxDepth);
    SkipSpace();
    if (Peek() != ')') Fail("expected ')' to close float(...)");
    ++pos_;
    if (arg.is_number()) return Value::Float(arg.as_number());
    if (!arg.is_string()) Fail("float(...) takes a number or a string");
    std::string s = arg.as_string();
    for (auto& ch : s) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
    if (s == "inf" || s == "+inf" || s == "infinity")
      return Value::Float(std::numeric_limits<double>::infinity());
    if (s == "-inf" || s == "-infinity")
      return Value::Float(-std::numeric_limits<double>::infinity());
    if (s == "nan") return Value::Float(std::numeric_limits<double>::quiet_NaN());
    char* end = nullptr;
    double d = std::strtod(s.c_str(), &end);
    if (s.empty() || end != s.c_str() + s.size()) Fail("float('" + s + "') is not a number");
    return Value::Float(d);
  }

  Value ParseNumber() {
    size_t start = pos_;
    if (Peek() == '-' || (py_ && Peek() == '+')) ++pos_;
    if (py_ && (Keyword("inf") || Keyword("Infinity"))) {
      double inf = std::numeric_limits<double>::infinity();
      return Value::Float(text_[start] == '-' ? -inf : inf);
    }
    bool is_float = false;
    size_t digits = 0;
    while (!AtEnd() && std::isdigit(static_cast<unsigned char>(Peek()))) {
      ++pos_;
      ++digits;
    }
    if (!py_ && digits > 1 && text_[start + (text_[start] == '-' ? 1 : 0)] == '0')
      Fail("numbers must not have leading zeros");
    if (Peek() == '.') {
      is_float = true;
      ++pos_;
      size_t frac = 0;
      while (!AtEnd() && std::isdigit(static_cast<unsigned char>(Peek()))) {
        ++pos_;
        ++frac;
      }
      if (!py_ && frac == 0) Fail("expected digits after the decimal point");
      digits += frac;
    }
    if (digits == 0) Fail("malformed number");
    if (Peek() == 'e' || Peek() == 'E') {
      is_float = true;
      ++pos_;
      if (Peek() == '+' || Peek() == '-') ++pos_;
      size_t exp = 0;
      while (!AtEnd() && std::isdigit(static_cast<unsigned char>(Peek()))) {
        ++pos_;
        ++exp;
      }
      if (exp == 0) Fail("malformed exponent");
    }
    if (!AtEnd() && IsIdentChar(Peek())) Fail("malformed number");
    std::string num(text_.substr(start, pos_ - start));
    if (num[0] == '+') num.erase(0, 1);
    if (!is_float) {
      int64_t i = 0;
      auto [p, ec] = std::from_chars(num.data(), num.data() + num.size(), i);
      if (ec == std::errc() && p == num.data() + num.size()) return Value::Int(i);
      // Out of the 64-bit range: keep it as a double, as JSON readers do.
    }
    char* end = nullptr;
    double d = std::strtod(num.c_str(), &end);
    return Value::Float(d);
  }

  static void AppendUtf8(std::string& out, uint32_t cp) {
    if (cp < 0x80) {
      out += static_cast<char>(cp);
    } else if (cp < 0x800) {
      out += static_cast<char>(0xC0 | (cp >> 6));
      out += static_cast<char>(0x80 | (cp & 0x3F));
    } else if (cp < 0x10000) {
      out += static_cast<char>(0xE0 | (cp >> 12));
      out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
      out += static_cast<char>(0x80 | (cp & 0x3F));
    } else {
      out += static_cast<char>(0xF0 | (cp >> 18));
      out += static_cast<char>(0x80 | ((cp >> 12) & 0x3F));
      out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
      out += static_cast<char>(0x80 | (cp & 0x3F));
    }
  }

  uint32_t ParseHex4() {
    if (pos_ + 4 > text_.size()) Fail("truncated \\u escape");
    uint32_t v = 0;
    for (int k = 0; k < 4; ++k) {
      char c = text_[pos_++];
      v <<= 4;
      if (c >= '0' && c <= '9') {
        v |= static_cast<uint32_t>(c - '0');
      } else if (c >= 'a' && c <= 'f') {
        v |= static_cast<uint32_t>(c - 'a' + 10);
      } else if (c >= 'A' && c <= 'F') {
        v |= static_cast<uint32_t>(c - 'A' + 10);
      } else {
        Fail("bad hex digit in \\u escape");
      }
    }
    return v;
  }

  std::string ParseString() {
    char q = Peek();
    bool triple = py_ && StartsWith(std::string(3, q));
    pos_ += triple ? 3 : 1;
    std::string out;
    while (true) {
      if (AtEnd()) Fail("unterminated string");
      char c = text_[pos_];
      if (triple) {
        if (StartsWith(std::string(3, q))) {
          pos_ += 3;
          return out;
        }
      } else if (c == q) {
        ++pos_;
        return out;
      }
      if (c == '\n' && !triple) Fail("line break inside a string");
      if (!py_ && static_cast<unsigned char>(c) < 0x20) Fail("control character inside a string");
      if (c == '\\') {
        ++pos_;
        if (AtEnd()) Fail("unterminated escape");
        char e = text_[pos_++];
        switch (e) {
          case 'n':
            out += '\n';
            break;
          case 't':
            out += '\t';
            break;
          case 'r':
            out += '\r';
            break;
          case 'b':
            out += '\b';
            break;
          case 'f':
            out += '\f';
            break;
          case '/':
            out += '/';
            break;
          case '\\':
            out += '\\';
            break;
          case '"':
            out += '"';
            break;
          case '\'':
            if (!py_) Fail("invalid escape \\' in JSON");
            out += '\'';
            break;
          case '\n':
            if (!py_) Fail("invalid escape");
            break;
          case 'u': {
            uint32_t cp = ParseHex4();
            if (cp >= 0xD800 && cp < 0xDC00) {
              if (!StartsWith("\\u")) Fail("unpaired surrogate in \\u escape");
              pos_ += 2;
              uint32_t lo = ParseHex4();
              if (lo < 0xDC00 || lo >= 0xE000) Fail("unpaired surrogate in \\u escape");
              cp = 0x10000 + ((cp - 0xD800) << 10) + (lo - 0xDC00);
            } else if (cp >= 0xDC00 && cp < 0xE000) {
              Fail("unpaired surrogate in \\u escape");
            }
            AppendUtf8(out, cp);
            break;
          }
          default:
            Fail(std::string("invalid escape \\") + Printable(e));
        }
        continue;
      }
      out += c;
      ++pos_;
    }
  }

  Value ParseList(int depth) {
    char close = Peek() == '[' ? ']' : ')';
    ++pos_;
    Value::List items;
    SkipSpace();
    if (Peek() == close) {
      ++pos_;
      return Value::MakeList(std::move(items));
    }
    while (true) {
      items.push_back(ParseValue(depth + 1));
      SkipSpace();
      if (Peek() == ',') {
        ++pos_;
        SkipSpace();
        if (Peek() == close) {
          if (!py_) Fail("trailing comma in a list");
          ++pos_;
          break;
        }
        continue;
      }
      if (Peek() == close) {
        ++pos_;
        break;
      }
      if (AtEnd()) Fail(std::string("unterminated list, expected '") + close + "'");
      Fail(std::string("expected ',' or '") + close + "' in a list");
    }
    return Value::MakeList(std::move(items));
  }

  Value ParseDict(int depth) {
    ++pos_;
    Value::Dict items;
    SkipSpace();
    if (Peek() == '}') {
      ++pos_;
      return Value::MakeDict(std::move(items));
    }
    while (true) {
      SkipSpace();
      if (!(Peek() == '"' || (py_ && Peek() == '\''))) {
        if (AtEnd()) Fail("unterminated object, expected '}'");
        Fail("expected a string key");
      }
      std::string key = ParseString();
      SkipSpace();
      if (Peek() != ':') Fail("expected ':' after the key \"" + key + "\"");
      ++pos_;
      Value v = ParseValue(depth + 1);
      for (const auto& kv : items)
        if (kv.first == key) Fail("duplicate key \"" + key + "\"");
      items.emplace_back(std::move(key), std::move(v));
      SkipSpace();
      if (Peek() == ',') {
        ++pos_;
        SkipSpace();
        if (Peek() == '}') {
          if (!py_) Fail("trailing comma in an object");
          ++pos_;
          break;
        }
        continue;
      }
      if (Peek() == '}') {
        ++pos_;
        break;
      }
      if (AtEnd()) Fail("unterminated object, expected '}'");
      Fail("expected ',' or '}' in an object");
    }
    return Value::MakeDict(std::move(items));
  }

  std::string_view text_;
  bool py_;
  std::string_view source_;
  size_t pos_ = 0;
  std::vector<size_t> line_starts_;
};

void AppendJson(std::string& out, const Value& v, bool spaced) {
  switch (v.kind()) {
    case Value::Kind::kNull:
      out += "null";
      break;
    case Value::Kind::kBool:
      out += v.as_bool() ? "true" : "false";
      break;
    case Value::Kind::kInt:
      AppendJsonInt(out, v.as_int());
      break;
    case Value::Kind::kFloat:
      AppendJsonNumber(out, v.as_number());
      break;
    case Value::Kind::kString:
      AppendJsonString(out, v.as_string());
      break;
    case Value::Kind::kList: {
      out += '[';
      bool first = true;
      for (const auto& item : v.as_list()) {
        if (!first) out += spaced ? ", " : ",";
        first = false;
        AppendJson(out, item, spaced);
      }
      out += ']';
      break;
    }
    case Value::Kind::kDict: {
      out += '{';
      bool first = true;
      for (const auto& [k, item] : v.as_dict()) {
        if (!first) out += spaced ? ", " : ",";
        first = false;
        AppendJsonString(out, k);
        out += spaced ? ": " : ":";
        AppendJson(out, item, spaced);
      }
      out += '}';
      break;
    }
  }
}

}  // namespace

Value ParseLiteral(std::string_view text, Syntax syntax, std::string_view source_name) {
  Parser p(text, syntax, source_name);
  return p.ParseDocument();
}

void AppendJsonInt(std::string& out, int64_t i) {
  char buf[24];
  auto [p, ec] = std::to_chars(buf, buf + sizeof buf, i);
  out.append(buf, p);
}

void AppendJsonNumber(std::string& out, double d) {
  if (std::isnan(d)) {
    out += "NaN";  // as Python's json module writes it; not strict JSON
    return;
  }
  if (std::isinf(d)) {
    out += d > 0 ? "Infinity" : "-Infinity";
    return;
  }
  if (d == std::floor(d) && std::fabs(d) < 9.0e15) {
    AppendJsonInt(out, static_cast<int64_t>(d));
    return;
  }
  char buf[32];
  auto [p, ec] = std::to_chars(buf, buf + sizeof buf, d);  // shortest round-trip form
  out.append(buf, p);
}

void AppendJsonString(std::string& out, std::string_view s) {
  out += '"';
  for (char c : s) {
    switch (c) {
      case '"':
        out += "\\\"";
        break;
      case '\\':
        out += "\\\\";
        break;
      case '\n':
        out += "\\n";
        break;
      case '\t':
        out += "\\t";
        break;
      case '\r':
        out += "\\r";
        break;
      default:
        if (static_cast<unsigned char>(c) < 0x20) {
          char buf[8];
          std::snprintf(buf, sizeof buf, "\\u%04x", static_cast<unsigned char>(c));
          out += buf;
        } else {
          out += c;
        }
    }
  }
  out += '"';
}

std::string ToJson(const Value& v, bool spaced) {
  std::string out;
  AppendJson(out, v, spaced);
  return out;
}

}  // namespace goat
