"""The grading of hand-ins (docs/testing.md, "Grading hand-ins"): every
scenes/handin/NAME.scene, rendered as a student renders it, against
tests/reference/handin/NAME.exr (make handin-references) with
volren diff --z.

  handin check [SEED]          each hand-in rendered with SEED (4242) passes
  handin false-fail N [NAME...]
                               N correct renders of each hand-in (or those
                               named; seeds 0..N-1): how many fail, the
                               worst pixel fraction and image z
  handin power [SEED]          volren built with each of four wrong
                               solutions: which hand-ins each fails
  handin stages [SEED]         volren built as the student tree of each
                               stage (later assignments stubs): its
                               hand-ins pass, as they must for a student

Run from the repository root after make volren scenes. JOBS (default 2)
renders or builds run at once, each render on one thread (check's renders
use every thread, one at a time, as a student's do). WORK (default a fresh
folder in /tmp) holds the renders and the patched builds."""

import argparse
import glob
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import assignments
import regions
from assignments import CourseError

VOLREN = "./volren"  # the solution's build: it renders check's images and judges every render
SCENES = os.path.join("scenes", "handin")
REFERENCES = os.path.join("tests", "reference", "handin")
PIXELS_NEEDED = 99.5  # % of pixels within |z| < 4.5 that volren diff --z needs: below it, power names the fraction

# The wrong solutions of power: name, the hand-in of its stage (which must
# fail), what is wrong, and the change to volren.c (the first occurrence of
# the text on each line replaced).
WRONG = [
    ("hg-sign", "scattering", "HG with the sign of g cos_theta flipped",
     "+ 2 * g * cos_theta", "- 2 * g * cos_theta"),
    ("dt-for-dz", "absorption", "the camera march's T over dt, not the step's dz",
     "T = mul(T, vexp(scale(sigma_t, -m.dz)));", "T = mul(T, vexp(scale(sigma_t, -m.step)));"),
    ("no-1/r^2", "scattering", "the light loop without the 1/r^2",
     "l->L = mul(scale(s->lights[i].intensity, cos_theta / (r * r)), T);",
     "l->L = mul(scale(s->lights[i].intensity, cos_theta), T);"),
    ("camera-step", "shadows", "shadow rays marched with the camera's step",
     "optical_depth(ctx, r, 0, dist, s->march.shadow_step, xi)",
     "optical_depth(ctx, r, 0, dist, s->march.step, xi)"),
]

STAGES = [1, 2, 4, 5]  # the stages whose trees stages builds: each adds a hand-in


class GradeError(CourseError):
    """volren diff --z could not grade (bad usage): neither pass nor fail."""


@dataclass(frozen=True)
class Grade:
    """One render of a hand-in, graded: the fields of a line of a
    .false-fail file, "NAME SEED STATUS FRACTION ZR ZG ZB"."""
    name: str
    seed: int
    status: int     # 0 pass, 1 fail, 3 the render failed
    fraction: str   # % of the pixels within |z| < 4.5, as diff printed it
    z: tuple        # the image z of R, G and B, as diff printed them

    def fields(self):
        return "%s %d %d %s %s %s %s" % ((self.name, self.seed, self.status, self.fraction) + self.z)

    def worst_z(self):
        """The image z of largest magnitude, its sign kept."""
        worst = 0.0
        for z in map(number, self.z):
            if abs(z) > abs(worst):
                worst = z
        return worst


def number(text):
    """A field of diff's line as a number (0 where diff printed none)."""
    try:
        return float(text)
    except ValueError:
        return 0.0


# --- grading one render ------------------------------------------------

def grade_render(volren, exr, reference):
    """(passed, line): volren diff --z run by the trusted binary volren on
    the render exr against reference, and its one line (its message, where
    it could not read an image, which fails). Raises GradeError when diff
    does not grade (bad usage: a wrong size, no sd layer)."""
    done = subprocess.run([volren, "diff", "--z", exr, reference], stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, universal_newlines=True)
    line = (done.stdout.strip() or done.stderr.strip()).split("\n")[-1]
    if done.returncode not in (0, 1):
        raise GradeError(line or "volren diff --z %s %s: exit status %d" % (exr, reference, done.returncode))
    return done.returncode == 0, line


