// A small reader and writer for JSON and for the Python dictionary literals of `.layout` files.
//
// The game library depends on the standard library only, so it carries its own parser. One parser
// serves both syntaxes: strict JSON, and the Python literal subset used by overcooked_ai layout
// files (single/triple-quoted strings, None/True/False, trailing commas, tuples, comments and
// float('inf')).
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace goat {

class Value {
 public:
  enum class Kind { kNull, kBool, kInt, kFloat, kString, kList, kDict };
  using Dict = std::vector<std::pair<std::string, Value>>;  // keeps key order
  using List = std::vector<Value>;

  Value() = default;
  static Value Null() { return Value(); }
  static Value Bool(bool b);
  static Value Int(int64_t i);
  static Value Float(double f);
  static Value String(std::string s);
  static Value MakeList(List l);
  static Value MakeDict(Dict d);

  Kind kind() const { return kind_; }
  bool is_null() const { return kind_ == Kind::kNull; }
  bool is_bool() const { return kind_ == Kind::kBool; }
  bool is_int() const { return kind_ == Kind::kInt; }
  bool is_number() const { return kind_ == Kind::kInt || kind_ == Kind::kFloat; }
  bool is_string() const { return kind_ == Kind::kString; }
  bool is_list() const { return kind_ == Kind::kList; }
  bool is_dict() const { return kind_ == Kind::kDict; }

  bool as_bool() const { return b_; }
  int64_t as_int() const { return i_; }
  double as_number() const { return kind_ == Kind::kInt ? static_cast<double>(i_) : f_; }
  const std::string& as_string() const { return s_; }
  const List& as_list() const { return list_; }
  const Dict& as_dict() const { return dict_; }
  List& mutable_list() { return list_; }
  Dict& mutable_dict() { return dict_; }

  // Dictionary lookup; nullptr when absent or when this is not a dictionary.
  const Value* Find(std::string_view key) const;

  // Where the value started in its source text (1-based), 0 when built in code.
  int line() const { return line_; }
  int column() const { return col_; }
  void set_position(int line, int col) {
    line_ = line;
    col_ = col;
  }

  static const char* KindName(Kind k);

 private:
  Kind kind_ = Kind::kNull;
  bool b_ = false;
  int64_t i_ = 0;
  double f_ = 0;
  std::string s_;
  List list_;
  Dict dict_;
  int line_ = 0;
  int col_ = 0;
};

enum class Syntax { kJson, kPython };

// Parses a whole document; throws InputError "<source>:<line>:<col>: <problem>" on bad input.
// Nesting deeper than 200 levels is refused rather than risking the stack.
Value ParseLiteral(std::string_view text, Syntax syntax, std::string_view source_name);

// Compact JSON text of a value (no spaces), with ", " and ": " separators when `spaced`.
std::string ToJson(const Value& v, bool spaced = false);

// Appends JSON forms to `out`. Integral finite doubles are written as integers.
void AppendJsonNumber(std::string& out, double d);
void AppendJsonInt(std::string& out, int64_t i);
void AppendJsonString(std::string& out, std::string_view s);

// "line 3, column 7" style location of a value for error messages.
std::string Where(const Value& v);

}  // namespace goat
