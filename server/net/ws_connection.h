// One WebSocket connection (internal to server/net): read loop, bounded send queue, close handshake.
#pragma once

#include <memory>

#include "server/net/server_impl.h"

namespace goat::server {

// Takes over an upgraded HTTP connection: registers it in server.connections and runs it.
void StartWsConnection(Server::Impl& server, tcp::socket socket, std::unique_ptr<ConnSlot> slot,
                       http::request<http::string_body> req);

}  // namespace goat::server
