#include "game/action_json.h"

#include <cctype>

#include "game/check.h"
#include "game/overcooked.h"

namespace goat::overcooked {

namespace {
constexpr const char* kJson[] = {"[0,-1]", "[0,1]", "[1,0]", "[-1,0]", "[0,0]", "\"interact\""};

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}
}  // namespace

const char* ActionJson(int action) {
  GOAT_CHECK(action >= 0 && action < kNumActions, "ActionJson: action out of range");
  return kJson[action];
}

void AppendJointActionJson(std::string& out, const uint8_t* joint, int players) {
  out += '[';
  for (int i = 0; i < players; ++i) {
    if (i) out += ',';
    out += ActionJson(joint[i]);
  }
  out += ']';
}

std::string JointActionJson(const uint8_t* joint, int players) {
  std::string s;
  AppendJointActionJson(s, joint, players);
  return s;
}

int ActionFromValue(const Value& v, const std::string& where) {
  if (v.is_int() && v.as_int() >= 0 && v.as_int() < kNumActions) return static_cast<int>(v.as_int());
  if (v.is_string()) {
    const std::string s = Lower(v.as_string());
    if (s == "interact") return kInteract;
    if (s == "stay") return kStay;
  }
  if (v.is_list() && v.as_list().size() == 2 && v.as_list()[0].is_int() && v.as_list()[1].is_int()) {
    const int64_t dx = v.as_list()[0].as_int(), dy = v.as_list()[1].as_int();
    if (dx == 0 && dy == -1) return kNorth;
    if (dx == 0 && dy == 1) return kSouth;
    if (dx == 1 && dy == 0) return kEast;
    if (dx == -1 && dy == 0) return kWest;
    if (dx == 0 && dy == 0) return kStay;
  }
  throw InputError(where + ": not an action (0..5, [dx, dy], [0, 0] or \"interact\"): " + ToJson(v));
}

std::vector<uint8_t> JointActionFromValue(const Value& v, int players, const std::string& where) {
  if (!v.is_list() || static_cast<int>(v.as_list().size()) != players)
    throw InputError(where + ": a joint action is a list of " + std::to_string(players) + " actions");
  std::vector<uint8_t> out;
  for (const Value& a : v.as_list()) out.push_back(static_cast<uint8_t>(ActionFromValue(a, where)));
  return out;
}

}  // namespace goat::overcooked
