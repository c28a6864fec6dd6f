// The study's records (spec server-and-study §4.8): participants with their stage history,
// Prolific ids, answers, events and plans, and their trials. Every SQL statement of the study
// service lives here; each function runs on a connection inside the caller's transaction
// (store::Store::Read for the lookups, Write / WriteSync for the changes), so the service decides
// what is committed together and this layer only how it is stored.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "server/store/sqlite.h"

namespace goat::server::study::records {

using store::Db;

int64_t NowMs();

// A participant as stored.
struct Participant {
  std::string id, study_id, token, csrf, status, outcome, stage, plan, completion_code,
      consented_at;
  int round = 0, attempt = 1, quiz_attempts = 0;
  bool is_test = false;
  int64_t last_activity_ms = 0;
};

// ---- lookups ------------------------------------------------------------------------------------
std::optional<Participant> ByToken(Db& db, const std::string& token);
std::optional<Participant> ByTokenInStudy(Db& db, const std::string& token,
                                          const std::string& study);
std::optional<Participant> ByProlificId(Db& db, const std::string& study, const std::string& pid);
// Whether the Prolific study and session ids are those the participant entered with first.
bool StartedWith(Db& db, const std::string& participant, const std::string& prolific_study,
                 const std::string& session);
// Whether the participant is still where `p` was read (active, same stage, round, attempt and
// quiz attempts): false when a parallel request moved them on.
bool StillAt(Db& db, const Participant& p);
// The time (ISO) of the first stage after consent, if any.
std::optional<std::string> FirstStageAfterConsent(Db& db, const std::string& participant);
// Where a participant is now.
struct Position {
  std::string status, stage;
  int64_t round = 0, attempt = 0;
};
std::optional<Position> PositionOf(Db& db, const std::string& participant);

// ---- a participant's changes
// ------------------------------------------------------------------------ A new participant at the
// consent stage (with its first stage-history line).
void Create(Db& db, const std::string& id, const std::string& study, const std::string& token,
            const std::string& csrf, const std::string& client_json);
void AddProlific(Db& db, const std::string& participant, const std::string& study,
                 const std::string& pid, const std::string& prolific_study,
                 const std::string& session);
void ReplaceToken(Db& db, const std::string& participant, const std::string& token);
// Adds a Prolific session id to the participant's list (once).
void AddSessionId(Db& db, const std::string& participant, const std::string& session);
void AddEvent(Db& db, const std::string& participant, const std::string& kind,
              const std::string& detail_json);
// Moves the participant to (stage, round, attempt) and logs it in the stage history.
void SetStage(Db& db, const std::string& participant, const std::string& stage, int round,
              int attempt);
// Ends the participation: status (completed, ended, abandoned, withdrawn), outcome and code.
void End(Db& db, const std::string& participant, const std::string& status,
         const std::string& outcome, const std::string& code);
void Touch(Db& db, const std::string& participant, int64_t now_ms);
void SetConsented(Db& db, const std::string& participant);
void SaveAnswer(Db& db, const std::string& participant, const std::string& page,
                const std::string& question, const std::string& value);
void CountQuizAttempt(Db& db, const std::string& participant);
// Appends a reason to the participant's exclusion from the paired analysis.
void AddExclusion(Db& db, const std::string& participant, const std::string& reason);
bool HasPlan(Db& db, const std::string& participant);
void StorePlan(Db& db, const std::string& participant, const std::string& plan_json);
// The plans assignment balances over: completed participants and those active since
// `active_since_ms` (not tests, not excluded).
std::vector<std::string> BalancePlans(Db& db, const std::string& study, int64_t active_since_ms);
// Withdrawal: the deletion flag, and (with deletion) the participant's steps, trials, answers,
// events, plan and client data removed, with an audit line.
void SetWithdrawDelete(Db& db, const std::string& participant, bool del);
void DeleteData(Db& db, const std::string& participant);

// ---- trials
// ---------------------------------------------------------------------------------------
struct NewTrial {
  std::string id, study, participant, kind, layout, agent_type, agent, meta_json;
  int round = 0, attempt = 1, horizon = 0, tick_ms = 0, human_seat = 0, agent_seed = 0,
      position = -1, plan_row = -1;
  bool old_dynamics = false;
  uint64_t game_seed = 0;
};
void InsertTrial(Db& db, const NewTrial& t);  // status 'running'
void EndTrial(Db& db, const std::string& trial, bool complete, const std::string& reason, int steps,
              double score);
void AbortTrial(Db& db, const std::string& trial, const std::string& message);
struct RunningTrial {
  std::string trial, study, participant;
  int round = 0, attempt = 0;
  std::string kind;
};
std::vector<RunningTrial> RunningTrials(Db& db);
// A running trial of a study no longer served: interrupted by the restart.
void InterruptOrphan(Db& db, const std::string& trial);
// The trial's step count from its recorded steps.
void RecountSteps(Db& db, const std::string& trial);
// How many of the trial's steps are in the database.
int64_t RecordedSteps(Db& db, const std::string& trial);
// The score and kind of the participant's last complete trial.
std::optional<std::pair<double, std::string>> LastCompleteTrial(Db& db,
                                                                const std::string& participant);

// ---- admin
// ------------------------------------------------------------------------------------------
int64_t CompletedOnLayout(Db& db, const std::string& study, const std::string& layout);
// "status/stage" → participants.
std::map<std::string, int64_t> ParticipantsByStatusAndStage(Db& db, const std::string& study);
struct TrialCounts {
  int64_t trials = 0, steps = 0;
};
std::map<std::string, TrialCounts> TrialsByStatus(Db& db, const std::string& study);
// The plans of completed and active participants (not tests).
std::vector<std::string> ActivePlans(Db& db, const std::string& study);
struct AdminRow {
  std::string id, status, outcome, stage, exclusion, layout;
  int64_t round = 0, attempt = 0, last_activity_ms = 0, main_rounds_done = 0, focus_losses = 0;
  bool test = false;
};
// A page of the study's participants in the order they came.
std::vector<AdminRow> AdminList(Db& db, const std::string& study, int64_t offset, int64_t limit);
int64_t CountParticipants(Db& db, const std::string& study);

}  // namespace goat::server::study::records
