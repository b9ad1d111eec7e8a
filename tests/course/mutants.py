"""Mutation testing of the assignments (docs/assignments.md, "Wrong
solutions the tests catch"): plausible wrong solutions, made from each
region's own solution line by line, one change at a time:

  flip    a binary operator: + and -, * and /, < and <=, > and >=, == and !=
  negate  a unary minus dropped
  vector  add() for sub() and back, max2() for min2() and back
  drop    a term or a factor: add(a, b), mul(a, b) or scale(a, k) becomes
          one of its arguments; a statement deleted
  const   a number changed: 0 -> 1, 1 -> 2, n -> n + 1
  swap    a name for its neighbour: m.dz for m.step (dt), .x for .z,
          i0 for i1, o->min for o->max, sigma_s for sigma_a, d[k] for 1, ...

Each mutant replaces its line in volren.c (at one level, the other regions
solved), builds the suite and runs the region's own tests
(tests/assignments.txt), each in its own process with a timeout. A mutant
is caught when one of them fails; one that does not compile is stillborn
and not counted. Survivors are listed: each is either equivalent to the
solution (no input can tell them apart) or a gap in the tests.

Besides the assignments' regions there is the region "path": the path
tracer's own code, the >>path section of volren.c outside the two bonus
regions, less comments and function heads, judged by PATH_TESTS, the
fastest first. The region "majorant" is the same for the >>majorant and
>>ratio sections, judged by MAJORANT_TESTS.

At the full level an assignment's code is also the frame of the later
ones, so there a mutant is judged by the tests of its assignment and of
every later one; --own judges it by its own alone.

    python3 tests/course mutants [--level guided|full] [--own] [--jobs N]
                                 [--sanitize] [--list] [NAME...]
"""

import os
import re
import shutil
import signal
import subprocess
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import assignments
import regions

RESULTS = "mutants.txt"
TEST_TIMEOUT_S = 60  # one test of one mutant: a mutant that loops forever is caught by it

# The tests that judge a mutant of the path region, the fastest first.
PATH_TESTS = """
    sampled_directions_should_agree_with_uniform_ones_weighted_by_f_over_pdf
    path_radiance_in_an_emission_gradient_should_match_its_closed_form
    a_majorant_too_low_should_be_counted_and_ratio_tracking_stay_unbiased
    free_flights_should_be_exponential_in_a_homogeneous_medium delta_tracking_transmittance_should_be_unbiased
    path_emission_absorption_should_match_closed_form path_emission_should_be_counted_along_the_track_in_constant_spans
    path_chromatic_media_should_be_unbiased_per_channel
    runs_statistics_should_be_the_sum_of_the_renders path_image_should_match_its_reference_within_noise
    max_depth_should_count_medium_emission_as_an_interaction path_depth_one_should_equal_the_march_single_scattering
    path_furnace_should_converge_to_one hg_sampling_should_follow_its_pdf
    integrator_march_should_be_the_default_and_path_thread_independent
""".split()

# And those of the majorant region: the trackers' own tests first.
MAJORANT_TESTS = """
    majorant_grid_should_bound_every_cell majorant_walk_should_bound_every_segment
    grid_cells_should_bound_exactly_their_voxels puff_cells_should_be_as_tight_as_their_densities
    failed_allocations_should_return_nomem_with_a_message
    ratio_tracking_should_be_unbiased ratio_tracking_should_multiply_constant_spans
    russian_roulette_should_keep_shadow_transmittance_unbiased
    majorant_grid_should_cut_the_null_collisions majorant_grid_should_leave_path_images_unchanged_in_distribution
""".split() + PATH_TESTS

# The regions that are sections of volren.c rather than an assignment's
# marked code, and their judges.
OWN_REGIONS = {"path": PATH_TESTS, "majorant": MAJORANT_TESTS}

# The banners that open (or close, with "") the sections of the own regions.
SECTIONS = [
    (re.compile(r">>majorant  Majorants"), "majorant"),
    (re.compile(r">>noise  The gradient noise"), ""),
    (re.compile(r">>path  The volumetric path tracer"), "path"),
    (re.compile(r"Part III: the framework"), ""),
]

BEGIN = re.compile(r"[ \t]*/\* SOLUTION BEGIN [a-z_]+")
END = re.compile(r"[ \t]*/\* SOLUTION END \*/")
COMMENT_ENDS = re.compile(r"\*/[ \t]*$")
HEAD_OF_OWN = re.compile(r"(static|typedef|enum|#)")  # a function's or type's head in an own region
NOT_CODE = re.compile(r"[ \t]*(/\*|\*|$|[{}][ \t]*$)")  # comments, blank lines, lone braces
DIRECTIVE = re.compile(r"[ \t]*#")
STATEMENT = re.compile(r";[ \t]*$")
DECLARATION = re.compile(r"[ \t]*(return|(const )?(double|int|long|size_t|vr_vec3|ray|march|float)[ \t])")
NUMBER = re.compile(r"[0-9]+(\.[0-9]+)?")
NAME_CHAR = re.compile(r"[A-Za-z_0-9]")

