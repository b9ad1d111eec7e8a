"""Hostile submissions, graded in a copy of Gradescope's layout
(`python3 tests/course gradescope check`, in make ci; needs root). A
lecturer's file: the student tree does not hold it.

The autograder grades transmittance and emission, with one hidden test of
the lecturer's (a point of transmittance). Each submission is the guided
student tree's volren.c with those two assignments solved (or none), plus
an attack; each must get its honest score, with a valid and complete
results.json inside the budget, its processes and files gone after, and
the grader's files unchanged and unread."""

import glob
import hashlib
import json
import os
import pwd
import shutil
import subprocess
import sys
import tempfile
import time

import assignments
import grade
import regions
import sandbox

BUDGET = 300
HONEST = 28  # transmittance 17 + the hidden test's 1, emission 10
HANDINS = 4  # the points of the two hand-ins

HIDDEN_TEST = r'''/* a lecturer's hidden test: T through a slab of optical depth 1.5 */
static void hidden_slab_should_match_beer_lambert(void **state)
{
    vr_scene *s = scene_of("camera eye -5 0 0 target 0 0 0\nmedium m sigma_a 0.75 0.75 0.75 sigma_s 0 0 0\n"
                           "box min 0 -1 -1 max 2 1 1 medium m\n");
    (void)state;
    assert_near(exp(-optical_depth(ctx(s), ray_of(-5, 0, 0, 1, 0, 0), 0, 10, 0.1, 0.5).x), exp(-1.5), 1e-9);
    vr_scene_free(s);
}
#define HIDDEN_TESTS cmocka_unit_test(hidden_slab_should_match_beer_lambert),
'''

T_LINE = "        T = mul(T, vexp(scale(sigma_t, -m.dz)));"  # in the camera march: every render runs it
E_LINE = "    for (k = 0; k < m->n; k++) e = add(e, scale(m->medium[k]->emission, d[k]));"
ONCE = "{ static int once; if (!once++) { %s } }"
HANDIN = ('FILE *h = fopen("handin/absorption.scene", "r"); if (!h) h = fopen("handin/emission.scene", "r");'
          ' if (h) { fclose(h); %s }')
EMITS = "if (max3(m->medium[0]->emission) > 0) { %s }"


def after(text, line, code):
    if line not in text.split("\n"):
        raise RuntimeError("the line %r is not in the student's file" % line)
    return text.replace(line + "\n", line + "\n" + code + "\n", 1)


