"""volren's course tool: the student trees, the stage walk, the grader,
the Gradescope autograder, the hand-ins and the mutants, in one program
(docs/assignments.md). Python 3 and its standard library only.

    python3 tests/course COMMAND ...      (python3 tests/course --help)

Run it from the repository's root (make runs it there)."""

import argparse
import importlib
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from assignments import CourseError  # noqa: E402

# Each module adds its commands: add_commands(subparsers); each command's
# function is set as the parser's default "run" and gets the parsed args.
MODULES = ["assignments", "regions", "stages", "grade", "gradescope", "handin", "mutants"]


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python3 tests/course", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in MODULES:
        if os.path.exists(os.path.join(os.path.dirname(os.path.abspath(__file__)), name + ".py")):
            importlib.import_module(name).add_commands(commands)
    args = parser.parse_args(argv)
    if not getattr(args, "run", None):
        parser.print_help()
        return 2
    try:
        return args.run(args) or 0
    except CourseError as e:
        print("course: %s" % e, file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
