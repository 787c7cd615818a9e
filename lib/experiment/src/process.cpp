// Child processes of `ragruss run`: fork + exec with stdout and stderr on one pipe, streamed line by
// line to the console (behind the step's name) and to the step's log. A child is sent SIGTERM when
// the runner dies, so a killed runner leaves no step writing on in the background.
#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <ostream>

#include "ragruss/core/error.h"
#include "ragruss/experiment/runner.h"

extern char** environ;

namespace ragruss::experiment {

namespace {

// Closes a descriptor once.
struct Fd {
  int fd = -1;
  ~Fd() { reset(); }
  void reset() {
    if (fd >= 0) ::close(fd);
    fd = -1;
  }
};

}  // namespace

ChildResult run_child(const std::vector<std::string>& argv, const std::string& prefix, std::ostream& out,
                      const std::filesystem::path& log_file, const std::function<void(int pid)>& on_start) {
  RAGRUSS_CHECK(!argv.empty(), "run_child: empty command line");
  std::ofstream log;
  if (!log_file.empty()) {
    log.open(log_file, std::ios::app);
    RAGRUSS_CHECK(log, log_file.string() << ": cannot open for writing");
  }
  int fds[2];
  RAGRUSS_CHECK(::pipe2(fds, O_CLOEXEC) == 0, "cannot create a pipe: " << std::strerror(errno));
  Fd read_end{fds[0]}, write_end{fds[1]};

  // exec failures come back through a close-on-exec pipe: empty read = exec succeeded.
  int err_fds[2];
  RAGRUSS_CHECK(::pipe2(err_fds, O_CLOEXEC) == 0, "cannot create a pipe: " << std::strerror(errno));
  Fd err_read{err_fds[0]}, err_write{err_fds[1]};
  std::vector<char*> cargv;
  for (const auto& a : argv) cargv.push_back(const_cast<char*>(a.c_str()));
  cargv.push_back(nullptr);
  const pid_t parent = ::getpid();
  const pid_t pid = ::fork();
  RAGRUSS_CHECK(pid >= 0, "cannot start " << argv[0] << ": fork failed: " << std::strerror(errno));
  if (pid == 0) {  // only async-signal-safe calls from here on
    ::prctl(PR_SET_PDEATHSIG, SIGTERM);
    if (::getppid() != parent) ::_exit(127);  // the runner died before prctl
    ::dup2(write_end.fd, STDOUT_FILENO);
    ::dup2(write_end.fd, STDERR_FILENO);
    ::execve(cargv[0], cargv.data(), environ);
    const int e = errno;
    (void)!::write(err_write.fd, &e, sizeof e);
    ::_exit(127);
  }
  err_write.reset();
  int exec_errno = 0;
  ssize_t got;
  while ((got = ::read(err_read.fd, &exec_errno, sizeof exec_errno)) < 0 && errno == EINTR) {
  }
  if (got > 0) {
    int status = 0;
    ::waitpid(pid, &status, 0);
    RAGRUSS_FAIL("cannot start " << argv[0] << ": " << std::strerror(exec_errno));
  }
  write_end.reset();
  if (on_start) on_start(static_cast<int>(pid));

  // Lines end at \n or \r (progress bars redraw with \r); blank ones are dropped.
  std::string line;
  auto emit = [&] {
    if (line.empty()) return;
    out << prefix << line << "\n";
    out.flush();
    if (log) log << line << "\n";
    line.clear();
  };
  char buf[4096];
  for (;;) {
    const ssize_t n = ::read(read_end.fd, buf, sizeof buf);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    for (ssize_t i = 0; i < n; ++i) {
      if (buf[i] == '\n' || buf[i] == '\r') {
        emit();
      } else {
        line += buf[i];
      }
    }
  }
  emit();
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0) {
    RAGRUSS_CHECK(errno == EINTR, "waiting for " << argv[0] << ": " << std::strerror(errno));
  }
  ChildResult r;
  if (WIFEXITED(status)) {
    r.exit_code = WEXITSTATUS(status);
  } else if (WIFSIGNALED(status)) {
    r.signal = WTERMSIG(status);
    r.exit_code = 128 + r.signal;
  }
  return r;
}

}  // namespace ragruss::experiment
