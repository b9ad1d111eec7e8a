"""The one reader of tests/assignments.txt (and of a lecturer's
tests/hidden/assignments.txt): the assignments in the course's order, each
one's tests and their points.

A line is ASSIGNMENT POINTS TEST [bonus]; a TEST named handin:NAME renders
scenes/handin/NAME.scene with the code graded and z-tests it against
tests/reference/handin/NAME.exr. Stage k of the course has assignments
1..k solved and the later ones stubs."""

import os
from dataclasses import dataclass

LIST = os.path.join("tests", "assignments.txt")
HIDDEN_LIST = os.path.join("tests", "hidden", "assignments.txt")


class CourseError(Exception):
    """A mistake in the course's files or in how the tool was called: one
    line that says what to fix."""


@dataclass(frozen=True)
class Test:
    assignment: str  # the assignment whose points it carries
    points: int
    name: str        # a cmocka test's name, or handin:NAME
    bonus: bool      # extra credit, beyond the lecture
    hidden: bool     # a lecturer's test, from tests/hidden/

    @property
    def handin(self):
        """The hand-in scene's name, or None for a test of the suite."""
        return self.name[len("handin:"):] if self.name.startswith("handin:") else None


class Course:
    def __init__(self, tests):
        self.tests = tests
        self.assignments = []
        for t in tests:
            if t.assignment not in self.assignments:
                self.assignments.append(t.assignment)

    def tests_of(self, assignment, handins=True):
        return [t for t in self.tests if t.assignment == assignment and (handins or not t.handin)]

    def number(self, assignment):
        """1 for the first assignment of the course."""
        return self.assignments.index(assignment) + 1

    def assignment_of(self, test_name):
        for t in self.tests:
            if t.name == test_name:
                return t.assignment
        return None

    def from_nth(self, n):
        """The assignments from the n-th on (1: all)."""
        return self.assignments[n - 1:]

    def check_names(self, names, what="assignment"):
        for a in names:
            if a not in self.assignments:
                raise CourseError("no %s '%s'; the assignments are: %s" % (what, a, " ".join(self.assignments)))


def parse(text, path, hidden=False):
    tests = []
    for number, line in enumerate(text.splitlines(), 1):
        words = line.split()
        if not words or words[0].startswith("#"):
            continue
        if len(words) not in (3, 4) or not words[1].isdigit() or (len(words) == 4 and words[3] != "bonus"):
            raise CourseError("%s:%d: expected 'ASSIGNMENT POINTS TEST [bonus]', not '%s'" % (path, number, line.strip()))
        tests.append(Test(words[0], int(words[1]), words[2], len(words) == 4, hidden))
    return tests


def load(root=".", hidden=True):
    """The course of the tree at root; its hidden tests too where hidden is
    true and tests/hidden/assignments.txt exists."""
    tests = []
    for path, is_hidden in ((LIST, False), (HIDDEN_LIST, True)):
        full = os.path.join(root, path)
        if is_hidden and (not hidden or not os.path.exists(full)):
            continue
        with open(full, encoding="utf-8") as f:
            tests += parse(f.read(), path, is_hidden)
    course = Course(tests)
    public = set(t.assignment for t in tests if not t.hidden)
    for t in tests:
        if t.hidden and t.assignment not in public:
            raise CourseError("%s: the hidden test %s names no assignment of %s" % (HIDDEN_LIST, t.name, LIST))
    return course


def run_list(args):
    course = load(".", hidden=not args.public)
    for a in course.assignments:
        if args.tests:
            for t in course.tests_of(a):
                print(a, t.points, t.name)
        else:
            print(a)
    return 0


def add_commands(subparsers):
    p = subparsers.add_parser("list", help="the assignments in the course's order (--tests: each one's tests and points)")
    p.add_argument("--tests", action="store_true", help="a line a test: ASSIGNMENT POINTS TEST")
    p.add_argument("--public", action="store_true", help="without the lecturer's hidden tests")
    p.set_defaults(run=run_list)
