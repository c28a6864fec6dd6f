#include "server/core/replay.h"

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>

namespace goat::server {

ReplayWriter::ReplayWriter(std::string dir) : dir_(std::move(dir)), thread_([this] { Loop(); }) {}

ReplayWriter::~ReplayWriter() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  thread_.join();
}

void ReplayWriter::Save(std::string name, std::vector<std::string> lines) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    queue_.emplace_back(std::move(name), std::move(lines));
  }
  cv_.notify_one();
}

void ReplayWriter::Flush() {
  std::unique_lock<std::mutex> lock(mu_);
  done_cv_.wait(lock, [&] { return queue_.empty() && busy_ == 0; });
}

uint64_t ReplayWriter::written() const {
  std::lock_guard<std::mutex> lock(mu_);
  return written_;
}
uint64_t ReplayWriter::failed() const {
  std::lock_guard<std::mutex> lock(mu_);
  return failed_;
}

void ReplayWriter::Loop() {
  namespace fs = std::filesystem;
  std::unique_lock<std::mutex> lock(mu_);
  for (;;) {
    cv_.wait(lock, [&] { return stop_ || !queue_.empty(); });
    if (queue_.empty()) {
      if (stop_) return;
      continue;
    }
    auto item = std::move(queue_.front());
    queue_.pop_front();
    ++busy_;
    lock.unlock();
    bool ok = true;
    std::error_code ec;
    fs::create_directories(dir_, ec);
    const fs::path final_path = fs::path(dir_) / item.first;
    const fs::path tmp = fs::path(dir_) / ("." + item.first + ".tmp");
    {
      std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
      for (const auto& line : item.second) out << line << '\n';
      out.flush();
      ok = static_cast<bool>(out);
    }
    if (ok) {
      fs::rename(tmp, final_path, ec);
      ok = !ec;
    }
    if (!ok) {
      std::cerr << "replay: could not write " << final_path.string() << "\n";
      fs::remove(tmp, ec);
    }
    lock.lock();
    --busy_;
    (ok ? written_ : failed_) += 1;
    done_cv_.notify_all();
  }
}

}  // namespace goat::server
