"""The grader (docs/assignments.md, "Grading").

In the lecturer's tree (volren.c with its solutions), `grade` grades one
student's file as Gradescope's autograder does, and `autograde` is that
autograder (tests/gradescope/run_autograder). A verdict is never made in a
process that runs the student's code:

  1. The submission is read as data: one .c file at the guided or the full
     level, its code outside the regions the handed-out code (a changed line
     is named), its regions free of preprocessor lines, pragmas and
     assembly (regions.directives()).
  2. For each assignment graded, its build: the student's file with the
     regions of the later assignments as stubs and, of the earlier ones,
     the lecturer's solutions where they are released (the option
     `released`), the student's own code elsewhere. It compiles as the
     student's user in a folder that holds the public tree alone; the
     compiler's messages name the lines of the student's file. A build
     with the lecturer's hidden tests compiles in the grader's folder, its
     messages never shown.
  3. Each test runs twice at inputs drawn for this run (tests/probe.h):
     in the lecturer's build, in the grader's process, and in the
     student's, in the sandbox (sandbox.py). judge.py compares the values.
     A hand-in renders its scene with the student's volren; the grader's
     own volren compares the image with the reference (volren diff --z).
  4. results.json (Gradescope's format) is written after every test, in
     one piece; hidden tests and their points stay out of what it shows
     before publication.

In a student tree (stubs, no solutions), `grade` scores the student's own
work on their machine: each test of the suite and each hand-in against
its public reference, a table and the failures' messages."""

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import threading
import time

import assignments
import judge
import regions
import sandbox
from assignments import CourseError

STUDENT_USER = "volren-student"
SUBMISSION_LIMIT = 4 * 1024 * 1024   # bytes of a submitted file
IMAGE_LIMIT = 64 * 1024 * 1024       # bytes of a rendered hand-in
BUILD_SECONDS = 180                  # a build's time limit
HANDIN_SECONDS = 120                 # a hand-in's limit where setup measured none
RESERVE = 20                         # seconds of the budget kept for writing results.json
MESSAGE_LINES = 40                   # compiler messages shown
VISIBILITIES = ("hidden", "after_due_date", "after_published", "visible")
# Whose code an assignment's build runs for the assignments before it:
#   released   the lecturer's solutions of those before the first graded
#              (released with the upload's assignments), the student's own
#              of the graded ones before it
#   solutions  the lecturer's solutions of all before it: a mistake costs
#              only its own assignment, but the build of a later assignment
#              holds the compiled solution of an earlier one of the same
#              upload, which a student's code could read from its memory
#   own        the student's own code everywhere
EARLIER = ("released", "solutions", "own")
PUBLIC_SOURCES = ["volren.h", "tests/test_volren.c", "tests/probe.h", "tests/scene_check.h"]


class GraderError(Exception):
    """The grader itself failed (a full disk, a broken setup): said as that."""


# ---- the options (gradescope.json)

def options(path):
    """The autograder's options: which assignments it grades (only: all
    where empty), its budget in seconds, what students see of the hidden
    tests, and whose code the earlier assignments run (released: the
    solutions of the assignments before the first graded, or own)."""
    opts = {"only": [], "budget": 480, "hidden_visibility": "after_published", "earlier": "released"}
    if path and os.path.exists(path):
        with open(path, encoding="utf-8") as f:
            opts.update(json.load(f))
    if opts["hidden_visibility"] not in VISIBILITIES:
        raise CourseError("hidden_visibility is one of %s, not %r" % (", ".join(VISIBILITIES), opts["hidden_visibility"]))
    if opts["earlier"] not in EARLIER:
        raise CourseError("earlier is %s, not %r" % (", ".join(EARLIER), opts["earlier"]))
    return opts


# ---- the grader's own files

class Private:
    """The grader's folder (mode 0700): the lecturer's builds (volren, the
    suite as a probe with the hidden tests), the compiler's flags, and the
    hand-ins' scenes and references. prepare() fills it from the
    lecturer's tree, as root at Gradescope's setup."""

    def __init__(self, folder):
        self.folder = folder
        self.volren = os.path.join(folder, "volren")
        self.probe = os.path.join(folder, "probe")
        self.flags_file = os.path.join(folder, "flags.json")
        self.timings_file = os.path.join(folder, "timings.json")

    def flags(self):
        with open(self.flags_file) as f:
            return json.load(f)

    def timings(self):
        if not os.path.exists(self.timings_file):
            return {}
        with open(self.timings_file) as f:
            return json.load(f)


