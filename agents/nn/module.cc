#include "agents/nn/module.h"

#include "game/check.h"

namespace goat::nn {

Parameter& Module::AddParameter(const std::string& name, std::vector<int> shape) {
  for (const auto& p : params_) GOAT_CHECK(p.first != name, "duplicate parameter " + name);
  auto p = std::make_unique<Parameter>();
  p->value.Resize(shape);
  p->grad.Resize(shape);
  params_.emplace_back(name, std::move(p));
  return *params_.back().second;
}

void Module::AddModule(const std::string& name, Module& child) {
  for (const auto& c : children_) GOAT_CHECK(c.first != name, "duplicate module " + name);
  children_.emplace_back(name, &child);
}

void Module::Collect(const std::string& prefix, NamedParameters& out) {
  for (auto& [n, p] : params_) out.emplace_back(prefix + n, p.get());
  for (auto& [n, c] : children_) c->Collect(prefix + n + ".", out);
}

NamedParameters Module::Parameters() {
  NamedParameters out;
  Collect("", out);
  return out;
}

void Module::ZeroGrad() {
  for (auto& [n, p] : Parameters()) p->grad.SetZero();
}

int64_t Module::NumParameters() {
  int64_t n = 0;
  for (auto& [name, p] : Parameters()) n += p->value.size();
  return n;
}

void Module::LoadState(const std::map<std::string, Tensor>& values) {
  NamedParameters params = Parameters();
  for (auto& [name, p] : params) {
    auto it = values.find(name);
    if (it == values.end())
      throw InputError("missing parameter '" + name + "' " + p->value.ShapeString());
    if (it->second.shape() != p->value.shape())
      throw InputError("parameter '" + name + "' has shape " + it->second.ShapeString() +
                       ", the network expects " + p->value.ShapeString());
  }
  if (values.size() != params.size())
    for (const auto& [name, t] : values) {
      bool known = false;
      for (auto& [n, p] : params) known |= n == name;
      if (!known)
        throw InputError("unexpected parameter '" + name + "' (not part of this network)");
    }
  for (auto& [name, p] : params) {
    const Tensor& t = values.at(name);
    std::copy(t.data(), t.data() + t.size(), p->value.data());
    p->Touch();
  }
}

std::map<std::string, Tensor> Module::State() {
  std::map<std::string, Tensor> out;
  for (auto& [name, p] : Parameters()) out[name] = p->value;
  return out;
}

}  // namespace goat::nn
