#include "server/net/bot.h"

#include <chrono>

#include "agents/agent.h"
#include "game/check.h"
#include "game/literal.h"
#include "game/state_json.h"
#include "server/core/protocol.h"
#include "server/net/client.h"

namespace goat::server {
namespace ov = goat::overcooked;

namespace {

const Value& Field(const Value& v, const char* key) {
  const Value* f = v.Find(key);
  if (!f) throw InputError(std::string("server message lacks '") + key + "'");
  return *f;
}

std::string Type(const Value& v) {
  const Value* t = v.Find("type");
  return t && t->is_string() ? t->as_string() : "";
}

[[noreturn]] void ServerError(const Value& v) {
  const Value* code = v.Find("code");
  const Value* msg = v.Find("message");
  throw InputError("server error " + (code && code->is_string() ? code->as_string() : "?") + ": " +
                   (msg && msg->is_string() ? msg->as_string() : ""));
}

}  // namespace

std::vector<BotGame> PlayAsBot(const BotOptions& o) {
  auto agent = agents::MakeAgent(o.agent);
  WsClient ws;
  ws.Connect(o.url);
  const auto timeout = std::chrono::milliseconds(o.read_timeout_ms);
  auto next = [&]() -> Value {
    auto text = ws.Read(timeout);
    if (!text)
      throw InputError(ws.closed() ? "the server closed the connection (code " +
                                         std::to_string(ws.close_code()) + ")"
                                   : "no message from the server for " +
                                         std::to_string(o.read_timeout_ms) + " ms");
    return ParseLiteral(*text, Syntax::kJson, "server message");
  };
  std::string hello = "{\"type\":\"hello\",\"protocol\":1,\"client\":\"bot\"";
  if (!o.token.empty()) hello += ",\"token\":" + JsonString(o.token);
  ws.SendText(hello + "}");
  {
    Value w = next();
    if (Type(w) == "error") ServerError(w);
    if (Type(w) != "welcome") throw InputError("expected welcome, got " + Type(w));
  }
  std::vector<BotGame> out;
  Rng rng(o.agent_seed);
  for (int gi = 0; gi < o.games; ++gi) {
    if (!o.join.empty()) {
      ws.SendText("{\"type\":\"join\",\"game_id\":" + JsonString(o.join) + ",\"detail\":true}");
    } else {
      std::string me = "{\"kind\":\"me\"}";
      std::string other = o.partner == "open" ? "{\"kind\":\"open\"}"
                                              : "{\"kind\":\"agent\",\"agent\":" + JsonString(o.partner) + "}";
      std::string c = "{\"type\":\"create\",\"layout\":" + JsonString(o.layout) + ",\"seats\":[" +
                      (o.seat == 0 ? me + "," + other : other + "," + me) + "],\"detail\":true";
      if (o.lockstep) c += ",\"sync\":\"lockstep\"";
      if (o.horizon) c += ",\"horizon\":" + std::to_string(*o.horizon);
      if (o.tick_ms) c += ",\"tick_ms\":" + std::to_string(*o.tick_ms);
      if (o.seed) c += ",\"seed\":" + std::to_string(*o.seed + gi);
      if (o.old_dynamics) c += std::string(",\"old_dynamics\":") + (*o.old_dynamics ? "true" : "false");
      if (o.record) c += ",\"record\":true";
      ws.SendText(c + "}");
    }
    BotGame g;
    Value start;
    for (;;) {
      Value m = next();
      const std::string t = Type(m);
      if (t == "error") ServerError(m);
      if (t == "waiting") {
        if (const Value* id = m.Find("game_id"); id && id->is_string() && o.on_game_id)
          o.on_game_id(id->as_string());
        continue;
      }
      if (t == "game_start") {
        start = std::move(m);
        break;
      }
    }
    g.game_id = Field(start, "game_id").as_string();
    if (o.on_game_id && o.partner != "open") o.on_game_id(g.game_id);
    const Value& lay = Field(start, "layout");
    g.layout = Field(lay, "name").as_string();
    g.old_dynamics = Field(lay, "old_dynamics").as_bool();
    g.seed = static_cast<uint64_t>(Field(start, "seed").as_int());
    const auto& you = Field(start, "you").as_list();
    if (you.empty()) throw InputError("game_start gives this bot no seat");
    g.seat = static_cast<int>(you[0].as_int());
    ov::LayoutOptions lo;
    lo.old_dynamics = g.old_dynamics;
    const ov::Layout layout = ov::Layout::Load(g.layout, lo);
    agent->Reset(layout, g.seat);
    ov::State state = ov::StateFromValue(layout, Field(start, "state"));
    int steps_left = static_cast<int>(Field(start, "steps_left").as_int());
    if (o.keep_trace) g.states.push_back(ToJson(Field(start, "state")));
    auto act = [&] {
      int a = agent->Act(state, rng);
      ws.SendText("{\"type\":\"action\",\"action\":" + std::to_string(a) +
                  ",\"t\":" + std::to_string(state.timestep) + "}");
      ++g.actions_sent;
    };
    if (steps_left > 0) act();
    for (;;) {
      Value m = next();
      const std::string t = Type(m);
      if (t == "state") {
        state = ov::StateFromValue(layout, Field(m, "state"));
        g.steps = static_cast<int>(Field(m, "timestep").as_int());
        g.score = Field(m, "score").as_number();
        if (o.keep_trace) {
          g.states.push_back(ToJson(Field(m, "state")));
          std::vector<int> ja;
          for (const auto& a : Field(m, "joint_action").as_list()) ja.push_back(static_cast<int>(a.as_int()));
          g.joint_actions.push_back(std::move(ja));
        }
        if (Field(m, "steps_left").as_int() > 0) act();
      } else if (t == "game_over") {
        g.reason = Field(m, "reason").as_string();
        g.score = Field(m, "score").as_number();
        g.steps = static_cast<int>(Field(m, "timestep").as_int());
        break;
      } else if (t == "error") {
        const Value* fatal = m.Find("fatal");
        if (fatal && fatal->is_bool() && fatal->as_bool()) ServerError(m);
      }
    }
    out.push_back(std::move(g));
    if (!o.join.empty()) break;  // a joined game cannot be joined again
  }
  ws.Close();
  return out;
}

}  // namespace goat::server
