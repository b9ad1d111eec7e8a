"""The Gradescope autograder (docs/assignments.md, "Gradescope"). A
lecturer's file: the student tree does not hold it.

  gradescope zip OUT [--only NAME...] [--budget S] [--hidden-visibility V] [--earlier released|solutions|own]
      the autograder's zip: setup.sh and run_autograder at its root
      (tests/gradescope/), gradescope.json with the options, and the
      lecturer's tree (the files git tracks, and tests/hidden)
  gradescope setup      Gradescope's setup.sh, once, as root, in the
                        unzipped tree: the grader's folder, the student's
                        user, the hand-ins' secret variants and their
                        references, and a check that the solution scores
                        in full
  gradescope run        run_autograder, per submission, as root
  gradescope check      the zip in a copy of Gradescope's layout: setup,
                        then each hostile submission of hostile.py,
                        graded honestly, in its budget, with a valid
                        and complete results.json (needs root)"""

import json
import os
import random
import re
import shutil
import stat
import subprocess
import sys
import tempfile
import time

import assignments
import grade
import regions
from assignments import CourseError

CONF = "gradescope.json"
GRADER = "grader"            # the grader's folder in /autograder/source
REFERENCE_RUNS = 256         # renders averaged into a variant's reference (make handin-references's)
BUDGET_MAX = 570             # Gradescope stops a run at 600 s by default


# ---- the zip

