// One plain HTTP connection (internal to server/net).
#pragma once

#include <memory>

#include "server/net/server_impl.h"

namespace goat::server {

// Serves the connection until it closes or upgrades to a WebSocket.
void StartHttpSession(Server::Impl& server, tcp::socket socket, std::unique_ptr<ConnSlot> slot);

}  // namespace goat::server
