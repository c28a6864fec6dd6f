#include <algorithm>

#include "game/overcooked.h"

namespace goat::overcooked {
namespace embedded {
struct Entry {
  const char* name;
  const char* text;
};
extern const Entry kLayouts[];
extern const int kNumLayouts;
}  // namespace embedded

std::vector<std::string> BundledLayoutNames() {
  std::vector<std::string> names;
  for (int i = 0; i < embedded::kNumLayouts; ++i) names.emplace_back(embedded::kLayouts[i].name);
  std::sort(names.begin(), names.end());
  return names;
}

const char* BundledLayoutText(std::string_view name) {
  for (int i = 0; i < embedded::kNumLayouts; ++i)
    if (name == embedded::kLayouts[i].name) return embedded::kLayouts[i].text;
  return nullptr;
}

}  // namespace goat::overcooked
