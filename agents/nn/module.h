// Parameters and modules: a network is declared once as a tree of modules, and its parameters
// are found, initialised, optimised, saved and loaded by their dotted names ("conv1.weight").
#pragma once

#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "agents/nn/tensor.h"

namespace goat::nn {

struct Parameter {
  Tensor value;
  Tensor grad;  // same shape, accumulated by Backward
  // Bumped whenever `value` changes (optimiser steps, LoadState, initialisation, Touch): layers
  // that keep a derived form of a weight (Conv2d3x3's tap-major copy) rebuild it when it moves.
  // Code that writes `value` directly must call Touch() afterwards.
  uint64_t version = 0;
  void Touch() { ++version; }
};

using NamedParameters = std::vector<std::pair<std::string, Parameter*>>;

class Module {
 public:
  Module() = default;
  Module(const Module&) = delete;
  Module& operator=(const Module&) = delete;
  virtual ~Module() = default;

  // Every parameter of this module and its children, depth first in declaration order.
  NamedParameters Parameters();
  void ZeroGrad();
  int64_t NumParameters();
  // Copies values from `values` (name → tensor). Every parameter must be present with the same
  // shape and no extra names may appear; throws InputError naming the first mismatch.
  void LoadState(const std::map<std::string, Tensor>& values);
  std::map<std::string, Tensor> State();

 protected:
  Parameter& AddParameter(const std::string& name, std::vector<int> shape);
  void AddModule(const std::string& name, Module& child);

 private:
  void Collect(const std::string& prefix, NamedParameters& out);
  std::vector<std::pair<std::string, std::unique_ptr<Parameter>>> params_;
  std::vector<std::pair<std::string, Module*>> children_;
};

}  // namespace goat::nn
