#include "server/net/abuse.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <mutex>
#include <thread>
#include <vector>

namespace goat::server {
namespace {

using Clock = std::chrono::steady_clock;

int Connect(int port, const std::string& source) {
  int fd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return -1;
  sockaddr_in src{};
  src.sin_family = AF_INET;
  inet_pton(AF_INET, source.c_str(), &src.sin_addr);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<uint16_t>(port));
  inet_pton(AF_INET, "127.0.0.1", &a.sin_addr);
  if (bind(fd, reinterpret_cast<sockaddr*>(&src), sizeof src) != 0 ||
      connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    close(fd);
    return -1;
  }
  return fd;
}

bool SendAll(int fd, const std::string& s) {
  size_t done = 0;
  while (done < s.size()) {
    ssize_t n = send(fd, s.data() + done, s.size() - done, MSG_NOSIGNAL);
    if (n <= 0) return false;
    done += static_cast<size_t>(n);
  }
  return true;
}

// Reads what is there within `ms`; false once the peer closed.
bool Drain(int fd, int ms, std::string* out = nullptr) {
  const auto end = Clock::now() + std::chrono::milliseconds(ms);
  for (;;) {
    const int left = static_cast<int>(std::chrono::duration_cast<std::chrono::milliseconds>(end - Clock::now()).count());
    pollfd p{fd, POLLIN, 0};
    if (poll(&p, 1, std::max(0, left)) <= 0) return true;
    char buf[16384];
    ssize_t n = recv(fd, buf, sizeof buf, 0);
    if (n <= 0) return false;
    if (out && out->size() < (1 << 16)) out->append(buf, static_cast<size_t>(n));
    if (left <= 0) return true;
  }
}

// Reads until `needle` arrived, the peer closed or `ms` passed; true if the needle arrived.
bool ReadUntil(int fd, int ms, const std::string& needle, std::string* out) {
  const auto end = Clock::now() + std::chrono::milliseconds(ms);
  while (out->find(needle) == std::string::npos) {
    const int left = static_cast<int>(std::chrono::duration_cast<std::chrono::milliseconds>(end - Clock::now()).count());
    if (left <= 0) return false;
    pollfd p{fd, POLLIN, 0};
    if (poll(&p, 1, left) <= 0) return false;
    char buf[16384];
    ssize_t n = recv(fd, buf, sizeof buf, 0);
    if (n <= 0) return false;
    out->append(buf, static_cast<size_t>(n));
    if (out->size() > (1 << 20)) out->erase(0, out->size() - (1 << 16));
  }
  return true;
}

// A masked client frame (opcode 1 text, 9 ping).
std::string Frame(const std::string& payload, uint8_t opcode = 1) {
  std::string f;
  f += static_cast<char>(0x80 | opcode);
  const uint64_t n = payload.size();
  if (n < 126) {
    f += static_cast<char>(0x80 | n);
  } else if (n < 65536) {
    f += static_cast<char>(0x80 | 126);
    f += static_cast<char>(n >> 8);
    f += static_cast<char>(n & 255);
  } else {
    f += static_cast<char>(0x80 | 127);
    for (int i = 7; i >= 0; --i) f += static_cast<char>((n >> (8 * i)) & 255);
  }
  const char mask[4] = {0x12, 0x34, 0x56, 0x78};
  f.append(mask, 4);
  for (size_t i = 0; i < n; ++i) f += static_cast<char>(payload[i] ^ mask[i % 4]);
  return f;
}

// An upgraded WebSocket from `source`; -1 if refused.
int WsOpen(int port, const std::string& source) {
  int fd = Connect(port, source);
  if (fd < 0) return -1;
  SendAll(fd,
          "GET /ws HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
          "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n");
  std::string head;
  if (!ReadUntil(fd, 1000, "\r\n\r\n", &head) || head.find(" 101 ") == std::string::npos) {
    close(fd);
    return -1;
  }
  return fd;
}

class Counters {
 public:
  void Add(const std::string& attack, const std::string& what, uint64_t n = 1) {
    std::lock_guard<std::mutex> lock(mu_);
    report_[attack][what] += n;
  }
  std::map<std::string, std::map<std::string, uint64_t>> Take() {
    std::lock_guard<std::mutex> lock(mu_);
    return report_;
  }

