// Hostile environments for the core writers: a full disk (RLIMIT_FSIZE in a child, SIGXFSZ ignored, so
// write() returns EFBIG as on a full file system), a read-only output folder, an unreadable input, an
// output folder locked by another process. Each gives one Error of the documented kind, leaves nothing
// that looks finished, and the next try after the cause is gone succeeds.
#include <grp.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <functional>
#include <string>

#include "ragruss/core/bounded_io.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/manifest.h"
#include "support/test_support.h"

namespace fs = std::filesystem;

namespace ragruss {
namespace {

const char* kind_name(ErrorKind k) {
  switch (k) {
    case ErrorKind::bad_input:
      return "bad_input";
    case ErrorKind::missing_file:
      return "missing_file";
    case ErrorKind::environment:
      return "environment";
  }
  return "?";
}

// Runs f in a forked child and returns what it printed to the pipe: "<kind>|<message>" for an Error,
// "ok" when f returned, "skip|<reason>" when the child could not set itself up.
std::string in_child(const std::function<void()>& setup, const std::function<void()>& f) {
  int fds[2];
  if (::pipe(fds) != 0) return "pipe failed";
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::close(fds[0]);
    std::string out;
    try {
      setup();
      f();
      out = "ok";
    } catch (const Error& e) {
      out = std::string(kind_name(e.kind())) + "|" + e.what();
    } catch (const std::exception& e) {
      out = std::string("exception|") + e.what();
    }
    (void)!::write(fds[1], out.data(), out.size());
    ::_exit(0);
  }
  ::close(fds[1]);
  std::string out;
  char buf[4096];
  ssize_t n;
  while ((n = ::read(fds[0], buf, sizeof buf)) > 0) out.append(buf, static_cast<std::size_t>(n));
  ::close(fds[0]);
  int status = 0;
  ::waitpid(pid, &status, 0);
  return out;
}

// A file size limit, with SIGXFSZ ignored: write() then fails with EFBIG instead of killing us.
void limit_file_size(rlim_t bytes) {
  ::signal(SIGXFSZ, SIG_IGN);
  const rlimit lim{bytes, bytes};
  if (::setrlimit(RLIMIT_FSIZE, &lim) != 0) throw std::runtime_error("setrlimit failed");
}

// Root reads and writes through chmod: as root, run as nobody (65534) so permissions count.
void drop_root() {
  if (::geteuid() != 0) return;
  if (::setgroups(0, nullptr) != 0 || ::setgid(65534) != 0 || ::setuid(65534) != 0)
    throw std::runtime_error("skip|cannot drop root privileges");
}

void expect_error(const std::string& result, const std::string& kind, const std::string& needle) {
  if (result.rfind("exception|skip|", 0) == 0) GTEST_SKIP() << result;
  EXPECT_EQ(result.substr(0, result.find('|')), kind) << result;
  EXPECT_NE(result.find(needle), std::string::npos) << "expected \"" << needle << "\" in: " << result;
}

TEST(HostileEnv, FullDiskLeavesNoFileAndNamesTheFile) {
  test::TempDir dir;
  const fs::path target = dir / "weights.bin";
  const std::string data(256 * 1024, 'x');
  const std::string r = in_child([] { limit_file_size(64 * 1024); }, [&] { write_file_atomic(target, data); });
  expect_error(r, "environment", target.string() + ": cannot write: File too large");
  EXPECT_FALSE(fs::exists(target));
  EXPECT_TRUE(fs::is_empty(dir.path())) << "a temporary was left behind";
  write_file_atomic(target, data);  // the cause gone, the same write succeeds
  EXPECT_EQ(fs::file_size(target), data.size());
}

TEST(HostileEnv, FullDiskDuringARunLeavesNoManifest) {
  test::TempDir dir;
  const fs::path out = dir / "step";
  const std::string r = in_child([] { limit_file_size(64 * 1024); },
                                 [&] {
                                   RunManifest m("test-step", out, 1);
                                   m.write_config(YAML::Load("a: 1"));
                                   write_file_atomic(out / "result.bin", std::string(256 * 1024, 'r'));
                                   m.add_output(out / "result.bin");
                                   m.finish();
                                 });
  expect_error(r, "environment", "result.bin: cannot write: File too large");
  EXPECT_TRUE(fs::exists(out / "config.yaml"));  // written first: the failed run shows what it was asked
  EXPECT_FALSE(fs::exists(out / "manifest.json"));
  EXPECT_FALSE(fs::exists(out / "result.bin"));
  EXPECT_FALSE(fs::exists(OutputLock::folder_lock_file(out))) << "the lock file outlived its holder";
}

TEST(HostileEnv, ReadOnlyOutputFolder) {
  test::TempDir dir;
  const fs::path out = dir / "out";
  fs::create_directories(out);
  fs::permissions(out, fs::perms::owner_read | fs::perms::owner_exec | fs::perms::group_read | fs::perms::group_exec |
                           fs::perms::others_read | fs::perms::others_exec);
  expect_error(in_child(drop_root, [&] { ensure_output_dir(out); }), "environment",
               out.string() + ": output folder is not writable: Permission denied");
  expect_error(in_child(drop_root, [&] { RunManifest m("test-step", out, 1); }), "environment",
               "output folder is not writable");
  expect_error(in_child(drop_root, [&] { write_file_atomic(out / "a.txt", "x"); }), "environment",
               (out / "a.txt").string() + ": cannot create: Permission denied");
  EXPECT_TRUE(fs::is_empty(out));
  fs::permissions(out, fs::perms::owner_all | fs::perms::others_all, fs::perm_options::add);
  EXPECT_EQ(in_child(drop_root,
                     [&] {
                       RunManifest m("test-step", out, 1);
                       m.finish();
                     }),
            "ok");
  EXPECT_TRUE(fs::exists(out / "manifest.json"));
}

TEST(HostileEnv, UnreadableInputIsEnvironmentMissingIsMissingFile) {
  test::TempDir dir;
  const fs::path input = dir / "options.yaml";
  test::write_text(input, "a: 1\n");
  fs::permissions(input, fs::perms::none);
  expect_error(in_child(drop_root, [&] { read_text_file(input); }), "environment",
               input.string() + ": cannot open for reading: Permission denied");
  expect_error(in_child(drop_root, [&] { read_text_file_bounded(input); }), "environment",
               input.string() + ": cannot open for reading: Permission denied");
  expect_error(in_child(drop_root, [&] { sha256_file(input); }), "environment", "Permission denied");
  expect_error(in_child([] {}, [&] { read_text_file(dir / "absent.yaml"); }), "missing_file",
               (dir / "absent.yaml").string() + ": no such file");
  fs::permissions(input, fs::perms::owner_read | fs::perms::others_read);
  EXPECT_EQ(in_child(drop_root, [&] { read_text_file(input); }), "ok");
}

TEST(HostileEnv, LockedOutputFolderStopsTheSecondWriterAtOnce) {
  test::TempDir dir;
  const fs::path out = dir / "step";
  int ready[2], go[2];
  ASSERT_EQ(::pipe(ready), 0);
  ASSERT_EQ(::pipe(go), 0);
  const pid_t holder = ::fork();
  if (holder == 0) {  // the first process: holds the folder until told to finish
    ::close(ready[0]);
    ::close(go[1]);
    int rc = 0;
    try {
      RunManifest m("first", out, 1);
      m.write_config(YAML::Load("who: first"));
      (void)!::write(ready[1], "r", 1);
      char c;
      (void)!::read(go[0], &c, 1);
      m.finish();
    } catch (...) {
      rc = 1;
    }
    ::_exit(rc);
  }
  ::close(ready[1]);
  ::close(go[0]);
  char c;
  ASSERT_EQ(::read(ready[0], &c, 1), 1);
  const std::string config_before = read_text_file(out / "config.yaml");
  try {
    RunManifest second("second", out, 2);
    ADD_FAILURE() << "a second writer of a locked folder was not refused";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::environment);
    EXPECT_NE(std::string(e.what()).find("output folder " + out.string() + ": in use by another ragruss process (PID " +
                                         std::to_string(holder) + ", lock file "),
              std::string::npos)
        << e.what();
  }
  EXPECT_EQ(read_text_file(out / "config.yaml"), config_before) << "the refused writer changed the folder";
  (void)!::write(go[1], "g", 1);
  int status = 0;
  ASSERT_EQ(::waitpid(holder, &status, 0), holder);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  EXPECT_TRUE(fs::exists(out / "manifest.json"));
  EXPECT_FALSE(fs::exists(OutputLock::folder_lock_file(out)));
  {
    RunManifest again("second", out, 2);  // the holder gone: the next run goes ahead
    again.finish();
  }
  EXPECT_FALSE(fs::exists(OutputLock::folder_lock_file(out)));
}

TEST(HostileEnv, StaleLockFileOfAKilledRunLocksNothing) {
  test::TempDir dir;
  const fs::path out = dir / "step";
  test::write_text(OutputLock::folder_lock_file(out), "999999\n");  // SIGKILL leaves the file, not the lock
  RunManifest m("test-step", out, 1);
  EXPECT_EQ(read_text_file(OutputLock::folder_lock_file(out)), std::to_string(::getpid()) + "\n");
  // A second holder in the same process is refused too (two steps writing one folder is a bug).
  EXPECT_NE(test::error_of([&] { RunManifest twice("test-step", out, 1); }).find("in use by another ragruss process"),
            std::string::npos);
  EXPECT_EQ(m.finish()["outputs"].size(), 0u);  // the lock file is no output
}

}  // namespace
}  // namespace ragruss
