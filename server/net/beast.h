// Boost.Asio and Boost.Beast for the network server (internal to server/net), and the short names
// every file of it uses.
#pragma once

#include <utility>  // Boost 1.74 asio/awaitable.hpp needs std::exchange

#include <boost/asio.hpp>
#include <boost/beast.hpp>

namespace goat::server {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
using tcp = asio::ip::tcp;

}  // namespace goat::server
