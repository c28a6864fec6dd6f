// Forward outputs of the spec's networks against PyTorch (tests/data/golden/networks.json, made by
// tools/make_golden.py from the same closed-form weights and inputs; no Python is needed here).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>

#include "agents/policy.h"
#include "tests/support/data.h"

namespace goat::agents {
namespace {

using nlohmann::json;
using nn::Tensor;

// The weight pattern of tools/make_golden.py: fill().
std::vector<std::string> Fill(nn::Module& m) {
  auto params = m.Parameters();
  std::sort(params.begin(), params.end(),
            [](const auto& a, const auto& b) { return a.first < b.first; });
  std::vector<std::string> names;
  for (size_t j = 0; j < params.size(); ++j) {
    const std::string& name = params[j].first;
    Tensor& t = params[j].second->value;
    double scale, base = 0;
    if (t.rank() > 1) {
      scale = 1.5 / std::sqrt(static_cast<double>(t.size() / t.dim(0)));
    } else {
      scale = 0.1;
      if (name.find("ln") != std::string::npos && name.size() >= 6 &&
          name.compare(name.size() - 6, 6, "weight") == 0)
        base = 1.0;
    }
    for (int64_t i = 0; i < t.size(); ++i)
      t[i] = static_cast<float>(
          scale * std::sin(0.37 * static_cast<double>(i) + 1.3 * static_cast<double>(j) + 0.5) +
          base);
    names.push_back(name);
  }
  return names;
}

Tensor Pattern(std::vector<int> shape, int offset, double scale) {
  Tensor t(shape);
  for (int64_t i = 0; i < t.size(); ++i)
    t[i] = static_cast<float>(scale * std::sin(0.37 * static_cast<double>(i) + 1.3 * offset + 0.5));
  return t;
}

Tensor Obs(int n, int x, int y, int c) {
  Tensor t({n, x, y, c});
  for (int64_t i = 0; i < t.size(); ++i)
    t[i] = static_cast<float>(std::floor(2.5 + 2.5 * std::sin(0.731 * static_cast<double>(i))));
  return t;
}

void ExpectClose(const Tensor& got, const json& want, const std::string& what) {
  ASSERT_EQ(static_cast<size_t>(got.size()), want.size()) << what;
  double worst = 0;
  for (size_t k = 0; k < want.size(); ++k) {
    double w = want[k].get<double>();
    double err = std::fabs(got[k] - w) / std::max(1.0, std::fabs(w));
    worst = std::max(worst, err);
    EXPECT_LT(err, 1e-4) << what << "[" << k << "]: got " << got[k] << ", torch " << w;
  }
  ::testing::Test::RecordProperty(what, std::to_string(worst));
  std::printf("  %s: %zu outputs, worst relative error vs torch %.2g\n", what.c_str(), want.size(),
              worst);
}

TEST(Golden, NetworksMatchPyTorch) {
  json golden = json::parse(std::ifstream(testing::DataPath("golden/networks.json")));
  ASSERT_EQ(golden["cases"].size(), 6u);
  for (const json& c : golden["cases"]) {
    const std::string name = c["name"];
    SCOPED_TRACE(name);
    if (c["kind"] == "recurrent") {
      RecurrentNet net(
          {c["width"], c["height"], c["channels"], c["hidden"], c["outputs"], true, 1.f});
      EXPECT_EQ(Fill(net), c["parameters"].get<std::vector<std::string>>())
          << "same parameter names as torch";
      EXPECT_EQ(net.NumParameters(), c["num_parameters"].get<int64_t>());
      const int T = c["T"], B = c["B"];
      Tensor obs = Obs(T * B, c["width"], c["height"], c["channels"]);
      Tensor h0 = Pattern({B, c["hidden"].get<int>()}, 99, 0.5);
      std::vector<float> masks = c["masks"].get<std::vector<float>>();
      ExpectClose(net.ForwardSequence(obs, T, h0, masks.data()), c["output"], name);
    } else if (c["kind"] == "mlp") {
      MlpPolicy net(c["inputs"], c["hidden"], c["outputs"]);
      EXPECT_EQ(Fill(net), c["parameters"].get<std::vector<std::string>>());
      EXPECT_EQ(net.NumParameters(), c["num_parameters"].get<int64_t>());
      Tensor x = Pattern({c["N"].get<int>(), c["inputs"].get<int>()}, 7, 3.0);
      ExpectClose(net.Forward(x), c["output"], name);
    } else {
      const int side_dim = c["side_dim"], T = c["T"], B = c["B"];
      LatentRecurrentActor net(c["channels"], c["width"], c["height"], side_dim, c["outputs"],
                               c["hidden"]);
      EXPECT_EQ(Fill(net), c["parameters"].get<std::vector<std::string>>());
      EXPECT_EQ(net.NumParameters(), c["num_parameters"].get<int64_t>());
      Tensor obs = Obs(T * B, c["width"], c["height"], c["channels"]);
      Tensor side({T * B, side_dim});
      if (side_dim == 6) {
        for (int k = 0; k < T * B; ++k) side[k * 6 + k % 6] = 1.f;
      } else {
        side = Pattern({T * B, side_dim}, 42, 1.0);
      }
      ExpectClose(net.ForwardSequence(obs, side, T, nullptr), c["output"], name);
    }
  }
}

}  // namespace
}  // namespace goat::agents
