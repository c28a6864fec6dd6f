// A study deployment (spec server-and-study §2.6, §4, §5): the participant's routes on the
// server's route table, the stage machine (consent → background → instructions → quiz →
// practice → rounds → final → completion; withdrawal from anywhere), assignment at the first
// main round in the same transaction that stores the plan, and each round as a lobby game from a
// server-side plan (a keyed human seat, masked, paused on a dropped connection) recorded into
// the study database. server/core and server/net know nothing of this.
#pragma once

#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "server/core/http.h"
#include "server/core/lobby.h"
#include "server/core/workers.h"
#include "server/store/store.h"
#include "server/study/config.h"
#include "server/study/records.h"

namespace goat::server::study {

struct ServiceOptions {
  bool secure_cookies = false;  // behind TLS: the participant cookie is Secure
  // Origins allowed to POST (the Origin header); empty: the request's own Host.
  std::vector<std::string> allowed_origins;
  int64_t active_window_ms = 10 * 60 * 1000;  // balance counts participants active this recently
  // The participant and admin routes run on these threads, never on the network's I/O threads
  // (which also run the games): database waits and withdrawals stall no game and no /healthz.
  // Past `max_queued` waiting requests the answer is 503 {"waiting": "busy"} at once.
  int workers = 4;
  size_t max_queued = 512;
  // New participants per address: a bucket of `signup_burst` refilled at `signups_per_minute`
  // (a lab running a session from one address fits); all addresses together at most
  // `signups_per_second_total` (burst 5 s of it). Past either: 429 and a page saying so.
  double signup_burst = 40, signups_per_minute = 20, signups_per_second_total = 20;
  // Rounds from one address at a time (being set up, waiting to be joined or playing; a lab's
  // session behind one address fits), and how long a round waits for its participant to join
  // before it ends and frees its place. Past the cap: 503 {"waiting": "capacity"} (the page
  // waits and asks again).
  int rounds_per_address = 12;
  int round_join_timeout_s = 20;
};

class StudyService {
 public:
  StudyService(std::vector<StudyConfig> studies, store::Store& store, Lobby& lobby, ServiceOptions options = {});
  ~StudyService();
  // Marks trials still running (the server died) as interrupted and applies each study's
  // interruption policy to their participants. Call once before serving.
  void Recover();
  void AddRoutes(RouteTable& routes);
  const std::vector<StudyConfig>& studies() const { return studies_; }
  // Admin: progress of every study (participants by status and stage, trials) as JSON.
  nlohmann::json Progress();
  // Admin: a page of a study's participants (stage, round, last activity, flags, live game), in
  // the order they came: {"total", "offset", "limit", "participants": [...]}.
  nlohmann::json Participants(const std::string& study, int64_t offset = 0, int64_t limit = 100);

  // The routes' work, public for tests without sockets.
  HttpResponse Enter(const HttpRequest& req);
  HttpResponse Participant(const HttpRequest& req);
  HttpResponse Consent(const HttpRequest& req);
  HttpResponse Answers(const HttpRequest& req);
  HttpResponse Round(const HttpRequest& req);
  HttpResponse Withdraw(const HttpRequest& req);
  HttpResponse Completion(const HttpRequest& req);

 private:
  using Row = records::Participant;
  struct LiveRound {
    std::string game_id, key, trial_id, address;
    std::weak_ptr<LiveGame> live;
  };
  const StudyConfig* Study(const std::string& id) const;
  // The participant of the request's cookie, or an error response.
  std::optional<Row> Authenticate(const HttpRequest& req, HttpResponse* error, bool state_changing);
  nlohmann::json StageJson(const Row& p, const StudyConfig& c);
  // The stage after `stage` (round k → post_round k / round k+1 / final / done).
  static std::pair<std::string, int> Next(const StudyConfig& c, const std::string& stage, int round);
  // The opening every participant handler shares: the participant of the request's cookie (for
  // a state-changing request also its CSRF token and Origin) and their study; with `running`, a
  // study no longer served answers 410. Then `handle` with both (the study null if not served).
  HttpResponse AsParticipant(const HttpRequest& req, bool state_changing, bool running,
                             const std::function<HttpResponse(Row*, const StudyConfig*)>& handle);
  // In the writer's transaction, `write` only while the participant is still where `p` was read
  // (status, stage, round, attempt, quiz attempts); false, with nothing written, when a parallel
  // request moved them on.
  bool WriteIfStillAt(const Row& p, const std::function<void(store::Db&)>& write);
  // In the writer's transaction: the participant moves on from (stage, round): the next stage,
  // the plan on entering the main rounds, the completion at the end.
  void Advance(store::Db& db, const StudyConfig& c, const std::string& participant, const std::string& stage, int round);
  // In the writer's transaction: the plan (assignment made now if there is none yet).
  bool EnsurePlan(store::Db& db, const StudyConfig& c, const std::string& participant);
  // Writer transaction at a trial's end: its status and the participant's next stage.
  void FinishTrial(store::Db& db, const StudyConfig& c, const std::string& participant, const std::string& trial,
                   const std::string& kind, int round, int attempt, const std::string& reason, int steps,
                   double score);
  // The interruption policy for a participant whose round `round` (attempt `attempt`) stopped.
  void Interrupted(store::Db& db, const StudyConfig& c, const std::string& participant, int round,
                          int attempt);
  bool OriginOk(const HttpRequest& req) const;
  // Takes one sign-up from `address`'s bucket and the total one; false when either is empty.
  bool SignupAllowed(const std::string& address);

  std::vector<StudyConfig> studies_;
  store::Store& store_;
  Lobby& lobby_;
  ServiceOptions options_;
  std::mutex mu_;
  std::map<std::string, LiveRound> live_;  // participant → the round being played
  std::map<std::string, std::string> starting_;  // participant → address, while its round is set up
  struct Bucket {
    double tokens = 0;
    int64_t at_ms = 0;
  };
  std::mutex signup_mu_;
  std::map<std::string, Bucket> signups_;  // per address, at most 4096 (full ones dropped first)
  Bucket signups_total_;
  // Last: destroyed first, so no queued request outlives the members it uses.
  std::unique_ptr<BlockingWorkers> workers_;
};

}  // namespace goat::server::study
