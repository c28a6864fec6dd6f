// goat bench dds: the round trip of one remote agent request on loopback (the server's
// AgentClient → a goat worker → the reply), p50/p99 over many requests, with a worker in a
// separate process; and rollout collection (self-play rollouts of the learner's networks, no
// update) in this process (the anchor: one engine on all threads, as `goat train` runs it) and
// spread over one and two `goat worker --rollouts` processes.
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <spawn.h>
#include <thread>

#include "training/remote/collector.h"
#include "training/config.h"
#include "training/trainer.h"

#include "cli/bench_common.h"
#include "cli/commands.h"
#include "game/check.h"
#include "game/overcooked.h"
#include "game/state_json.h"
#include "dds/agents.h"

extern char** environ;

namespace goat::cli {

namespace {

struct DdsBenchArgs {
  int requests = 2000;
  int domain = 0;  // 0: one derived from the process id
  std::string agent = "greedy";
  std::string layout = "cramped_room";
  // Rollouts.
  bool rollouts = true;
  int envs = 16;
  int shards = 4;
  int reps = 3;
  int threads = 2;  // the in-process anchor's threads
  std::string preset = "fast_sp";
};

using Clock = std::chrono::steady_clock;

// `goat worker --rollouts` processes of this binary on the domain.
pid_t SpawnWorker(int domain, const std::string& name) {
  const std::string d = std::to_string(domain);
  std::vector<std::string> args = {"goat", "worker", "--domain", d, "--rollouts", "--threads", "1", "--name", name};
  std::vector<char*> argv;
  for (auto& s : args) argv.push_back(s.data());
  argv.push_back(nullptr);
  pid_t pid = 0;
  if (posix_spawn(&pid, "/proc/self/exe", nullptr, nullptr, argv.data(), environ) != 0)
    throw std::runtime_error("cannot start a worker process");
  return pid;
}

void StopWorker(pid_t pid) {
  kill(pid, SIGTERM);
  int status = 0;
  waitpid(pid, &status, 0);
}

struct RolloutBench {
  training::TrainConfig cfg;
  overcooked::Layout layout;
  std::unique_ptr<agents::ActorNetwork> actor;
  std::unique_ptr<agents::RecurrentNet> critic;
  training::EpisodePlan plan;
  training::RolloutOptions options;
};

// Env steps per second of `reps` rollouts through `collect` (split into `shards`), after one warm-up.
double TimeRollouts(RolloutBench& b, int shards, int reps, const std::function<void(training::CollectJob&)>& collect,
                    uint64_t& version) {
  double steps = 0, seconds = 0;
  for (int r = 0; r <= reps; ++r) {
    Rng rng(1000 + r);
    training::CollectJob job;
    job.policy_version = ++version;
    job.actor = b.actor.get();
    job.critic = b.critic.get();
    job.options = b.options;
    job.layout = &b.layout;
    job.horizon = b.cfg.episode_length;
    job.orders = training::SplitPlan(b.plan, shards, rng);
    const auto t0 = Clock::now();
    collect(job);
    const double s = std::chrono::duration<double>(Clock::now() - t0).count();
    if (r == 0) continue;  // warm-up (weights reach the workers, engines are built)
    seconds += s;
    steps += static_cast<double>(b.cfg.envs) * b.cfg.episode_length;
  }
  return steps / seconds;
}

nlohmann::json BenchRollouts(const DdsBenchArgs& a, int domain) {
  training::TrainConfig cfg = training::LoadTrainConfig(a.preset);
  cfg.envs = a.envs;
  if (a.envs % a.shards != 0) throw InputError("--shards must divide --envs");
  RolloutBench b{cfg, overcooked::Layout::Load(a.layout, overcooked::LayoutOptions{cfg.old_dynamics}), nullptr, nullptr,
                 {}, {}};
  b.actor = std::make_unique<agents::ActorNetwork>(training::LearnerConfig(b.cfg, b.layout, "sp", 1));
  Rng init(1);
  b.actor->Init(init);
  agents::NetConfig nc;
  nc.width = b.layout.width();
  nc.height = b.layout.height();
  nc.channels = 52;
  nc.hidden = b.cfg.hidden;
  nc.outputs = 1;
  nc.head_gain = 1;
  nc.conv = {b.cfg.conv_channels[0], b.cfg.conv_channels[1], b.cfg.conv_channels[2]};
  b.critic = std::make_unique<agents::RecurrentNet>(nc);
  b.critic->Init(init);
  b.plan.seats.assign(a.envs, {training::kLearner, training::kLearner});
  b.options.chunk_length = b.cfg.chunk_length;
  uint64_t version = 0;
  // In process: one engine over all environments on `threads` threads (what goat train does).
  ThreadPool pool(a.threads);
  training::RolloutEngine engine(b.layout, a.envs, b.cfg.episode_length, &pool);
  const training::LearnerNets nets{b.actor->recurrent(), b.critic.get()};
  training::TrajectoryBuffer buffer;
  const double in_process = TimeRollouts(b, 1, a.reps, [&](training::CollectJob& job) {
    Rng rng(job.orders[0].seed);
    engine.Run(b.plan, {}, &nets, &buffer, b.options, rng);
  }, version);
  // On workers.
  dds::Domain d(domain);
  training::remote::DdsCollectorOptions co;
  co.wait_s = 20;
  training::remote::DdsCollector collector(d, co);
  const pid_t w1 = SpawnWorker(domain, "bench-w1");
  auto remote = [&](training::CollectJob& job) {
    std::vector<training::ShardOutput> out = collector.Collect(job);
    training::MergeShards(out, job.orders, &buffer);
  };
  double one = 0, two = 0;
  std::string error;
  pid_t w2 = -1;
  try {
    one = TimeRollouts(b, a.shards, a.reps, remote, version);
    w2 = SpawnWorker(domain, "bench-w2");
    const auto until = Clock::now() + std::chrono::seconds(20);
    training::remote::RolloutClient probe(d, "bench-probe");
    while (probe.Workers().size() < 2 && Clock::now() < until) std::this_thread::sleep_for(std::chrono::milliseconds(20));
    two = TimeRollouts(b, a.shards, a.reps, remote, version);
  } catch (const std::exception& e) {
    error = e.what();
  }
  StopWorker(w1);
  if (w2 > 0) StopWorker(w2);
  nlohmann::json by = nlohmann::json::object();
  for (const auto& [w, n] : collector.stats().shards_by_worker) by[w] = n;
  // The machine's limit: its GEMM peak on all threads over the networks' FLOPs per env step (two
  // seats, each an actor and a critic forward pass).
  const double peak = GemmPeakGflops(pool, 1.0);
  const double flops = 2.0 * 2.0 * static_cast<double>(agents::ForwardMacs(b.actor->recurrent()->config()) +
                                                       agents::ForwardMacs(b.critic->config()));
  const double limit = peak * 1e9 / flops;
  nlohmann::json j = {{"in_process", in_process},
                      {"gemm_peak_gflops", peak},
                      {"mflop_per_env_step", flops / 1e6},
                      {"limit", limit},
                      {"in_process_fraction_of_limit", in_process / limit},
                      {"workers_2_fraction_of_limit", two / limit},
                      {"workers_1", one},
                      {"workers_2", two},
                      {"workers_2_over_1", one > 0 ? two / one : 0.0},
                      {"workers_2_over_in_process", in_process > 0 ? two / in_process : 0.0},
                      {"goal_workers_2_over_1", 1.7},
                      {"envs", a.envs},
                      {"episode_length", b.cfg.episode_length},
                      {"shards", a.shards},
                      {"reps", a.reps},
                      {"preset", a.preset},
                      {"in_process_threads", a.threads},
                      {"worker_threads", 1},
                      {"received_mb", collector.stats().wire_mb},
                      {"shards_by_worker", by},
                      {"reissued", collector.stats().reissued}};
  if (!error.empty()) j["error"] = error;
  return j;
}

int RunBenchDds(const DdsBenchArgs& a) {
  const int domain = a.domain > 0 ? a.domain : static_cast<int>(1 + getpid() % 200);
  std::fflush(nullptr);
  const pid_t pid = fork();
  if (pid < 0) throw std::runtime_error("fork failed");
  if (pid == 0) {
    dds::Domain d(domain);
    dds::AgentWorker w(d, "bench-worker", {a.agent});
    static dds::AgentWorker* self = &w;
    std::signal(SIGTERM, [](int) { self->Stop(); });
    w.Run();
    _exit(0);
  }
  dds::Domain d(domain);
  dds::AgentClient client(d);
  const auto wait_until = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while (!client.Served(a.agent) && std::chrono::steady_clock::now() < wait_until)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  const bool up = client.Served(a.agent);
  const overcooked::Layout L = overcooked::Layout::Load(a.layout);
  const std::string state = overcooked::StateToJson(L, L.start_state());
  std::vector<double> rtt;
  int lost = 0;
  for (int i = 0; up && i < a.requests + 100; ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    client.Request("gbench", 1, static_cast<uint64_t>(i), a.agent, a.layout, L.old_dynamics(), state, dds::NowUs() + 100000);
    const std::optional<dds::Reply> r = client.Wait("gbench", 1, static_cast<uint64_t>(i), 200000);
    if (!r) {
      ++lost;
      continue;
    }
    if (i >= 100) rtt.push_back(std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count());
  }
  kill(pid, SIGTERM);
  int status = 0;
  waitpid(pid, &status, 0);
  const nlohmann::json rollouts = a.rollouts ? BenchRollouts(a, domain) : nlohmann::json(nullptr);
  std::sort(rtt.begin(), rtt.end());
  auto q = [&](double f) { return rtt.empty() ? 0.0 : rtt[static_cast<size_t>(f * (rtt.size() - 1))]; };
  nlohmann::json out = {
      {"bench", "dds"},
      {"agent", a.agent},
      {"layout", a.layout},
      {"domain", domain},
      {"worker_up", up},
      {"requests", rtt.size()},
      {"lost", lost},
      {"agent_round_trip_us", {{"p50", q(0.5)}, {"p99", q(0.99)}, {"max", rtt.empty() ? 0.0 : rtt.back()}}},
      {"goal_p99_us", 1000},
      {"threads", {{"agent_worker", 1}, {"rollout_in_process", a.threads}, {"rollout_worker", 1}}},
      {"rollout_env_steps_per_s", rollouts},
      {"note", "round trip: one request in flight at a time, worker in another process; rollouts: self-play "
               "episodes of the learner's networks (no update), workers are goat worker processes on this machine"}};
  std::printf("%s\n", out.dump(2).c_str());
  return up ? 0 : 1;
}

}  // namespace

void RegisterBenchDds(CLI::App& bench, std::function<int()>& runner) {
  auto a = std::make_shared<DdsBenchArgs>();
  CLI::App* sub = bench.add_subcommand(
      "dds", "Remote agent round trip and rollout collection over Cyclone DDS on loopback (JSON)");
  sub->add_option("--requests", a->requests, "requests timed (2000, after 100 warm-up)")->check(CLI::Range(1, 1000000));
  sub->add_option("--domain", a->domain, "DDS domain id (default: derived from the process id)")->check(CLI::Range(0, 230));
  sub->add_option("--agent", a->agent, "agent the worker runs (greedy)");
  sub->add_option("--layout", a->layout, "layout (cramped_room)");
  sub->add_option("--envs", a->envs, "rollout environments (16)")->check(CLI::Range(1, 4096));
  sub->add_option("--shards", a->shards, "rollout shards on workers (4; must divide --envs)")->check(CLI::Range(1, 4096));
  sub->add_option("--reps", a->reps, "timed rollouts per mode (3, after one warm-up)")->check(CLI::Range(1, 1000));
  sub->add_option("--threads", a->threads, "threads of the in-process anchor (2)")->check(CLI::Range(1, 256));
  sub->add_option("--preset", a->preset, "training preset for the networks and episode length (fast_sp)");
  sub->add_flag("!--no-rollouts", a->rollouts, "only the agent round trip");
  runner = [a] { return RunBenchDds(*a); };
}

}  // namespace goat::cli