def parse_line(line):
    """The pixel fraction and the image z of R, G and B in a line of
    volren diff --z ("... 99.90% of 4800 pixels ..., image z R -0.13 G 0.2 B 1.1 ...")."""
    words = line.split()
    fraction, z = "", ("", "", "")
    for i, word in enumerate(words):
        if word == "of" and i > 0 and words[i - 1].endswith("%"):
            fraction = words[i - 1][:-1]
        if word == "z" and words[i + 1:i + 2] == ["R"]:
            z = tuple((words[j] if j < len(words) else "") for j in (i + 2, i + 4, i + 6))
    return fraction, z


def grade(binary, name, seed, work):
    """The hand-in name rendered by binary with seed on one thread, as
    WORK's renders are, graded by the solution's volren."""
    fd, out = tempfile.mkstemp(prefix="%s-%d-" % (name, seed), suffix=".exr", dir=work)
    os.close(fd)
    try:
        render = [binary, "-q", "--threads", "1", "--seed", str(seed), "-o", out, scene(name)]
        if subprocess.run(render, stdout=subprocess.DEVNULL).returncode != 0:
            return Grade(name, seed, 3, "0", ("0", "0", "0"))
        try:
            passed, line = grade_render(VOLREN, out, reference(name))
        except GradeError as e:
            print(e, file=sys.stderr)
            return Grade(name, seed, 2, "0", ("0", "0", "0"))
        fraction, z = parse_line(line)
        return Grade(name, seed, 0 if passed else 1, fraction, z)
    finally:
        os.remove(out)


# --- the hand-ins and the builds ---------------------------------------

def scene(name):
    return os.path.join(SCENES, name + ".scene")


def reference(name):
    return os.path.join(REFERENCES, name + ".exr")


def handins():
    """The hand-ins' names, from scenes/handin/*.scene."""
    return sorted(os.path.basename(p)[:-len(".scene")] for p in glob.glob(os.path.join(SCENES, "*.scene")))


def check_ready():
    if not os.access(VOLREN, os.X_OK):
        raise CourseError("no ./volren: run make volren scenes first")
    for name in handins():
        if not os.path.isfile(reference(name)):
            raise CourseError("no %s: run make handin-references" % reference(name))


def work_folder():
    """WORK, or a fresh folder in /tmp; and whether it was made here."""
    if os.environ.get("WORK"):
        os.makedirs(os.environ["WORK"], exist_ok=True)
        return os.environ["WORK"], False
    return tempfile.mkdtemp(prefix="volren-handin-"), True


def jobs():
    try:
        return max(1, int(os.environ.get("JOBS", "2")))
    except ValueError:
        raise CourseError("JOBS is a number of renders at once, not '%s'" % os.environ["JOBS"])


def variant(folder, source):
    """folder/volren built from the text source, with the build files of
    the tree; returns its path."""
    os.makedirs(os.path.join(folder, "tests"), exist_ok=True)
    for name in ("volren.h", "Makefile"):
        shutil.copy(name, folder)
    shutil.copy(os.path.join("tests", "deps.sh"), os.path.join(folder, "tests"))
    regions.write(os.path.join(folder, "volren.c"), source)
    log = os.path.join(folder, "build.log")
    with open(log, "w") as f:
        if subprocess.run(["make", "-s", "-C", folder, "volren"], stdout=f, stderr=subprocess.STDOUT).returncode:
            raise CourseError("the build in %s failed (%s)" % (folder, log))
    return os.path.join(folder, "volren")


def replace_first_on_each_line(text, old, new):
    return "".join(line.replace(old, new, 1) for line in text.splitlines(True))


