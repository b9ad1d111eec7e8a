"""The stage walk (make assignment-check): that the course's files agree,
and that its stages behave at both levels.

  1. the lists agree: every region of volren.c has tests, every test exists
     and docs/assignments.md names it, every hand-in has its scene and
     reference;
  2. at both levels, at every stage k = 0..n: the tree builds without a
     warning (-Werror), the tests of assignments 1..k pass, and each test
     of assignment k + 1 fails;
  3. at both levels, the solution re-inserted into the student's file is
     volren.c at that level again, byte for byte;
  4. the grader's checks (grade_step).

Each stage builds in a folder of its own and each test runs in its own
process, with a timeout; builds and tests of both levels share the CPUs."""

import glob
import heapq
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
from collections import Counter

import assignments
import regions

TEST_TIMEOUT = 120  # seconds a test may run before it counts as failed


# ---- 1. the lists agree

def region_keys(text):
    """"NAME<tab>FUNCTION" (with " (full)" for a FULL region) of each
    region marker of volren.c."""
    keys, function = [], ""
    for line in regions.split_lines(text):
        function = regions.function_of(line, function)
        m = re.match(r"[ \t]*/\* (SOLUTION|FULL) BEGIN [a-z_]+ \*/", line)
        if m:
            keys.append(regions.nth_field(line, 4) + "\t" + function + (" (full)" if m.group(1) == "FULL" else ""))
    return sorted(keys)


def text_keys(regions_dir):
    """"NAME<tab>KEY" of each "== KEY" of tests/regions/NAME.txt."""
    keys = []
    for path in sorted(glob.glob(os.path.join(regions_dir, "*.txt"))):
        name = os.path.basename(path)[:-len(".txt")]
        keys += [name + "\t" + line[3:] for line in regions.split_lines(regions.read(path)) if line.startswith("== ")]
    return sorted(keys)


def keys_disagree(text, regions_dir):
    """The lines that say how the regions of volren.c and the texts of
    tests/regions/ disagree, or [] where they agree."""
    ours, theirs = Counter(region_keys(text)), Counter(text_keys(regions_dir))
    if ours == theirs:
        return []
    return (["the regions of volren.c (<) and the texts of tests/regions/ (>) disagree:"]
            + ["< " + k for k in sorted((ours - theirs).elements())]
            + ["> " + k for k in sorted((theirs - ours).elements())])


def defines_test(root, name):
    """Whether a test file of the suite (or of tests/hidden/) defines name."""
    for path in [os.path.join(root, "tests", "test_volren.c")] + sorted(glob.glob(os.path.join(root, "tests", "hidden", "*.c"))):
        if any(line.startswith("static void %s(" % name) for line in regions.split_lines(regions.read(path))):
            return True
    return False


def lists_disagree(root, course, text):
    """Step 1: the lines that say what disagrees, or [] where all agree."""
    listed = assignments.LIST
    for name in sorted(set(n for n in re.findall(r"(?:SOLUTION|FULL) BEGIN ([a-z_]*)", text) if n)):
        if not course.tests_of(name, handins=False):
            return ["%s: region '%s' of volren.c has no tests" % (listed, name)]
    lines = keys_disagree(text, os.path.join(root, regions.REGIONS_DIR))
    if lines:
        return lines
    docs = regions.read(os.path.join(root, "docs", "assignments.md"))
    hidden = os.path.isdir(os.path.join(root, "tests", "hidden"))
    for a in course.assignments:
        if not re.search(r"SOLUTION BEGIN %s\b" % re.escape(a), text, re.ASCII):
            return ["%s: assignment '%s' has no region in volren.c" % (listed, a)]
        for t in course.tests_of(a, handins=False):
            if not defines_test(root, t.name):
                return ["%s: no test %s" % (listed, t.name)]
            if t.name not in docs and not hidden:
                return ["docs/assignments.md does not name %s's test %s" % (a, t.name)]
        for t in course.tests_of(a):
            if t.handin and not (os.path.isfile(os.path.join(root, "scenes", "handin", t.handin + ".scene"))
                                 and os.path.isfile(os.path.join(root, "tests", "reference", "handin", t.handin + ".exr"))):
                return ["%s: no scenes/handin/%s.scene or tests/reference/handin/%s.exr (make handin-references)"
                        % (listed, t.handin, t.handin)]
    return []


# ---- 2. the stages

