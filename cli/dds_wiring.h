// Where the CLI joins Cyclone DDS (dds/) to the server (server/core): a SeatAgent that asks
// a remote worker for every action, and the agent factory that makes one for `dds:<name>` and an
// embedded agent for every other name. server/core and dds/ know nothing of each other.
#pragma once

#include <memory>
#include <string>

#include "server/core/lobby.h"
#include "dds/agents.h"

namespace goat::cli {

// A seat played by a remote worker: Begin publishes the state, Ready() is the reply once it
// has come (the game waits agent_grace_ms past the tick, then plays STAY and counts a miss).
std::unique_ptr<server::SeatAgent> MakeRemoteAgent(dds::AgentClient& client, const std::string& agent);
// "dds:<name>" → a remote agent; anything else → the embedded registry agent.
server::AgentFactory DdsAgentFactory(dds::AgentClient& client);

}  // namespace goat::cli