def student_tree(level, stubs):
    """volren.c at level with the regions of the assignments stubs as
    their stubs: the student's file of a stage."""
    one = regions.level(regions.read("volren.c"), level)
    return regions.stub(one, names=stubs) if stubs else one


# --- the commands ------------------------------------------------------

def check(args):
    """Each hand-in rendered with the seed, on every thread, passes."""
    seed = args.seed
    work, made = work_folder()
    fails = 0
    for name in handins():
        out = os.path.join(work, name + ".exr")
        if subprocess.run([VOLREN, "-q", "--seed", str(seed), "-o", out, scene(name)]).returncode:
            return 1
        try:
            passed, line = grade_render(VOLREN, out, reference(name))
        except GradeError as e:
            passed, line = False, str(e)
        print(line, flush=True)
        fails += not passed
        os.remove(out)
    if made:
        os.rmdir(work)
    if fails:
        print("course handin: %d hand-in(s) failed with seed %d" % (fails, seed), file=sys.stderr)
        return 1
    return 0


def false_fail_row(name, grades):
    """The false-fail table's row of one hand-in's grades."""
    fractions = [number(g.fraction) for g in grades]
    zs = [number(z) for g in grades for z in g.z]
    mean = sum(zs) / len(zs)
    sd = math.sqrt(max(0.0, sum(z * z for z in zs) / len(zs) - mean * mean))
    fails = sum(g.status != 0 for g in grades)
    return "%-11s %9s %12.2f%% %12.3f%% %10.2f %8.2f %8.2f" % (
        name, "%d/%d" % (fails, len(grades)), min(fractions), sum(fractions) / len(grades),
        max([0.0] + [abs(z) for z in zs]), mean, sd)


def false_fail(args):
    """N correct renders of each hand-in: how often a correct solution fails."""
    if args.runs < 1:
        raise CourseError("false-fail renders each hand-in N >= 1 times, not %d" % args.runs)
    names = args.names or handins()
    for name in names:
        if name not in handins():
            raise CourseError("no hand-in '%s'; the hand-ins are: %s" % (name, " ".join(handins())))
    work, _ = work_folder()
    print("%-11s %9s %13s %13s %10s %8s %8s" % ("hand-in", "fails/N", "worst pixels", "mean pixels", "worst |Z|",
                                                 "mean Z", "sd of Z"))
    with ThreadPoolExecutor(jobs()) as pool:
        for name in names:
            grades = list(pool.map(lambda seed: grade(VOLREN, name, seed, work), range(args.runs)))
            with open(os.path.join(work, name + ".false-fail"), "w") as f:
                f.writelines(g.fields() + "\n" for g in grades)
            errors = sum(g.status > 1 for g in grades)
            if errors:
                print("%s: %d of %d graded, %d errors" % (name, len(grades), args.runs, errors))
                return 1
            print(false_fail_row(name, grades), flush=True)
    print("(seeds 0..%d; pixels: the fraction with |z| < 4.5; Z: the image z of R, G and B pooled;" % (args.runs - 1))
    print(" every grade is in %s/NAME.false-fail)" % work)
    return 0


def power_cell(g):
    """What a wrong solution's render of one hand-in gives: pass, error,
    FAIL and the pixel fraction where too few pixels pass, else FAIL and
    the image z."""
    if g.status == 0:
        return "pass"
    if g.status != 1:
        return "error"
    if number(g.fraction) < PIXELS_NEEDED:
        return "FAIL %.1f%%" % number(g.fraction)
    return "FAIL Z%+.1f" % g.worst_z()


