// A dense float32 tensor with a shape, stored row-major (last dimension fastest), and Eigen views.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <initializer_list>
#include <string>
#include <vector>

namespace goat::nn {

using Matrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using MatrixMap = Eigen::Map<Matrix>;
using ConstMatrixMap = Eigen::Map<const Matrix>;
using Vector = Eigen::Matrix<float, Eigen::Dynamic, 1>;

class Tensor {
 public:
  Tensor() = default;
  explicit Tensor(std::vector<int> shape, float fill = 0.f) { Resize(std::move(shape), fill); }
  // Copies own their data (a copy of a view is an ordinary tensor); moves keep what they move.
  Tensor(const Tensor& o);
  Tensor& operator=(const Tensor& o);
  Tensor(Tensor&& o) noexcept;
  Tensor& operator=(Tensor&& o) noexcept;

  // A view of rows [first, first + count) of src's first dimension, without a copy: src's storage
  // must outlive the view and not be resized meanwhile. A view cannot be resized.
  static Tensor RowsView(const Tensor& src, int64_t first, int64_t count);
  bool is_view() const { return view_; }

  // Changes the shape; existing storage is reused when large enough. New values are `fill`
  // only when the storage grows.
  void Resize(std::vector<int> shape, float fill = 0.f);
  void SetZero() { std::fill(ptr_, ptr_ + (view_ ? size_ : static_cast<int64_t>(data_.size())), 0.f); }
  void Fill(float v) { std::fill(ptr_, ptr_ + (view_ ? size_ : static_cast<int64_t>(data_.size())), v); }

  const std::vector<int>& shape() const { return shape_; }
  int rank() const { return static_cast<int>(shape_.size()); }
  int dim(int i) const { return shape_[i < 0 ? shape_.size() + i : i]; }
  int64_t size() const { return size_; }
  float* data() { return ptr_; }
  const float* data() const { return ptr_; }
  float& operator[](int64_t i) { return ptr_[i]; }
  float operator[](int64_t i) const { return ptr_[i]; }
  std::string ShapeString() const;

  // The tensor as a [rows, size/rows] row-major matrix.
  MatrixMap Mat(int64_t rows) { return MatrixMap(data(), rows, size_ / rows); }
  ConstMatrixMap Mat(int64_t rows) const { return ConstMatrixMap(data(), rows, size_ / rows); }
  // [product of all but the last dimension, last dimension].
  MatrixMap Rows() { return Mat(size_ / shape_.back()); }
  ConstMatrixMap Rows() const { return Mat(size_ / shape_.back()); }

 private:
  std::vector<int> shape_;
  int64_t size_ = 0;
  std::vector<float, Eigen::aligned_allocator<float>> data_;
  float* ptr_ = nullptr;  // data_.data(), or a view's rows of another tensor
  bool view_ = false;
};

int64_t NumElements(const std::vector<int>& shape);
std::string ShapeString(const std::vector<int>& shape);

}  // namespace goat::nn
