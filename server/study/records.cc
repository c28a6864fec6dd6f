#include "server/study/records.h"

#include <chrono>

#include "server/store/store.h"

namespace goat::server::study::records {

using store::Stmt;

int64_t NowMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

namespace {

constexpr const char* kColumns =
    "id, study_id, token, csrf, status, COALESCE(outcome, ''), stage, COALESCE(plan, ''), "
    "COALESCE(completion_code, ''), COALESCE(consented_at, ''), round, attempt, quiz_attempts, "
    "is_test, "
    "last_activity_ms";

Participant Read(const Stmt& s) {
  Participant r;
  r.id = s.Text(0);
  r.study_id = s.Text(1);
  r.token = s.Text(2);
  r.csrf = s.Text(3);
  r.status = s.Text(4);
  r.outcome = s.Text(5);
  r.stage = s.Text(6);
  r.plan = s.Text(7);
  r.completion_code = s.Text(8);
  r.consented_at = s.Text(9);
  r.round = static_cast<int>(s.Int(10));
  r.attempt = static_cast<int>(s.Int(11));
  r.quiz_attempts = static_cast<int>(s.Int(12));
  r.is_test = s.Int(13) != 0;
  r.last_activity_ms = s.Int(14);
  return r;
}

std::optional<Participant> First(Stmt& s) {
  if (!s.Step()) return std::nullopt;
  return Read(s);
}

void StageHistory(Db& db, const std::string& participant, const std::string& stage, int round) {
  Stmt h(db, "INSERT INTO stages(participant_id, stage, round, at) VALUES(?, ?, ?, ?)");
  h.Bind(1, participant).Bind(2, stage).Bind(3, round).Bind(4, store::IsoNow()).Run();
}

std::vector<std::string> Texts(Stmt& s) {
  std::vector<std::string> out;
  while (s.Step()) out.push_back(s.Text(0));
  return out;
}

}  // namespace

// ---- lookups ------------------------------------------------------------------------------------

std::optional<Participant> ByToken(Db& db, const std::string& token) {
  Stmt q(db, std::string("SELECT ") + kColumns + " FROM participants WHERE token = ?");
  q.Bind(1, token);
  return First(q);
}

std::optional<Participant> ByTokenInStudy(Db& db, const std::string& token,
                                          const std::string& study) {
  Stmt q(db,
         std::string("SELECT ") + kColumns + " FROM participants WHERE token = ? AND study_id = ?");
  q.Bind(1, token).Bind(2, study);
  return First(q);
}

std::optional<Participant> ByProlificId(Db& db, const std::string& study, const std::string& pid) {
  Stmt q(db, std::string("SELECT ") + kColumns +
                 " FROM participants WHERE id = (SELECT participant_id FROM prolific WHERE "
                 "study_id = ? AND "
                 "prolific_pid = ?)");
  q.Bind(1, study).Bind(2, pid);
  return First(q);
}

bool StartedWith(Db& db, const std::string& participant, const std::string& prolific_study,
                 const std::string& session) {
  Stmt q(db,
         "SELECT COALESCE(prolific_study_id, '') = ? AND (session_ids = ? OR instr(session_ids, ? || ',') = 1) "
         "FROM prolific WHERE participant_id = ?");
  q.Bind(1, prolific_study).Bind(2, session).Bind(3, session).Bind(4, participant);
  return q.Step() && q.Int(0) != 0;
}

bool StillAt(Db& db, const Participant& p) {
  Stmt q(db,
         "SELECT status = 'active' AND stage = ? AND round = ? AND attempt = ? AND quiz_attempts = "
         "? FROM participants WHERE id = ?");
  q.Bind(1, p.stage).Bind(2, p.round).Bind(3, p.attempt).Bind(4, p.quiz_attempts).Bind(5, p.id);
  return q.Step() && q.Int(0) != 0;
}

std::optional<std::string> FirstStageAfterConsent(Db& db, const std::string& participant) {
  Stmt q(db, "SELECT MIN(at) FROM stages WHERE participant_id = ? AND stage != 'consent'");
  q.Bind(1, participant);
  if (!q.Step() || q.IsNull(0)) return std::nullopt;
  return q.Text(0);
}

std::optional<Position> PositionOf(Db& db, const std::string& participant) {
  Stmt q(db, "SELECT status, stage, round, attempt FROM participants WHERE id = ?");
  q.Bind(1, participant);
  if (!q.Step()) return std::nullopt;
  return Position{q.Text(0), q.Text(1), q.Int(2), q.Int(3)};
}

// ---- a participant's changes
// ------------------------------------------------------------------------

void Create(Db& db, const std::string& id, const std::string& study, const std::string& token,
            const std::string& csrf, const std::string& client_json) {
  Stmt p(db,
         "INSERT INTO participants(id, study_id, token, csrf, status, stage, created_at, "
         "last_activity_ms, client) "
         "VALUES(?, ?, ?, ?, 'active', 'consent', ?, ?, ?)");
  p.Bind(1, id)
      .Bind(2, study)
      .Bind(3, token)
      .Bind(4, csrf)
      .Bind(5, store::IsoNow())
      .Bind(6, NowMs())
      .Bind(7, client_json)
      .Run();
  StageHistory(db, id, "consent", 0);
}

void AddProlific(Db& db, const std::string& participant, const std::string& study,
                 const std::string& pid, const std::string& prolific_study,
                 const std::string& session) {
  Stmt r(db,
         "INSERT INTO prolific(participant_id, study_id, prolific_pid, prolific_study_id, "
         "session_ids) "
         "VALUES(?, ?, ?, ?, ?)");
  r.Bind(1, participant).Bind(2, study).Bind(3, pid).Bind(4, prolific_study).Bind(5, session).Run();
}

void ReplaceToken(Db& db, const std::string& participant, const std::string& token) {
  Stmt u(db, "UPDATE participants SET token = ? WHERE id = ?");
  u.Bind(1, token).Bind(2, participant).Run();
}

void AddSessionId(Db& db, const std::string& participant, const std::string& session) {
  Stmt u(db,
         "UPDATE prolific SET session_ids = session_ids || ',' || ? WHERE participant_id = ? AND "
         "instr(',' || session_ids || ',', ',' || ? || ',') = 0");
  u.Bind(1, session).Bind(2, participant).Bind(3, session).Run();
}

void AddEvent(Db& db, const std::string& participant, const std::string& kind,
              const std::string& detail_json) {
  Stmt e(db, "INSERT INTO events(participant_id, kind, detail, at) VALUES(?, ?, ?, ?)");
  e.Bind(1, participant).Bind(2, kind).Bind(3, detail_json).Bind(4, store::IsoNow()).Run();
}

void SetStage(Db& db, const std::string& participant, const std::string& stage, int round,
              int attempt) {
  Stmt u(db,
         "UPDATE participants SET stage = ?, round = ?, attempt = ?, last_activity_ms = ? WHERE id "
         "= ?");
  u.Bind(1, stage).Bind(2, round).Bind(3, attempt).Bind(4, NowMs()).Bind(5, participant).Run();
  StageHistory(db, participant, stage, round);
}

void End(Db& db, const std::string& participant, const std::string& status,
         const std::string& outcome, const std::string& code) {
  Stmt u(db,
         "UPDATE participants SET status = ?, outcome = ?, stage = ?, completion_code = NULLIF(?, "
         "''), "
         "ended_at = ?, last_activity_ms = ? WHERE id = ?");
  u.Bind(1, status)
      .Bind(2, outcome)
      .Bind(3, status == "completed" ? "done" : "ended")
      .Bind(4, code)
      .Bind(5, store::IsoNow())
      .Bind(6, NowMs())
      .Bind(7, participant)
      .Run();
  StageHistory(db, participant, status == "completed" ? "done" : "ended:" + outcome, 0);
}

void Touch(Db& db, const std::string& participant, int64_t now_ms) {
  Stmt u(db, "UPDATE participants SET last_activity_ms = ? WHERE id = ?");
  u.Bind(1, now_ms).Bind(2, participant).Run();
}

void SetConsented(Db& db, const std::string& participant) {
  Stmt u(db, "UPDATE participants SET consented_at = ? WHERE id = ?");
  u.Bind(1, store::IsoNow()).Bind(2, participant).Run();
}

void SaveAnswer(Db& db, const std::string& participant, const std::string& page,
                const std::string& question, const std::string& value) {
  Stmt a(db,
         "INSERT OR REPLACE INTO answers(participant_id, page, question_id, value, answered_at) "
         "VALUES(?, ?, ?, ?, ?)");
  a.Bind(1, participant)
      .Bind(2, page)
      .Bind(3, question)
      .Bind(4, value)
      .Bind(5, store::IsoNow())
      .Run();
}

void CountQuizAttempt(Db& db, const std::string& participant) {
  Stmt u(db, "UPDATE participants SET quiz_attempts = quiz_attempts + 1 WHERE id = ?");
  u.Bind(1, participant).Run();
}

void AddExclusion(Db& db, const std::string& participant, const std::string& reason) {
  Stmt x(db,
         "UPDATE participants SET exclusion = COALESCE(exclusion || '; ', '') || ? WHERE id = ?");
  x.Bind(1, reason).Bind(2, participant).Run();
}

bool HasPlan(Db& db, const std::string& participant) {
  Stmt q(db, "SELECT plan IS NOT NULL FROM participants WHERE id = ?");
  q.Bind(1, participant);
  return q.Step() && q.Int(0);
}

void StorePlan(Db& db, const std::string& participant, const std::string& plan_json) {
  Stmt u(db, "UPDATE participants SET plan = ? WHERE id = ?");
  u.Bind(1, plan_json).Bind(2, participant).Run();
}

std::vector<std::string> BalancePlans(Db& db, const std::string& study, int64_t active_since_ms) {
  Stmt q(
      db,
      "SELECT plan FROM participants WHERE study_id = ? AND plan IS NOT NULL AND is_test = 0 AND "
      "exclusion IS NULL AND (status = 'completed' OR (status = 'active' AND last_activity_ms >= "
      "?))");
  q.Bind(1, study).Bind(2, active_since_ms);
  return Texts(q);
}

void SetWithdrawDelete(Db& db, const std::string& participant, bool del) {
  Stmt u(db, "UPDATE participants SET withdraw_delete = ? WHERE id = ?");
  u.Bind(1, del ? 1 : 0).Bind(2, participant).Run();
}

void DeleteData(Db& db, const std::string& participant) {
  int64_t steps = 0, trials = 0;
  {
    Stmt q(db,
           "SELECT (SELECT COUNT(*) FROM steps WHERE trial_id IN (SELECT id FROM trials WHERE "
           "participant_id = ?1)), (SELECT COUNT(*) FROM trials WHERE participant_id = ?1)");
    q.Bind(1, participant);
    if (q.Step()) {
      steps = q.Int(0);
      trials = q.Int(1);
    }
  }
  for (const char* sql :
       {"DELETE FROM steps WHERE trial_id IN (SELECT id FROM trials WHERE participant_id = ?)",
        "DELETE FROM trials WHERE participant_id = ?",
        "DELETE FROM answers WHERE participant_id = ?",
        "DELETE FROM events WHERE participant_id = ?",
        "UPDATE participants SET plan = NULL, client = NULL WHERE id = ?"}) {
    Stmt d(db, sql);
    d.Bind(1, participant).Run();
  }
  Stmt a(db, "INSERT INTO audit(at, what) VALUES(?, ?)");
  a.Bind(1, store::IsoNow())
      .Bind(2, "participant " + participant +
                   " withdrew and asked for deletion: " + std::to_string(trials) + " trials, " +
                   std::to_string(steps) + " steps, answers and events deleted")
      .Run();
}

// ---- trials
// ---------------------------------------------------------------------------------------

void InsertTrial(Db& db, const NewTrial& t) {
  Stmt s(db,
         "INSERT INTO trials(id, study_id, participant_id, round, kind, attempt, layout, "
         "old_dynamics, horizon, "
         "tick_ms, human_seat, agent_type, agent, agent_seed, game_seed, position, plan_row, "
         "status, started_at, meta) "
         "VALUES(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, 'running', ?, ?)");
  s.Bind(1, t.id)
      .Bind(2, t.study)
      .Bind(3, t.participant)
      .Bind(4, t.round)
      .Bind(5, t.kind)
      .Bind(6, t.attempt)
      .Bind(7, t.layout)
      .Bind(8, t.old_dynamics ? 1 : 0)
      .Bind(9, t.horizon)
      .Bind(10, t.tick_ms)
      .Bind(11, t.human_seat)
      .Bind(12, t.agent_type)
      .Bind(13, t.agent)
      .Bind(14, t.agent_seed)
      .Bind(15, static_cast<int64_t>(t.game_seed))
      .Bind(16, t.position)
      .Bind(17, t.plan_row)
      .Bind(18, store::IsoNow())
      .Bind(19, t.meta_json)
      .Run();
}

void EndTrial(Db& db, const std::string& trial, bool complete, const std::string& reason, int steps,
              double score) {
  Stmt u(db,
         "UPDATE trials SET status = ?, ended_at = ?, end_reason = ?, steps = ?, score = ? WHERE "
         "id = ?");
  u.Bind(1, complete ? "complete" : "interrupted")
      .Bind(2, store::IsoNow())
      .Bind(3, reason)
      .Bind(4, steps)
      .Bind(5, score)
      .Bind(6, trial)
      .Run();
}

void AbortTrial(Db& db, const std::string& trial, const std::string& message) {
  Stmt u(db, "UPDATE trials SET status = 'aborted', end_reason = ?, ended_at = ? WHERE id = ?");
  u.Bind(1, message).Bind(2, store::IsoNow()).Bind(3, trial).Run();
}

std::vector<RunningTrial> RunningTrials(Db& db) {
  std::vector<RunningTrial> running;
  Stmt q(db,
         "SELECT id, study_id, participant_id, round, attempt, kind FROM trials WHERE status = "
         "'running'");
  while (q.Step())
    running.push_back({q.Text(0), q.Text(1), q.Text(2), static_cast<int>(q.Int(3)),
                       static_cast<int>(q.Int(4)), q.Text(5)});
  return running;
}

void InterruptOrphan(Db& db, const std::string& trial) {
  Stmt u(db,
         "UPDATE trials SET status = 'interrupted', end_reason = 'server_restart' WHERE id = ?");
  u.Bind(1, trial).Run();
}

int64_t RecordedSteps(Db& db, const std::string& trial) {
  Stmt q(db, "SELECT COUNT(*) FROM steps WHERE trial_id = ?");
  q.Bind(1, trial);
  q.Step();
  return q.Int(0);
}

void RecountSteps(Db& db, const std::string& trial) {
  Stmt u(db,
         "UPDATE trials SET steps = (SELECT COUNT(*) FROM steps WHERE trial_id = ?) WHERE id = ?");
  u.Bind(1, trial).Bind(2, trial).Run();
}

std::optional<std::pair<double, std::string>> LastCompleteTrial(Db& db,
                                                                const std::string& participant) {
  Stmt q(db,
         "SELECT score, kind FROM trials WHERE participant_id = ? AND status = 'complete' ORDER BY "
         "ended_at DESC LIMIT 1");
  q.Bind(1, participant);
  if (!q.Step()) return std::nullopt;
  return std::make_pair(q.Real(0), q.Text(1));
}

// ---- admin
// ------------------------------------------------------------------------------------------

int64_t CompletedOnLayout(Db& db, const std::string& study, const std::string& layout) {
  Stmt q(db,
         "SELECT COUNT(*) FROM participants WHERE study_id = ? AND status = 'completed' AND "
         "is_test = 0 AND json_extract(plan, '$.layout') = ?");
  q.Bind(1, study).Bind(2, layout);
  q.Step();
  return q.Int(0);
}

std::map<std::string, int64_t> ParticipantsByStatusAndStage(Db& db, const std::string& study) {
  std::map<std::string, int64_t> out;
  Stmt q(
      db,
      "SELECT status, stage, COUNT(*) FROM participants WHERE study_id = ? GROUP BY status, stage");
  q.Bind(1, study);
  while (q.Step()) out[q.Text(0) + "/" + q.Text(1)] = q.Int(2);
  return out;
}

std::map<std::string, TrialCounts> TrialsByStatus(Db& db, const std::string& study) {
  std::map<std::string, TrialCounts> out;
  Stmt t(db,
         "SELECT status, COUNT(*), COALESCE(SUM(steps), 0) FROM trials WHERE study_id = ? GROUP BY "
         "status");
  t.Bind(1, study);
  while (t.Step()) out[t.Text(0)] = {t.Int(1), t.Int(2)};
  return out;
}

std::vector<std::string> ActivePlans(Db& db, const std::string& study) {
  Stmt b(db,
         "SELECT plan FROM participants WHERE study_id = ? AND plan IS NOT NULL AND is_test = 0 "
         "AND status IN ('completed', 'active')");
  b.Bind(1, study);
  return Texts(b);
}

int64_t CountParticipants(Db& db, const std::string& study) {
  Stmt q(db, "SELECT COUNT(*) FROM participants WHERE study_id = ?");
  q.Bind(1, study);
  q.Step();
  return q.Int(0);
}

std::vector<AdminRow> AdminList(Db& db, const std::string& study, int64_t offset, int64_t limit) {
  std::vector<AdminRow> out;
  Stmt q(
      db,
      "SELECT id, status, COALESCE(outcome, ''), stage, round, attempt, is_test, last_activity_ms, "
      "COALESCE(exclusion, ''), COALESCE(json_extract(plan, '$.layout'), ''), "
      "(SELECT COUNT(*) FROM trials t WHERE t.participant_id = p.id AND t.status = 'complete' AND "
      "t.kind = 'main'), "
      "(SELECT COUNT(*) FROM events e WHERE e.participant_id = p.id AND e.kind IN ('client_blur', "
      "'client_hidden')) "
      "FROM participants p WHERE study_id = ? ORDER BY created_at, id LIMIT ? OFFSET ?");
  q.Bind(1, study).Bind(2, limit).Bind(3, offset);
  while (q.Step()) {
    AdminRow r;
    r.id = q.Text(0);
    r.status = q.Text(1);
    r.outcome = q.Text(2);
    r.stage = q.Text(3);
    r.round = q.Int(4);
    r.attempt = q.Int(5);
    r.test = q.Int(6) != 0;
    r.last_activity_ms = q.Int(7);
    r.exclusion = q.Text(8);
    r.layout = q.Text(9);
    r.main_rounds_done = q.Int(10);
    r.focus_losses = q.Int(11);
    out.push_back(std::move(r));
  }
  return out;
}

}  // namespace goat::server::study::records
