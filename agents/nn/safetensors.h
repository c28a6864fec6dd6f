// The safetensors file format: an 8-byte little-endian header length, a JSON header mapping each
// tensor name to {dtype, shape, data_offsets} (plus an optional "__metadata__" of strings), then
// the raw little-endian data. Only float32 ("F32") tensors are read and written.
#pragma once

#include <map>
#include <string>

#include "agents/nn/tensor.h"

namespace goat::nn {

struct SafetensorsFile {
  std::map<std::string, Tensor> tensors;
  std::map<std::string, std::string> metadata;
};

// Writes atomically (a temporary file renamed into place). Throws InputError on I/O errors.
void WriteSafetensors(const std::string& path, const std::map<std::string, Tensor>& tensors,
                      const std::map<std::string, std::string>& metadata = {});
// Reads and validates; throws InputError naming the file and the problem (truncated file, bad
// header, unsupported dtype, offsets out of range or overlapping, size/shape mismatch).
SafetensorsFile ReadSafetensors(const std::string& path);
SafetensorsFile ParseSafetensors(const std::string& bytes, const std::string& source);
std::string SerializeSafetensors(const std::map<std::string, Tensor>& tensors,
                                 const std::map<std::string, std::string>& metadata);

}  // namespace goat::nn
