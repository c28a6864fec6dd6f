// A WebSocket client for bots, tests and `goat agents play`: blocking calls with time-outs over
// Boost.Beast (each call runs the client's own io_context until done or timed out).
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>

namespace goat::server {

struct WsUrl {
  std::string host;
  std::string port;
  std::string path;
};
// Parses ws://HOST:PORT/PATH; throws InputError naming what is wrong.
WsUrl ParseWsUrl(const std::string& url);

class WsClient {
 public:
  WsClient();
  ~WsClient();
  WsClient(const WsClient&) = delete;
  WsClient& operator=(const WsClient&) = delete;

  // Connects and performs the WebSocket handshake; throws InputError on failure.
  void Connect(const std::string& url, std::chrono::milliseconds timeout = std::chrono::seconds(5),
               const std::string& origin = "");
  void SendText(const std::string& text);
  void SendBinary(const std::string& data);
  void Ping();  // a WebSocket-level ping frame
  // The next text frame, or nullopt on time-out. Once the server closed the connection,
  // returns nullopt at once and closed() is true.
  std::optional<std::string> Read(std::chrono::milliseconds timeout);
  bool closed() const;
  // The close code the server sent (0 if none, e.g. the TCP connection just dropped).
  uint16_t close_code() const;
  void Close(uint16_t code = 1000);
  // Drops the TCP connection without a close handshake (a client that vanishes).
  void Abort();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace goat::server
