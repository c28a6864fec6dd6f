// The weights that travel to the workers: the learner's actor and critic (its critic's network
// configuration as JSON) and partners' actors, as safetensors with "actor." / "critic." prefixes.
#pragma once

#include <map>
#include <nlohmann/json.hpp>
#include <string>

#include "agents/policy.h"

namespace goat::training::remote {

nlohmann::json NetConfigJson(const agents::NetConfig& c);
// Throws InputError when out of range.
agents::NetConfig ParseNetConfig(const nlohmann::json& j);
std::map<std::string, nn::Tensor> Prefixed(nn::Module& m, const std::string& prefix);
std::map<std::string, nn::Tensor> Unprefixed(const std::map<std::string, nn::Tensor>& all, const std::string& prefix);

}  // namespace goat::training::remote
