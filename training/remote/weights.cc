#include "training/remote/weights.h"

#include "game/check.h"

namespace goat::training::remote {

using nlohmann::json;

json NetConfigJson(const agents::NetConfig& c) {
  return {{"width", c.width},     {"height", c.height},       {"channels", c.channels},
          {"hidden", c.hidden},   {"outputs", c.outputs},     {"recurrent", c.recurrent},
          {"head_gain", c.head_gain}, {"conv", {c.conv[0], c.conv[1], c.conv[2]}}};
}

agents::NetConfig ParseNetConfig(const json& j) {
  agents::NetConfig c;
  c.width = j.at("width").get<int>();
  c.height = j.at("height").get<int>();
  c.channels = j.at("channels").get<int>();
  c.hidden = j.at("hidden").get<int>();
  c.outputs = j.at("outputs").get<int>();
  c.recurrent = j.at("recurrent").get<bool>();
  c.head_gain = j.at("head_gain").get<float>();
  for (int i = 0; i < 3; ++i) c.conv[i] = j.at("conv").at(i).get<int>();
  if (c.width < 1 || c.height < 1 || c.width > 64 || c.height > 64 || c.channels < 1 || c.channels > 512 ||
      c.hidden < 1 || c.hidden > 4096 || c.outputs < 1 || c.outputs > 64)
    throw InputError("critic configuration out of range");
  return c;
}

std::map<std::string, nn::Tensor> Prefixed(nn::Module& m, const std::string& prefix) {
  std::map<std::string, nn::Tensor> out;
  for (auto& [name, t] : m.State()) out[prefix + name] = t;
  return out;
}

std::map<std::string, nn::Tensor> Unprefixed(const std::map<std::string, nn::Tensor>& all, const std::string& prefix) {
  std::map<std::string, nn::Tensor> out;
  for (const auto& [name, t] : all)
    if (name.rfind(prefix, 0) == 0) out[name.substr(prefix.size())] = t;
  return out;
}

}  // namespace goat::training::remote