def power(args):
    """volren with each wrong solution of WRONG: which hand-ins each fails;
    each must fail its stage's."""
    work, _ = work_folder()
    solution = regions.read("volren.c")
    names = handins()
    sources = []
    for wrong, _, _, old, new in WRONG:
        source = replace_first_on_each_line(solution, old, new)
        if source == solution:
            raise CourseError("%s: the change '%s' changes nothing in volren.c" % (wrong, old))
        sources.append((os.path.join(work, re.sub(r"[^a-z0-9-]", "_", wrong)), source))
    print("%-10s" % "wrong" + "".join(" %-12s" % n for n in names))
    missed = 0
    with ThreadPoolExecutor(jobs()) as pool:
        builds = [pool.submit(variant, folder, source) for folder, source in sources]
        rows = [[pool.submit(grade, build.result(), n, args.seed, work) for n in names] for build in builds]
        for (wrong, stage, what, _, _), row in zip(WRONG, rows):
            grades = [g.result() for g in row]
            print("%-10s" % wrong + "".join(" %-12s" % power_cell(g) for g in grades)
                  + "   (%s; its stage: %s)" % (what, stage), flush=True)
            missed += sum(g.name == stage and g.status != 1 for g in grades)
    print("(seed %d; builds in %s)" % (args.seed, work))
    if missed:
        print("course handin: %d wrong solution(s) pass their stage's hand-in" % missed, file=sys.stderr)
        return 1
    return 0


def stage_of(course, name):
    """The stage at which the hand-in renders correctly: its assignment's
    number (None for a hand-in of no assignment)."""
    assignment = course.assignment_of("handin:" + name)
    return course.number(assignment) if assignment else None


def build_stage(work, course, level, k):
    """volren built from the student's file of stage k at level."""
    return variant(os.path.join(work, "%s-%d" % (level, k)), student_tree(level, course.from_nth(k + 1)))


def handins_of_stage(course, names, k):
    """The hand-ins whose assignments stage k has solved."""
    return [n for n in names if stage_of(course, n) is not None and stage_of(course, n) <= k]


def stages(args):
    """Each stage's student tree, at both levels, passes the hand-ins of
    its assignments and the earlier ones."""
    course = assignments.load(".", hidden=False)
    work, made = work_folder()
    names = handins()
    trees = [(level, k) for level in ("guided", "full") for k in STAGES]
    fails = 0
    with ThreadPoolExecutor(jobs()) as pool:
        builds = [pool.submit(build_stage, work, course, level, k) for level, k in trees]
        rows = [[(n, pool.submit(grade, build.result(), n, args.seed, work))
                 for n in handins_of_stage(course, names, k)]
                for (_, k), build in zip(trees, builds)]
        for (level, k), row in zip(trees, rows):
            for n, future in row:
                g = future.result()
                cell = "pass" if g.status == 0 else "FAIL"
                fails += g.status != 0
                print("%s level, stage %d: %s %s (%s%% of pixels, image z %s %s %s)" % ((level, k, n, cell, g.fraction)
                                                                                        + g.z), flush=True)
    if made:
        shutil.rmtree(work, ignore_errors=True)
    if fails:
        print("course handin: %d hand-in(s) fail in their stage's tree" % fails, file=sys.stderr)
        return 1
    return 0


def ready(command):
    """command, run once ./volren and the references are there."""
    def run(args):
        check_ready()
        return command(args)
    return run


def add_commands(commands):
    p = commands.add_parser("handin", help="the hand-ins graded against their references (docs/testing.md)",
                            description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="handin_command", metavar="COMMAND")
    sub.required = True
    c = sub.add_parser("check", help="each hand-in rendered with SEED passes")
    c.add_argument("seed", nargs="?", type=int, default=4242, metavar="SEED")
    c.set_defaults(run=ready(check))
    c = sub.add_parser("false-fail", help="N correct renders of each hand-in: how many fail")
    c.add_argument("runs", nargs="?", type=int, default=1000, metavar="N")
    c.add_argument("names", nargs="*", metavar="NAME")
    c.set_defaults(run=ready(false_fail))
    c = sub.add_parser("power", help="volren with wrong solutions: which hand-ins each fails")
    c.add_argument("seed", nargs="?", type=int, default=777, metavar="SEED")
    c.set_defaults(run=ready(power))
    c = sub.add_parser("stages", help="each stage's student tree passes its hand-ins")
    c.add_argument("seed", nargs="?", type=int, default=555, metavar="SEED")
    c.set_defaults(run=ready(stages))
