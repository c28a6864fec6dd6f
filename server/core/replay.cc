#include "server/core/replay.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "server/core/log.h"

namespace goat::server {
namespace fs = std::filesystem;

namespace {

constexpr const char* kPart = ".part";

bool EndsWith(const std::string& s, const std::string& tail) {
  return s.size() >= tail.size() && s.compare(s.size() - tail.size(), tail.size(), tail) == 0;
}

bool WriteAll(int fd, const char* data, size_t n) {
  while (n > 0) {
    ssize_t w = ::write(fd, data, n);
    if (w < 0) {
      if (errno == EINTR) continue;
      return false;
    }
    data += w;
    n -= static_cast<size_t>(w);
  }
  return true;
}

bool FsyncDir(const std::string& dir) {
  int d = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (d < 0) return false;
  bool ok = ::fsync(d) == 0;
  ::close(d);
  return ok;
}

std::string EndLine(const std::string& reason, int steps, double score, bool truncated) {
  nlohmann::json j = {{"game_over",
                       {{"reason", reason}, {"steps", steps}, {"score", score}, {"truncated", truncated}}}};
  return j.dump();
}

}  // namespace

// Appends a game's steps to its .part file on the game's context (a write(2) into the page
// cache: no disk wait), hands the end to the store's thread. The file is created at the first
// step, so a game that never starts (an open seat nobody joined) leaves nothing on disk.
class FileRecorder final : public Recorder {
 public:
  FileRecorder(ReplayStore& store, std::string name) : store_(store), name_(std::move(name)) {}
  ~FileRecorder() override {
    if (fd_ >= 0) ::close(fd_);  // never ended (the server died): recovered at the next start
  }
  void Step(const StepRecord& step) override {
    if (truncated_) return;
    if (terrain_.empty()) terrain_ = TerrainJson(*step.layout);
    Write(StepRecordJson(step, terrain_));
  }
  // One line (no newline), appended to the file.
  void Write(const std::string& line) {
    if (truncated_) return;
    if (fd_ < 0 && !Create()) return;
    if (!store_.Reserve(line.size() + 1, name_)) {
      truncated_ = true;
      return;
    }
    std::string out = line;
    out += '\n';
    if (!WriteAll(fd_, out.data(), out.size())) {
      log::Error("replay_write_failed", {{"replay", name_}, {"error", std::strerror(errno)}});
      truncated_ = true;
    }
  }
  void End(const std::string& reason, int steps, double score, std::function<void()> durable) override {
    if (fd_ < 0) {  // nothing was recorded
      if (durable) durable();
      return;
    }
    ReplayStore::Job job;
    job.fd = fd_;
    fd_ = -1;
    job.name = name_;
    job.end_line = EndLine(reason, steps, score, truncated_);
    job.durable = std::move(durable);
    store_.Queue(std::move(job));
  }

 private:
  bool Create() {
    std::error_code ec;
    fs::create_directories(store_.dir(), ec);
    const std::string path = (fs::path(store_.dir()) / (name_ + kPart)).string();
    fd_ = ::open(path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_APPEND | O_CLOEXEC | O_NOFOLLOW, 0640);
    if (fd_ < 0) {
      log::Error("replay_open_failed", {{"replay", name_}, {"error", std::strerror(errno)}});
      store_.failed_.fetch_add(1);
      truncated_ = true;
      return false;
    }
    return true;
  }

  ReplayStore& store_;
  std::string name_;
  int fd_ = -1;
  bool truncated_ = false;
  std::string terrain_;
};

ReplayStore::ReplayStore(std::string dir, uint64_t quota_bytes)
    : dir_(std::move(dir)), quota_(quota_bytes), thread_([this] { Loop(); }) {}

ReplayStore::~ReplayStore() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  thread_.join();
}

