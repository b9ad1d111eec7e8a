"""Where a student's code runs: as an unprivileged user of its own, in a
fresh scratch folder, with bounded time, memory, file sizes, processes and
output, in namespaces of its own where the machine allows them, and with
every process it started killed and every file it left removed before
the grader looks at what it produced.

The grader itself never runs student code and never follows a link the
student made: it reads the student's files through read_file(), which
opens them without following links and takes only regular files of the
student's user.

Without a user (a student grading their own tree, as themselves), the
code runs as the caller, in a process group that is killed after it."""

import os
import pwd
import resource
import selectors
import shutil
import signal
import stat
import subprocess
import time

# What one run may use. The output kept is what the grader reads; more is
# drained and counted, not kept.
OUTPUT_KEPT = 256 * 1024          # bytes of stdout and stderr kept
PROBE_KEPT = 8 * 1024 * 1024      # bytes of the probe's values kept
FILE_SIZE = 64 * 1024 * 1024      # RLIMIT_FSIZE: the largest file a run may write
MEMORY = 4 * 1024 * 1024 * 1024   # RLIMIT_AS
PROCESSES = 256                   # RLIMIT_NPROC, for the user (OpenMP's threads count)
OPEN_FILES = 256                  # RLIMIT_NOFILE
DISK = 1024 * 1024 * 1024         # bytes of disk a run may fill, all its files together
DISK_FREE = 256 * 1024 * 1024     # bytes kept free for the grader, whatever a run may use

# Folders any user may write to: a run's files there are removed after it.
SHARED_FOLDERS = ["/tmp", "/var/tmp", "/dev/shm", "/run/lock", "/var/lock", "/dev/mqueue"]


