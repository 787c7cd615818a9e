#include "cli.h"

#include <algorithm>
#include <cerrno>
#include <climits>
#include <cstdlib>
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

void Command::override_seed(std::uint64_t& seed) const {
  if (app->count("--seed")) seed = common.seed;
}

CLI::Option* Command::add_workflow(std::string& file, const std::string& when_absent) {
  return app->add_option("--workflow", file, "workflow file (default: " + when_absent + ")");
}

CLI::Option* Command::add_top_k(int& k) {
  return app->add_option("-k,--top-k", k, "report Top@1 .. Top@k")->capture_default_str()->check(at_least(1));
}

CLI::Option* Command::add_input_dir(const std::string& flag, std::string& dir, const std::string& help) {
  return app->add_option(flag, dir, help)->required()->check(CLI::ExistingDirectory);
}

CLI::Option* Command::add_input_file(const std::string& flag, std::string& file, const std::string& help) {
  return app->add_option(flag, file, help)->required()->check(CLI::ExistingFile);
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
  RAGRUSS_CHECK(datasets.size() == features.size(),
                "--extra-dataset given " << datasets.size() << " times but --extra-features " << features.size()
                                         << " times: give one features file per dataset");
  std::vector<std::pair<std::string, std::string>> out;
  for (std::size_t i = 0; i < datasets.size(); ++i) out.emplace_back(datasets[i], features[i]);
  return out;
}

CLI::Validator between(long long min, long long max) {
  const std::string expected = max == LLONG_MAX
                                   ? "an integer >= " + std::to_string(min)
                                   : "an integer in [" + std::to_string(min) + ", " + std::to_string(max) + "]";
  return CLI::Validator(
      [=](std::string& input) -> std::string {
        errno = 0;
        char* end = nullptr;
        const long long value = std::strtoll(input.c_str(), &end, 10);
        if (input.empty() || end != input.c_str() + input.size() || errno == ERANGE)
          return "expected " + expected + ", got \"" + input + "\"";
        if (value < min || value > max) return input + " is out of range: expected " + expected;
        return std::string();
      },
      max == LLONG_MAX ? ">= " + std::to_string(min) : "in [" + std::to_string(min) + ", " + std::to_string(max) + "]");
}

CLI::Validator at_least(long long min) { return between(min, LLONG_MAX); }

config::Document Command::document() const {
  return config::load_document(common.config_file.empty() ? std::filesystem::path() : resolve_path(common.config_file),
                               common.sets);
}

namespace {

void add_common_flags(Command& cmd) {
  cmd.app->add_option("-c,--config", cmd.common.config_file,
                      "YAML options file (keys as in configs/; unknown keys are errors); a path, or a shipped file "
                      "such as configs/train/retriever.yaml");
  cmd.app
      ->add_option("--set", cmd.common.sets, "override one option, key.path=value (repeatable, applied after --config)")
      ->type_name("KEY=VALUE")
      ->allow_extra_args(false);
  cmd.app->add_option("-j,--threads", cmd.common.threads, "worker threads for torch, OpenMP and OpenCV (0 = all cores)")
      ->capture_default_str()
      ->check(between(0, 4096));
  cmd.app->add_option("--log-level", cmd.common.log_level, "debug, info, warn or error")
      ->capture_default_str()
      ->check(CLI::IsMember({"debug", "info", "warn", "error"}));
  cmd.app->add_flag("-q,--quiet", cmd.common.quiet, "no progress bars");
}

// The one mapping from an error's class to the exit code (README, "exit codes").
int exit_code_for(ErrorKind kind) {
  switch (kind) {
    case ErrorKind::bad_input:
      return kExitBadInput;
    case ErrorKind::missing_file:
      return kExitMissingFile;
    case ErrorKind::environment:
      return kExitEnvironment;
  }
  return kExitInternal;
}

// CLI11's own errors carry no kind: its ExistingFile/ExistingDirectory validators say "File does not
// exist: <path>" / "Directory does not exist: <path>"; every other parse error is bad input.
int exit_code_for(const CLI::ParseError& e) {
  const std::string message = e.what();
  return message.find("does not exist") != std::string::npos ? exit_code_for(ErrorKind::missing_file)
                                                             : exit_code_for(ErrorKind::bad_input);
}

// The first word that is not a flag names the subcommand (the main app has no option with a value).
// CLI11 handles --help before it looks at subcommands, so `ragruss no-such-step --help` would print
// the main help and exit 0: check the name first. Returns "" when it is a command (or absent).
std::string unknown_command(int argc, char** argv) {
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--") return "";
    if (!a.empty() && a[0] == '-') continue;
    for (const auto& r : registry())
      if (r.name == a) return "";
    return a;
  }
  return "";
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
  app.footer(
      "Pipeline steps write config.yaml (resolved options) first and manifest.json last next to their outputs\n"
      "(export: bundle.json; run: run_summary.json and report.md); slice, encode, generate, tokenize, ask, info\n"
      "and launch write only the outputs they name.");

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

  if (const std::string name = unknown_command(argc, argv); !name.empty()) {
    std::string list;
    for (const auto& r : reg) list += (list.empty() ? "" : ", ") + r.name;
    std::cerr << "ragruss: error: unknown command \"" << name << "\" (commands: " << list << "; see ragruss --help)\n";
    return exit_code_for(ErrorKind::bad_input);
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
    const std::string command = app.get_subcommands().empty() ? "" : app.get_subcommands().front()->get_name();
    std::cerr << "ragruss: error: " << e.what() << " (see ragruss " << (command.empty() ? "" : command + " ")
              << "--help)\n";
    return exit_code_for(e);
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
    // Every command checks its --config file and --set syntax up front; one that reads no options
    // refuses them, so that a key given there is never silently ignored.
    RAGRUSS_CHECK(chosen->reads_options || (chosen->common.config_file.empty() && chosen->common.sets.empty()),
                  "takes no options file: --config and --set have nothing to set here (its inputs are the flags in "
                  "ragruss "
                      << name << " --help)");
    (void)chosen->document();
    chosen->run();
  } catch (const Error& e) {
    std::cerr << "ragruss " << name << ": error: " << e.what() << "\n";
    return exit_code_for(e.kind());
  } catch (const std::exception& e) {
    std::cerr << "ragruss " << name << ": internal error: " << e.what() << "\n";
    return kExitInternal;
  } catch (...) {
    std::cerr << "ragruss " << name << ": internal error: unknown exception\n";
    return kExitInternal;
  }
  return 0;
}

}  // namespace ragruss::app