def make(root, *targets):
    run = subprocess.run(["make", "-s", "--no-print-directory"] + list(targets), cwd=root,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    if run.returncode != 0:
        raise GraderError("make %s failed in the lecturer's tree:\n%s" % (" ".join(targets), run.stdout.decode(errors="replace")[-4000:]))
    return run.stdout.decode()


def prepare(root, folder):
    """The grader's folder from the lecturer's tree at root."""
    os.makedirs(folder, exist_ok=True)
    os.chmod(folder, 0o700)
    make(root, "volren", "scenes", "tests/probe_volren")
    private = Private(folder)
    shutil.copy2(os.path.join(root, "volren"), private.volren)
    shutil.copy2(os.path.join(root, "tests", "probe_volren"), private.probe)
    lines = make(root, "grader-flags").splitlines()
    if len(lines) != 4:
        raise GraderError("make grader-flags printed %d lines, not 4" % len(lines))
    cc, cflags, ldlibs, probe = lines
    with open(private.flags_file, "w") as f:
        json.dump({"cc": shlex.split(cc), "cflags": shlex.split(cflags), "ldlibs": shlex.split(ldlibs),
                   "probe": shlex.split(probe)}, f)
    return private


# ---- results.json

class Results:
    """Gradescope's results.json, rewritten in one piece (a new file renamed
    over the old) after every change. A write that fails is retried once
    the run's files are gone, and said in the output."""

    def __init__(self, path, tests, hidden_visibility, assignment_numbers):
        self.path = path
        self.hidden_visibility = hidden_visibility
        self.started = time.monotonic()
        self.rows = []
        for t in tests:
            # a bonus test's points are extra credit: Gradescope adds a score above max_score to the total
            self.rows.append({"name": "%d. %s: %s%s" % (assignment_numbers[t.assignment], t.assignment, t.name,
                                                         " (bonus)" if t.bonus else ""),
                              "score": 0, "max_score": 0 if t.bonus else t.points, "status": "failed",
                              "output": "not run yet: the grader stopped before it", "output_format": "text",
                              "visibility": hidden_visibility if t.hidden else "visible"})
        self.tests = tests
        self.notes = []
        self.failed_writes = 0

    def set(self, i, passed, message):
        row = self.rows[i]
        row["score"] = self.tests[i].points if passed else 0
        row["status"] = "passed" if passed else "failed"
        row["output"] = message or ("passed" if passed else "failed")

    def set_all(self, message):
        for i in range(len(self.rows)):
            self.set(i, False, message)

    def note(self, text):
        self.notes.append(text)

    def document(self):
        visible = [r for r in self.rows if r["visibility"] == "visible"]
        got = sum(r["score"] for r in visible)
        most = sum(r["max_score"] for r in visible)
        hidden = len(self.rows) - len(visible)
        head = "Your visible tests score %g of %g%s." % (got, most, " (with bonus points)" if got > most else "")
        if hidden:
            head += (" %d more test(s) of the lecturer's are graded too, and shown %s." %
                     (hidden, self.hidden_visibility.replace("_", " ")))
        doc = {"output": "\n\n".join([head] + self.notes), "output_format": "text",
               "stdout_visibility": "hidden", "execution_time": round(time.monotonic() - self.started, 1),
               "tests": self.rows}
        if not hidden or self.hidden_visibility == "visible":
            doc["score"] = sum(r["score"] for r in self.rows)
        return doc

    def write(self):
        if not self.path:
            return True
        text = json.dumps(self.document(), indent=2) + "\n"
        temporary = self.path + ".new"
        for attempt in range(3):
            try:
                with open(temporary, "w", encoding="utf-8") as f:
                    f.write(text)
                    f.flush()
                    os.fsync(f.fileno())
                os.replace(temporary, self.path)
                return True
            except OSError as e:
                self.failed_writes += 1
                error = e
                time.sleep(0.2)
        print("grade: cannot write %s: %s" % (self.path, error), file=sys.stderr)
        return False


# ---- the submission

def read_submission(folder):
    """(name, text) of the one .c file in folder, read without following a
    link; CourseError says what is wrong with the upload."""
    try:
        entries = sorted(os.scandir(folder), key=lambda e: e.name)
    except OSError as e:
        raise CourseError("the submission's folder cannot be read (%s)" % e.strerror)
    files = [e for e in entries if e.name.endswith(".c") and e.is_file(follow_symlinks=False)]
    if len(files) != 1:
        names = ", ".join(regions.printable(e.name) for e in entries[:10]) or "nothing"
        raise CourseError("upload exactly one file, your volren.c (any name ending in .c); this upload holds: %s" % names)
    return files[0].name, read_bounded(folder, files[0].name)


def read_bounded(folder, name):
    fd = os.open(os.path.join(folder, name), os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    with os.fdopen(fd, "rb") as f:
        data = f.read(SUBMISSION_LIMIT + 1)
    if len(data) > SUBMISSION_LIMIT:
        raise CourseError("the file is over %d MB: upload your volren.c" % (SUBMISSION_LIMIT >> 20))
    if data.count(b"\r\n") == data.count(b"\n") > 0:
        data = data.replace(b"\r\n", b"\n")  # saved with Windows line ends: the same code
    return data.decode("utf-8", "surrogateescape")


def check_submission(solution, text):
    """The submission's level, or CourseError naming what to fix."""
    lvl = regions.level_of(text)
    if lvl == "both":
        raise CourseError("the file has FULL BEGIN markers: upload the volren.c of your student tree, not the lecturer's")
    problem = regions.markers(solution, text, None)
    if problem:
        raise CourseError(problem)
    handed_out = regions.stub(regions.level(solution, lvl))
    for problem in (regions.directives(text), regions.given_changes(handed_out, text)):
        if problem:
            raise CourseError(problem)
    return lvl


def compose(student, lecturer, replaced):
    """The build file of the student's text: each region of an assignment
    in replaced ("solution" or "stub") taken from the lecturer's one-level
    file (its solution, or the stub a student tree holds), the rest the
    student's own. #line directives keep the compiler's messages on the
    lines of the student's file, volren.c; a region taken from the
    lecturer is named apart, and no message shows its text."""
    stubbed = regions.stub(lecturer, [n for n, kind in replaced.items() if kind == "stub"])
    taken = {"solution": regions.taken_regions(lecturer), "stub": regions.taken_regions(stubbed)}
    out, seen, inside = ['#line 1 "volren.c"'], {}, False
    for number, line in enumerate(regions.split_lines(student), 1):
        if inside:
            if regions.END.match(line):
                inside = False
                out.append('#line %d "volren.c"' % (number + 1))
            continue
        if regions.BEGIN.match(line):
            name = regions.nth_field(line, 4)
            seen[name] = seen.get(name, 0) + 1
            if name in replaced:
                region = taken[replaced[name]].get((name, seen[name]))
                if region is None:
                    raise CourseError("the region %s number %d is not in the handed-out volren.c" % (name, seen[name]))
                out.append('#line 1 "(the given %s of %s)"' % (replaced[name], name))
                out += region.lines
                inside = True
                continue
        out.append(line)
    return regions.join_lines(out)


# ---- the grader

def quick(cflags):
    """The grader's builds compile at -O1: three times faster to build than
    -O3, and at most twice as slow to run, well inside a test's limit. The
    floats are the same (-ffp-contract=off)."""
    return [f for f in cflags if not re.fullmatch(r"-O[0-9s]", f)] + ["-O1"]


class Build:
    def __init__(self, assignment, replaced):
        self.assignment = assignment
        self.replaced = replaced
        self.folder = None          # the student's scratch folder of the build
        self.volren = self.probe = self.hidden_probe = None
        self.problem = None         # why it did not build, for the student
        self.own_earlier = []       # earlier assignments that run the student's own code


class Grader:
    def __init__(self, root, private, box, course, opts, results, log=print):
        self.root = root
        self.private = private
        self.box = box
        self.course = course
        self.opts = opts
        self.results = results
        self.log = log
        self.deadline = time.monotonic() + opts["budget"] - RESERVE
        self.solution = regions.read(os.path.join(root, "volren.c"))
        self.trusted = sandbox.Sandbox(os.path.join(private.folder, "runs"))  # the solution's runs, as the grader
        self.timings = private.timings()
        self.failed = set()  # assignments with a failed test
        self.functions = {}  # each assignment's functions, as the solution's regions name them
        for r in regions.regions_of(self.solution):
            if r.function not in self.functions.setdefault(r.name, []):
                self.functions[r.name].append(r.function)

    def left(self):
        return self.deadline - time.monotonic()

    # -- builds

    def graded(self):
        names = self.opts["only"] or self.course.assignments
        return [a for a in self.course.assignments if a in names]

    def replaced_for(self, a):
        order, graded = self.course.assignments, self.graded()
        k = order.index(a)
        replaced = {b: "stub" for b in order[k + 1:]}
        first = order.index(graded[0])
        own = []
        for b in order[:k]:
            if self.opts["earlier"] == "solutions" or (self.opts["earlier"] == "released" and order.index(b) < first):
                replaced[b] = "solution"
            else:
                own.append(b)
        return replaced, own

    def compile(self, argv, cwd, user):
        """A build, as the student's user or as the grader."""
        return (self.box if user else self.trusted).run(argv, cwd, min(BUILD_SECONDS, max(5, self.left())))

    def messages(self, result, folder):
        text = result.output.decode("utf-8", "replace").replace(folder + "/", "").replace("build/", "")
        lines = [l for l in text.splitlines() if l.strip()]
        shown = "\n".join(regions.printable(l, 200) for l in lines[:MESSAGE_LINES])
        if len(lines) > MESSAGE_LINES:
            shown += "\n(%d more lines)" % (len(lines) - MESSAGE_LINES)
        return shown

    def build(self, a, student, lvl):
        replaced, own = self.replaced_for(a)
        b = Build(a, replaced)
        b.own_earlier = own
        lecturer = regions.level(self.solution, lvl)
        text = compose(student, lecturer, replaced)
        flags = self.private.flags()
        folder = self.box.scratch("build-%s" % a)
        b.folder = folder
        self.box.subfolder(self.box.subfolder(folder, "build"), "tests")
        self.box.write_file(folder, "volren.c", student.encode("utf-8", "surrogateescape"))
        self.box.write_file(os.path.join(folder, "build"), "volren.c", text.encode("utf-8", "surrogateescape"))
        for path in PUBLIC_SOURCES:
            with open(os.path.join(self.root, path), "rb") as f:
                self.box.write_file(os.path.join(folder, "build", os.path.dirname(path)), os.path.basename(path), f.read())
        cc, cflags, ldlibs = flags["cc"], quick(flags["cflags"]), flags["ldlibs"]
        # volren and the probe at once, on two cores; the probe's messages,
        # the same as volren's for the student's own lines, only where volren built
        script = "%s 2>probe.log & p=$!; %s; v=$?; wait $p; exit $((v ? 1 : $? ? 2 : 0))" % (
            shlex.join(cc + cflags + flags["probe"] + ["-o", "probe", "build/tests/test_volren.c"] + ldlibs),
            shlex.join(cc + cflags + ["-o", "volren", "build/volren.c"] + ldlibs))
        result = self.compile(["/bin/sh", "-c", script], folder, True)
        if result.returncode == 2 and not result.timed_out:
            result.output, _ = self.box.read_file(folder, "probe.log", sandbox.OUTPUT_KEPT)
            result.output = result.output or b""
        if result.returncode != 0 or result.timed_out:
            b.problem = "your file does not compile (%s):\n%s" % (
                result.why() or "the compiler's messages follow", self.messages(result, folder))
            return b
        b.volren, b.probe = os.path.join(folder, "volren"), os.path.join(folder, "probe")
        if any(t.hidden for t in self.course.tests_of(a)):
            b.hidden_probe = self.build_hidden(a, text, flags)
        return b

    def build_hidden(self, a, text, flags):
        """The suite with the hidden tests, compiled by the grader in its own
        folder, its binary kept there (probe_test lends it to a hidden
        test's run alone), the compiler's messages never shown."""
        folder = os.path.join(self.private.folder, "hidden-%s" % a)
        shutil.rmtree(folder, ignore_errors=True)
        os.makedirs(os.path.join(folder, "build", "tests"), mode=0o700)
        regions.write(os.path.join(folder, "build", "volren.c"), text)
        for path in PUBLIC_SOURCES:
            shutil.copy(os.path.join(self.root, path), os.path.join(folder, "build", path))
        shutil.copytree(os.path.join(self.root, "tests", "hidden"), os.path.join(folder, "build", "tests", "hidden"))
        argv = (flags["cc"] + quick(flags["cflags"]) + flags["probe"] + ["-DVR_HIDDEN_TESTS", "-o", "probe",
                "build/tests/test_volren.c"] + flags["ldlibs"])
        result = self.compile(argv, folder, False)
        if result.returncode != 0:
            return None
        kept = os.path.join(self.private.folder, "hidden-probe-%s" % a)
        shutil.copy(os.path.join(folder, "probe"), kept)
        shutil.rmtree(folder, ignore_errors=True)
        return kept

    # -- tests

    def limit(self, seconds, slack):
        """A run's time limit: five times the solution's, and slack, within the budget."""
        return max(1.0, min(5 * seconds + slack, self.left()))

    def out_of_time(self, what="run"):
        return "not %s: the time budget of %d s ran out" % (what, self.opts["budget"])

    def probe_test(self, b, t):
        binary = b.hidden_probe if t.hidden else b.probe
        if binary is None:
            return False, "the build with the lecturer's tests did not compile: a name of yours may clash with a test's; keep your helpers static and named after your region"
        seed = str(int.from_bytes(os.urandom(6), "little"))
        cwd = self.trusted.scratch("solution")
        mine = self.trusted.run([self.private.probe, "probe", t.name, seed], cwd, 600, probe=True)
        self.trusted.remove(cwd)
        solution = judge.parse(mine.probe)
        if mine.returncode != 0 or not solution.ended:
            raise GraderError("the solution's run of %s failed (%s)" % (t.name, mine.why() or solution.problem or "exit %d" % mine.returncode))
        if self.left() < 2:
            return False, self.out_of_time()
        cwd = self.box.scratch("test")
        shared = None
        if t.hidden:
            # the build with the hidden tests, where the student's user may run it for this run alone, and not read it
            shared = os.path.join(self.box.root, "hidden")
            shutil.rmtree(shared, ignore_errors=True)
            os.mkdir(shared, 0o711)
            shutil.copy(binary, os.path.join(shared, "probe"))
            os.chmod(os.path.join(shared, "probe"), 0o711)
            binary = os.path.join(shared, "probe")
        theirs = self.box.run([binary, "probe", t.name, seed], cwd, self.limit(mine.seconds, 3), probe=True)
        self.box.remove(cwd)
        if shared:
            shutil.rmtree(shared, ignore_errors=True)
        student = judge.parse(theirs.probe)
        why = theirs.why() or (theirs.disk and "it filled the disk") or (
            "it exited with status %d" % theirs.returncode if theirs.returncode else None)
        verdict = judge.judge(solution, student, why)
        return verdict.passed, verdict.message

    def handin_test(self, b, t):
        name = t.handin
        scene = os.path.join(self.root, "scenes", "handin", name + ".scene")
        reference = os.path.join(self.root, "tests", "reference", "handin", name + ".exr")
        grids = os.path.join(self.root, "scenes", "grids")
        if os.path.exists(os.path.join(self.private.folder, "handin", name + ".exr")):  # setup's secret variant
            scene = os.path.join(self.private.folder, "handin", name + ".scene")
            reference = os.path.join(self.private.folder, "handin", name + ".exr")
            grids = os.path.join(self.private.folder, "grids")
        cwd = self.box.scratch("handin")
        with open(scene, "rb") as f:
            text = f.read()
        self.box.write_file(self.box.subfolder(cwd, "handin"), name + ".scene", text)
        their_grids = self.box.subfolder(cwd, "grids")
        for grid in re.findall(rb"\.\./grids/([a-z0-9_-]+\.vol)", text):
            with open(os.path.join(grids, grid.decode()), "rb") as f:
                self.box.write_file(their_grids, grid.decode(), f.read())
        seed = str(int.from_bytes(os.urandom(3), "little"))
        seconds = self.timings.get(t.name, HANDIN_SECONDS / 5.0)
        run = self.box.run([b.volren, "-q", "--seed", seed, "-o", "out.exr", "handin/%s.scene" % name], cwd,
                           self.limit(seconds, 10))
        data, problem = self.box.read_file(cwd, "out.exr", IMAGE_LIMIT)
        self.box.remove(cwd)
        if run.why():
            return False, "the render of scenes/handin/%s.scene %s" % (name, run.why())
        if data is None:
            return False, "the render of scenes/handin/%s.scene wrote no image: %s" % (name, problem)
        mine = self.trusted.scratch("judge")
        with open(os.path.join(mine, "yours.exr"), "wb") as f:
            f.write(data)
        shutil.copy(reference, os.path.join(mine, "reference.exr"))
        diff = subprocess.run([self.private.volren, "diff", "--z", "yours.exr", "reference.exr"], cwd=mine,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=120)
        self.trusted.remove(mine)
        message = diff.stdout.decode("utf-8", "replace").strip()
        message = "the render of scenes/handin/%s.scene against its reference:\n%s" % (
            name, message.replace("yours.exr", "your image").replace("reference.exr", "the reference"))
        return diff.returncode == 0, message

    def region_hint(self, a):
        functions = self.functions.get(a)
        return "It tests %s's code: %s." % (a, ", ".join(f + "()" for f in functions)) if functions else ""

    def grade(self, student, tests):
        lvl = check_submission(self.solution, student)
        self.log("grading a file at the %s level: %s" % (lvl, self.box.containment()))
        builds = {}
        for i, t in enumerate(tests):
            a = t.assignment
            if a not in builds:
                if self.left() < 5:
                    builds[a] = Build(a, {})
                    builds[a].problem = self.out_of_time("built")
                else:
                    builds[a] = self.build(a, student, lvl)
                    if builds[a].problem:
                        self.results.note("%s: %s" % (a, builds[a].problem))
            b = builds[a]
            if b.problem:
                passed, message = False, b.problem
            elif self.left() < 2:
                passed, message = False, self.out_of_time()
            else:
                try:
                    passed, message = (self.handin_test if t.handin else self.probe_test)(b, t)
                except (GraderError, RuntimeError, OSError, subprocess.SubprocessError) as e:
                    passed, message = False, "not graded: the grader failed here (%s); please tell your lecturer" % e
                    self.results.note("The grader failed on %s: %s. This is not your code's score; please tell your"
                                      " lecturer." % (t.name, e))
                if not passed and not message.startswith("not graded"):
                    hint = self.region_hint(a)
                    earlier = [e for e in b.own_earlier if e in self.failed]
                    if earlier:
                        hint += (" This build runs your own %s, which failed a test too: its mistake may be"
                                 " the cause, so fix it first." % " and ".join(earlier))
                    message = (message + "\n" + hint).strip()
            if not passed and not t.hidden:  # a hidden test's result shows nowhere before publication
                self.failed.add(a)
            self.results.set(i, passed, message)
            self.log("%-4s %s %s" % ("ok" if passed else "FAIL", a, t.name))
            if not self.results.write():
                raise GraderError("results.json could not be written")
        for b in builds.values():
            if b.folder:
                self.box.remove(b.folder)


# ---- the commands

def graded_tests(course, only):
    course.check_names(only)
    return [t for t in course.tests if not only or t.assignment in only]


def numbers(course):
    return {a: course.number(a) for a in course.assignments}


def grade_file(root, private, text, opts, results_path, user, box_root, log=print):
    """Grades text (a student's volren.c) and writes results_path; the
    document of results.json."""
    course = assignments.load(root, hidden=True)
    tests = graded_tests(course, opts["only"])
    results = Results(results_path, tests, opts["hidden_visibility"], numbers(course))
    results.write()
    box = sandbox.Sandbox(box_root, user)
    results.note("Your code ran " + box.containment() + ".")
    grader = Grader(root, private, box, course, opts, results, log)
    try:
        grader.grade(text, tests)
    except CourseError as e:
        results.set_all("not graded: %s" % e)
        results.note("Your file was not graded: %s" % e)
    except (GraderError, OSError, RuntimeError, subprocess.SubprocessError) as e:
        results.set_all("not graded: the grader failed (%s); please tell your lecturer" % e)
        results.note("The grader failed: %s. Please tell your lecturer; this is not your code's score." % e)
    if results.failed_writes:
        results.note("The grader could not write results.json %d time(s) (a full disk?)." % results.failed_writes)
    if not results.write():
        raise GraderError("results.json could not be written")
    return results.document()


def default_user():
    """The student's user where the grader runs as root and it exists
    (Gradescope's setup makes it), else None: the code runs as the caller."""
    if os.geteuid() != 0:
        return None
    import pwd
    try:
        pwd.getpwnam(STUDENT_USER)
        return STUDENT_USER
    except KeyError:
        return None


def lecturer_grade(args):
    """grade --student FILE in the lecturer's tree, as the autograder does."""
    root = os.getcwd()
    opts = options(None)
    opts["only"] = args.only or []
    if args.budget:
        opts["budget"] = args.budget
    if args.student:
        path = args.student
        if os.path.isdir(path):
            _, text = read_submission(path)
        else:
            text = read_bounded(os.path.dirname(os.path.abspath(path)), os.path.basename(path))
    else:
        text = regions.level(regions.read("volren.c"), "guided")
    user = args.user or default_user()
    work = tempfile.mkdtemp(prefix="volren-grade.")
    try:
        os.chmod(work, 0o711)
        private = prepare(root, os.path.join(work, "grader"))
        doc = grade_file(root, private, text, opts, os.path.abspath(args.results), user, os.path.join(work, "runs"))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print_table(doc)
    return 0


def print_table(doc):
    for row in doc["tests"]:
        most = "%g" % row["max_score"] if row["max_score"] else "+"  # +: a bonus test's extra credit
        print("%5s/%-3s %s" % ("%g" % row["score"], most, row["name"]))
    for row in doc["tests"]:
        if row["status"] != "passed":
            print("\n%s:\n  %s" % (row["name"], row["output"].replace("\n", "\n  ")))
    print("\n" + doc["output"])


# ---- a student's own tree

def self_grade(args):
    """The student's tree: the suite's tests and the hand-ins, run here on
    the student's own code, and a table."""
    course = assignments.load(".", hidden=False)
    tests = graded_tests(course, args.only or [])
    make(".", "volren", "scenes", "tests/test_volren")
    rows, failures = [], []
    work = tempfile.mkdtemp(prefix="volren-grade.")
    try:
        for t in tests:
            if t.handin:
                out = os.path.join(work, t.handin + ".exr")
                run = run_quietly(["./volren", "-q", "--seed", "4242", "-o", out, "scenes/handin/%s.scene" % t.handin])
                if run[0] == 0:
                    run = run_quietly(["./volren", "diff", "--z", out, "tests/reference/handin/%s.exr" % t.handin])
            else:
                run = run_quietly(["./tests/test_volren", t.name])
            passed = run[0] == 0
            rows.append((t, passed))
            if not passed:
                failures.append((t, run[1]))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    for a in course.assignments:
        mine = [(t, p) for t, p in rows if t.assignment == a]
        if mine:
            got = sum(t.points for t, p in mine if p)
            print("%2d. %-15s %3d of %3d" % (course.number(a), a, got, sum(t.points for t, _ in mine)))
    for t, output in failures:
        said = [l for l in output.splitlines() if l.strip() and "FAILED TEST" not in l
                and not re.match(r"\[( RUN|  FAILED|====|  PASSED)", l)]
        print("\n%s (%s):\n  %s" % (t.name, t.assignment, "\n  ".join(said[-12:])))
    total = sum(t.points for t, p in rows if p and not t.bonus)
    bonus = sum(t.points for t, p in rows if p and t.bonus)
    print("\nscore: %d of %d%s (the grader draws its own inputs, and runs the lecturer's tests too)"
          % (total, sum(t.points for t, _ in rows if not t.bonus), ", and %d bonus points" % bonus if bonus else ""))
    if args.results:
        with open(args.results, "w") as f:
            json.dump({"score": total + bonus, "tests": [{"name": t.name, "score": t.points if p else 0,
                                                         "max_score": 0 if t.bonus else t.points} for t, p in rows]},
                      f, indent=2)
    return 0


def run_quietly(argv, seconds=300):
    try:
        run = subprocess.run(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=seconds)
        return run.returncode, run.stdout.decode("utf-8", "replace")
    except subprocess.TimeoutExpired:
        return 1, "stopped after %d s (an endless loop?)" % seconds


def run_grade(args):
    if regions.level_of(regions.read("volren.c")) == "both":
        return lecturer_grade(args)
    if args.student:
        raise CourseError("--student grades a student's file in the lecturer's tree; here, make grade grades this tree")
    return self_grade(args)


def add_commands(subparsers):
    p = subparsers.add_parser("grade", help="grade a student's file as the autograder does (lecturer's tree), or this tree's own code (student's tree)")
    p.add_argument("--student", metavar="FILE", help="the student's volren.c, or a folder holding one .c file")
    p.add_argument("--only", nargs="+", metavar="NAME", help="grade these assignments alone")
    p.add_argument("--results", default="results.json", help="where results.json goes (default: ./results.json)")
    p.add_argument("--user", help="the user that runs the student's code (root only; default volren-student where it exists)")
    p.add_argument("--budget", type=int, help="seconds the whole grading may take (default 480)")
    p.set_defaults(run=run_grade)