void ReplayStore::Recover() {
  std::error_code ec;
  fs::create_directories(dir_, ec);
  uint64_t total = 0;
  std::set<std::string> names;
  std::vector<fs::path> parts, temps;
  for (const auto& e : fs::directory_iterator(dir_, ec)) {
    const std::string n = e.path().filename().string();
    if (!e.is_regular_file(ec)) continue;
    if (EndsWith(n, std::string(".jsonl") + kPart)) {
      parts.push_back(e.path());
    } else if (!n.empty() && n[0] == '.' && EndsWith(n, ".tmp")) {
      temps.push_back(e.path());  // an older version's half-written replay
    } else if (EndsWith(n, ".jsonl") && n[0] != '.') {
      names.insert(n);
      total += e.file_size(ec);
    }
  }
  for (const auto& t : temps) {
    fs::remove(t, ec);
    log::Warn("replay_leftover_removed", {{"file", t.filename().string()}});
  }
  for (const auto& p : parts) {
    const std::string part = p.filename().string();
    const std::string final_name = part.substr(0, part.size() - std::strlen(kPart));
    // Keep the complete lines (a crash may have cut the last one).
    int fd = ::open(p.c_str(), O_RDWR | O_CLOEXEC);
    if (fd < 0) continue;
    std::string data;
    char buf[1 << 16];
    for (;;) {
      ssize_t n = ::read(fd, buf, sizeof buf);
      if (n <= 0) break;
      data.append(buf, static_cast<size_t>(n));
    }
    const size_t keep = data.rfind('\n') == std::string::npos ? 0 : data.rfind('\n') + 1;
    int steps = 0;
    double score = 0;
    for (size_t i = 0, start = 0; i < keep; ++i) {
      if (data[i] != '\n') continue;
      ++steps;
      if (i + 1 == keep) {
        auto j = nlohmann::json::parse(data.substr(start, i - start), nullptr, false);
        if (j.is_object() && j.contains("score") && j["score"].is_number()) score = j["score"].get<double>();
      }
      start = i + 1;
    }
    if (steps == 0) {
      ::close(fd);
      fs::remove(p, ec);
      log::Warn("replay_leftover_removed", {{"file", part}, {"why", "no complete step"}});
      continue;
    }
    bool ok = ::ftruncate(fd, static_cast<off_t>(keep)) == 0 && ::lseek(fd, 0, SEEK_END) >= 0;
    const std::string end = EndLine("interrupted", steps, score, false) + "\n";
    ok = ok && WriteAll(fd, end.data(), end.size()) && ::fsync(fd) == 0;
    ::close(fd);
    if (ok) {
      fs::rename(p, fs::path(dir_) / final_name, ec);
      ok = !ec && FsyncDir(dir_);
    }
    if (ok) {
      names.insert(final_name);
      total += keep + end.size();
      log::Warn("replay_recovered", {{"file", final_name}, {"steps", steps}, {"cut_bytes", data.size() - keep}});
    } else {
      log::Error("replay_recovery_failed", {{"file", part}});
    }
  }
  bytes_ = total;
  std::lock_guard<std::mutex> lock(mu_);
  index_.insert(names.begin(), names.end());
}

bool ReplayStore::Reserve(uint64_t n, const std::string& name) {
  uint64_t now = bytes_.fetch_add(n);
  if (now + n <= quota_) return true;
  bytes_.fetch_sub(n);
  quota_hits_.fetch_add(1);
  if (!quota_logged_.exchange(true))
    log::Error("replay_quota_reached", {{"replay", name}, {"quota_bytes", quota_},
                                        {"what", "recording stops; raise replays_quota_mb or move old replays"}});
  return false;
}

std::shared_ptr<Recorder> ReplayStore::Open(const std::string& name) {
  if (name.empty() || name.find('/') != std::string::npos || name[0] == '.' || !EndsWith(name, ".jsonl"))
    return nullptr;
  if (bytes_.load() >= quota_) {
    quota_hits_.fetch_add(1);
    if (!quota_logged_.exchange(true))
      log::Error("replay_quota_reached", {{"replay", name}, {"quota_bytes", quota_}});
    return nullptr;
  }
  return std::make_shared<FileRecorder>(*this, name);
}

std::vector<std::string> ReplayStore::Newest(size_t n) const {
  std::lock_guard<std::mutex> lock(mu_);
  std::vector<std::string> out;
  for (auto it = index_.rbegin(); it != index_.rend() && out.size() < n; ++it) out.push_back(*it);
  return out;
}