def tracked_files(root):
    run = subprocess.run(["git", "ls-files", "-z"], cwd=root, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    if run.returncode != 0:
        raise CourseError("run it in the lecturer's git repository (the zip packs the files git tracks)")
    return [p for p in run.stdout.decode().split("\0") if p]


def make_zip(args):
    root = os.getcwd()
    course = assignments.load(root, hidden=True)
    only = args.only or []
    course.check_names(only)
    if not 30 <= args.budget <= 3600:
        raise CourseError("the budget is whole seconds, 30 to 3600, not %d" % args.budget)
    if args.budget > BUDGET_MAX:
        print("gradescope: a budget of %d s leaves less than 30 s of Gradescope's default 10 minutes; raise the"
              " autograder's timeout to match" % args.budget, file=sys.stderr)
    if not shutil.which("zip"):
        raise CourseError("needs zip (apt-get install zip, or brew install zip)")
    stage = tempfile.mkdtemp(prefix="volren-zip.")
    try:
        for path in tracked_files(root):
            if os.path.isfile(path):
                os.makedirs(os.path.join(stage, os.path.dirname(path)), exist_ok=True)
                shutil.copy2(path, os.path.join(stage, path))
        if os.path.isdir("tests/hidden"):
            shutil.copytree("tests/hidden", os.path.join(stage, "tests", "hidden"), dirs_exist_ok=True)
        for name in ("setup.sh", "run_autograder"):
            shutil.copy2(os.path.join("tests", "gradescope", name), os.path.join(stage, name))
        with open(os.path.join(stage, CONF), "w") as f:
            json.dump({"only": only, "budget": args.budget, "hidden_visibility": args.hidden_visibility,
                       "earlier": args.earlier}, f, indent=2)
            f.write("\n")
        out = os.path.abspath(args.out)
        os.makedirs(os.path.dirname(out), exist_ok=True)
        if os.path.exists(out):
            os.unlink(out)
        subprocess.run(["zip", "-qr", out, "."], cwd=stage, check=True)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    print("wrote %s: upload it as the autograder of a Gradescope assignment (Ubuntu 24.04 base image)%s"
          % (args.out, ", grading: " + " ".join(only) if only else ""))
    return 0


# ---- setup

def ensure_user():
    try:
        import pwd
        pwd.getpwnam(grade.STUDENT_USER)
    except KeyError:
        subprocess.run(["useradd", "--system", "--no-create-home", "--shell", "/usr/sbin/nologin", grade.STUDENT_USER],
                       check=True)


def variant(text, rng):
    """A hand-in scene's secret variant: each light's intensity scaled and
    its position moved a little, each medium's coefficients scaled and its
    noise seeded anew. A student renders it without knowing it is not the
    scene of the tree, and no image printed from the public reference
    matches its reference."""
    out = []
    for line in text.split("\n"):
        code, hash_, comment = line.partition("#")
        words = code.split()
        if words and words[0] in ("light", "medium"):
            i, scaled = 1, []
            while i < len(words):
                w = words[i]
                if w in ("intensity", "sigma_a", "sigma_s", "emission"):
                    f = rng.uniform(0.8, 1.25)
                    scaled += [w] + ["%.6g" % (float(x) * f) for x in words[i + 1:i + 4]]
                    i += 4
                elif w == "position" and words[0] == "light":
                    scaled += [w] + ["%.6g" % (float(x) + rng.uniform(-0.1, 0.1)) for x in words[i + 1:i + 4]]
                    i += 4
                elif w == "seed":
                    scaled += [w, str(int(words[i + 1]) + rng.randrange(1, 1000))]
                    i += 2
                else:
                    scaled.append(w)
                    i += 1
            code = " ".join([words[0]] + scaled) + (" " if hash_ else "")
        out.append(code + hash_ + comment)
    return "\n".join(out)


def setup(args):
    """Gradescope's setup.sh, after the packages: as root, in the unzipped
    tree. The grader's folder holds the lecturer's builds, the timings
    and the hand-ins' variants; the tree becomes the grader's alone."""
    root = os.getcwd()
    opts = grade.options(CONF)
    if os.geteuid() != 0:
        raise CourseError("setup runs as root, as Gradescope runs it")
    ensure_user()
    course = assignments.load(root, hidden=True)
    folder = os.path.join(root, GRADER)
    private = grade.prepare(root, folder)
    tests = grade.graded_tests(course, opts["only"])
    rng = random.SystemRandom()
    timings = {}
    handins = os.path.join(folder, "handin")
    os.makedirs(handins, exist_ok=True)
    for t in tests:
        if not t.handin:
            continue
        with open(os.path.join(root, "scenes", "handin", t.handin + ".scene")) as f:
            text = variant(f.read(), rng)
        scene = os.path.join(handins, t.handin + ".scene")
        with open(scene, "w") as f:
            f.write(text)
        for grid in re.findall(r"\.\./grids/([a-z0-9_-]+\.vol)", text):
            os.makedirs(os.path.join(folder, "grids"), exist_ok=True)
            shutil.copy(os.path.join(root, "scenes", "grids", grid), os.path.join(folder, "grids", grid))
        start = time.monotonic()
        subprocess.run([private.volren, "-q", "--runs", str(REFERENCE_RUNS), "--seed", str(rng.randrange(1 << 30)),
                        "-o", os.path.join(handins, t.handin + ".exr"), scene], check=True)
        timings[t.name] = (time.monotonic() - start) / REFERENCE_RUNS
        print("setup: the variant of the hand-in %s and its reference (%.1f s)" % (t.handin, time.monotonic() - start))
    with open(private.timings_file, "w") as f:
        json.dump(timings, f)
    for path in (root, folder):
        os.chmod(path, 0o700)
    work = tempfile.mkdtemp(prefix="volren-setup.")
    os.chmod(work, 0o711)
    try:
        text = regions.level(regions.read("volren.c"), "guided")
        doc = grade.grade_file(root, private, text, opts, os.path.join(work, "results.json"),
                               grade.STUDENT_USER, os.path.join(work, "runs"), log=lambda *a: None)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    got = sum(r["score"] for r in doc["tests"])
    most = sum(t.points for t in tests)  # bonus points too
    if got != most:
        for r in doc["tests"]:
            if r["status"] != "passed":
                print("%s: %s" % (r["name"], r["output"]), file=sys.stderr)
        raise CourseError("the solution scores %g of %g here: see above" % (got, most))
    print("setup: the grader is built; the solution scores %g of %g in %.0f s" % (got, most, doc["execution_time"]))
    return 0


# ---- run_autograder

def protect(path, mode):
    try:
        os.chmod(path, mode)
    except OSError:
        pass


def run(args):
    """Grades /autograder/submission into /autograder/results/results.json."""
    top = os.environ.get("AUTOGRADER_ROOT", "/autograder")
    source, results_dir = os.path.join(top, "source"), os.path.join(top, "results")
    os.makedirs(results_dir, exist_ok=True)
    results_path = os.path.join(results_dir, "results.json")
    # Before anything can fail, a results.json that says so.
    with open(results_path, "w") as f:
        json.dump({"score": 0, "output": "The autograder stopped before it could grade: please tell your lecturer.",
                   "tests": []}, f)
    protect(source, 0o700)
    protect(results_dir, 0o700)  # results.json shows the hidden tests' results: the grader's alone until it ends
    for name in ("submission_metadata.json",):
        protect(os.path.join(top, name), 0o600)
    os.chdir(source)
    opts = grade.options(CONF)
    submission = os.path.join(top, "submission")
    protect(submission, 0o700)
    try:
        _, text = grade.read_submission(submission)
    except CourseError as e:
        course = assignments.load(source, hidden=True)
        tests = grade.graded_tests(course, opts["only"])
        results = grade.Results(results_path, tests, opts["hidden_visibility"], grade.numbers(course))
        results.set_all("not graded: %s" % e)
        results.note("Your upload was not graded: %s" % e)
        results.write()
        return 0
    work = tempfile.mkdtemp(prefix="volren-grade.")
    os.chmod(work, 0o711)
    try:
        grade.grade_file(source, grade.Private(os.path.join(source, GRADER)), text, opts, results_path,
                         grade.STUDENT_USER, os.path.join(work, "runs"), log=lambda line: print(line, flush=True))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


def add_commands(subparsers):
    p = subparsers.add_parser("gradescope", help="the Gradescope autograder: zip, setup, run, check")
    sub = p.add_subparsers(dest="step", metavar="STEP")
    z = sub.add_parser("zip", help="the autograder's zip")
    z.add_argument("out")
    z.add_argument("--only", nargs="+", metavar="NAME", help="grade these assignments alone (default: all)")
    z.add_argument("--budget", type=int, default=480, help="seconds a submission's grading may take (480)")
    z.add_argument("--hidden-visibility", default="after_published", choices=grade.VISIBILITIES,
                   help="when students see the hidden tests' results (after_published)")
    z.add_argument("--earlier", default="released", choices=grade.EARLIER,
                   help="whose code the assignments before a graded one run: the lecturer's solutions of those before"
                        " the first graded (released), of all (solutions), or the student's own (own)")
    z.set_defaults(run=make_zip)
    sub.add_parser("setup", help="Gradescope's setup.sh, as root, in the unzipped tree").set_defaults(run=setup)
    sub.add_parser("run", help="run_autograder, as root").set_defaults(run=run)
    c = sub.add_parser("check", help="hostile submissions in a copy of Gradescope's layout (root)")
    c.set_defaults(run=lambda args: __import__("hostile").check(args))