def processes_of(uid):
    """The PIDs of the processes that uid runs as (its real, effective, saved
    or file-system uid)."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open("/proc/%s/status" % entry) as f:
                for line in f:
                    if line.startswith("Uid:"):
                        if uid in [int(x) for x in line.split()[1:]]:
                            found.append(int(entry))
                        break
        except OSError:
            pass
    return found


def disk_free(folder):
    try:
        return shutil.disk_usage(folder).free
    except OSError:
        return 0


class Result:
    """What a run did: its exit status (or the signal that ended it),
    whether it ran out of time, its output (cut at OUTPUT_KEPT bytes) and
    the values it wrote to file descriptor 3."""

    def __init__(self):
        self.returncode = None
        self.timed_out = False
        self.output = b""
        self.output_bytes = 0
        self.probe = b""
        self.probe_bytes = 0
        self.seconds = 0.0
        self.disk = False  # stopped for filling the disk

    @property
    def signal(self):
        return -self.returncode if self.returncode is not None and self.returncode < 0 else None

    def why(self):
        """One line on how the run ended, or None for an ordinary exit."""
        if self.disk:
            return "stopped for writing more than the disk it may use (%d MB)" % (DISK >> 20)
        if self.timed_out:
            return "stopped after %.0f s (an endless loop?)" % self.seconds
        if self.signal:
            name = {signal.SIGSEGV: "a segmentation fault", signal.SIGABRT: "an abort",
                    signal.SIGFPE: "a floating-point exception", signal.SIGBUS: "a bus error",
                    signal.SIGKILL: "killed", signal.SIGXFSZ: "a file over %d MB" % (FILE_SIZE >> 20),
                    signal.SIGXCPU: "out of CPU time"}.get(self.signal, "signal %d" % self.signal)
            return "the code crashed (%s)" % name
        return None


class Sandbox:
    def __init__(self, root, user=None):
        """root: a folder of the grader's in which each run's scratch
        folder is made; user: the name of the unprivileged user that runs
        the student's code (needs root), or None to run as the caller."""
        self.root = root
        self.user = user
        self.uid = self.gid = None
        if user is not None:
            if os.geteuid() != 0:
                raise PermissionError("running code as the user %s needs root" % user)
            entry = pwd.getpwnam(user)
            self.uid, self.gid = entry.pw_uid, entry.pw_gid
            if self.uid == 0:
                raise PermissionError("the student's user may not be root")
        os.makedirs(root, exist_ok=True)
        os.chmod(root, 0o711)  # the student's user may enter its scratch, and list nothing
        if self.uid is not None:
            folder = os.path.dirname(os.path.abspath(root))
            while folder != os.path.dirname(folder):
                if not os.stat(folder).st_mode & stat.S_IXOTH:
                    raise PermissionError("the student's user cannot reach %s: %s is closed to it (chmod o+x)" % (root, folder))
                folder = os.path.dirname(folder)
        self.namespaces = self._namespaces()
        self.count = 0

    # -- what the machine allows ------------------------------------------

    def _namespaces(self):
        """The unshare(1) options that work here: a network and an IPC
        namespace of its own, and a PID namespace whose processes all die
        with its first. Gradescope's Docker image may allow none of them."""
        if self.user is None or not shutil.which("unshare"):
            return []
        for options in (["--net", "--ipc", "--pid", "--fork", "--kill-child"], ["--net", "--ipc"], ["--net"]):
            try:
                if subprocess.run(["unshare"] + options + ["true"], stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL, timeout=10).returncode == 0:
                    return options
            except (OSError, subprocess.TimeoutExpired):
                pass
        return []

    def containment(self):
        """How runs are contained, in one line, for the grader's log."""
        if self.user is None:
            return "as the caller, in a process group killed after each run"
        parts = ["user %s (uid %d)" % (self.user, self.uid), "rlimits", "kill(-1) as that user after each run"]
        names = {"--net": "no network (a network namespace)", "--ipc": "an IPC namespace",
                 "--pid": "a PID namespace"}
        parts += [names[o] for o in self.namespaces if o in names]
        if "--net" not in self.namespaces:
            parts.append("no namespaces allowed here, so the network is not cut off")
        return ", ".join(parts)

    # -- scratch folders -------------------------------------------------

    def scratch(self, name=None):
        """A fresh, empty folder that only the student's user can use."""
        self.count += 1
        path = os.path.join(self.root, name or "run-%d" % self.count)
        if os.path.lexists(path):
            shutil.rmtree(path)
        os.mkdir(path, 0o700)
        if self.uid is not None:
            os.chown(path, self.uid, self.gid)
        return path

    def subfolder(self, folder, name):
        """A folder made in a scratch folder, the student's user's."""
        path = os.path.join(folder, name)
        os.mkdir(path, 0o700)
        if self.uid is not None:
            os.chown(path, self.uid, self.gid)
        return path

    def write_file(self, folder, name, data, mode=0o644):
        """A file the grader gives the run, made in a fresh scratch folder
        (no link can be there yet; O_EXCL refuses one all the same)."""
        fd = os.open(os.path.join(folder, name), os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, mode)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        if self.uid is not None:
            os.chown(os.path.join(folder, name), self.uid, self.gid)

    def read_file(self, folder, name, limit):
        """The bytes of a file the run left in its scratch folder, or a
        one-line reason why not: no link is followed, only a regular file
        of the student's user and of at most limit bytes is taken."""
        try:
            dir_fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW)
        except OSError:
            return None, "its folder is gone"
        try:
            try:
                fd = os.open(name, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK, dir_fd=dir_fd)
            except FileNotFoundError:
                return None, "it wrote no %s" % name
            except OSError:
                return None, "%s is a link or cannot be read" % name
            with os.fdopen(fd, "rb") as f:
                st = os.fstat(f.fileno())
                if not stat.S_ISREG(st.st_mode):
                    return None, "%s is not a regular file" % name
                if self.uid is not None and st.st_uid != self.uid:
                    return None, "%s is not a file the code wrote (a link to another's file?)" % name
                if st.st_size > limit:
                    return None, "%s is over %d bytes" % (name, limit)
                return f.read(limit + 1)[:limit], None
        finally:
            os.close(dir_fd)

    # -- runs ---------------------------------------------------------------

    def _limits(self, seconds):
        def apply():
            os.setsid()
            resource.setrlimit(resource.RLIMIT_CPU, (int(seconds) + 2, int(seconds) + 3))
            resource.setrlimit(resource.RLIMIT_FSIZE, (FILE_SIZE, FILE_SIZE))
            resource.setrlimit(resource.RLIMIT_AS, (MEMORY, MEMORY))
            resource.setrlimit(resource.RLIMIT_NOFILE, (OPEN_FILES, OPEN_FILES))
            resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
            if self.uid is not None:
                resource.setrlimit(resource.RLIMIT_NPROC, (PROCESSES, PROCESSES))
        return apply

    def command(self, argv):
        """argv as the student's user, in the namespaces the machine allows."""
        if self.uid is None:
            return list(argv)
        prefix = ["unshare"] + self.namespaces + ["--"] if self.namespaces else []
        return prefix + ["setpriv", "--reuid=%d" % self.uid, "--regid=%d" % self.gid, "--clear-groups",
                         "--no-new-privs", "--"] + list(argv)

    def run(self, argv, cwd, seconds, env=None, probe=False):
        """Runs argv in cwd for at most seconds, then ends every process it
        left and removes its files outside cwd. With probe, file descriptor
        3 is a pipe whose bytes are the result's probe."""
        result = Result()
        environment = {"PATH": "/usr/local/bin:/usr/bin:/bin", "HOME": cwd, "TMPDIR": cwd, "LC_ALL": "C",
                       "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "2")}
        environment.update(env or {})
        out_r, out_w = os.pipe()
        probe_r = probe_w = None
        if probe:
            probe_r, probe_w = os.pipe()
        start = time.monotonic()

        def child_setup():
            self._limits(seconds)()
            if probe_w is not None:
                os.dup2(probe_w, 3)

        try:
            process = subprocess.Popen(self.command(argv), cwd=cwd, env=environment, stdin=subprocess.DEVNULL,
                                       stdout=out_w, stderr=out_w, pass_fds=(3,) if probe else (),
                                       preexec_fn=child_setup)
        except OSError as e:
            os.close(out_r), os.close(out_w)
            if probe:
                os.close(probe_r), os.close(probe_w)
            result.returncode = 127
            result.output = ("cannot run %s: %s" % (argv[0], e.strerror)).encode()
            return result
        os.close(out_w)
        if probe:
            os.close(probe_w)
        streams = {out_r: "output"}
        if probe:
            streams[probe_r] = "probe"
        kept = {"output": bytearray(), "probe": bytearray()}
        counted = {"output": 0, "probe": 0}
        caps = {"output": OUTPUT_KEPT, "probe": PROBE_KEPT}
        selector = selectors.DefaultSelector()
        for fd in streams:
            os.set_blocking(fd, False)
            selector.register(fd, selectors.EVENT_READ)
        deadline = start + seconds
        ended = None  # when the first process exited, or time ran out
        free_at_start, checked = disk_free(cwd), start
        while selector.get_map():
            now = time.monotonic()
            if ended is None and now - checked > 0.2:
                checked = now
                free = disk_free(cwd)
                if free < DISK_FREE or free_at_start - free > DISK:
                    result.disk = True
                    ended = now
            if process.poll() is not None and ended is None:
                ended = now
            if ended is None and now >= deadline:
                result.timed_out = True
                ended = now
            if ended is not None and (now - ended > 0.5 or result.disk):
                break  # what its left-over processes hold open is closed by kill_all()
            for key, _ in selector.select(timeout=0.05):
                try:
                    data = os.read(key.fd, 65536)
                except BlockingIOError:
                    continue
                if not data:
                    selector.unregister(key.fd)
                    continue
                name = streams[key.fd]
                counted[name] += len(data)
                room = caps[name] - len(kept[name])
                if room > 0:
                    kept[name] += data[:room]
        self.kill_all(process)
        for fd in list(selector.get_map()):
            try:
                while True:
                    data = os.read(fd, 65536)
                    if not data:
                        break
                    name = streams[fd]
                    counted[name] += len(data)
                    room = caps[name] - len(kept[name])
                    if room > 0:
                        kept[name] += data[:room]
            except (BlockingIOError, OSError):
                pass
        selector.close()
        for fd in streams:
            os.close(fd)
        try:
            process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            pass
        result.returncode = process.returncode if process.returncode is not None else -signal.SIGKILL
        if result.timed_out:
            result.returncode = -signal.SIGKILL
        result.seconds = time.monotonic() - start
        result.output, result.output_bytes = bytes(kept["output"]), counted["output"]
        result.probe, result.probe_bytes = bytes(kept["probe"]), counted["probe"]
        self.clean(cwd)
        return result

    # -- after a run -------------------------------------------------------

    def kill_all(self, process):
        """Ends every process of the run: its process group, and (with a
        user of its own) every process of that user, by kill(-1) made as
        that user, again until none is left (a process that forks to new
        PIDs is caught by the next round; RLIMIT_NPROC bounds it)."""
        try:
            os.killpg(process.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        if self.uid is None:
            return
        for _ in range(200):
            if not processes_of(self.uid):
                return
            pid = os.fork()
            if pid == 0:
                try:
                    os.setgid(self.gid)
                    os.setuid(self.uid)
                    os.kill(-1, signal.SIGKILL)
                finally:
                    os._exit(0)
            os.waitpid(pid, 0)
            time.sleep(0.01)

    def clean(self, cwd):
        """Removes what the student's user left outside cwd: files in the
        folders every user may write to, and System V IPC objects."""
        if self.uid is None:
            return
        for folder in SHARED_FOLDERS:
            try:
                entries = list(os.scandir(folder))
            except OSError:
                continue
            for entry in entries:
                try:
                    if entry.stat(follow_symlinks=False).st_uid != self.uid:
                        continue
                    if entry.is_dir(follow_symlinks=False):
                        shutil.rmtree(entry.path, ignore_errors=True)
                    else:
                        os.unlink(entry.path)
                except OSError:
                    pass
        for kind, option in (("shm", "-m"), ("sem", "-s"), ("msg", "-q")):
            try:
                with open("/proc/sysvipc/" + kind) as f:
                    rows = f.read().splitlines()[1:]
            except OSError:
                continue
            for row in rows:
                words = row.split()
                # the uid column: shm 8th, sem 5th, msg 8th (after key, id, perms, ...)
                column = {"shm": 7, "sem": 4, "msg": 7}[kind]
                if len(words) > column and words[column] == str(self.uid):
                    subprocess.run(["ipcrm", option, words[1]], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def remove(self, folder):
        """Removes a scratch folder once nothing of the run is left."""
        shutil.rmtree(folder, ignore_errors=True)
