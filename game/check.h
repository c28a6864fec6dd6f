// Error handling for the whole project: programming bugs abort, bad input throws InputError.
#pragma once

#include <stdexcept>
#include <string>

namespace goat {

// Bad external input (files, configs, JSON, actions). The message names the problem so a user
// can act on it; callers at a boundary (CLI, server) catch it and report it.
class InputError : public std::runtime_error {
 public:
  explicit InputError(const std::string& what) : std::runtime_error(what) {}
};

[[noreturn]] void CheckFailed(const char* file, int line, const char* cond, const std::string& msg);

}  // namespace goat

// A violated internal invariant: a bug in this code base, never a consequence of user input.
#define GOAT_CHECK(cond, msg)                                           \
  do {                                                                  \
    if (!(cond)) ::goat::CheckFailed(__FILE__, __LINE__, #cond, (msg)); \
  } while (0)
