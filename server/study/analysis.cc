#include "server/study/analysis.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <set>
#include <sstream>

#include "game/rng.h"

namespace goat::server::study {

using nlohmann::json;
using store::Stmt;

namespace {

double NormalCdf(double z) { return 0.5 * std::erfc(-z / std::sqrt(2.0)); }

double Mean(const std::vector<double>& v) {
  return v.empty() ? 0 : std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
}
double Sd(const std::vector<double>& v) {
  if (v.size() < 2) return 0;
  const double m = Mean(v);
  double s = 0;
  for (double x : v) s += (x - m) * (x - m);
  return std::sqrt(s / static_cast<double>(v.size() - 1));
}
double Sem(const std::vector<double>& v) { return v.size() < 2 ? 0 : Sd(v) / std::sqrt(static_cast<double>(v.size())); }

json Finite(double x) { return std::isfinite(x) ? json(x) : json(nullptr); }

}  // namespace


Test PairedT(const std::vector<double>& d) {
  Test r;
  const size_t n = d.size();
  if (n < 2) return {std::nan(""), std::nan("")};
  const double se = Sd(d) / std::sqrt(static_cast<double>(n));
  if (se == 0) return {Mean(d) == 0 ? 0.0 : std::copysign(INFINITY, Mean(d)), Mean(d) == 0 ? 1.0 : 0.0};
  r.statistic = Mean(d) / se;
  r.p = 2 * (1 - StudentTCdf(std::fabs(r.statistic), static_cast<double>(n - 1)));
  return r;
}

Test WilcoxonSignedRank(const std::vector<double>& d_in) {
  std::vector<double> d;
  for (double x : d_in)
    if (x != 0) d.push_back(x);
  const size_t n = d.size();
  if (n == 0) return {0, 1};
  std::vector<size_t> idx(n);
  std::iota(idx.begin(), idx.end(), 0);
  std::sort(idx.begin(), idx.end(), [&](size_t a, size_t b) { return std::fabs(d[a]) < std::fabs(d[b]); });
  std::vector<double> rank(n);
  bool ties = false;
  double tie_term = 0;
  for (size_t i = 0; i < n;) {
    size_t j = i;
    while (j + 1 < n && std::fabs(d[idx[j + 1]]) == std::fabs(d[idx[i]])) ++j;
    const double avg = (static_cast<double>(i + j) + 2) / 2;
    for (size_t k = i; k <= j; ++k) rank[idx[k]] = avg;
    const double t = static_cast<double>(j - i + 1);
    if (t > 1) {
      ties = true;
      tie_term += t * t * t - t;
    }
    i = j + 1;
  }
  double w_plus = 0;
  for (size_t i = 0; i < n; ++i)
    if (d[i] > 0) w_plus += rank[i];
  Test r;
  r.statistic = w_plus;
  const double nn = static_cast<double>(n);
  if (!ties && n <= 25) {
    // Exact: the number of subsets of {1..n} with each rank sum.
    const int max = static_cast<int>(n * (n + 1) / 2);
    std::vector<double> ways(static_cast<size_t>(max) + 1, 0.0);
    if (ways.empty()) return r;
    ways.front() = 1;
    for (int k = 1; k <= static_cast<int>(n); ++k)
      for (int s = max; s >= k; --s) ways[s] += ways[s - k];
    const double total = std::pow(2.0, nn);
    const int w = static_cast<int>(std::lround(w_plus));
    const int lo = std::min(w, max - w);
    double tail = 0;
    for (int s = 0; s <= lo; ++s) tail += ways[s];
    r.p = std::min(1.0, 2 * tail / total);
    return r;
  }
  const double mean = nn * (nn + 1) / 4;
  const double var = nn * (nn + 1) * (2 * nn + 1) / 24 - tie_term / 48;
  const double z = (w_plus - mean - (w_plus > mean ? 0.5 : w_plus < mean ? -0.5 : 0)) / std::sqrt(var);
  r.p = std::min(1.0, 2 * (1 - NormalCdf(std::fabs(z))));
  return r;
}

std::vector<double> Holm(const std::vector<double>& p) {
  const size_t m = p.size();
  std::vector<size_t> idx(m);
  std::iota(idx.begin(), idx.end(), 0);
  std::sort(idx.begin(), idx.end(), [&](size_t a, size_t b) { return p[a] < p[b]; });
  std::vector<double> out(m);
  double running = 0;
  for (size_t k = 0; k < m; ++k) {
    running = std::max(running, std::min(1.0, static_cast<double>(m - k) * p[idx[k]]));
    out[idx[k]] = running;
  }
  return out;
}

json AnalyzeStudy(store::Db& db, const AnalysisOptions& o) {
  struct Round {
    std::string participant, layout, type;
    int seed, position, seat;
    double score, press_rate;
  };
  std::vector<Round> rounds;
  std::map<std::string, std::string> exclusion;  // participant → why
  std::map<std::string, std::string> status;
  {
    Stmt q(db, "SELECT id, status, COALESCE(exclusion, ''), is_test FROM participants WHERE study_id = ?");
    q.Bind(1, o.study);
    while (q.Step()) {
      if (q.Int(3)) continue;
      status[q.Text(0)] = q.Text(1);
      if (!q.Text(2).empty()) exclusion[q.Text(0)] = q.Text(2);
    }
  }
  {
    Stmt q(db, "SELECT t.id, t.participant_id, t.layout, t.agent_type, t.agent_seed, t.position, t.human_seat, t.score "
               "FROM trials t WHERE t.study_id = ? AND t.kind = 'main' AND t.status = 'complete'");
    q.Bind(1, o.study);
    Stmt st(db, "SELECT record FROM steps WHERE trial_id = ?");
    while (q.Step()) {
      if (!status.count(q.Text(1))) continue;  // test participants
      Round r{q.Text(1), q.Text(2), q.Text(3), static_cast<int>(q.Int(4)), static_cast<int>(q.Int(5)),
              static_cast<int>(q.Int(6)), q.Real(7), 0};
      st.Bind(1, q.Text(0));
      int steps = 0, presses = 0;
      while (st.Step()) {
        const json rec = json::parse(st.Text(0));
        ++steps;
        presses += rec["joint_action_codes"][r.seat].get<int>() != 4;
      }
      st.Reset();
      r.press_rate = steps ? static_cast<double>(presses) / steps : 0;
      rounds.push_back(r);
    }
  }
  // Exclusions decided before data collection: not completed, withdrawn, attention failed or a
  // missing round (the study records those), an idle main round (here).
  std::map<std::string, int> reasons;
  for (const auto& [p, s] : status) {
    if (s != "completed") {
      ++reasons[s == "withdrawn" ? "withdrew" : "did not complete"];
      exclusion.emplace(p, s);
    }
  }
  for (const auto& r : rounds)
    if (r.press_rate < o.idle_threshold && !exclusion.count(r.participant)) {
      exclusion[r.participant] = "idle main round";
      ++reasons["idle main round"];
    }
  for (const auto& [p, why] : exclusion)
    if (status.count(p) && status[p] == "completed") {
      if (why.find("attention") != std::string::npos) ++reasons["failed attention check"];
      else if (why.find("missing") != std::string::npos) ++reasons["missing round"];
    }
  json out = {{"study", o.study}, {"reference", o.reference}, {"unit", "final team score of a main round"},
              {"participants", status.size()}, {"excluded", exclusion.size()}, {"exclusion_reasons", reasons},
              {"layouts", json::object()}};
  std::set<std::string> layouts;
  for (const auto& r : rounds) layouts.insert(r.layout);
  Rng rng(o.seed);
  for (const auto& layout : layouts) {
    std::map<std::string, std::map<std::string, double>> score;  // type → participant → score
    std::map<std::string, std::map<int, std::vector<double>>> per_seed;
    std::vector<std::tuple<std::string, int, int, double>> for_trend;  // participant, position, seat, score
    for (const auto& r : rounds) {
      if (r.layout != layout || exclusion.count(r.participant)) continue;
      score[r.type][r.participant] = r.score;
      per_seed[r.type][r.seed].push_back(r.score);
      for_trend.emplace_back(r.participant, r.position, r.seat, r.score);
    }
    json L = {{"types", json::object()}, {"comparisons", json::array()}, {"per_seed", json::object()}};
    for (const auto& [type, by_p] : score) {
      std::vector<double> v;
      for (const auto& [p, s] : by_p) v.push_back(s);
      L["types"][type] = {{"n", v.size()}, {"mean", Mean(v)}, {"sem", Sem(v)}, {"sd", Sd(v)}};
      for (const auto& [seed, s] : per_seed[type])
        L["per_seed"][type][std::to_string(seed)] = {{"n", s.size()}, {"mean", Mean(s)}, {"sem", Sem(s)}};
    }
    // The reference against every other type, paired within participant.
    if (score.count(o.reference)) {
      std::vector<json> comps;
      std::vector<double> pt, pw;
      for (const auto& [type, by_p] : score) {
        if (type == o.reference) continue;
        std::vector<double> d;
        for (const auto& [p, s] : by_p)
          if (score[o.reference].count(p)) d.push_back(score[o.reference][p] - s);
        const Test t = PairedT(d), w = WilcoxonSignedRank(d);
        const double md = Mean(d), se = Sem(d);
        const double tq = d.size() > 1 ? StudentTQuantile(0.975, static_cast<double>(d.size() - 1)) : NAN;
        // Participant-level bootstrap of the mean paired difference.
        std::vector<double> boots;
        if (!d.empty()) {
          for (int b = 0; b < o.bootstrap; ++b) {
            double s = 0;
            for (size_t i = 0; i < d.size(); ++i) s += d[rng.Below(static_cast<uint32_t>(d.size()))];
            boots.push_back(s / static_cast<double>(d.size()));
          }
          std::sort(boots.begin(), boots.end());
        }
        auto q = [&](double f) { return boots.empty() ? NAN : boots[static_cast<size_t>(f * (boots.size() - 1))]; };
        const double mean_ref = L["types"][o.reference]["mean"].get<double>();
        const double mean_other = L["types"][type]["mean"].get<double>();
        comps.push_back({{"baseline", type},
                         {"n_pairs", d.size()},
                         {"relative_improvement", mean_other != 0 ? Finite(mean_ref / mean_other - 1) : json(nullptr)},
                         {"mean_difference", md},
                         {"ci95_t", {Finite(md - tq * se), Finite(md + tq * se)}},
                         {"ci95_bootstrap", {Finite(q(0.025)), Finite(q(0.975))}},
                         {"paired_t", {{"t", Finite(t.statistic)}, {"p", Finite(t.p)}}},
                         {"wilcoxon", {{"w_plus", Finite(w.statistic)}, {"p", Finite(w.p)}}},
                         {"cohens_dz", Sd(d) > 0 ? Finite(md / Sd(d)) : json(nullptr)}});
        pt.push_back(std::isfinite(t.p) ? t.p : 1);
        pw.push_back(std::isfinite(w.p) ? w.p : 1);
      }
      const auto ht = Holm(pt), hw = Holm(pw);
      for (size_t i = 0; i < comps.size(); ++i) {
        comps[i]["paired_t"]["p_holm"] = ht[i];
        comps[i]["wilcoxon"]["p_holm"] = hw[i];
        L["comparisons"].push_back(comps[i]);
      }
    }
    // Order and seat: score minus the participant's mean, regressed on position and seat (a
    // within-participant fixed-effects regression; the linear mixed model of the spec is not
    // implemented).
    {
      std::map<std::string, std::vector<double>> by_p;
      for (const auto& [p, pos, seat, s] : for_trend) by_p[p].push_back(s);
      std::map<std::string, double> pm;
      for (const auto& [p, v] : by_p) pm[p] = Mean(v);
      double sx = 0, sy = 0, sxx = 0, sxy = 0, n = 0;
      std::map<int, std::vector<double>> by_position;
      std::vector<double> seat0, seat1;
      for (const auto& [p, pos, seat, s] : for_trend) {
        const double y = s - pm[p];
        sx += pos;
        sy += y;
        sxx += pos * pos;
        sxy += pos * y;
        n += 1;
        by_position[pos].push_back(s);
        (seat == 0 ? seat0 : seat1).push_back(y);
      }
      const double denom = n * sxx - sx * sx;
      json positions = json::array();
      for (const auto& [pos, v] : by_position) positions.push_back({{"position", pos + 1}, {"n", v.size()}, {"mean", Mean(v)}, {"sem", Sem(v)}});
      L["order"] = {{"slope_per_round", denom > 0 ? Finite((n * sxy - sx * sy) / denom) : json(nullptr)},
                    {"method", "within-participant regression of (score − participant mean) on round position"},
                    {"per_position", positions}};
      L["seat"] = {{"seat1_minus_seat0_within_participant", Finite(Mean(seat1) - Mean(seat0))},
                   {"n_seat0", seat0.size()}, {"n_seat1", seat1.size()}};
    }
    out["layouts"][layout] = L;
  }
  return out;
}

std::string AnalysisMarkdown(const json& a) {
  std::ostringstream md;
  auto f = [](const json& v, int digits = 2) {
    if (!v.is_number()) return std::string("–");
    std::ostringstream s;
    s.setf(std::ios::fixed);
    s.precision(digits);
    s << v.get<double>();
    return s.str();
  };
  md << "# Study " << a["study"].get<std::string>() << ": analysis\n\n";
  md << "Unit: " << a["unit"].get<std::string>() << ". Participants: " << a["participants"] << ", excluded: "
     << a["excluded"] << " (";
  bool first = true;
  for (const auto& [k, v] : a["exclusion_reasons"].items()) {
    md << (first ? "" : ", ") << k << " " << v;
    first = false;
  }
  md << (first ? "none" : "") << ").\n\n";
  for (const auto& [layout, L] : a["layouts"].items()) {
    md << "## " << layout << "\n\n| partner type | n | mean | SEM |\n|---|---|---|---|\n";
    for (const auto& [type, t] : L["types"].items())
      md << "| " << type << " | " << t["n"] << " | " << f(t["mean"]) << " | " << f(t["sem"]) << " |\n";
    if (!L["comparisons"].empty()) {
      md << "\n" << a["reference"].get<std::string>() << " against each baseline (paired within participant):\n\n"
         << "| baseline | pairs | relative improvement | mean diff [95 % CI t] | bootstrap CI | t (p, Holm) | Wilcoxon p (Holm) | d_z |\n"
         << "|---|---|---|---|---|---|---|---|\n";
      for (const auto& c : L["comparisons"]) {
        md << "| " << c["baseline"].get<std::string>() << " | " << c["n_pairs"] << " | "
           << (c["relative_improvement"].is_number() ? f(json(100 * c["relative_improvement"].get<double>()), 1) + " %" : "–")
           << " | " << f(c["mean_difference"]) << " [" << f(c["ci95_t"][0]) << ", " << f(c["ci95_t"][1]) << "] | ["
           << f(c["ci95_bootstrap"][0]) << ", " << f(c["ci95_bootstrap"][1]) << "] | " << f(c["paired_t"]["t"]) << " ("
           << f(c["paired_t"]["p"], 4) << ", " << f(c["paired_t"]["p_holm"], 4) << ") | " << f(c["wilcoxon"]["p"], 4)
           << " (" << f(c["wilcoxon"]["p_holm"], 4) << ") | " << f(c["cohens_dz"]) << " |\n";
      }
    }
    md << "\nOrder: " << f(L["order"]["slope_per_round"]) << " points per round position ("
       << L["order"]["method"].get<std::string>() << "). Seat: seat 1 − seat 0 = "
       << f(L["seat"]["seat1_minus_seat0_within_participant"]) << " points within participant.\n\n";
  }
  return md.str();
}

}  // namespace goat::server::study
