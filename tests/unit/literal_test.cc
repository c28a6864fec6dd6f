#include "game/literal.h"

#include <gtest/gtest.h>

#include <cmath>

#include "game/check.h"

namespace goat {
namespace {

TEST(Literal, ParsesJson) {
  Value v =
      ParseLiteral(R"({"a": [1, -2, 3.5, 1e3], "b": {"c": null, "d": true}, "s": "x\"\u00e9"})",
                   Syntax::kJson, "t");
  ASSERT_TRUE(v.is_dict());
  EXPECT_EQ(v.Find("a")->as_list()[1].as_int(), -2);
  EXPECT_DOUBLE_EQ(v.Find("a")->as_list()[2].as_number(), 3.5);
  EXPECT_DOUBLE_EQ(v.Find("a")->as_list()[3].as_number(), 1000);
  EXPECT_TRUE(v.Find("b")->Find("c")->is_null());
  EXPECT_EQ(v.Find("s")->as_string(), "x\"\xc3\xa9");
}

TEST(Literal, ParsesPythonLayoutSyntax) {
  Value v = ParseLiteral(
      "{\n\t'grid': \"\"\"XX\n   X1\"\"\",  # comment\n \"o\": float('inf'), 'n': None, 't': "
      "(True, False,),\n}",
      Syntax::kPython, "t");
  EXPECT_EQ(v.Find("grid")->as_string(), "XX\n   X1");
  EXPECT_TRUE(std::isinf(v.Find("o")->as_number()));
  EXPECT_TRUE(v.Find("n")->is_null());
  EXPECT_EQ(v.Find("t")->as_list().size(), 2u);
}

TEST(Literal, JsonIsStrict) {
  for (const char* bad :
       {"{'a': 1}", "[1, 2,]", "{\"a\": None}", "[01]", "[1.]", "{\"a\" 1}", "[1 2]", "\"abc", "[",
        "{", "", "nul", "[1]x", "{\"a\": 1, \"a\": 2}", "\"\\q\"", "\"\\ud800\""})
    EXPECT_THROW(ParseLiteral(bad, Syntax::kJson, "t"), InputError) << bad;
}

TEST(Literal, ErrorsNameLineAndColumn) {
  try {
    ParseLiteral("{\n  \"a\": [1,\n  2 3]\n}", Syntax::kJson, "file.json");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_STREQ(e.what(), "file.json:3:5: expected ',' or ']' in a list");
  }
}

TEST(Literal, DeepNestingIsRefusedNotACrash) {
  std::string deep(100000, '[');
  EXPECT_THROW(ParseLiteral(deep, Syntax::kJson, "t"), InputError);
  std::string ok = std::string(150, '[') + std::string(150, ']');
  EXPECT_NO_THROW(ParseLiteral(ok, Syntax::kJson, "t"));
}

TEST(Literal, JsonRoundTrip) {
  const char* text = R"({"a":[1,-2,3.5,"x\ny"],"b":{"c":null,"d":true,"e":false},"f":0.1})";
  Value v = ParseLiteral(text, Syntax::kJson, "t");
  EXPECT_EQ(ToJson(v), text);
  EXPECT_EQ(ToJson(ParseLiteral(ToJson(v), Syntax::kJson, "t")), text);
}

TEST(Literal, NumbersPrintShortestRoundTrip) {
  std::string s;
  AppendJsonNumber(s, 20.0);
  s += ' ';
  AppendJsonNumber(s, 0.1);
  s += ' ';
  AppendJsonNumber(s, 283.70315979438925);
  EXPECT_EQ(s, "20 0.1 283.70315979438925");
  for (double d : {1.0 / 3, 4.9e-7, 123456.789, -2.5}) {
    std::string t;
    AppendJsonNumber(t, d);
    EXPECT_EQ(ParseLiteral(t, Syntax::kJson, "t").as_number(), d);
  }
}

}  // namespace
}  // namespace goat
