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

Tensor::Tensor(const Tensor& o) : shape_(o.shape_), size_(o.size_), data_(o.ptr_, o.ptr_ + o.size_) {
  ptr_ = data_.data();
}

Tensor& Tensor::operator=(const Tensor& o) {
  if (this == &o) return *this;
  if (view_) {
    view_ = false;
    data_.clear();
  }
  shape_ = o.shape_;
  size_ = o.size_;
  if (static_cast<int64_t>(data_.size()) < size_) data_.resize(size_);
  ptr_ = data_.data();
  std::copy(o.ptr_, o.ptr_ + o.size_, ptr_);
  return *this;
}

Tensor::Tensor(Tensor&& o) noexcept
    : shape_(std::move(o.shape_)), size_(o.size_), data_(std::move(o.data_)), ptr_(o.ptr_), view_(o.view_) {
  if (!view_) ptr_ = data_.data();
  o.size_ = 0;
  o.ptr_ = nullptr;
  o.view_ = false;
  o.shape_.clear();
}

Tensor& Tensor::operator=(Tensor&& o) noexcept {
  if (this == &o) return *this;
  shape_ = std::move(o.shape_);
  size_ = o.size_;
  data_ = std::move(o.data_);
  view_ = o.view_;
  ptr_ = view_ ? o.ptr_ : data_.data();
  o.size_ = 0;
  o.ptr_ = nullptr;
  o.view_ = false;
  o.shape_.clear();
  return *this;
}

Tensor Tensor::RowsView(const Tensor& src, int64_t first, int64_t count) {
  GOAT_CHECK(src.rank() >= 1 && first >= 0 && count >= 0 && first + count <= src.dim(0),
             "Tensor::RowsView: rows out of range");
  Tensor v;
  v.shape_ = src.shape_;
  v.shape_[0] = static_cast<int>(count);
  const int64_t row = src.dim(0) ? src.size_ / src.dim(0) : 0;
  v.size_ = count * row;
  v.ptr_ = const_cast<float*>(src.ptr_) + first * row;
  v.view_ = true;
  return v;
}

void Tensor::Resize(std::vector<int> shape, float fill) {
  const int64_t n = NumElements(shape);
  GOAT_CHECK(!view_ || n <= size_, "Tensor::Resize: a view cannot grow");
  size_ = n;
  shape_ = std::move(shape);
  if (view_) return;
  if (static_cast<int64_t>(data_.size()) < size_) data_.resize(size_, fill);
  ptr_ = data_.data();
}

std::string Tensor::ShapeString() const { return nn::ShapeString(shape_); }

}  // namespace goat::nn