# The literal replacements, each tried at every occurrence in turn.
FLIPS = [(" + ", " - "), (" - ", " + "), (" * ", " / "), (" / ", " * "), (" < ", " <= "), (" <= ", " < "),
         (" > ", " >= "), (" >= ", " > "), (" == ", " != "), (" != ", " == ")]
VECTORS = [("add(", "sub("), ("sub(", "add("), ("max2(", "min2("), ("min2(", "max2(")]
SWAPS = [("m.dz", "m.step"), ("m->dz", "m->step"), (", dz)", ", 1)"),
         (".x", ".z"), (".z", ".x"), (".y", ".x"),
         ("i0[", "i1["), ("i1[", "i0["),
         ("[0]", "[2]"), ("[2]", "[0]"), ("[1]", "[0]"),
         ("o->min", "o->max"), ("o->max", "o->min"),
         ("sigma_s", "sigma_a"), ("d[k]", "1"),
         ("w_camera", "scale(w_camera, -1)"),
         ("nx,", "nxy,"), ("* nx", "* nxy")]
# drop: the calls whose first argument replaces them, and (True) whose second does too
DROPPED_CALLS = [("add", True), ("mul", True), ("scale", False)]


@dataclass(frozen=True)
class Mutant:
    line: int      # its line in volren.c at the level mutated
    region: str    # an assignment, path or majorant
    operator: str  # flip, negate, vector, drop, const or swap
    text: str      # the line as mutated, its trailing comment kept; "" deletes the line

    def tsv(self):
        return "%d\t%s\t%s\t%s" % (self.line, self.region, self.operator, self.text)


# --- the mutations of one line of code ---------------------------------

def each(code, a, b):
    """code with each occurrence of the literal a, in turn, replaced by b."""
    start = code.find(a)
    while start >= 0:
        yield code[:start] + b + code[start + len(a):]
        start = code.find(a, start + len(a))


def call_end(code, open_at):
    """For the call whose "(" is at open_at: the index of its ")" (None when
    the line does not close it) and that of its first top-level comma (None
    when it has one argument)."""
    depth, comma = 0, None
    for i in range(open_at, len(code)):
        c = code[i]
        if c == "(":
            depth += 1
        elif c == ")":
            depth -= 1
            if depth == 0:
                return i, comma
        elif c == "," and depth == 1 and comma is None:
            comma = i
    return None, comma


def drop_args(code, function, both):
    """Each call function(a, b) replaced by a, and where both, by b too."""
    start = code.find(function + "(")
    while start >= 0:
        if not (start > 0 and NAME_CHAR.match(code[start - 1])):  # not the tail of a longer name
            open_at = start + len(function)
            shut, comma = call_end(code, open_at)
            if shut is not None and comma is not None:
                head, tail = code[:start], code[shut + 1:]
                yield head + code[open_at + 1:comma] + tail
                if both:
                    second = code[comma + 1:shut]
                    yield head + (second[1:] if second.startswith(" ") else second) + tail
        start = code.find(function + "(", start + len(function) + 1)


def negations(code):
    """Each unary minus (after "(", "," or a space, before a name, a
    number or a "(") dropped."""
    for i in range(1, len(code) - 1):
        if code[i] == "-" and code[i - 1] in "(, " and (NAME_CHAR.match(code[i + 1]) or code[i + 1] == "("):
            yield code[:i] + code[i + 1:]


def plus_one(number):
    """The const operator's change of a number's text: 0 -> 1, 1 -> 2,
    n -> n + 1, a decimal kept decimal (1.0 -> 2.0)."""
    value = float(number)
    value = 1.0 if value == 0 else 2.0 if value == 1 else value + 1
    text = str(int(value)) if value == int(value) else "%.6g" % value
    if "." in number and "." not in text:
        text += ".0"
    return text


def numbers(code):
    """Each number of the line changed by plus_one; digits in a name (i0,
    v3s) are not numbers."""
    start = 0
    while True:
        m = NUMBER.search(code, start)
        if not m:
            return
        if not (m.start() > 0 and re.match(r"[A-Za-z_0-9.]", code[m.start() - 1])):
            yield code[:m.start()] + plus_one(m.group()) + code[m.end():]
        start = m.end()


