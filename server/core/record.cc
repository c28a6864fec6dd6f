#include "server/core/record.h"

#include <cmath>
#include <cstdio>

#include "game/action_json.h"
#include "game/state_json.h"
#include "server/core/protocol.h"

namespace goat::server {
namespace ov = goat::overcooked;

void AppendNumber(std::string& out, double x) {
  if (!std::isfinite(x)) {
    out += "null";
  } else if (x == std::floor(x) && std::fabs(x) < 1e15) {
    out += std::to_string(static_cast<int64_t>(x));
  } else {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.17g", x);
    out += buf;
  }
}

void AppendStepDetail(std::string& out, const char* codes_key, const uint8_t* joint,
                      const ov::StepResult& r, int n) {
  out += ",\"";
  out += codes_key;
  out += "\":[";
  for (int i = 0; i < n; ++i) out += (i ? "," : "") + std::to_string(joint[i]);
  out += "],\"sparse_r_by_agent\":[";
  for (int i = 0; i < n; ++i) {
    if (i) out += ',';
    AppendNumber(out, r.sparse[i]);
  }
  out += "],\"shaped_r_by_agent\":[";
  for (int i = 0; i < n; ++i) {
    if (i) out += ',';
    AppendNumber(out, r.shaped[i]);
  }
  out += "],\"events\":";
  ov::AppendEventsJson(out, r, n);
}

std::string TerrainJson(const ov::Layout& layout) {
  std::string out = "[";
  for (size_t y = 0; y < layout.grid_rows().size(); ++y) {
    if (y) out += ',';
    out += '[';
    const std::string& row = layout.grid_rows()[y];
    for (size_t x = 0; x < row.size(); ++x) {
      if (x) out += ',';
      out += '"';
      out += row[x];
      out += '"';
    }
    out += ']';
  }
  return out + "]";
}

namespace {

template <class T, class F>
void AppendArray(std::string& out, const std::vector<T>& v, int n, F each) {
  out += '[';
  for (int i = 0; i < n; ++i) {
    if (i) out += ',';
    if (i < static_cast<int>(v.size())) {
      each(v[i]);
    } else {
      out += "null";
    }
  }
  out += ']';
}

}  // namespace

std::string StepRecordJson(const StepRecord& r, const std::string& terrain_json) {
  const ov::Layout& L = *r.layout;
  const int n = r.num_players;
  std::string line = "{\"state\":";
  ov::AppendStateJson(line, L, r.state, ov::StateFormat::kPackage);
  line += ",\"joint_action\":";
  ov::AppendJointActionJson(line, r.joint.data(), n);
  line += ",\"reward\":";
  AppendNumber(line, r.reward);
  line += ",\"score\":";
  AppendNumber(line, r.score);
  line += ",\"time_left\":";
  AppendNumber(line, r.time_left);
  line += ",\"time_elapsed\":";
  AppendNumber(line, r.time_elapsed);
  line += ",\"cur_gameloop\":" + std::to_string(r.t + 1) + ",\"layout\":" +
          (terrain_json.empty() ? TerrainJson(L) : terrain_json) +
          ",\"layout_name\":" + JsonString(L.name()) + ",\"trial_id\":" + JsonString(r.trial_id);
  for (int i = 0; i < n; ++i)
    line += ",\"player_" + std::to_string(i) + "_id\":" +
            JsonString(i < static_cast<int>(r.player_ids.size()) ? r.player_ids[i] : "");
  for (int i = 0; i < n; ++i)
    line += ",\"player_" + std::to_string(i) + "_is_human\":" +
            (i < static_cast<int>(r.is_human.size()) && r.is_human[i] ? "true" : "false");
  line += ",\"t\":" + std::to_string(r.t);
  AppendStepDetail(line, "joint_action_codes", r.joint.data(), r.result, n);
  line += ",\"human_input\":";
  AppendArray(line, r.input, n, [&](const std::string& s) { line += JsonString(s); });
  auto ms = [&](double x) {
    if (x < 0) {
      line += "null";
    } else {
      AppendNumber(line, std::round(x * 1000.0) / 1000.0);
    }
  };
  line += ",\"human_input_age_ms\":";
  AppendArray(line, r.input_age_ms, n, ms);
  line += ",\"agent_ms\":";
  AppendArray(line, r.agent_ms, n, ms);
  line += ",\"agent_deadline_missed\":";
  line += r.agent_deadline_missed ? "true" : "false";
  line += ",\"tick_late_ms\":";
  AppendNumber(line, std::round(r.tick_late_ms * 1000.0) / 1000.0);
  line += ",\"old_dynamics\":";
  line += L.old_dynamics() ? "true" : "false";
  line += ",\"horizon\":" + std::to_string(r.horizon) + ",\"tick_ms\":" + std::to_string(r.tick_ms) +
          ",\"seed\":" + std::to_string(r.seed) + "}";
  return line;
}

}  // namespace goat::server
