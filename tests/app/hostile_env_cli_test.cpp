// The CLI in hostile environments, through a real step (phantom: config.yaml, volumes, PNGs,
// manifest.json; demos for HDF5): a full disk (ulimit -f with SIGXFSZ ignored: write() returns EFBIG), a read-only
// output folder, an unreadable input, an output folder locked by another process. Each: one line,
// exit 74 (README, exit codes), no manifest.json and no output at its final name, and the next run
// after the cause is fixed succeeds.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cstdlib>

#include "ragruss/core/fileio.h"
#include "support/test_support.h"

namespace fs = std::filesystem;

namespace ragruss {
namespace {

constexpr int kExitEnvironment = 74;

std::string binary() {
  const char* bin = std::getenv("RAGRUSS_BINARY");
  return bin ? std::string("'") + bin + "'" : "ragruss";
}

std::string phantom(const fs::path& out, const std::string& extra = "") {
  return binary() + " phantom --subjects 1 --preset fast --quiet --log-level warn --out '" + out.string() + "' " +
         extra;
}

// Root reads and writes through chmod: as root the command runs as nobody (setpriv, util-linux).
std::string as_unprivileged() { return ::geteuid() == 0 ? "setpriv --reuid=65534 --regid=65534 --clear-groups " : ""; }
bool can_drop_root() { return ::geteuid() != 0 || fs::exists("/usr/bin/setpriv"); }

void expect_one_line(const test::CommandResult& r, int exit_code, const std::string& needle) {
  EXPECT_EQ(r.exit_code, exit_code) << r.output;
  EXPECT_NE(r.output.find(needle), std::string::npos) << "expected \"" << needle << "\" in:\n" << r.output;
  EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << r.output;
}

// Nothing that looks finished: no manifest.json, no volume at its final name, no temporary left.
void expect_nothing_finished(const fs::path& out) {
  EXPECT_FALSE(fs::exists(out / "manifest.json"));
  EXPECT_FALSE(fs::exists(out / "vol_000" / "volume.mha"));
  if (!fs::exists(out)) return;
  for (const auto& e : fs::recursive_directory_iterator(out))
    EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos) << "temporary left: " << e.path();
}

void make_open_to_all(const fs::path& p) { fs::permissions(p, fs::perms::all, fs::perm_options::add); }

// Once the cause is fixed, the same command finishes: exit 0 and its manifest written.
void expect_rerun_finishes(const std::string& command, const fs::path& out) {
  const auto again = test::run_shell(command);
  EXPECT_EQ(again.exit_code, 0) << again.output;
  EXPECT_TRUE(fs::exists(out / "manifest.json"));
}

TEST(CliHostileEnv, FullDisk) {
  test::TempDir dir;
  const fs::path out = dir / "phantom";
  // dash's ulimit -f counts 512-byte blocks: 128 KiB, less than one volume (~700 KB).
  const auto r = test::run_shell("ulimit -f 256; trap '' XFSZ; " + phantom(out));
  expect_one_line(r, kExitEnvironment, "volume.mha: cannot write: File too large");
  expect_nothing_finished(out);
  expect_rerun_finishes(phantom(out), out);
}

// The same through HDF5 (demos writes frames.h5 with libhdf5): exit 74 naming the limit, one line.
// libhdf5's exit handler used to crash (SIGSEGV, exit 139) closing the file whose close had failed.
TEST(CliHostileEnv, FullDiskUnderHdf5) {
  test::TempDir dir;
  ASSERT_EQ(test::run_shell(phantom(dir / "phantom")).exit_code, 0);
  const fs::path out = dir / "demos";
  const std::string demos = binary() + " demos --quiet --log-level warn --subjects '" + (dir / "phantom").string() +
                            "' --out '" + out.string() + "'";
  const auto r = test::run_shell("ulimit -f 256; trap '' XFSZ; " + demos);
  expect_one_line(r, kExitEnvironment, "File too large (over the file size limit");
  EXPECT_NE(r.output.find("frames"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(out / "manifest.json"));
  EXPECT_FALSE(fs::exists(out / "vol_000" / "frames.h5"));
  for (const auto& e : fs::recursive_directory_iterator(out))
    EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos) << "temporary left: " << e.path();
  expect_rerun_finishes(demos, out);
}

// A real full disk (ENOSPC, not a size limit): a 1 MiB tmpfs over the output's folder in a private
// mount namespace (unshare -rm: no root needed where user namespaces are allowed; skipped where they
// are not). phantom writes through ragruss's own writers, demos through libhdf5. Each: exit 74 with
// one error line naming the full disk, nothing that looks finished, and, once the tmpfs is grown,
// the same command finishes.
TEST(CliHostileEnv, RealFullDisk) {
  if (test::run_shell("unshare -rm sh -c 'mount -t tmpfs -o size=64k tmpfs /mnt'").exit_code != 0)
    GTEST_SKIP() << "no private mount namespace here (unshare -rm with a tmpfs mount)";
  test::TempDir dir;
  ASSERT_EQ(test::run_shell(phantom(dir / "source")).exit_code, 0);
  fs::create_directories(dir / "disk");
  const std::string disk = dir.path().string() + "/disk";
  const std::string demos = binary() + " demos --quiet --log-level warn --subjects '" + (dir / "source").string() +
                            "' --out '" + disk + "/out'";
  // 256 KiB holds no volume of phantom's; 1 MiB holds no frames.h5 of demos.
  for (const auto& [command, size] : {std::pair{phantom(disk + "/out"), "256k"}, std::pair{demos, "1m"}}) {
    // What the namespace saw is printed from inside it: the tmpfs goes when the shell ends.
    const auto r = test::run_shell(
        "unshare -rm sh -c \"mount -t tmpfs -o size=" + std::string(size) + " tmpfs '" + disk + "' && { " + command +
        "; echo rc=\\$?; find '" + disk + "' -name '*.tmp*' | sed 's/^/left: /'; " + "test -e '" + disk +
        "/out/manifest.json' && echo finished; mount -o remount,size=256m '" + disk + "' && " + command +
        " && test -e '" + disk + "/out/manifest.json' && echo rerun finished; }\"");
    SCOPED_TRACE(command);
    EXPECT_NE(r.output.find("rc=74\n"), std::string::npos) << r.output;
    EXPECT_NE(r.output.find("No space left on device (the disk or quota is full"), std::string::npos) << r.output;
    std::size_t errors = 0;
    for (std::size_t at = r.output.find("error:"); at != std::string::npos; at = r.output.find("error:", at + 1))
      ++errors;
    EXPECT_EQ(errors, 1u) << r.output;
    EXPECT_EQ(r.output.find("HDF5-DIAG"), std::string::npos) << r.output;
    EXPECT_EQ(r.output.find("left: "), std::string::npos) << r.output;
    EXPECT_EQ(r.output.find("\nfinished"), std::string::npos) << r.output;
    EXPECT_NE(r.output.find("rerun finished"), std::string::npos) << r.output;
  }
}

TEST(CliHostileEnv, ReadOnlyOutputFolder) {
  if (!can_drop_root()) GTEST_SKIP() << "running as root without setpriv: chmod does not stop root";
  test::TempDir dir;
  make_open_to_all(dir.path());
  const fs::path out = dir / "phantom";
  fs::create_directories(out);
  fs::permissions(out, fs::perms::owner_read | fs::perms::owner_exec | fs::perms::others_read | fs::perms::others_exec);
  const auto r = test::run_shell(as_unprivileged() + phantom(out));
  expect_one_line(r, kExitEnvironment, out.string() + ": output folder is not writable: Permission denied");
  EXPECT_TRUE(fs::is_empty(out));
  make_open_to_all(out);
  expect_rerun_finishes(as_unprivileged() + phantom(out), out);
}

TEST(CliHostileEnv, UnreadableInput) {
  if (!can_drop_root()) GTEST_SKIP() << "running as root without setpriv: chmod does not stop root";
  test::TempDir dir;
  make_open_to_all(dir.path());
  const fs::path config = dir / "phantom.yaml";
  test::write_text(config, "{}\n");
  fs::permissions(config, fs::perms::owner_write);
  const fs::path out = dir / "phantom";
  const auto r = test::run_shell(as_unprivileged() + phantom(out, "--config '" + config.string() + "'"));
  expect_one_line(r, kExitEnvironment, config.string() + ": cannot open for reading: Permission denied");
  expect_nothing_finished(out);
  fs::permissions(config, fs::perms::owner_read | fs::perms::others_read, fs::perm_options::add);
  expect_rerun_finishes(as_unprivileged() + phantom(out, "--config '" + config.string() + "'"), out);
}

TEST(CliHostileEnv, OutputFolderLockedByAnotherProcess) {
  test::TempDir dir;
  const fs::path out = dir / "phantom";
  test::write_text(out / "config.yaml", "# the first run's\n");
  {
    // This test process is the first writer; the ragruss child is the second.
    const OutputLock first(OutputLock::folder_lock_file(out), "output folder " + out.string());
    const auto r = test::run_shell(phantom(out));
    expect_one_line(r, kExitEnvironment,
                    "output folder " + out.string() + ": in use by another ragruss process (PID " +
                        std::to_string(::getpid()) + ", lock file " + (out / ".ragruss.lock").string() +
                        "): wait for it to end or write elsewhere");
    EXPECT_EQ(read_text_file(out / "config.yaml"), "# the first run's\n") << "the refused run changed the folder";
    expect_nothing_finished(out);
  }
  expect_rerun_finishes(phantom(out), out);
  EXPECT_FALSE(fs::exists(out / ".ragruss.lock"));
}

}  // namespace
}  // namespace ragruss
