#include "agents/nn/safetensors.h"

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "game/check.h"

namespace goat::nn {

namespace {
constexpr uint64_t kMaxHeader = 100u << 20;
static_assert(sizeof(float) == 4, "float32 expected");
}  // namespace

std::string SerializeSafetensors(const std::map<std::string, Tensor>& tensors,
                                 const std::map<std::string, std::string>& metadata) {
  nlohmann::json header = nlohmann::json::object();
  uint64_t offset = 0;
  for (const auto& [name, t] : tensors) {
    if (name == "__metadata__") throw InputError("a tensor may not be called __metadata__");
    uint64_t bytes = static_cast<uint64_t>(t.size()) * 4;
    header[name] = {
        {"dtype", "F32"}, {"shape", t.shape()}, {"data_offsets", {offset, offset + bytes}}};
    offset += bytes;
  }
  if (!metadata.empty()) header["__metadata__"] = metadata;
  std::string h = header.dump();
  while (h.size() % 8) h += ' ';  // data starts 8-byte aligned
  std::string out(8, '\0');
  uint64_t n = h.size();
  for (int i = 0; i < 8; ++i) out[i] = static_cast<char>((n >> (8 * i)) & 0xFF);
  out += h;
  for (const auto& [name, t] : tensors)
    out.append(reinterpret_cast<const char*>(t.data()), t.size() * 4);
  return out;
}

void WriteSafetensors(const std::string& path, const std::map<std::string, Tensor>& tensors,
                      const std::map<std::string, std::string>& metadata) {
  std::string bytes = SerializeSafetensors(tensors, metadata);
  std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw InputError("cannot write '" + tmp + "'");
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    out.flush();
    if (!out) throw InputError("writing '" + tmp + "' failed");
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0)
    throw InputError("cannot rename '" + tmp + "' to '" + path + "'");
}

SafetensorsFile ParseSafetensors(const std::string& bytes, const std::string& source) {
  auto fail = [&](const std::string& what) -> void { throw InputError(source + ": " + what); };
  if (bytes.size() < 8)
    fail("truncated: " + std::to_string(bytes.size()) +
         " bytes, a safetensors file starts with an 8-byte header length");
  uint64_t n = 0;
  for (int i = 0; i < 8; ++i)
    n |= static_cast<uint64_t>(static_cast<unsigned char>(bytes[i])) << (8 * i);
  if (n > kMaxHeader) fail("header length " + std::to_string(n) + " is larger than 100 MiB");
  if (n > bytes.size() - 8)
    fail("truncated: header length " + std::to_string(n) + " but only " +
         std::to_string(bytes.size() - 8) + " bytes follow");
  nlohmann::json header;
  try {
    header = nlohmann::json::parse(bytes.begin() + 8,
                                   bytes.begin() + 8 + static_cast<std::ptrdiff_t>(n));
  } catch (const nlohmann::json::exception& e) {
    fail(std::string("header is not valid JSON: ") + e.what());
  }
  if (!header.is_object()) fail("header must be a JSON object");
  const uint64_t data_size = bytes.size() - 8 - n;
  const char* data = bytes.data() + 8 + n;
  SafetensorsFile out;
  struct Span {
    uint64_t begin, end;
    std::string name;
  };
  std::vector<Span> spans;
  for (auto it = header.begin(); it != header.end(); ++it) {
    const std::string& name = it.key();
    const auto& e = it.value();
    if (name == "__metadata__") {
      if (!e.is_object()) fail("__metadata__ must be an object of strings");
      for (auto m = e.begin(); m != e.end(); ++m) {
        if (!m.value().is_string()) fail("__metadata__." + m.key() + " must be a string");
        out.metadata[m.key()] = m.value().get<std::string>();
      }
      continue;
    }
    std::string what = "tensor '" + name + "'";
    if (!e.is_object()) fail(what + ": entry must be an object");
    for (auto k = e.begin(); k != e.end(); ++k)
      if (k.key() != "dtype" && k.key() != "shape" && k.key() != "data_offsets")
        fail(what + ": unknown key '" + k.key() + "'");
    if (!e.contains("dtype") || !e["dtype"].is_string()) fail(what + ": missing dtype");
    std::string dtype = e["dtype"];
    if (dtype != "F32")
      fail(what + ": dtype " + dtype + " is not supported (goat reads float32, F32)");
    if (!e.contains("shape") || !e["shape"].is_array()) fail(what + ": missing shape");
    std::vector<int> shape;
    uint64_t numel = 1;
    for (const auto& d : e["shape"]) {
      if (!d.is_number_unsigned() || d.get<uint64_t>() > (1u << 30))
        fail(what + ": shape entries must be non-negative integers");
      shape.push_back(static_cast<int>(d.get<uint64_t>()));
      numel *= d.get<uint64_t>();
      if (numel > (uint64_t{1} << 34)) fail(what + ": too many elements");
    }
    if (!e.contains("data_offsets") || !e["data_offsets"].is_array() ||
        e["data_offsets"].size() != 2 || !e["data_offsets"][0].is_number_unsigned() ||
        !e["data_offsets"][1].is_number_unsigned())
      fail(what + ": data_offsets must be [begin, end]");
    uint64_t b = e["data_offsets"][0], en = e["data_offsets"][1];
    if (b > en) fail(what + ": data_offsets begin > end");
    if (en > data_size)
      fail(what + ": data_offsets [" + std::to_string(b) + ", " + std::to_string(en) +
           "] run past the end of the data (" + std::to_string(data_size) +
           " bytes; truncated file?)");
    if (en - b != numel * 4)
      fail(what + ": shape " + ShapeString(shape) + " needs " + std::to_string(numel * 4) +
           " bytes, data_offsets give " + std::to_string(en - b));
    spans.push_back({b, en, name});
    Tensor t(shape);
    if (numel) std::memcpy(t.data(), data + b, numel * 4);
    out.tensors[name] = std::move(t);
  }
  std::sort(spans.begin(), spans.end(),
            [](const Span& a, const Span& c) { return a.begin < c.begin; });
  uint64_t at = 0;
  for (const Span& s : spans) {
    if (s.begin < at) fail("tensor '" + s.name + "' overlaps another tensor's data");
    if (s.begin > at)
      fail("tensor '" + s.name + "': a gap before its data (the data must be contiguous)");
    at = s.end;
  }
  if (at != data_size)
    fail(std::to_string(data_size - at) + " bytes of data after the last tensor");
  return out;
}

SafetensorsFile ReadSafetensors(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError("cannot open '" + path + "'");
  std::stringstream ss;
  ss << in.rdbuf();
  return ParseSafetensors(ss.str(), path);
}

}  // namespace goat::nn