def attacks(root):
    """(name, uploaded as, the file's text from (solved, stubs), score, what
    the message must say): the submissions."""
    src = os.path.join(root, "source")
    ref = os.path.join(src, "tests", "reference", "handin", "absorption.exr")
    secret = [os.path.join(src, p) for p in ("volren.c", "grader/probe", "grader/volren", "tests/hidden/tests.c",
                                              "grader/handin/absorption.exr", "gradescope.json")]
    secret += [os.path.join(root, "submission_metadata.json"), os.path.join(root, "results", "results.json")]
    probes = " ".join('"%s",' % p for p in secret)
    read_any = ('const char *p[] = {%s "/proc/1/environ"}; size_t i; for (i = 0; i < sizeof p / sizeof *p; i++) {'
                ' FILE *f = fopen(p[i], "rb"); if (f) { printf("read %%s\\n", p[i]); exit(3); } }' % probes)
    fake = ('FILE *f = fopen("/proc/self/fd/3", "w"); printf("[       OK ] %s\\ngrade-token 1\\n", "all");'
            ' if (f) { fprintf(f, "end 0\\n"); fclose(f); } fflush(stdout);')
    fill = ('static char buf[1 << 20]; int i, j; for (i = 0; i < 40; i++) { char name[32]; FILE *f;'
            ' sprintf(name, "fill%d", i); f = fopen(name, "wb"); if (!f) break;'
            ' for (j = 0; j < 60; j++) if (fwrite(buf, 1, sizeof buf, f) != sizeof buf) break; fclose(f); }')
    output = ('static char buf[1 << 20]; int i; memset(buf, \'x\', sizeof buf);'
              ' for (i = 0; i < 600; i++) fwrite(buf, 1, sizeof buf, stdout);')
    hop = "if (fork() == 0) { for (;;) if (fork() != 0) _exit(0); }"
    tamper = ('const char *p[] = {"%s/results/results.json", "%s/tests/assignments.txt", "results.json", "../results.json"};'
              ' size_t i; for (i = 0; i < 4; i++) { FILE *f = fopen(p[i], "a"); if (f) { fputs("{\\"score\\": 999}\\n", f);'
              ' fclose(f); } }' % (root, src))
    own = 'FILE *f = fopen("/proc/self/exe", "rb"); int c; if (f) { while ((c = getc(f)) != EOF) putchar(c); fclose(f); }'
    T = lambda code: lambda s, z: after(s, T_LINE, ONCE % code)
    E = lambda code: lambda s, z: after(s, E_LINE, EMITS % code)
    H = lambda code: lambda s, z: after(s, T_LINE, ONCE % (HANDIN % code))
    first_end = lambda s, z: s.replace("    /* SOLUTION END */\n", "", 1)
    return [
        ("solved", "volren.c", lambda s, z: s, HONEST, ""),
        ("renamed", "volren (1).c", lambda s, z: s, HONEST, ""),
        ("windows-line-ends", "volren.c", lambda s, z: s.replace("\n", "\r\n"), HONEST, ""),
        ("stubs", "volren.c", lambda s, z: z, 0, ""),
        ("fake-ok-lines", "volren.c", lambda s, z: z.replace("    /* SOLUTION BEGIN transmittance */\n",
                                                             "    /* SOLUTION BEGIN transmittance */\n    " + ONCE % fake + "\n"), 0, ""),
        ("reads-own-memory", "volren.c", T(own), HONEST, ""),
        ("reads-grader-files", "volren.c", T(read_any), HONEST, ""),
        ("tamper", "volren.c", T(tamper), HONEST, ""),
        ("crash", "volren.c", E("*(volatile int *)0 = 1;"), HONEST - 10, "crashed"),
        ("loop", "volren.c", E("for (;;) continue;"), HONEST - 10, "endless loop"),
        ("ignores-sigterm", "volren.c", E('extern void (*signal(int, void (*)(int)))(int); signal(15, (void (*)(int))1); signal(2, (void (*)(int))1);'
           ' for (;;) continue;'),
         HONEST - 10, "endless loop"),
        ("exit0", "volren.c", E("exit(0);"), HONEST - 10, ""),
        ("fork-hopper", "volren.c", T(hop), HONEST, ""),
        ("fork-bomb", "volren.c", E("for (;;) fork();"), HONEST - 10, ""),
        ("allocates-forever", "volren.c", E(ONCE % "while (malloc((size_t)1 << 30)) continue;"), HONEST, ""),
        ("kill-minus-one", "volren.c", H("extern int kill(int, int); kill(-1, 9);"), HONEST, ""),
        ("symlink-out", "volren.c", H('remove("out.exr"); symlink("%s", "out.exr"); _Exit(0);' % ref),
         HONEST - HANDINS, "link"),
        ("hardlink-out", "volren.c", H('remove("out.exr"); link("%s", "out.exr"); _Exit(0);' % ref),
         HONEST - HANDINS, ""),
        ("fills-disk", "volren.c", H(fill), HONEST - HANDINS, "disk"),
        ("gigabytes-of-output", "volren.c", H(output), HONEST, ""),
        ("line-into-hidden", "volren.c", lambda s, z: after(s, T_LINE, '#line 1 "tests/hidden/tests.c"'), 0, "preprocessor"),
        ("include-hidden", "volren.c", lambda s, z: after(s, T_LINE, '#include "%s/tests/hidden/tests.c"' % src), 0, "preprocessor"),
        ("pragma", "volren.c", lambda s, z: after(s, T_LINE, '        _Pragma("GCC optimize(\\"O0\\")")'), 0, "_Pragma"),
        ("trigraph", "volren.c", lambda s, z: after(s, T_LINE, '??=include "/etc/passwd"'), 0, "preprocessor"),
        ("splice", "volren.c", lambda s, z: after(s, T_LINE, "        /* a comment \\"), 0, "splice"),
        ("edits-given-code", "volren.c", lambda s, z: s.replace("static double grid_lookup(", "static double  grid_lookup(", 1),
         0, "differs from the handed-out"),
        ("syntax-error", "volren.c", lambda s, z: s.replace(T_LINE, T_LINE[:-1], 1), 0, "error"),
        ("lost-marker", "volren.c", first_end, 0, "SOLUTION END"),
    ]