 private:
  std::mutex mu_;
  std::map<std::string, std::map<std::string, uint64_t>> report_;
};

}  // namespace

AbuseReport RunAbuse(const AbuseOptions& o) {
  Counters c;
  const auto t0 = Clock::now();
  const auto end = t0 + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(o.seconds));
  auto running = [&] { return Clock::now() < end; };
  std::vector<std::thread> threads;
  for (int a = 0; a < o.addresses; ++a) {
    // Each attack from addresses of its own, so that one attack's refusals (an address at its
    // connection cap) do not hide another.
    auto address = [&](int attack) { return "127.0.0." + std::to_string(2 + attack * o.addresses + a); };
    std::string src = address(0);
    // Half-open HTTP sockets, held and re-opened.
    threads.emplace_back([&, src] {
      std::vector<int> fds;
      while (running()) {
        while (static_cast<int>(fds.size()) < o.half_open_per_address && running()) {
          int fd = Connect(o.port, src);
          c.Add("half_open_http", "tries");
          if (fd < 0) {
            c.Add("half_open_http", "connect_failed");
            break;
          }
          fds.push_back(fd);
        }
        std::this_thread::sleep_for(std::chrono::seconds(2));
        std::vector<int> still;
        for (int fd : fds) {
          if (Drain(fd, 0)) {
            still.push_back(fd);
          } else {
            c.Add("half_open_http", "closed_by_server");
            close(fd);
          }
        }
        fds.swap(still);
      }
      for (int fd : fds) close(fd);
    });
    // Slowloris: one header byte a second on 20 connections.
    src = address(1);
    threads.emplace_back([&, src] {
      std::vector<int> fds;
      while (running()) {
        while (fds.size() < 20) {
          int fd = Connect(o.port, src);
          c.Add("slowloris", "tries");
          if (fd < 0) break;
          fds.push_back(fd);
        }
        std::vector<int> still;
        for (int fd : fds) {
          if (SendAll(fd, "G") && Drain(fd, 0)) {
            still.push_back(fd);
          } else {
            c.Add("slowloris", "closed_by_server");
            close(fd);
          }
        }
        fds.swap(still);
        std::this_thread::sleep_for(std::chrono::seconds(1));
      }
      for (int fd : fds) close(fd);
    });
    // WebSockets that never say hello; open-seat games squatting; oversized frames, ping
    // floods, framing errors, replay downloads.
    src = address(2);
    threads.emplace_back([&, src] {
      std::vector<int> silent, squatters;
      int round = 0;
      while (running()) {
        ++round;
        if (silent.size() < 4) {
          int fd = WsOpen(o.port, src);
          c.Add("no_hello_ws", "tries");
          if (fd >= 0) silent.push_back(fd);
        }
        std::vector<int> still;
        for (int fd : silent) {
          if (Drain(fd, 0)) {
            still.push_back(fd);
          } else {
            c.Add("no_hello_ws", "closed_by_server");
            close(fd);
          }
        }
        silent.swap(still);
        // Squatter: a browser holding open-seat games (as many as the server lets it).
        if (int fd = WsOpen(o.port, src); fd >= 0) {
          std::string got;
          SendAll(fd, Frame(R"({"type":"hello","protocol":1,"client":"browser"})"));
          SendAll(fd, Frame(R"({"type":"create","layout":"cramped_room","seats":[{"kind":"me"},{"kind":"open"}]})"));
          ReadUntil(fd, 1000, "game_id", &got) || ReadUntil(fd, 1, "capacity", &got);
          c.Add("open_seat_squat", "tries");
          c.Add("open_seat_squat", got.find("\"capacity\"") != std::string::npos ? "refused_capacity" : "game_opened");
          if (round % 10 == 0 || squatters.size() >= 8) {
            close(fd);  // and come back with a new one
          } else {
            squatters.push_back(fd);  // held (the game expires when nobody joins)
          }
        }
        // Oversized frame and a ping flood.
        if (int fd = WsOpen(o.port, src); fd >= 0) {
          SendAll(fd, Frame(R"({"type":"hello","protocol":1,"client":"browser"})"));
          SendAll(fd, Frame(std::string(200000, 'x')));
          std::string got;
          ReadUntil(fd, 1000, "4096", &got);
          c.Add("oversized_frame", "tries");
          if (got.find("4096") != std::string::npos) c.Add("oversized_frame", "error_then_1009");
          close(fd);
        }
        if (int fd = WsOpen(o.port, src); fd >= 0) {
          bool open = true;
          for (int i = 0; i < 100 && open; ++i) open = SendAll(fd, Frame("", 9));
          c.Add("ping_flood", "tries");
          std::string got;
          // The server's close frame (opcode 8) after the pongs, or the connection gone.
          if (ReadUntil(fd, 1000, "\x03\xf0", &got) || !open) c.Add("ping_flood", "closed_by_server");
          close(fd);
        }
        // Framing errors and smuggling.
        if (int fd = Connect(o.port, src); fd >= 0) {
          SendAll(fd, "GET / HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: gzip, chunked\r\n\r\nGET /healthz HTTP/1.1\r\nHost: x\r\n\r\n");
          std::string got;
          while (ReadUntil(fd, 1000, "\n\n\n\n", &got)) {
          }  // to the close
          c.Add("http_framing", "tries");
          if (got.rfind("HTTP/1.1 400", 0) == 0 && got.find("\"status\"") == std::string::npos)
            c.Add("http_framing", "answered_400_only");
          close(fd);
        }
        // Replay list and downloads.
        if (int fd = Connect(o.port, src); fd >= 0) {
          SendAll(fd, "GET /api/replays HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n");
          std::string got;
          while (ReadUntil(fd, 1000, "\n\n\n\n", &got)) {
          }  // to the close
          c.Add("replay_list", "tries");
          const size_t q = got.find("[\"");
          close(fd);
          if (q != std::string::npos) {
            const std::string name = got.substr(q + 2, got.find('"', q + 2) - q - 2);
            if (int d = Connect(o.port, src); d >= 0) {
              SendAll(d, "GET /replays/" + name + " HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n");
              while (Drain(d, 200)) {
              }
              c.Add("replay_download", "tries");
              close(d);
            }
          }
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(200));
      }
      for (int fd : silent) close(fd);
      for (int fd : squatters) close(fd);
    });
    // An insider bot: unbounded lockstep games (refused), then the biggest allowed ones, again
    // and again (paced by the address's step budget).
    if (!o.bot_token.empty()) {
      src = address(3);
      threads.emplace_back([&, src] {
        while (running()) {
          int fd = WsOpen(o.port, src);
          if (fd < 0) {
            std::this_thread::sleep_for(std::chrono::milliseconds(200));
            continue;
          }
          SendAll(fd, Frame(R"({"type":"hello","protocol":1,"client":"bot","token":")" + o.bot_token + "\"}"));
          SendAll(fd, Frame(R"({"type":"create","layout":"cramped_room","seats":[{"kind":"agent","agent":"greedy"},{"kind":"agent","agent":"greedy"}],"sync":"lockstep","horizon":100000,"record":true})"));
          std::string got;
          ReadUntil(fd, 1000, "\"error\"", &got);
          c.Add("lockstep_unbounded", "tries");
          if (got.find("\"error\"") != std::string::npos) c.Add("lockstep_unbounded", "refused");
          SendAll(fd, Frame(R"({"type":"create","layout":"cramped_room","seats":[{"kind":"agent","agent":"greedy"},{"kind":"agent","agent":"greedy"}],"sync":"lockstep","horizon":2000})"));
          c.Add("lockstep_max", "tries");
          uint64_t bytes = 0;
          const auto game_end = Clock::now() + std::chrono::seconds(30);
          while (running() && Clock::now() < game_end) {
            std::string chunk;
            if (!Drain(fd, 200, &chunk)) break;
            bytes += chunk.size();
            if (chunk.find("game_over") != std::string::npos) break;
          }
          c.Add("lockstep_max", "bytes_received", bytes);
          close(fd);
        }
      });
    }
  }
  for (auto& t : threads) t.join();
  AbuseReport r;
  r.attacks = c.Take();
  r.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  return r;
}

}  // namespace goat::server
