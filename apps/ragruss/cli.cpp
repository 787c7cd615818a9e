#include "cli.h"

#include <algorithm>
#include <filesystem>
#include <iostream>
#include <memory>

#include "ragruss/core/error.h"
#include "ragruss/core/log.h"
#include "ragruss/core/manifest.h"
#include "ragruss/core/progress.h"
#include "ragruss/core/resources.h"
#include "ragruss/core/version.h"

namespace ragruss::app {

std::vector<RegisteredCommand>& registry() {
  static std::vector<RegisteredCommand> r;
  return r;
}

Registration::Registration(const char* name, const char* purpose, SetupFn setup, int order) {
  registry().push_back({name, purpose, setup, order});
}

CLI::Option* Command::add_out(const std::string& help, bool required) {
  auto* opt = app->add_option("-o,--out", common.out, help);
  if (required) opt->required();
  return opt;
}

CLI::Option* Command::add_seed(std::uint64_t default_seed, const std::string& help) {
  common.seed = default_seed;
  return app->add_option("--seed", common.seed, help)->capture_default_str();
}

void ExtraTrainingArgs::add_to(CLI::App* app) {
  app->add_option("--extra-dataset", datasets,
                  "another dataset folder whose training split the retriever also trains on and its database holds "
                  "(repeatable; e.g. the encoder's cohort, runs/demo/encoder_cohort/dataset)")
      ->check(CLI::ExistingDirectory);
  app->add_option("--extra-features", features,
                  "features.h5 of each --extra-dataset, in the same order, from the same encoder")
      ->check(CLI::ExistingFile);
}

std::vector<std::pair<std::string, std::string>> ExtraTrainingArgs::pairs() const {
  RAGRUSS_CHECK(datasets.size() == features.size(), "--extra-dataset given " << datasets.size() << " times but --extra-features "
                                                                               << features.size() << " times: give one features file per dataset");
  std::vector<std::pair<std::string, std::string>> out;
  for (std::size_t i = 0; i < datasets.size(); ++i) out.emplace_back(datasets[i], features[i]);
  return out;
}

void ExtraTrainingArgs::add_inputs(RunManifest& manifest) const {
  for (const auto& [dataset, features_file] : pairs()) {
    manifest.add_input(std::filesystem::path(dataset) / "a.h5");
    manifest.add_input(features_file);
  }
}

config::Document Command::document() const {
  config::Document doc =
      common.config_file.empty() ? config::empty_document() : config::load_file(resolve_path(common.config_file));
  for (const auto& s : common.sets) config::apply_set(doc, s);
  return doc;
}

namespace {

void add_common_flags(Command& cmd) {
  cmd.app->add_option("-c,--config", cmd.common.config_file,
                      "YAML options file (keys as in configs/; unknown keys are errors); a path, or a shipped file "
                      "such as configs/train/retriever.yaml");
  cmd.app->add_option("--set", cmd.common.sets, "override one option, key.path=value (repeatable, applied after --config)")
      ->type_name("KEY=VALUE")
      ->allow_extra_args(false);
  cmd.app->add_option("-j,--threads", cmd.common.threads, "worker threads for torch, OpenMP and OpenCV (0 = all cores)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  cmd.app->add_option("--log-level", cmd.common.log_level, "debug, info, warn or error")
      ->capture_default_str()
      ->check(CLI::IsMember({"debug", "info", "warn", "error"}));
  cmd.app->add_flag("-q,--quiet", cmd.common.quiet, "no progress bars");
}

}  // namespace

int main_entry(int argc, char** argv) {
  CLI::App app{
      "ragruss: datasets, training and closed-loop evaluation for RAG-RUSS, retrieval-augmented robotic\n"
      "carotid ultrasound. Pipeline: phantom -> demos -> dataset -> features -> train-retriever /\n"
      "eval-topk -> pretrain-projector / finetune -> export -> evaluate. `ragruss <command> --help`\n"
      "explains each command's options.",
      "ragruss"};
  app.require_subcommand(0, 1);
  app.set_version_flag("-V,--version", std::string("ragruss ") + version_string() + " (git " + git_hash() + ")");
  app.footer("Every command writes config.yaml (resolved options) and manifest.json next to its outputs.");

  auto& reg = registry();
  std::stable_sort(reg.begin(), reg.end(), [](const auto& a, const auto& b) { return a.order < b.order; });
  std::vector<std::unique_ptr<Command>> commands;
  for (const auto& r : reg) {
    auto cmd = std::make_unique<Command>();
    cmd->app = app.add_subcommand(r.name, r.purpose);
    add_common_flags(*cmd);
    r.setup(*cmd);
    commands.push_back(std::move(cmd));
  }

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::cerr << "ragruss: error: " << e.what() << " (see ragruss --help)\n";
    return e.get_exit_code() == 0 ? 2 : e.get_exit_code();
  }

  Command* chosen = nullptr;
  for (auto& c : commands)
    if (c->app->parsed()) chosen = c.get();
  if (!chosen) {
    std::cout << app.help();
    return 0;
  }
  const std::string name = chosen->app->get_name();
  try {
    log::set_level(log::parse_level(chosen->common.log_level));
    if (chosen->common.quiet) Progress::set_enabled(false);
    ProcessInfo info;
    for (int i = 0; i < argc; ++i) info.command_line.emplace_back(argv[i]);
    info.threads = configure_threads(chosen->common.threads);
    set_process_info(info);
    if (!chosen->run) throw InternalError("subcommand " + name + " has no run function");
    // Every command checks its --config file and --set syntax up front, even one that reads no options.
    (void)chosen->document();
    chosen->run();
  } catch (const Error& e) {
    std::cerr << "ragruss " << name << ": error: " << e.what() << "\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "ragruss " << name << ": internal error: " << e.what() << "\n";
    return 70;
  }
  return 0;
}

}  // namespace ragruss::app
