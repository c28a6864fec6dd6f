// Subcommands of the `goat` binary. Each Register* adds its subcommand to the app and returns
// the callback that runs it (exit status).
#pragma once

#include <CLI/CLI.hpp>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>

namespace goat::cli {

using Runner = std::function<int()>;

Runner RegisterSimulate(CLI::App& app);
Runner RegisterLayouts(CLI::App& app);
Runner RegisterBench(CLI::App& app);
Runner RegisterEval(CLI::App& app);
Runner RegisterImportHumanData(CLI::App& app);
Runner RegisterPlot(CLI::App& app);
// goat plot's work: RUN/curves.png (or out_png) and, for GOAT / MiniMax runs, RUN/latents.png;
// returns the summary it prints.
nlohmann::json PlotRunDirectory(const std::string& run, const std::string& out_png = "");
void RegisterBenchNn(CLI::App& bench, std::function<int()>& runner);
void RegisterBenchServer(CLI::App& bench, std::function<int()>& runner);
void RegisterBenchStudy(CLI::App& bench, std::function<int()>& runner);
void RegisterBenchDds(CLI::App& bench, std::function<int()>& runner);
void RegisterBenchTrain(CLI::App& bench, std::function<int()>& runner);
void RegisterBenchStartup(CLI::App& bench, std::function<int()>& runner);
Runner RegisterAgents(CLI::App& app);
Runner RegisterServe(CLI::App& app);
Runner RegisterStudy(CLI::App& app);
Runner RegisterWorker(CLI::App& app);
// The Cyclone DDS XML of a file ("": the loopback default).
std::string ReadDdsConfig(const std::string& path);
Runner RegisterRender(CLI::App& app);
Runner RegisterTrain(CLI::App& app);
Runner RegisterVae(CLI::App& app);
Runner RegisterReproduce(CLI::App& app);
void RegisterTrainPop(CLI::App& train, std::function<int()>& runner);
void RegisterTrainCoop(CLI::App& train, std::function<int()>& runner);
void RegisterTrainLatent(CLI::App& train, std::function<int()>& runner);

}  // namespace goat::cli
