"""The regions of volren.c and the student tree (docs/assignments.md).

volren.c marks the code a student writes as regions, at two levels:

    /* SOLUTION BEGIN name */       guided level: a few lines
    ... the solution ...
    /* SOLUTION END */

    /* FULL BEGIN name */           full level: a whole function body, which
    ... the solution ...            may hold guided regions; at the guided
    /* FULL END */                  level these markers are dropped

A one-level file (level()) has SOLUTION markers alone; the full level's
regions read "SOLUTION BEGIN name full". What the student sees in a
region's place, a TODO and a stub, is in tests/regions/NAME.txt under the
name of the region's function ("== FUNCTION", or "== FUNCTION (full)").

Every function here but tree() takes and returns text (str): read files
with read() and write them with write(), which keep their bytes as they
are (no newline translation; undecodable bytes survive): a region taken
from one file into another keeps its bytes."""

import glob
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass, field

import assignments
from assignments import CourseError

REGIONS_DIR = os.path.join("tests", "regions")

# The lecturer's files, which stay out of the student tree (a path, or a
# folder and all below it; those missing are fine).
LECTURER_ONLY = ["tests/hidden", "tests/gradescope", "tests/course/hostile.py", "tests/course/gradescope.py",
                 "tests/course/handin.py", "tests/course/mutants.py"]

LEVELS = ("guided", "full")

BEGIN = re.compile(r"[ \t]*/\* SOLUTION BEGIN [a-z_]+")
END = re.compile(r"[ \t]*/\* SOLUTION END \*/")
FULL_BEGIN = re.compile(r"[ \t]*/\* FULL BEGIN [a-z_]+")
FULL_END = re.compile(r"[ \t]*/\* FULL END \*/")
COMMENT_END = re.compile(r"\*/[ \t]*$")
FUNCTION = re.compile(r"[a-z_][a-z0-9_]*\(")  # on a line at column 0: the function it defines