std::vector<ReplayStore::Summary> ReplayStore::Summaries(size_t n) const {
  std::vector<Summary> out;
  for (const std::string& name : Newest(n)) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      auto it = summaries_.find(name);
      if (it != summaries_.end()) {
        out.push_back(it->second);
        continue;
      }
    }
    Summary s;
    s.name = name;
    if (name.size() >= 16)  // 20261219T041500Z_… → 2026-12-19 04:15 UTC
      s.date = name.substr(0, 4) + "-" + name.substr(4, 2) + "-" + name.substr(6, 2) + " " + name.substr(9, 2) + ":" +
               name.substr(11, 2) + " UTC";
    std::ifstream in(fs::path(dir_) / name);
    std::string first, line, last;
    if (std::getline(in, first)) {
      // The last line: seek near the end (it is short) rather than read the whole file.
      in.clear();
      in.seekg(0, std::ios::end);
      const std::streamoff size = in.tellg();
      in.seekg(std::max<std::streamoff>(0, size - 4096));
      while (std::getline(in, line))
        if (!line.empty()) last = line;
    }
    const auto f = nlohmann::json::parse(first, nullptr, false);
    if (f.is_object()) {
      s.layout = f.value("layout_name", "");
      for (int k = 0; k < 4; ++k) {
        const std::string key = "player_" + std::to_string(k) + "_id";
        if (!f.contains(key)) break;
        const bool human = f.value("player_" + std::to_string(k) + "_is_human", false);
        const std::string id = f[key].is_string() ? f[key].get<std::string>() : "";
        s.players.push_back(human ? "human" : id.rfind("ai:", 0) == 0 ? id : (id.rfind("bot:", 0) == 0 ? "bot" : "player"));
      }
    }
    const auto l = nlohmann::json::parse(last, nullptr, false);
    if (l.is_object() && l.contains("game_over")) {
      s.steps = l["game_over"].value("steps", 0);
      s.score = l["game_over"].value("score", 0.0);
      s.reason = l["game_over"].value("reason", "");
    }
    std::lock_guard<std::mutex> lock(mu_);
    summaries_[name] = s;
    out.push_back(std::move(s));
  }
  return out;
}

bool ReplayStore::Has(const std::string& name) const {
  std::lock_guard<std::mutex> lock(mu_);
  return index_.count(name) > 0;
}

void ReplayStore::Queue(Job job) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    queue_.push_back(std::move(job));
  }
  cv_.notify_one();
}

void ReplayStore::Flush() {
  std::unique_lock<std::mutex> lock(mu_);
  done_cv_.wait(lock, [&] { return queue_.empty() && busy_ == 0; });
}

void ReplayStore::Finalise(Job& job) {
  const std::string line = job.end_line + "\n";
  bytes_.fetch_add(line.size());  // the end line is written even past the quota (a few bytes)
  bool ok = WriteAll(job.fd, line.data(), line.size()) && ::fsync(job.fd) == 0;
  ::close(job.fd);
  std::error_code ec;
  const fs::path part = fs::path(dir_) / (job.name + kPart);
  if (ok) {
    fs::rename(part, fs::path(dir_) / job.name, ec);
    ok = !ec && FsyncDir(dir_);
  }
  if (ok) {
    std::lock_guard<std::mutex> lock(mu_);
    index_.insert(job.name);
  } else {
    log::Error("replay_finish_failed", {{"replay", job.name}, {"error", std::strerror(errno)}});
  }
  (ok ? written_ : failed_).fetch_add(1);
}

void ReplayStore::Loop() {
  std::unique_lock<std::mutex> lock(mu_);
  for (;;) {
    cv_.wait(lock, [&] { return stop_ || !queue_.empty(); });
    if (queue_.empty()) {
      if (stop_) return;
      continue;
    }
    Job job = std::move(queue_.front());
    queue_.pop_front();
    ++busy_;
    lock.unlock();
    Finalise(job);
    if (job.durable) job.durable();
    lock.lock();
    --busy_;
    done_cv_.notify_all();
  }
}

}  // namespace goat::server
