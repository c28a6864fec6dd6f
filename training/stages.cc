#include "training/stages.h"

#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <sstream>

#include "agents/nn/safetensors.h"
#include "game/check.h"
#include "game/files.h"

namespace goat::training {
namespace fs = std::filesystem;
using nlohmann::json;

StopPolicy StopPolicy::After(double minutes) {
  if (!(minutes >= 0)) throw InputError("--stop-after: minutes must be >= 0");
  StopPolicy p;
  p.has_deadline_ = true;
  p.deadline_ = Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(minutes * 60.0));
  return p;
}

bool StopPolicy::Due() const { return (has_deadline_ && Clock::now() >= deadline_) || stages_exhausted(); }

bool StopPolicy::StageFinished() {
  ++stages_done_;
  return Due();
}

bool GlobMatch(const std::string& pattern, const std::string& path) {
  // Iterative wildcard match ('*' only), '/' not special.
  size_t p = 0, s = 0, star = std::string::npos, mark = 0;
  while (s < path.size()) {
    if (p < pattern.size() && pattern[p] == '*') {
      star = p++;
      mark = s;
    } else if (p < pattern.size() && pattern[p] == path[s]) {
      ++p;
      ++s;
    } else if (star != std::string::npos) {
      p = star + 1;
      s = ++mark;
    } else {
      return false;
    }
  }
  while (p < pattern.size() && pattern[p] == '*') ++p;
  return p == pattern.size();
}

std::string FileDigest(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw InputError("cannot read " + file.string());
  uint64_t h = 1469598103934665603ull;
  char buf[1 << 16];
  while (in) {
    in.read(buf, sizeof buf);
    for (std::streamsize i = 0; i < in.gcount(); ++i) {
      h ^= static_cast<unsigned char>(buf[i]);
      h *= 1099511628211ull;
    }
  }
  char out[20];
  std::snprintf(out, sizeof out, "%016" PRIx64, h);
  return out;
}

json ApplyManifest(const fs::path& dir, const StageManifest& m) {
  json kept = json::object();
  for (const std::string& root : m.roots) {
    const fs::path r = dir / root;
    if (!fs::exists(r)) continue;
    std::vector<fs::path> files, dirs;
    if (fs::is_regular_file(r)) files.push_back(r);
    else
      for (const auto& e : fs::recursive_directory_iterator(r)) {
        if (e.is_directory()) dirs.push_back(e.path());
        else files.push_back(e.path());
      }
    for (const fs::path& f : files) {
      const std::string rel = f.lexically_relative(dir).generic_string();
      bool keep = false;
      for (const std::string& k : m.keep) keep = keep || GlobMatch(k, rel);
      if (keep) kept[rel] = FileDigest(f);
      else fs::remove(f);
    }
    // Deepest first: folders left empty go.
    std::sort(dirs.begin(), dirs.end(), [](const fs::path& a, const fs::path& b) { return a.string() > b.string(); });
    for (const fs::path& d : dirs)
      if (fs::is_empty(d)) fs::remove(d);
    if (fs::is_directory(r) && fs::is_empty(r)) fs::remove(r);
  }
  return kept;
}

// ---- Metrics compaction ---------------------------------------------------------------------------

namespace {

std::vector<std::string> Lines(const fs::path& file) {
  std::vector<std::string> out;
  std::istringstream in(ReadAll(file.string()));
  std::string line;
  while (std::getline(in, line))
    if (!line.empty()) out.push_back(line);
  return out;
}

const char* const kLatentFields[] = {"z", "eps", "log_prob"};

}  // namespace

void CompactMetrics(const fs::path& run_dir) {
  const fs::path metrics = run_dir / "metrics.jsonl", side = run_dir / "latents.safetensors";
  if (!fs::exists(metrics)) return;
  std::vector<std::string> lines = Lines(metrics);
  // Rows: every latent vector of every line, in order; per field its own tensor.
  std::map<std::string, std::vector<float>> data;
  std::map<std::string, int> width;
  int64_t rows = 0;
  if (fs::exists(side)) {
    // Already compacted once: keep the rows there, append only lines that still carry latents.
    for (auto& [k, t] : nn::ReadSafetensors(side.string()).tensors) {
      data[k].assign(t.data(), t.data() + t.size());
      width[k] = t.rank() > 1 ? t.dim(1) : 1;
      rows = t.dim(0);
    }
  }
  bool changed = false;
  std::ostringstream out;
  for (const std::string& line : lines) {
    json j = json::parse(line, nullptr, false);
    if (j.is_discarded() || !j.contains("latents") || !j["latents"].is_object()) {
      out << line << "\n";
      continue;
    }
    const json& lat = j["latents"];
    const int64_t n = lat.contains("z") ? static_cast<int64_t>(lat["z"].size()) : 0;
    for (const char* f : kLatentFields) {
      if (!lat.contains(f)) continue;
      const json& a = lat[f];
      if (static_cast<int64_t>(a.size()) != n) throw InputError(metrics.string() + ": latents of unequal length");
      for (const json& row : a) {
        std::vector<float> v = row.is_array() ? row.get<std::vector<float>>() : std::vector<float>{row.get<float>()};
        if (!width.count(f)) width[f] = static_cast<int>(v.size());
        if (static_cast<int>(v.size()) != width[f]) throw InputError(metrics.string() + ": latents of unequal width");
        data[f].insert(data[f].end(), v.begin(), v.end());
      }
    }
    j.erase("latents");
    j["latents_rows"] = {rows, rows + n};
    rows += n;
    out << j.dump() << "\n";
    changed = true;
  }
  if (!changed) return;
  std::map<std::string, nn::Tensor> tensors;
  for (auto& [k, v] : data) {
    nn::Tensor t({static_cast<int>(rows), width[k]});
    GOAT_CHECK(static_cast<int64_t>(v.size()) == rows * width[k], "CompactMetrics: rows");
    std::copy(v.begin(), v.end(), t.data());
    tensors[k] = std::move(t);
  }
  // The arrays first (atomically): a crash between the two writes leaves the lines with their
  // latents, which the next compaction appends again.
  nn::WriteSafetensors(side.string(), tensors, {});
  WriteAtomic(metrics, out.str());
}