# The #line directives' file name: these characters, each other byte "_".
LINE_NAME_CHARS = set(b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789._ ()-")

RESTORE = "only the code between SOLUTION BEGIN and SOLUTION END is yours to change; restore the rest"
REFUSED = "which a region may not hold (the grader refuses it): remove it"


# ---- text, lines and fields, as awk reads them

def read(path):
    """A file's text, its bytes kept (see the module's comment)."""
    with open(path, encoding="utf-8", errors="surrogateescape", newline="") as f:
        return f.read()


def write(path, text):
    with open(path, "w", encoding="utf-8", errors="surrogateescape", newline="") as f:
        f.write(text)


def split_lines(text):
    """The lines of text without their newlines, as awk's records: a last
    line without a newline is a line; "\\r" stays part of its line."""
    lines = text.split("\n")
    if lines[-1] == "":
        lines.pop()
    return lines


def join_lines(lines):
    """The text of lines, each ended by a newline (as awk prints them)."""
    return "".join(line + "\n" for line in lines)


def fields(line):
    """awk's fields of a line: split at runs of blanks, the ends trimmed."""
    return re.split(r"[ \t\n]+", line.strip(" \t\n"))


def nth_field(line, n):
    """awk's $n (1-based), "" past the last field."""
    words = fields(line)
    return words[n - 1] if n - 1 < len(words) else ""


def selector(names):
    """Whether a region is selected: every one where names is None or
    empty, else those named."""
    chosen = set(names or ())
    return lambda name: not chosen or name in chosen


def function_of(line, current):
    """The function a line at column 0 begins (as `name(`), else current."""
    if line[:1].isascii() and line[:1].islower():
        m = FUNCTION.search(line)
        if m:
            return m.group()[:-1]
    return current


def printable(text, width=60):
    """text for a message: printable ASCII only, at most width characters."""
    text = "".join(c if " " <= c <= "~" else "?" for c in text.strip())
    return text if len(text) <= width else text[:width - 3] + "..."


# ---- levels

def level_of(text):
    """both (volren.c, with FULL markers), full or guided."""
    if re.search(r"FULL BEGIN [a-z_]", text):
        return "both"
    if re.search(r"SOLUTION BEGIN [a-z_]* full", text):
        return "full"
    return "guided"


def skip_comment(lines, i):
    """The index of the line that ends the comment begun on line i."""
    start = i
    while not COMMENT_END.search(lines[i]):
        i += 1
        if i == len(lines):
            raise CourseError("the marker comment of line %d never ends" % (start + 1))
    return i


def level(text, lvl):
    """text (both kinds of markers) as a file of one level, whose regions do
    not nest. guided: the FULL markers go. full: each FULL region becomes a
    region "NAME full", and the guided markers inside it go."""
    if lvl not in LEVELS:
        raise CourseError("the level is guided or full, not '%s'" % lvl)
    lines, out, full, i = split_lines(text), [], False, 0
    while i < len(lines):
        line = lines[i]
        if FULL_BEGIN.match(line):
            if lvl == "guided":
                i = skip_comment(lines, i)
            else:
                name = nth_field(line, 4)
                out.append(re.sub(r"FULL BEGIN [a-z_]+", lambda m: "SOLUTION BEGIN " + name + " full", line, count=1))
                full = True
        elif FULL_END.match(line):
            if lvl == "full":
                out.append(line.replace("FULL END", "SOLUTION END", 1))
                full = False
        elif full and BEGIN.match(line):
            i = skip_comment(lines, i)
        elif not (full and END.match(line)):
            out.append(line)
        i += 1
    return join_lines(out)


# ---- stubs

def region_text(regions_dir, name, key, indent, cache):
    """The TODO (one comment, not yet closed) and the stub's lines of the
    region NAME in the function KEY, from regions_dir/NAME.txt."""
    path = os.path.join(regions_dir, name + ".txt")
    if path not in cache:
        try:
            cache[path] = split_lines(read(path))
        except OSError:
            raise CourseError("cannot read " + path)
    found, todo, code = False, "", []
    for line in cache[path]:
        if line.startswith("== "):
            if found:
                break
            found = line[3:] == key
            continue
        if not found:
            continue
        line = line.lstrip(" \t")
        if line.startswith("STUB:"):
            code.append(indent + re.sub(r"^STUB:[ \t]*", "", line))
        elif line != "":
            todo += (indent + "/* " if todo == "" else "\n" + indent + "   ") + line
    if not found:
        raise CourseError('no text for the region %s in %s: add "== %s" to %s' % (name, key, key, path))
    return todo, code


def stub(text, names=None, regions_dir=REGIONS_DIR):
    """In a one-level file, each selected region (all where names is None or
    empty) in the student's form:
        /* SOLUTION BEGIN name */  /* TODO ... */  stub lines  /* SOLUTION END */"""
    selected, out, cache = selector(names), [], {}
    function, inside, name = "", False, ""
    for line in split_lines(text):
        function = function_of(line, function)
        if not inside and BEGIN.match(line):
            indent = re.match(r"[ \t]*", line).group()
            name, full = nth_field(line, 4), " full" if nth_field(line, 5) == "full" else ""
            if not selected(name):
                out.append(line)
                continue
            todo, code = region_text(regions_dir, name, function + (" (full)" if full else ""), indent, cache)
            out += [indent + "/* SOLUTION BEGIN " + name + full + " */", todo + " */"] + code
            inside = True
        elif not inside:
            out.append(line)
        elif END.match(line):
            out.append(line)
            inside = False
    if inside:
        raise CourseError("unterminated SOLUTION region " + name)
    return join_lines(out)


# ---- taking regions from one file into another

@dataclass
class Taken:
    """A region of the file regions are taken from: its lines, markers too."""
    lines: list = field(default_factory=list)
    begin: int = 0  # the line of its BEGIN marker
    end: int = 0    # the line of its END marker (0: none)


def same_level(target, source):
    """target and source at one level: volren.c on either side is first
    taken to the other's level (both: guided)."""
    lt, ls = level_of(target), level_of(source)
    if lt == "both" and ls == "both":
        return level(target, "guided"), level(source, "guided")
    if lt == "both":
        return level(target, ls), source
    if ls == "both":
        return target, level(source, lt)
    return target, source


def safe_name(name):
    """name for a #line directive: each byte but letters, digits and
    ._ ()- made "_"."""
    return "".join(chr(b) if b in LINE_NAME_CHARS else "_" for b in os.fsencode(name))


def line_name(path):
    """The name #line directives give for the file path: its base name, safe."""
    return safe_name(os.path.basename(path))


def taken_regions(source):
    """Each region of source by (name, its number among those of that name)."""
    regions, count, key = {}, {}, None
    for number, line in enumerate(split_lines(source), 1):
        if BEGIN.match(line):
            name = nth_field(line, 4)
            count[name] = count.get(name, 0) + 1
            key = (name, count[name])
            regions[key] = Taken(begin=number)
        if key:
            regions[key].lines.append(line)
        if END.match(line):
            if key:
                regions[key].end = number
            key = None
    return regions


def reinsert(target, source, names=None, line_file=None):
    """target with each region (of names; all where None or empty) replaced
    by the region of the same name and order in source, markers and all.
    With line_file, #line directives before and after each region taken name
    line_file and source's lines, so that the compiler's messages point at
    the student's file (whose code outside its regions is the given code)."""
    target, source = same_level(target, source)
    regions, selected = taken_regions(source), selector(names)
    name_in_lines = safe_name(line_file or "")
    out, seen, inside, key = [], {}, False, None
    for line in split_lines(target):
        if not inside and BEGIN.match(line):
            name = nth_field(line, 4)
            seen[name] = seen.get(name, 0) + 1
            key = (name, seen[name])
            if not selected(name):
                out.append(line)
                continue
            if key not in regions:
                raise CourseError("no region %s#%d to take (are both files of one level?)" % key)
            if name_in_lines:
                out.append('#line %d "%s"' % (regions[key].begin, name_in_lines))
            out += regions[key].lines
            inside = True
        elif inside:
            if END.match(line):
                inside = False
                if name_in_lines:
                    out.append('#line %d "%s"' % (regions[key].end + 1, name_in_lines))
        else:
            out.append(line)
    return join_lines(out)


# ---- what a student's file may be

def begun_regions(text):
    """Each region's name, by its BEGIN markers."""
    return [nth_field(line, 4) for line in split_lines(text) if BEGIN.match(line)]


def markers(target, source, names):
    """None where source's regions can be taken into target: each region
    begun is ended before the next begins, and source has as many regions
    of each assignment of names as target at source's level (no count is
    checked where names is empty). Otherwise one line, naming the line of
    source and what to restore."""
    lvl = level_of(source)
    want = {}
    for name in begun_regions(level(target, "guided" if lvl == "both" else lvl)):
        want[name] = want.get(name, 0) + 1
    have, open_name, open_line = {}, None, 0
    for number, line in enumerate(split_lines(source), 1):
        if BEGIN.match(line):
            name = nth_field(line, 4)
            if open_name is not None:
                return ("line %d begins a region %s inside the region %s of line %d: restore the /* SOLUTION END */ line of %s"
                        % (number, name, open_name, open_line, open_name))
            open_name, open_line = name, number
            have[name] = have.get(name, 0) + 1
        elif END.match(line):
            if open_name is None:
                return ("line %d: a /* SOLUTION END */ with no SOLUTION BEGIN before it: restore the region's /* SOLUTION BEGIN ... */ line"
                        % number)
            open_name = None
    if open_name is not None:
        return "the region %s of line %d has no /* SOLUTION END */ line: restore it after your code" % (open_name, open_line)
    for name in want:
        if name in (names or ()) and have.get(name, 0) != want[name]:
            return ("the file has %d region(s) of %s where the handed-out volren.c has %d: restore the marker lines"
                    " /* SOLUTION BEGIN %s ... */ and /* SOLUTION END */ as they were handed out"
                    % (have.get(name, 0), name, want[name], name))
    return None


def blank_comments(lines, strings=False):
    """lines with their comments made blanks (and the insides of their
    string and character literals, where strings is true), as the compiler
    sees them: a comment may span lines, a literal may not."""
    out, in_comment = [], False
    for line in lines:
        chars, i, quote = list(line), 0, None
        while i < len(line):
            if in_comment:
                if line.startswith("*/", i):
                    chars[i:i + 2] = "  "
                    in_comment = False
                    i += 2
                    continue
                chars[i] = " "
            elif quote:
                if line[i] == "\\" and i + 1 < len(line):
                    if strings:
                        chars[i:i + 2] = "  "
                    i += 2
                    continue
                if line[i] == quote:
                    quote = None
                elif strings:
                    chars[i] = " "
            elif line.startswith("/*", i):
                chars[i:i + 2] = "  "
                in_comment = True
                i += 2
                continue
            elif line.startswith("//", i):
                chars[i:] = " " * (len(line) - i)
                break
            elif line[i] in "\"'":
                quote = line[i]
            i += 1
        out.append("".join(chars))
    return out


PREPROCESSOR = re.compile(r"[ \t\f\v]*(#|%:|\?\?=)[ \t\f\v]*([A-Za-z0-9_]{0,24})")
TRIGRAPH = re.compile(r"\?\?[=/'()!<>-]")
ASM = re.compile(r"(?<![A-Za-z0-9_$])(asm|__asm|__asm__)(?![A-Za-z0-9_$])")
MARKER_ONLY = re.compile(r"[ \t]*/\* SOLUTION (BEGIN [a-z_]+( full)?|END) \*/[ \t]*")


def refusal(line, code, view):
    """Why one line of a region may not be compiled, or None. line is the
    line as written, code with its comments blank, view with its literals
    blank too."""
    if (BEGIN.match(line) or END.match(line)) and not MARKER_ONLY.fullmatch(line):
        return "a marker line holds more than its marker, %s (what follows the marker)" % REFUSED
    m = PREPROCESSOR.match(code)
    if m:
        return "'%s%s' is a preprocessor line, %s" % (m.group(1), m.group(2), REFUSED)
    m = TRIGRAPH.search(line)
    if m:
        return "'%s' is a trigraph, %s" % (m.group(), REFUSED)
    if "%:" in view:
        return "'%%:' is a digraph of '#', %s" % REFUSED
    if "_Pragma" in view:
        return "'_Pragma' makes a pragma, %s" % REFUSED
    m = ASM.search(view)
    if m:
        return "'%s' is inline assembly, %s" % (m.group(), REFUSED)
    if line.rstrip(" \t\f\v\r").endswith("\\"):
        return "a backslash at the end of a line joins it to the next (a line splice), %s" % REFUSED
    return None


def directives(source):
    """None, or one line naming the first line of a region of the student's
    one-level file (its marker lines too) that holds what could change the
    code around it or the build: a preprocessor line (also after a comment,
    or spelt %: or ??=), a trigraph, the digraph %:, _Pragma, asm, a line
    splice, or text after a marker. The student's text is never shown, only
    the keyword at fault, printable ASCII."""
    segments, current = [], None
    for number, line in enumerate(split_lines(source), 1):
        if BEGIN.match(line):
            current = []
            segments.append(current)
        if current is not None:
            current.append((number, line))
        if END.match(line):
            current = None
    for region in segments:
        message = region_refusal(region)
        if message:
            return message
    return None


def region_refusal(region):
    """The first refusal of a region's numbered lines, as a message."""
    texts = [line for _, line in region]
    for (number, line), code, view in zip(region, blank_comments(texts), blank_comments(texts, strings=True)):
        why = refusal(line, code, view)
        if why:
            return "line %d of your file: %s" % (number, why)
    return None


def outside_lines(text):
    """The numbered lines of text outside its regions, their markers too."""
    out, inside = [], False
    for number, line in enumerate(split_lines(text), 1):
        if BEGIN.match(line):
            inside = True
        elif END.match(line):
            inside = False
        elif inside:
            continue
        out.append((number, line))
    return out


def shown(line):
    return "a blank line" if not line.strip() else "'%s'" % printable(line)


def given_changes(handed_out, submitted):
    """None where submitted (a student's file) has the code outside its
    regions, marker lines too, as handed_out (the student tree's volren.c,
    at the same level) has it; else one line naming the first line of
    submitted that differs, or was added, or where one was removed."""
    given, theirs = outside_lines(handed_out), outside_lines(submitted)
    a, b = [line for _, line in given], [line for _, line in theirs]
    i = next((i for i in range(min(len(a), len(b))) if a[i] != b[i]), min(len(a), len(b)))
    if i == len(a) == len(b):
        return None
    if i == len(b):
        end = len(split_lines(submitted))
        return "your file ends at line %d, where the handed-out volren.c goes on (with %s): %s" % (end, shown(a[i]), RESTORE)
    number = theirs[i][0]
    if i == len(a):
        return "line %d of your file is not in the handed-out volren.c, which ends before it: %s" % (number, RESTORE)
    if b[i] == a[i] + "\r":
        return ("line %d of your file ends in a carriage return (Windows line ends): save it with Unix line ends (LF), "
                "as it was handed out" % number)
    k = 3
    if a[i + 1:i + 1 + k] == b[i + 1:i + 1 + k]:
        return "line %d of your file differs from the handed-out volren.c (handed out: %s): %s" % (number, shown(a[i]), RESTORE)
    if b[i + 1:i + 1 + k] == a[i:i + k]:
        return "line %d of your file is not in the handed-out volren.c: %s" % (number, RESTORE)
    if a[i + 1:i + 1 + k] == b[i:i + k]:
        return ("line %d of your file should be the handed-out %s, which your file lacks: %s"
                % (number, shown(a[i]), RESTORE))
    return "line %d of your file differs from the handed-out volren.c (handed out: %s): %s" % (number, shown(a[i]), RESTORE)


# ---- the regions, parsed

@dataclass
class Region:
    name: str
    full: bool       # the full level's region of a whole function body
    function: str    # the function it is in
    begin: int       # the line of its BEGIN marker, from 1
    end: int         # the line of its END marker
    lines: list      # the lines between the markers

    @property
    def label(self):
        return self.name + (" full" if self.full else "")


def regions_of(text):
    """The regions of text, in the order they begin: of a one-level file,
    or of volren.c (its FULL regions, full, and the guided ones inside)."""
    lines, found, open_regions, function = split_lines(text), [], [], ""
    for number, line in enumerate(lines, 1):
        function = function_of(line, function)
        kind = "full" if FULL_BEGIN.match(line) or FULL_END.match(line) else "solution"
        if BEGIN.match(line) or FULL_BEGIN.match(line):
            region = Region(nth_field(line, 4), kind == "full" or nth_field(line, 5) == "full", function, number, 0, [])
            open_regions.append((kind, region))
            found.append(region)
        elif END.match(line) or FULL_END.match(line):
            if not open_regions or open_regions[-1][0] != kind:
                raise CourseError("line %d ends no region begun before it" % number)
            region = open_regions.pop()[1]
            region.end = number
            region.lines = lines[region.begin:number - 1]
    if open_regions:
        region = open_regions[-1][1]
        raise CourseError("the region %s of line %d has no END line" % (region.name, region.begin))
    return found


# ---- the solution outside its place

TRIVIAL = re.compile(r"[{}();\s]*(else)?[{}();\s]*")
JUMP = re.compile(r"(break|continue|return)\b")


# A loop's or a branch's head alone, such as "for (a = 0; a < 3; a++) {":
# the shape of code, which the given code shares, not its formula.
HEADER = re.compile(r"(\}\s*)?(for|if|while|switch|else)\b[^;{}]*(;[^;{}]*;[^;{}]*)?\{")


# A local named for a field, such as "const vr_medium *med = m->medium[k];".
ACCESS = re.compile(r"(const\s+)?\w+\s*\*?\s*\w+\s*=\s*[\w.]+(->\w+|\.\w+|\[\w+\])*;")


def solution_lines(region):
    """The lines of a region that give its solution away: stripped, with
    their comments gone; not blank, not a brace, not a short jump, and of
    16 characters at least."""
    out = []
    for code in blank_comments(region.lines):
        code = code.strip()
        if (len(code) < 16 or TRIVIAL.fullmatch(code) or (JUMP.match(code) and len(code) < 20) or HEADER.fullmatch(code)
                or ACCESS.fullmatch(code)):
            continue
        if code not in out:
            out.append(code)
    return out


def text_files(tree_dir):
    """The tree's text files (no NUL byte) as (relative path, text), sorted."""
    for folder, dirs, files in os.walk(tree_dir):
        dirs.sort()
        for name in sorted(files):
            path = os.path.join(folder, name)
            if os.path.islink(path) or not os.path.isfile(path):
                continue
            with open(path, "rb") as f:
                data = f.read()
            if b"\0" not in data:
                yield os.path.relpath(path, tree_dir).replace(os.sep, "/"), data.decode("utf-8", "replace")


def own_places(rel, text, name):
    """The line numbers of the file rel where the region name belongs: its
    places in the student's volren.c, all of its text in tests/regions/."""
    if rel == "tests/regions/%s.txt" % name:
        return None  # the whole file
    if rel != "volren.c":
        return set()
    places = set()
    for region in regions_of(text):
        if region.name == name:
            places.update(range(region.begin, region.end + 1))
    return places


def leaks(tree_dir, solution_text, lvl=None):
    """Where the student tree at tree_dir shows a line of a region's
    solution (of volren.c, solution_text, at the tree's level) outside that
    region's place: as "FILE:LINE holds a line of the solution of REGION:
    ..." messages, in the order of the files and their lines."""
    student = read(os.path.join(tree_dir, "volren.c"))
    lvl = lvl or level_of(student)
    if lvl == "both":
        raise CourseError("%s/volren.c holds the solution: not a student tree" % tree_dir)
    wanted = [(r, solution_lines(r)) for r in regions_of(level(solution_text, lvl))]
    found = []
    for rel, text in text_files(tree_dir):
        lines, places = None, {}
        for region, needles in wanted:
            for needle in needles:
                if needle not in text:
                    continue
                if region.name not in places:
                    places[region.name] = own_places(rel, text, region.name)
                lines = lines or text.split("\n")
                place = places[region.name]
                for number, line in enumerate(lines, 1):
                    if needle in line and place is not None and number not in place:
                        found.append((rel, number, region.label, needle))
    found = sorted(set(found), key=lambda f: (f[0], f[1], f[2]))
    merged, last = [], None
    for rel, number, label, needle in found:
        if (rel, number, label) != last:
            merged.append("%s:%d holds a line of the solution of %s: %s" % (rel, number, label, printable(needle, 72)))
        last = (rel, number, label)
    return merged


# ---- the student tree

def lecturer_only(path):
    return any(path == p or path.startswith(p + "/") for p in LECTURER_ONLY)


def tracked_files(root):
    """The files git tracks in root, less the lecturer's."""
    listing = subprocess.run(["git", "ls-files", "-z", "--", "."], cwd=root, check=True, stdout=subprocess.PIPE).stdout
    return [p for p in os.fsdecode(listing).split("\0") if p and not lecturer_only(p)]


def copy_files(root, out_dir, paths):
    """paths of root into out_dir: links as links, modes and times kept."""
    for path in paths:
        src, dst = os.path.join(root, path), os.path.join(out_dir, path)
        if not os.path.lexists(src):
            print("course: %s is tracked but missing: the tree goes without it" % path, file=sys.stderr)
            continue
        os.makedirs(os.path.dirname(dst), exist_ok=True)
        if os.path.islink(src):
            os.symlink(os.readlink(src), dst)
        elif os.path.isdir(src):
            shutil.copytree(src, dst, symlinks=True)
        else:
            shutil.copy2(src, dst)


def banner(lvl, order):
    """The student tree's README opening: what is theirs and how to check it."""
    return (
        "> **A student tree** (%s level), made by `make assignment`: the regions\n"
        "> `SOLUTION BEGIN` ... `SOLUTION END` of `volren.c` are yours to write, in\n"
        "> this order: %s.\n"
        "> Start with docs/assignments.md: what to write, which tests check it,\n"
        "> what to hand in, and a page for each assignment of the lecture.\n>\n"
        "> While you work: `make check` runs the suite, `make check A=NAME` one\n"
        "> assignment's tests, and `make grade` scores the tests and hand-ins\n"
        "> locally. To check a hand-in image: `./volren -o NAME.exr scenes/handin/NAME.scene`,\n"
        "> then `./volren diff --z NAME.exr tests/reference/handin/NAME.exr`\n"
        "> (docs/assignments.md, \"Hand-ins\").\n\n") % (lvl, ", ".join(order))


def drop_lecturer_sections(text):
    """text without its lines from <!-- lecturer --> to <!-- /lecturer -->."""
    out, skip = [], False
    for line in split_lines(text):
        if line == "<!-- lecturer -->":
            skip = True
        if not skip:
            out.append(line)
        if line == "<!-- /lecturer -->":
            skip = False
    return join_lines(out)


def student_docs(out_dir):
    """The README and the docs of the tree at out_dir without the
    lecturer's sections."""
    paths = [os.path.join(out_dir, "README.md")]
    paths += sorted(glob.glob(os.path.join(out_dir, "docs", "*.md"))) + sorted(glob.glob(os.path.join(out_dir, "docs", "*", "*.md")))
    for path in paths:
        text = read(path)
        if "<!-- lecturer -->" in split_lines(text):
            write(path, drop_lecturer_sections(text))


def check_out_dir(root, out_dir):
    """Refuses an out_dir that would remove the repository."""
    r, o = os.path.realpath(root), os.path.realpath(out_dir)
    if r == o or r.startswith(o.rstrip(os.sep) + os.sep):
        raise CourseError("%s holds the repository: the student tree goes elsewhere" % out_dir)


def tree(root, out_dir, lvl, names=None, allow_leaks=True):
    """The student tree at out_dir (made anew): the files git tracks in root
    but the lecturer's (LECTURER_ONLY), volren.c at lvl with the regions of
    names (all assignments where None or empty) stubbed, the README's
    banner, the docs without their lecturer's sections and with their
    links to volren.c's lines made right. Its leaks() are warnings where
    allow_leaks, else a CourseError."""
    if lvl not in LEVELS:
        raise CourseError("the level is guided or full, not '%s'" % lvl)
    names = list(names or assignments.load(root, hidden=False).assignments)
    check_out_dir(root, out_dir)
    solution = read(os.path.join(root, "volren.c"))
    if level_of(solution) != "both":
        raise CourseError("this is a student tree (volren.c holds no solutions): student trees are made from the"
                          " lecturer's tree")
    if os.path.lexists(out_dir):
        shutil.rmtree(out_dir) if os.path.isdir(out_dir) and not os.path.islink(out_dir) else os.remove(out_dir)
    os.makedirs(out_dir)
    copy_files(root, out_dir, tracked_files(root))
    student = stub(level(solution, lvl), names, os.path.join(root, REGIONS_DIR))
    write(os.path.join(out_dir, "volren.c"), student)
    order = [a for a in names if re.search(r"SOLUTION BEGIN %s\b" % re.escape(a), student, re.ASCII)]
    write(os.path.join(out_dir, "README.md"), banner(lvl, order) + read(os.path.join(root, "README.md")))
    student_docs(out_dir)
    if os.path.exists(os.path.join(out_dir, "tests", "doc-links.sh")):
        fixed = subprocess.run(["bash", "tests/doc-links.sh", "--fix"], cwd=out_dir, stdout=subprocess.DEVNULL)
        if fixed.returncode:
            raise CourseError("tests/doc-links.sh --fix failed in %s" % out_dir)
    found = leaks(out_dir, solution, lvl)
    if found and not allow_leaks:
        raise CourseError("the student tree %s shows the solution, %d time(s):\n  %s" % (out_dir, len(found), "\n  ".join(found)))
    for message in found:
        print("course: warning: %s" % message, file=sys.stderr)
    return order


# ---- the commands

def run_tree(args):
    course = assignments.load(".", hidden=False)
    if args.from_n is not None and args.names:
        raise CourseError("tree: --from N or NAME..., not both")
    if args.from_n is not None:
        if not 1 <= args.from_n <= len(course.assignments):
            raise CourseError("tree: --from N is 1 to %d" % len(course.assignments))
        names = course.from_nth(args.from_n)
    else:
        course.check_names(args.names)
        names = args.names or course.assignments
    tree(".", args.dir, args.level, names, allow_leaks=not args.refuse_leaks)
    print("wrote the student tree %s (%s level), with stubs for: %s" % (args.dir, args.level, " ".join(names)))


def run_reinsert(args):
    source = read(args.source)
    out = reinsert(read(args.target), source, args.only, line_name(args.source) if args.lines else None)
    write(args.out, out)


def run_markers(args):
    message = markers(read(args.target), read(args.source), args.names)
    if message:
        print(message)
        return 1
    return 0


def run_level(args):
    write(args.out, level(read(args.input), args.level))


def run_stub(args):
    write(args.out, stub(read(args.input), args.names))


def run_leaks(args):
    found = leaks(args.dir, read("volren.c"))
    for message in found:
        print(message)
    return 1 if found else 0


def add_commands(subparsers):
    p = subparsers.add_parser("tree", help="the student tree: the repository with assignments as stubs")
    p.add_argument("dir")
    p.add_argument("--level", choices=LEVELS, default="guided")
    p.add_argument("--from", dest="from_n", type=int, metavar="N", help="stubs for the assignments from the N-th on")
    p.add_argument("--refuse-leaks", action="store_true", help="fail where the tree shows a line of a solution")
    p.add_argument("names", nargs="*", metavar="NAME", help="stubs for these assignments (default: all)")
    p.set_defaults(run=run_tree)

    p = subparsers.add_parser("reinsert", help="TARGET with its regions taken from SOURCE")
    p.add_argument("target")
    p.add_argument("source")
    p.add_argument("out")
    p.add_argument("--lines", action="store_true", help="#line directives naming SOURCE's lines")
    p.add_argument("--only", nargs="+", metavar="NAME", help="only the regions of these assignments")
    p.set_defaults(run=run_reinsert)

    p = subparsers.add_parser("markers", help="whether SOURCE's regions can be taken into TARGET")
    p.add_argument("target")
    p.add_argument("source")
    p.add_argument("names", nargs="*", metavar="NAME")
    p.set_defaults(run=run_markers)

    p = subparsers.add_parser("level", help="volren.c at one level")
    p.add_argument("level", choices=LEVELS)
    p.add_argument("input")
    p.add_argument("out")
    p.set_defaults(run=run_level)

    p = subparsers.add_parser("stub", help="the regions of a one-level file as stubs")
    p.add_argument("input")
    p.add_argument("out")
    p.add_argument("names", nargs="*", metavar="NAME")
    p.set_defaults(run=run_stub)

    p = subparsers.add_parser("leaks", help="where a student tree shows a line of the solution")
    p.add_argument("dir")
    p.set_defaults(run=run_leaks)