def sources(root, folder):
    """What building the suite needs, without volren.c, into folder."""
    os.makedirs(os.path.join(folder, "tests"))
    for name in ("Makefile", "volren.h"):
        shutil.copy2(os.path.join(root, name), folder)
    for path in sorted(glob.glob(os.path.join(root, "tests", "*.c")) + glob.glob(os.path.join(root, "tests", "*.h"))) + [
            os.path.join(root, "tests", "deps.sh")]:
        shutil.copy2(path, os.path.join(folder, "tests"))
    if os.path.isdir(os.path.join(root, "tests", "hidden")):
        shutil.copytree(os.path.join(root, "tests", "hidden"), os.path.join(folder, "tests", "hidden"))


def run_test(binary, name, cwd):
    """Whether the test name passes, run alone in its own process group,
    killed after TEST_TIMEOUT seconds."""
    p = subprocess.Popen([binary, name], cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         start_new_session=True)
    try:
        return p.wait(timeout=TEST_TIMEOUT) == 0
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
        return False


class Stage:
    """Stage k at one level: its folder, its build and its tests' results."""

    def __init__(self, walk, lvl, k):
        self.walk, self.lvl, self.k = walk, lvl, k
        self.folder = os.path.join(walk.work, "%s-%d" % (lvl, k))
        course = walk.course
        # each test of assignments 1..k+1, with the number of its assignment
        self.tests = [(i, t.name) for i, a in enumerate(course.assignments[:k + 1], 1)
                      for t in course.tests_of(a, handins=False)]
        self.passed = {}
        self.build_log, self.built = "", None

    def build(self):
        """Makes the stage's tree and builds it; queues its tests."""
        walk = self.walk
        sources(walk.root, self.folder)
        leveled = walk.leveled[self.lvl]
        text = leveled if self.k == len(walk.course.assignments) else regions.stub(
            leveled, walk.course.from_nth(self.k + 1), walk.regions_dir)
        regions.write(os.path.join(self.folder, "volren.c"), text)
        made = subprocess.run(["make", "-s", "-C", self.folder, "CI=1", "volren", "tests/test_volren"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        self.build_log = made.stderr.decode("utf-8", "replace")
        self.built = made.returncode == 0
        if not self.built or not self.tests:
            self.finish()
        for index, (_, name) in enumerate(self.tests if self.built else []):
            walk.queue(0, (self.lvl, self.k, index), lambda name=name: self.test(name))

    def test(self, name):
        passed = run_test(os.path.join(self.folder, "tests", "test_volren"), name, self.walk.root)
        with self.walk.lock:
            self.passed[name] = passed
            done = len(self.passed) == len(self.tests)
        if done:
            self.finish()

    def finish(self):
        shutil.rmtree(self.folder, ignore_errors=True)

    def report(self):
        """The stage's lines, as the walk prints them, and
        whether it behaved."""
        lines, ok, lvl, k = [], True, self.lvl, self.k
        if self.build_log:
            lines.append(self.build_log.rstrip("\n"))
        if not self.built:
            return lines + ["FAIL: %s stage %d does not build without warnings" % (lvl, k)], False
        for number, name in self.tests:
            if self.passed[name] and number > k:
                lines.append("FAIL: %s stage %d: %s (assignment %d, a stub) passes" % (lvl, k, name, number))
                ok = False
            elif not self.passed[name] and number <= k:
                lines.append("FAIL: %s stage %d: %s (assignment %d, solved) fails" % (lvl, k, name, number))
                ok = False
        course = self.walk.course
        solved = sum(len(course.tests_of(a, handins=False)) for a in course.assignments[:k])
        line = "   stage %d: builds; %d tests pass" % (k, solved)
        if k < len(course.assignments):
            nxt = course.assignments[k]
            line += ", the %d of %s fail" % (len(course.tests_of(nxt, handins=False)), nxt)
        return lines + [line], ok


class Walk:
    """The stages of both levels, built and tested by os.cpu_count() workers
    that take the tests of built stages first, then the builds, the
    stages with the most tests first."""

    def __init__(self, root, course, solution, work):
        self.root, self.course, self.solution, self.work = root, course, solution, work
        self.regions_dir = os.path.join(root, regions.REGIONS_DIR)
        self.leveled = {lvl: regions.level(solution, lvl) for lvl in regions.LEVELS}
        self.lock = threading.Lock()
        self.ready = threading.Condition(self.lock)
        self.tasks, self.pending = [], 0
        self.errors = []

    def queue(self, rank, key, task):
        with self.lock:
            heapq.heappush(self.tasks, (rank, key, task))
            self.pending += 1
            self.ready.notify()

    def worker(self):
        while True:
            with self.lock:
                while not self.tasks and self.pending:
                    self.ready.wait()
                if not self.tasks:
                    return
                _, _, task = heapq.heappop(self.tasks)
            try:
                task()
            except Exception as e:  # a bug here must not hang the other workers
                with self.lock:
                    self.errors.append(e)
            with self.lock:
                self.pending -= 1
                self.ready.notify_all()

    def run(self):
        """Builds and tests every stage; returns them by level, in order."""
        n = len(self.course.assignments)
        stages = {lvl: [Stage(self, lvl, k) for k in range(n + 1)] for lvl in regions.LEVELS}
        for lvl in regions.LEVELS:
            for stage in stages[lvl]:
                self.queue(1, (-stage.k, lvl), stage.build)
        workers = [threading.Thread(target=self.worker) for _ in range(os.cpu_count() or 1)]
        for w in workers:
            w.start()
        for w in workers:
            w.join()
        if self.errors:
            raise self.errors[0]
        return stages


def level_report(walk, stages, lvl):
    """Steps 2 and 3 at one level: the lines to print, and whether it holds."""
    lines = ["== 2. %s level: stage k has assignments 1..k solved; their tests pass, and those of k + 1 fail" % lvl]
    ok = True
    for stage in stages:
        more, stage_ok = stage.report()
        lines += more
        ok = ok and stage_ok
    leveled = walk.leveled[lvl]
    student = regions.stub(leveled, None, walk.regions_dir)
    regions.write(os.path.join(walk.work, "%s.c" % lvl), leveled)
    regions.write(os.path.join(walk.work, "%s-student.c" % lvl), student)
    back = regions.reinsert(student, walk.solution)
    if back != leveled:
        line = next(i for i, (a, b) in enumerate(zip(leveled.split("\n") + [None], back.split("\n") + [None]), 1) if a != b)
        lines.append("FAIL: %s level: the solution re-inserted is not volren.c (from line %d on)" % (lvl, line))
        ok = False
    lines.append("== 3. %s level: the solution re-inserted into the student's file is volren.c again, byte for byte" % lvl)
    return lines, ok


# ---- 4. the grader

def grade_step(root, work):
    """Step 4, the grader (grade.py): the solution at the full level scores
    every point, and the guided student tree's stubs none."""
    import grade
    private = grade.prepare(root, os.path.join(work, "grader"))
    solution = regions.read(os.path.join(root, "volren.c"))
    ok = True
    for what, text, want_all in (("the solution at the full level", regions.level(solution, "full"), True),
                                 ("the guided tree's stubs", regions.stub(regions.level(solution, "guided")), False)):
        doc = grade.grade_file(root, private, text, grade.options(None), os.path.join(work, "results.json"),
                               grade.default_user(), os.path.join(work, "runs"), log=lambda line: None)
        got = sum(t["score"] for t in doc["tests"])
        most = sum(t.points for t in assignments.load(root, hidden=True).tests)  # bonus points too
        if got != (most if want_all else 0):
            ok = False
            print("FAIL: %s scores %g of %g" % (what, got, most))
            for t in doc["tests"]:
                if (t["status"] == "passed") != want_all:
                    print("   %s: %s" % (t["name"], t["output"].split("\n")[0]))
        else:
            print("   %s scores %g of %g" % (what, got, most), flush=True)
    print("== 4. the grader scores the solution in full and the stubs 0")
    return ok


# ---- the command

def check(root="."):
    """Steps 1 to 4 (the module's comment); whether all hold."""
    solution = regions.read(os.path.join(root, "volren.c"))
    if regions.level_of(solution) != "both":
        print("volren.c holds no solutions (a student tree): nothing to check")
        return True
    course = assignments.load(root, hidden=False)
    print("== 1. the regions, tests/assignments.txt and docs/assignments.md agree", flush=True)
    problems = lists_disagree(root, course, solution)
    if problems:
        print("\n".join(problems))
        return False
    work = tempfile.mkdtemp(prefix="volren-stages.")
    os.chmod(work, 0o711)  # the grader's runs below it, as the student's user (grade_step)
    try:
        walk = Walk(os.path.abspath(root), course, solution, work)
        stages = walk.run()
        ok = True
        for lvl in regions.LEVELS:
            lines, level_ok = level_report(walk, stages[lvl], lvl)
            print("\n".join(lines), flush=True)
            ok = ok and level_ok
        return grade_step(os.path.abspath(root), work) and ok
    finally:
        shutil.rmtree(work, ignore_errors=True)


def run_stages(args):
    return 0 if check(".") else 1


def add_commands(subparsers):
    p = subparsers.add_parser("stages", help="every stage at both levels builds, and its tests pass and fail as they should")
    p.set_defaults(run=run_stages)
