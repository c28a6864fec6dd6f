// The WebSocket's text frames and their UTF-8 check (internal to server/net).
#pragma once

#include "server/net/beast.h"
#include <cstdint>
#include <deque>
#include <string_view>

namespace goat::server {

// Sits between Beast's WebSocket stream and the TCP stream and marks client text frames as binary
// (the opcode is in the frame's unmasked first byte), so Beast does not check UTF-8 itself: its
// check closes the connection with 1007 before the server could say why. It remembers, per
// message, whether the client sent it as text; WsConnection checks the UTF-8 of each (at most
// 4 KiB) text message and answers invalid UTF-8 with an `error`, then 1007.
class TextFrameStream {
 public:
  using executor_type = beast::tcp_stream::executor_type;
  using next_layer_type = beast::tcp_stream;
  explicit TextFrameStream(tcp::socket socket) : next_(std::move(socket)) {}
  executor_type get_executor() noexcept { return next_.get_executor(); }
  next_layer_type& next_layer() noexcept { return next_; }
  const next_layer_type& next_layer() const noexcept { return next_; }

  template <class MutableBuffers, class Handler>
  void async_read_some(const MutableBuffers& buffers, Handler&& handler) {
    auto ex = asio::get_associated_executor(handler, next_.get_executor());
    next_.async_read_some(buffers, asio::bind_executor(ex, [this, buffers, h = std::forward<Handler>(handler)](
                                                               beast::error_code ec, std::size_t n) mutable {
      if (n > 0) Scan(buffers, n);
      std::move(h)(ec, n);
    }));
  }
  template <class ConstBuffers, class Handler>
  void async_write_some(const ConstBuffers& buffers, Handler&& handler) {
    next_.async_write_some(buffers, std::forward<Handler>(handler));
  }

  // Whether the oldest message not yet taken was sent as text; drops it.
  bool TakeMessageWasText() {
    if (was_text_.empty()) return false;
    const bool t = was_text_.front();
    was_text_.pop_front();
    return t;
  }

 private:
  enum class State { kByte0, kByte1, kLength, kMask, kPayload };

  template <class MutableBuffers>
  void Scan(const MutableBuffers& buffers, std::size_t n) {
    for (auto b : beast::buffers_range_ref(buffers)) {
      auto* p = static_cast<unsigned char*>(b.data());
      const std::size_t len = std::min(n, b.size());
      n -= len;
      for (std::size_t i = 0; i < len; ++i) {
        unsigned char& c = p[i];
        switch (state_) {
          case State::kByte0: {
            const int opcode = c & 0x0f;
            if (opcode == 1) c = static_cast<unsigned char>((c & 0xf0) | 2);  // text -> binary
            if (opcode == 1 || opcode == 2) was_text_.push_back(opcode == 1);
            state_ = State::kByte1;
            break;
          }
          case State::kByte1:
            masked_ = (c & 0x80) != 0;
            remaining_ = c & 0x7f;
            length_bytes_ = remaining_ == 126 ? 2 : remaining_ == 127 ? 8 : 0;
            if (length_bytes_) remaining_ = 0;
            state_ = length_bytes_ ? State::kLength : AfterLength();
            break;
          case State::kLength:
            remaining_ = (remaining_ << 8) | c;
            if (--length_bytes_ == 0) state_ = AfterLength();
            break;
          case State::kMask:
            if (--mask_left_ == 0) state_ = remaining_ ? State::kPayload : State::kByte0;
            break;
          case State::kPayload: {
            // Skip the rest of this frame's payload within the buffer at once.
            const std::size_t skip = static_cast<std::size_t>(std::min<uint64_t>(remaining_, len - i));
            remaining_ -= skip;
            i += skip - 1;
            if (remaining_ == 0) state_ = State::kByte0;
            break;
          }
        }
      }
      if (n == 0) break;
    }
  }
  State AfterLength() {
    if (masked_) {
      mask_left_ = 4;
      return State::kMask;
    }
    return remaining_ ? State::kPayload : State::kByte0;
  }

  beast::tcp_stream next_;
  State state_ = State::kByte0;
  bool masked_ = false;
  int length_bytes_ = 0;
  int mask_left_ = 0;
  uint64_t remaining_ = 0;
  std::deque<bool> was_text_;
};

inline void teardown(beast::role_type role, TextFrameStream& s, beast::error_code& ec) {
  using beast::websocket::teardown;
  teardown(role, s.next_layer().socket(), ec);
}
template <class Handler>
void async_teardown(beast::role_type role, TextFrameStream& s, Handler&& handler) {
  using beast::websocket::async_teardown;
  async_teardown(role, s.next_layer().socket(), std::forward<Handler>(handler));
}

// Whether `s` is well-formed UTF-8 (no overlongs, surrogates or code points past U+10FFFF).
bool ValidUtf8(std::string_view s);

}  // namespace goat::server
