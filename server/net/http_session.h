// One plain HTTP connection (internal to server/net).
#pragma once

#include <memory>

#include "server/net/server_impl.h"

namespace goat::server {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
using tcp = asio::ip::tcp;

// Serves the connection until it closes or upgrades to a WebSocket.
void StartHttpSession(Server::Impl& server, tcp::socket socket, std::unique_ptr<ConnSlot> slot);

}  // namespace goat::server