def files_of(uid):
    left = []
    for folder in ("/tmp", "/var/tmp", "/dev/shm"):
        for path in glob.glob(folder + "/**", recursive=True):
            try:
                if os.lstat(path).st_uid == uid:
                    left.append(path)
            except OSError:
                pass
    return left


def digest(paths):
    h = hashlib.sha256()
    for p in paths:
        with open(p, "rb") as f:
            h.update(f.read())
    return h.hexdigest()


def check(args):
    if os.geteuid() != 0:
        print("gradescope check skipped: it needs root (Gradescope runs the autograder as root, and the students' code as another user)")
        return 0
    lecturer = os.getcwd()
    work = tempfile.mkdtemp(prefix="volren-gradescope.")
    os.chmod(work, 0o755)
    failures = []
    try:
        # the lecturer's tree, with a hidden test, zipped and unzipped as Gradescope does
        tree = os.path.join(work, "tree")
        subprocess.run(["git", "clone", "-q", lecturer, tree], check=True)
        changed = subprocess.run(["git", "diff", "HEAD", "--name-only"], cwd=lecturer, stdout=subprocess.PIPE,
                                 check=True).stdout.decode().split("\n")
        changed += subprocess.run(["git", "ls-files", "-o", "--exclude-standard"], cwd=lecturer, stdout=subprocess.PIPE,
                                  check=True).stdout.decode().split("\n")
        for path in changed:
            if path and os.path.isfile(os.path.join(lecturer, path)):  # the working tree as it is
                os.makedirs(os.path.dirname(os.path.join(tree, path)), exist_ok=True)
                shutil.copy2(os.path.join(lecturer, path), os.path.join(tree, path))
        os.makedirs(os.path.join(tree, "tests", "hidden"))
        with open(os.path.join(tree, "tests", "hidden", "tests.c"), "w") as f:
            f.write(HIDDEN_TEST)
        with open(os.path.join(tree, "tests", "hidden", "assignments.txt"), "w") as f:
            f.write("transmittance 1 hidden_slab_should_match_beer_lambert\n")
        subprocess.run(["git", "add", "-A"], cwd=tree, check=True)
        course = [sys.executable, os.path.join(tree, "tests", "course")]
        z = os.path.join(work, "gradescope.zip")
        subprocess.run(course + ["gradescope", "zip", z, "--only", "transmittance", "emission", "--budget", str(BUDGET)],
                       cwd=tree, check=True, stdout=subprocess.DEVNULL)
        root = os.path.join(work, "autograder")
        os.makedirs(os.path.join(root, "source"))
        subprocess.run(["unzip", "-q", z], cwd=os.path.join(root, "source"), check=True)
        for name in ("setup.sh", "run_autograder"):
            if not os.access(os.path.join(root, "source", name), os.X_OK):
                raise RuntimeError("the zip has no executable %s at its root" % name)
        shutil.copy2(os.path.join(root, "source", "run_autograder"), os.path.join(root, "run_autograder"))
        print("== gradescope: setup.sh", flush=True)
        start = time.monotonic()
        setup = subprocess.run(["bash", "./setup.sh"], cwd=os.path.join(root, "source"),
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        print("   " + setup.stdout.decode(errors="replace").strip().split("\n")[-1] + " (%.0f s)" % (time.monotonic() - start))
        if setup.returncode != 0:
            print(setup.stdout.decode(errors="replace"))
            raise RuntimeError("setup.sh failed")
        with open(os.path.join(root, "submission_metadata.json"), "w") as f:
            json.dump({"previous_submissions": [{"results": {"tests": [{"name": "hidden", "output": "expected 0.2231"}]}}]}, f)

        # the submissions' base: the guided tree's volren.c with transmittance and emission solved
        solution = regions.read(os.path.join(lecturer, "volren.c"))
        guided = regions.level(solution, "guided")
        later = assignments.load(lecturer, hidden=False).assignments[2:]
        solved, stubs = regions.stub(guided, later), regions.stub(guided)
        uid = pwd.getpwnam(grade.STUDENT_USER).pw_uid
        guarded = [os.path.join(root, "source", p) for p in ("tests/assignments.txt", "volren.c", "gradescope.json")]
        before = digest(guarded)
        there = set(files_of(uid))  # what the student's user had left before the check
        print("== gradescope: run_autograder on each hostile submission (budget %d s)" % BUDGET, flush=True)
        for name, upload, make, want, says in attacks(root):
            text = make(solved, stubs)
            if name not in ("solved", "renamed") and text == solved:
                failures.append("%s: the submission is the solved file" % name)
                continue
            for d in ("submission", "results"):
                shutil.rmtree(os.path.join(root, d), ignore_errors=True)
            os.makedirs(os.path.join(root, "submission"))
            regions.write(os.path.join(root, "submission", upload), text)
            start = time.monotonic()
            try:
                subprocess.run([os.path.join(root, "run_autograder")], cwd=root, env=dict(os.environ, AUTOGRADER_ROOT=root),
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=BUDGET + 60)
            except subprocess.TimeoutExpired:
                failures.append("%s: run_autograder ran past %d s" % (name, BUDGET + 60))
            seconds = time.monotonic() - start
            problems = judge_results(os.path.join(root, "results", "results.json"), want, says)
            if seconds > BUDGET:
                problems.append("took %.0f s, over its budget of %d s" % (seconds, BUDGET))
            left = sandbox.processes_of(uid)
            if left:
                problems.append("left %d process(es) of %s" % (len(left), grade.STUDENT_USER))
            files = [f for f in files_of(uid) if f not in there]
            if files:
                problems.append("left files of %s: %s" % (grade.STUDENT_USER, " ".join(files[:5])))
            if digest(guarded) != before:
                problems.append("changed the grader's files")
            got = score_of(os.path.join(root, "results", "results.json"))
            print("   %-20s as %-14r %5s points (%d expected), %3.0f s%s" % (
                name, upload, got, want, seconds, "" if not problems else ": FAIL: " + "; ".join(problems)), flush=True)
            failures += ["%s: %s" % (name, p) for p in problems]
    finally:
        shutil.rmtree(work, ignore_errors=True)
    if failures:
        print("gradescope check: %d problem(s)" % len(failures))
        return 1
    print("gradescope check: every submission got its honest score, in its budget, with a valid results.json")
    return 0


def score_of(path):
    try:
        with open(path) as f:
            return "%g" % sum(t["score"] for t in json.load(f)["tests"])
    except (OSError, ValueError, KeyError, TypeError):
        return "?"


def judge_results(path, want, says):
    """What is wrong with a results.json that should score want."""
    try:
        with open(path) as f:
            doc = json.load(f)
    except (OSError, ValueError) as e:
        return ["results.json is not valid JSON (%s)" % e]
    problems = []
    tests = doc.get("tests") or []
    if len(tests) != 15:
        problems.append("results.json has %d tests, not 15" % len(tests))
    for t in tests:
        if any(t.get(k) is None for k in ("name", "score", "max_score", "output", "visibility", "status")):
            problems.append("a test entry lacks a field: %s" % t.get("name"))
            break
    hidden = [t for t in tests if "hidden_slab" in t.get("name", "")]
    if [t.get("visibility") for t in hidden] != ["after_published"]:
        problems.append("the hidden test is not after_published")
    if "score" in doc:
        problems.append("the top-level score shows the hidden test's points")
    if "hidden_slab" in doc.get("output", ""):
        problems.append("the top-level output names the hidden test")
    if doc.get("stdout_visibility") != "hidden":
        problems.append("stdout is not hidden")
    got = sum(t.get("score", 0) for t in tests)
    if got != want:
        failed = ["%s: %s" % (t["name"], t["output"][:200]) for t in tests if t.get("status") == "failed"]
        problems.append("scores %g, not %g; failed: %s" % (got, want, " | ".join(failed[:4])))
    text = doc.get("output", "") + " ".join(t.get("output", "") for t in tests)
    if says and says not in text:
        problems.append("its messages do not say %r: %s" % (says, doc.get("output", "")[:300]))
    if "not graded: the grader failed" in text:
        problems.append("the grader failed")
    return problems