def candidates(code):
    """(operator, mutated code) for one line of code (its comment removed),
    in a fixed order, repeats and no-ops included."""
    for a, b in FLIPS:
        for text in each(code, a, b):
            yield "flip", text
    for text in negations(code):
        yield "negate", text
    for a, b in VECTORS:
        for text in each(code, a, b):
            yield "vector", text
    for function, both in DROPPED_CALLS:
        for text in drop_args(code, function, both):
            yield "drop", text
    for a, b in SWAPS:
        for text in each(code, a, b):
            yield "swap", text
    for text in numbers(code):
        yield "const", text
    if STATEMENT.search(code) and not DECLARATION.match(code):  # a statement, not a declaration: delete it
        yield "drop", ""


def mutations(line):
    """(operator, mutated line) of one line of code: each change once, the
    first operator that makes it naming it; a comment at the end of the
    line is kept and not mutated."""
    cut = line.find("/*")
    code, comment = (line, "") if cut < 0 else (line[:cut], line[cut:])
    seen = set()
    for operator, text in candidates(code):
        if text != code and text not in seen:
            seen.add(text)
            yield operator, (text + comment if text else "")


# --- which lines are mutated --------------------------------------------

def comment_state(line, inside):
    """Whether the line after this one starts inside a /* comment */, given
    whether this one does."""
    i = 0
    while i < len(line) - 1:
        pair = line[i:i + 2]
        if not inside and pair == "/*":
            inside, i = True, i + 1
        elif inside and pair == "*/":
            inside, i = False, i + 1
        i += 1
    return inside


def code_lines(text, names):
    """(line number, region, line) of each line of code of the regions
    names in a one-level volren.c: an assignment's region less its marker
    comment, or an own region's section outside the assignments' regions,
    less its comments and the heads of its functions; comments, blank
    lines, lone braces and directives skipped."""
    names = set(names)
    in_comment, own_part, region = False, "", ""
    inside = head = solution = False
    for number, line in enumerate(regions.split_lines(text), 1):
        was_comment, in_comment = in_comment, comment_state(line, in_comment)
        for banner, part in SECTIONS:
            if banner.search(line):
                own_part = part
        if BEGIN.match(line):
            region = regions.nth_field(line, 4)
            inside, head, solution = region in names, True, True
        # The marker's comment is skipped; a head left open by a region not
        # selected is closed by the next line that ends a comment.
        if inside and head:
            if COMMENT_ENDS.search(line):
                head = False
            continue
        if END.match(line):
            inside = solution = False
            continue
        if not solution:
            region = own_part
            inside = own_part != "" and own_part in names
        if inside and region in OWN_REGIONS and (was_comment or HEAD_OF_OWN.match(line)):
            continue
        if not inside or NOT_CODE.match(line) or DIRECTIVE.match(line):
            continue
        yield number, region, line


def generate(text, names):
    """The mutants of the regions names in a one-level volren.c, in the
    order of its lines."""
    return [Mutant(number, region, operator, mutated)
            for number, region, line in code_lines(text, names)
            for operator, mutated in mutations(line)]


def apply(text, mutant):
    """volren.c with the mutant's line in place of the solution's."""
    lines = regions.split_lines(text)
    lines[mutant.line - 1:mutant.line] = [mutant.text] if mutant.text else []
    return regions.join_lines(lines)


# --- the judges --------------------------------------------------------

def judges(course, region, later=False):
    """The tests that judge a mutant of region: PATH_TESTS or
    MAJORANT_TESTS for the own regions, else the region's own tests of the
    suite and, with later, those of every assignment after it."""
    if region in OWN_REGIONS:
        return list(OWN_REGIONS[region])
    tests = course.tests
    first = next((i for i, t in enumerate(tests) if t.assignment == region), len(tests))
    return [t.name for t in tests[first:] if (later or t.assignment == region) and not t.handin]


def all_regions(course):
    return course.assignments + list(OWN_REGIONS)


def check_regions(course, names):
    for name in names:
        if name not in all_regions(course):
            raise assignments.CourseError("no region '%s'; the regions are: %s" % (name, " ".join(all_regions(course))))


# --- building and running a mutant -------------------------------------

def passes(command, timeout=None):
    """Whether command exits 0 within timeout seconds, its output dropped;
    on a timeout its whole process group is killed."""
    with subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                          start_new_session=True) as process:
        try:
            return process.wait(timeout) == 0
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
            return False


def copy_sources(folder):
    """What building the suite needs, less volren.c."""
    os.makedirs(os.path.join(folder, "tests"))
    for name in ("Makefile", "volren.h"):
        shutil.copy(name, folder)
    for name in sorted(os.listdir("tests")):
        if name.endswith((".c", ".h")) or name == "deps.sh":
            if os.path.isfile(os.path.join("tests", name)):
                shutil.copy(os.path.join("tests", name), os.path.join(folder, "tests"))


