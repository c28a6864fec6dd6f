// overcooked_ai's JSON form of actions, written and read in one place (the server's replay
// recorder, the replay renderer, the human-data importer and `goat simulate` all use it):
//   NORTH [0, -1]   SOUTH [0, 1]   EAST [1, 0]   WEST [-1, 0]   STAY [0, 0]   INTERACT "interact"
// Reading also takes the action codes 0..5 (this project's order) and, for the two that have
// names, "interact" and "stay" in any letter case.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "game/literal.h"

namespace goat::overcooked {

// The JSON text of an action code 0..5 ("[0,-1]" … "[0,0]", "\"interact\"").
const char* ActionJson(int action);
// "[a, b, …]" of a joint action, each in ActionJson form.
std::string JointActionJson(const uint8_t* joint, int players);
void AppendJointActionJson(std::string& out, const uint8_t* joint, int players);

// One action from its JSON / Python-literal value; InputError naming `where` otherwise.
int ActionFromValue(const Value& v, const std::string& where);
// A joint action of `players` actions (a list); InputError naming `where` otherwise.
std::vector<uint8_t> JointActionFromValue(const Value& v, int players, const std::string& where);

}  // namespace goat::overcooked