std::vector<std::pair<int64_t, json>> ReadLatents(const fs::path& run_dir) {
  std::vector<std::pair<int64_t, json>> out;
  const fs::path side = run_dir / "latents.safetensors";
  std::map<std::string, nn::Tensor> tensors;
  if (fs::exists(side)) tensors = nn::ReadSafetensors(side.string()).tensors;
  for (const std::string& line : Lines(run_dir / "metrics.jsonl")) {
    const json j = json::parse(line, nullptr, false);
    if (j.is_discarded()) continue;
    const int64_t it = j.value("iteration", int64_t{0});
    if (j.contains("latents")) {
      out.push_back({it, j["latents"]});
      continue;
    }
    if (!j.contains("latents_rows")) continue;
    const int64_t a = j["latents_rows"][0].get<int64_t>(), b = j["latents_rows"][1].get<int64_t>();
    json lat = json::object();
    for (auto& [k, t] : tensors) {
      if (b > t.dim(0) || a < 0 || a > b) throw InputError(side.string() + ": rows out of range");
      const int w = t.rank() > 1 ? t.dim(1) : 1;
      json rows = json::array();
      for (int64_t r = a; r < b; ++r) {
        if (k == "log_prob") rows.push_back(t.data()[r * w]);
        else rows.push_back(std::vector<float>(t.data() + r * w, t.data() + (r + 1) * w));
      }
      lat[k] = rows;
    }
    out.push_back({it, lat});
  }
  return out;
}

// ---- Stages ---------------------------------------------------------------------------------------

StageRunner::StageRunner(fs::path dir, StopPolicy* stop, std::function<void(const std::string&)> log)
    : dir_(std::move(dir)), stop_(stop), log_(std::move(log)) {
  fs::create_directories(dir_ / "stages");
}

bool StageRunner::Done(const std::string& name) const {
  const fs::path marker = dir_ / "stages" / (name + ".json");
  if (!fs::exists(marker)) return false;
  const json j = json::parse(ReadAll(marker.string()), nullptr, false);
  return !j.is_discarded() && j.value("done", false);
}

json StageRunner::Run(const std::string& name, const StageManifest& manifest, const std::function<json()>& fn) {
  const fs::path marker = dir_ / "stages" / (name + ".json"), part = dir_ / "stages" / (name + ".part.json");
  if (Done(name)) {
    const json j = json::parse(ReadAll(marker.string()));
    walls_[name] = j.value("wall_s", 0.0);
    return j;
  }
  if (stop_ && stop_->Due()) throw Stopped("before stage " + name);
  auto say = [&](const std::string& s) {
    if (log_) log_(s);
  };
  // "stage k of N", and what is left from the mean wall time of the stages this job ran.
  {
    int k = 0, left = 0;
    for (size_t i = 0; i < planned_.size(); ++i) {
      if (planned_[i] == name) k = static_cast<int>(i) + 1;
      if (!Done(planned_[i])) ++left;
    }
    char buf[256];
    if (k > 0) {
      std::snprintf(buf, sizeof buf, "== stage %s (%d of %zu, %d left", name.c_str(), k, planned_.size(), left);
      std::string s = buf;
      if (ran_ > 0) {
        std::snprintf(buf, sizeof buf, ", about %.0f min at this job's %.1f min a stage", left * ran_s_ / ran_ / 60.0,
                      ran_s_ / ran_ / 60.0);
        s += buf;
      }
      say(s + ")\n");
    } else {
      say("== stage " + name + "\n");
    }
  }
  json prior = fs::exists(part) ? json::parse(ReadAll(part.string()), nullptr, false) : json::object();
  if (prior.is_discarded()) prior = json::object();
  const auto t0 = std::chrono::steady_clock::now();
  auto spent = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };
  json j;
  try {
    j = fn();
  } catch (const Stopped&) {
    json p = prior;
    p["wall_s"] = prior.value("wall_s", 0.0) + spent();
    p["jobs"] = prior.value("jobs", 0) + 1;
    WriteAtomic(part, p.dump(2) + "\n");
    throw;
  }
  const double wall = spent();
  j["done"] = true;
  j["wall_s"] = prior.value("wall_s", 0.0) + wall;
  j["jobs"] = prior.value("jobs", 0) + 1;
  j["kept"] = ApplyManifest(dir_, manifest);
  WriteAtomic(marker, j.dump(2) + "\n");
  if (fs::exists(part)) fs::remove(part);
  walls_[name] = j["wall_s"];
  ran_s_ += wall;
  ++ran_;
  if (stop_ && stop_->StageFinished()) throw Stopped("after stage " + name);
  return j;
}

}  // namespace goat::training
