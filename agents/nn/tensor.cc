#include "agents/nn/tensor.h"

#include "game/check.h"

namespace goat::nn {

int64_t NumElements(const std::vector<int>& shape) {
  int64_t n = 1;
  for (int d : shape) {
    GOAT_CHECK(d >= 0, "negative tensor dimension");
    n *= d;
  }
  return n;
}

std::string ShapeString(const std::vector<int>& shape) {
  std::string s = "[";
  for (size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  return s + "]";
}

void Tensor::Resize(std::vector<int> shape, float fill) {
  size_ = NumElements(shape);
  shape_ = std::move(shape);
  if (static_cast<int64_t>(data_.size()) < size_) data_.resize(size_, fill);
}

std::string Tensor::ShapeString() const { return nn::ShapeString(shape_); }

}  // namespace goat::nn