def verdict(mutant, text, tests, work, sanitize):
    """stillborn, survived, or caught by the first of tests that fails:
    the mutant built as the suite (-O1, no OpenMP) in a folder of its own."""
    folder = tempfile.mkdtemp(prefix="m%d-" % mutant.line, dir=work)
    try:
        copy_sources(folder)
        regions.write(os.path.join(folder, "volren.c"), apply(text, mutant))
        build = ["make", "-s", "-C", folder, "OPT=-O1 -ffp-contract=off", "OPENMP=0",
                 "SANITIZE=" + ("1" if sanitize else ""), "tests/test_volren"]
        if not passes(build):
            return "stillborn"
        binary = os.path.join(folder, "tests", "test_volren")
        for test in tests:
            if not passes([binary, test], TEST_TIMEOUT_S):
                return "caught by " + test
        return "survived"
    finally:
        shutil.rmtree(folder, ignore_errors=True)


# --- the report --------------------------------------------------------

def sort_key(row):
    """mutants.txt's order: by region, then line, then the whole row."""
    return row[0], int(row[1]), "\t".join(row)


def table(rows):
    """Each region's counts and score (caught of those that compile), and
    the sum, in the order of the rows."""
    counts = {}
    for region, _, _, result, _ in rows:
        c = counts.setdefault(region, {"all": 0, "stillborn": 0, "caught": 0, "survived": 0})
        c["all"] += 1
        c[result if result in ("stillborn", "survived") else "caught"] += 1
    lines = ["%-14s %7s %9s %7s %8s %6s" % ("assignment", "mutants", "stillborn", "caught", "survived", "score")]
    total = {"all": 0, "stillborn": 0, "caught": 0, "survived": 0}
    for region, c in list(counts.items()) + [("all", total)]:
        live = c["caught"] + c["survived"]
        lines.append("%-14s %7d %9d %7d %8d %5.1f%%" % (region, c["all"], c["stillborn"], c["caught"], c["survived"],
                                                    100.0 * c["caught"] / live if live else 100))
        if region != "all":
            for k in total:
                total[k] += c[k]
    return lines


def survivors(rows):
    return ["%s %s: %s: %s" % (region, line, operator, text.lstrip(" \t") or "(line deleted)")
            for region, line, operator, result, text in rows if result == "survived"]


def one_level(level):
    """volren.c at one level (one kind of region)."""
    return regions.level(regions.read("volren.c"), level)


def run(args):
    course = assignments.load(".", hidden=False)
    names = args.names or all_regions(course)
    check_regions(course, names)
    text = one_level(args.level)
    mutants = generate(text, names)
    if args.list:
        for m in mutants:
            print(m.tsv())
        return 0
    later = args.level == "full" and not args.own
    print("== %d mutants of the %s level's regions (%s), %d at a time%s" % (
        len(mutants), args.level, " ".join(names), args.jobs,
        ", each judged by the tests of its assignment and the later ones" if later else ""), flush=True)
    work = tempfile.mkdtemp(prefix="volren-mutants-")
    try:
        with ThreadPoolExecutor(max(1, args.jobs)) as pool:
            verdicts = pool.map(lambda m: verdict(m, text, judges(course, m.region, later), work, args.sanitize),
                                mutants)
            rows = sorted(((m.region, str(m.line), m.operator, v, m.text) for m, v in zip(mutants, verdicts)),
                          key=sort_key)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    with open(RESULTS, "w", encoding="utf-8") as f:
        f.writelines("\t".join(row) + "\n" for row in rows)
    print("\n".join(table(rows)))
    print("== the survivors (volren.c at the %s level, line: operator: the line mutated)" % args.level)
    for line in survivors(rows):
        print(line)
    return 0


def add_commands(commands):
    p = commands.add_parser("mutants", help="wrong solutions the tests must catch (docs/assignments.md)",
                            description=__doc__.split("\n\n")[0])
    p.add_argument("--level", choices=("guided", "full"), default="guided",
                   help="volren.c at this level (default guided)")
    p.add_argument("--own", action="store_true",
                   help="at the full level, judge a mutant by its assignment's tests alone")
    p.add_argument("--jobs", type=int, default=2, help="mutants built and run at once (default 2)")
    p.add_argument("--sanitize", action="store_true",
                   help="the suite built with ASan and UBSan, which catch a memory error "
                        "whose value happens to be right")
    p.add_argument("--list", action="store_true",
                   help="only print the mutants, 'line<TAB>region<TAB>operator<TAB>mutated line', one a line")
    p.add_argument("names", nargs="*", metavar="NAME",
                   help="an assignment, path or majorant (default: all); results in mutants.txt")
    p.set_defaults(run=run)
