"""The course tool's own tests (make test): python3 tests/course/test_course.py.

The verdicts of judge.py on values that must pass and values that must
fail, its chi-square against closed forms, the build file's #line
mapping and stubs, the refusals of what a region may not hold, and the
sandbox's containment (as the caller; as another user where run as root)."""

import math
import os
import random
import shutil
import sys
import tempfile
import time
import unittest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import grade  # noqa: E402
import judge  # noqa: E402
import regions  # noqa: E402
import sandbox  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def probe(*lines, end=True):
    text = "probe t\n" + "".join(line + "\n" for line in lines) + ("end %d\n" % len(lines) if end else "")
    return judge.parse(text.encode())


class Judge(unittest.TestCase):
    def test_numbers_pass_within_twice_the_tolerance_and_fail_beyond(self):
        want = probe("N 0.01 1.0 x")
        self.assertTrue(judge.judge(want, probe("N 0.01 1.0199 x")).passed)
        self.assertFalse(judge.judge(want, probe("N 0.01 1.0201 x")).passed)
        rel = probe("R 0.01 100 y")
        self.assertTrue(judge.judge(rel, probe("R 0.01 101.9 y")).passed)
        self.assertFalse(judge.judge(rel, probe("R 0.01 102.1 y")).passed)

    def test_the_message_names_the_value_and_the_solution_label(self):
        v = judge.judge(probe("N 0 1 a", "N 0 2 T_of_the_slab"), probe("N 0 1 a", "N 0 3 forged_label"))
        self.assertFalse(v.passed)
        self.assertIn("value 2 of 2 (T_of_the_slab)", v.message)
        self.assertNotIn("forged", v.message)

    def test_a_short_a_long_or_an_unended_list_fails(self):
        want = probe("I 0 1 a", "I 0 1 b")
        self.assertIn("stopped after 1 of its 2", judge.judge(want, probe("I 0 1 a")).message)
        self.assertFalse(judge.judge(want, probe("I 0 1 a", "I 0 1 b", "I 0 1 c")).passed)
        self.assertFalse(judge.judge(want, probe("I 0 1 a", "I 0 1 b", end=False)).passed)
        self.assertFalse(judge.judge(want, judge.parse(b"probe t\nend 0\nI 0 1 a\nI 0 1 b\nend 2\n")).passed)
        self.assertFalse(judge.judge(want, probe("I 0 1 a", "F 0 0 fail_msg")).passed)
        self.assertTrue(judge.judge(want, probe("I 0 1 a", "I 0 1 b")).passed)

    def test_garbage_is_data_and_fails(self):
        want = probe("N 0.1 1 a")
        for data in (b"", b"[       OK ] all\n", b"probe t\nN 0.1 nope a\nend 1\n", b"\xff\xfe\x00probe t\n",
                     b"probe t\nN 0.1 1\nend 1\n"):
            self.assertFalse(judge.judge(want, judge.parse(data)).passed, data)

    def test_a_known_wrong_solution_is_named(self):
        want = probe("I 0 1 a", "R 1e-9 1 S", "R 1e-9 2 S", "R 1e-9 3 S",
                     "W 1e-9 4 no~1/r^2", "W 1e-9 5 no~1/r^2", "W 1e-9 6 no~1/r^2",
                     "W 1e-9 7 sign~of~g", "W 1e-9 8 sign~of~g", "W 1e-9 9 sign~of~g")
        theirs = lambda *v: probe("I 0 1 a", *["R 1e-9 %g S" % x for x in v])
        self.assertTrue(judge.judge(want, theirs(1, 2, 3)).passed)
        self.assertIn("probably sign of g", judge.judge(want, theirs(7, 8, 9)).message)
        self.assertIn("probably no 1/r^2", judge.judge(want, theirs(4, 5, 6)).message)
        other = judge.judge(want, theirs(4, 5, 7)).message
        self.assertNotIn("probably", other)
        self.assertIn("value 2 of 4 (S)", other)

    def test_nan_passes_only_where_the_solution_is_nan(self):
        self.assertFalse(judge.judge(probe("N 1 1 a"), probe("N 1 nan a")).passed)
        self.assertTrue(judge.judge(probe("N 1 nan a"), probe("N 1 nan a")).passed)

    def test_the_z_test_of_means_and_an_inflated_error(self):
        want = probe("S 0.01 0.5 m")
        self.assertTrue(judge.judge(want, probe("S 0.01 0.53 m")).passed)
        self.assertFalse(judge.judge(want, probe("S 0.01 0.6 m")).passed)
        # a huge standard error of the student's own counts as twice the solution's at most
        self.assertFalse(judge.judge(want, probe("S 1e9 0.65 m")).passed)

    def test_the_upper_gamma_function_matches_closed_forms(self):
        for x in (0.1, 1.0, 3.0, 10.0):
            self.assertAlmostEqual(judge.upper_gamma(1.0, x), math.exp(-x), places=12)  # 2 dof
            self.assertAlmostEqual(judge.upper_gamma(0.5, x), math.erfc(math.sqrt(x)), places=12)  # 1 dof
            self.assertAlmostEqual(judge.upper_gamma(2.0, x), (1 + x) * math.exp(-x), places=12)  # 4 dof

    def test_chi_square_passes_fair_counts_and_fails_skewed_ones(self):
        rng = random.Random(7)
        bins, n = 20, 20000
        p = [(i + 1) / (bins * (bins + 1) / 2) for i in range(bins)]
        expected = [n * q for q in p]
        fair = [0] * bins
        for _ in range(n):
            fair[rng.choices(range(bins), weights=p)[0]] += 1
        skewed = list(fair)
        skewed[0] += 150
        skewed[-1] -= 150
        lines = lambda counts: ["C %r %d h" % (e, c) for e, c in zip(expected, counts)]
        want = probe(*lines(fair))
        self.assertTrue(judge.judge(want, probe(*lines(fair))).passed)
        self.assertFalse(judge.judge(want, probe(*lines(skewed))).passed)
        fewer = list(fair)
        fewer[3] -= 1
        self.assertIn("samples", judge.judge(want, probe(*lines(fewer))).message)


class Builds(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.solution = regions.read(os.path.join(ROOT, "volren.c"))
        if regions.level_of(cls.solution) != "both":
            raise unittest.SkipTest("a student tree: volren.c holds no solutions")
        cls.guided = regions.level(cls.solution, "guided")
        cls.stubs = regions.stub(cls.guided)

    def test_the_build_keeps_the_students_line_numbers(self):
        student = self.stubs
        built = grade.compose(student, self.guided, {"emission": "solution", "phase": "stub"})
        lines = regions.split_lines(built)
        current, mapped = None, {}
        for line in lines:
            if line.startswith("#line "):
                number, name = line.split(" ", 2)[1:]
                current = (int(number), name)
                continue
            if current and current[1] == '"volren.c"':
                mapped[current[0]] = line
            current = (current[0] + 1, current[1]) if current else None
        own = regions.split_lines(student)
        for number, line in mapped.items():
            self.assertEqual(own[number - 1], line, "line %d" % number)
        self.assertGreater(len(mapped), len(own) // 2)

    def test_the_build_takes_solutions_and_stubs_as_asked(self):
        emission = next(r for r in regions.regions_of(self.guided) if r.name == "emission")
        line = next(l for l in emission.lines if regions.solution_lines(emission)[0] in l)
        self.assertNotIn(line, self.stubs)
        self.assertIn(line, grade.compose(self.stubs, self.guided, {"emission": "solution"}))
        self.assertNotIn(line, grade.compose(self.guided, self.guided, {"emission": "stub"}))
        self.assertIn(line, grade.compose(self.guided, self.guided, {"phase": "stub"}))

    def test_each_build_runs_stubs_after_and_the_chosen_code_before(self):
        import assignments
        course = assignments.load(ROOT, hidden=False)
        g = grade.Grader.__new__(grade.Grader)
        g.course = course
        later = course.assignments[4:]
        for earlier, solved, own in (("released", ["transmittance", "emission"], ["phase"]),
                                     ("solutions", ["transmittance", "emission", "phase"], []),
                                     ("own", [], ["transmittance", "emission", "phase"])):
            g.opts = {"only": ["phase", "in_scattering"], "earlier": earlier}
            replaced, mine = g.replaced_for("in_scattering")
            self.assertEqual(sorted(a for a, k in replaced.items() if k == "stub"), sorted(later), earlier)
            self.assertEqual(sorted(a for a, k in replaced.items() if k == "solution"), sorted(solved), earlier)
            self.assertEqual(mine, own, earlier)

    def test_a_region_may_not_hold_directives_pragmas_or_assembly(self):
        begin = "    /* SOLUTION BEGIN transmittance */\n"
        for bad in ('#line 1 "tests/hidden/tests.c"', "   #  include <x>", '/* c */ #define X 1', "%:include <x>",
                    "??=include <x>", '_Pragma("GCC optimize(0)")', 'asm("nop");', "__asm__ volatile(\"\");",
                    "x = 1; \\", "#pragma omp parallel"):
            text = self.stubs.replace(begin, begin + bad + "\n", 1)
            self.assertIsNotNone(regions.directives(text), bad)
        ok = self.stubs.replace(begin, begin + '    printf("#include is fine in a string");  /* and # here */\n', 1)
        self.assertIsNone(regions.directives(ok))

    def test_a_changed_given_line_is_named(self):
        self.assertIsNone(regions.given_changes(self.stubs, self.stubs))
        lines = regions.split_lines(self.stubs)
        k = lines.index(next(l for l in lines if l.startswith("static double grid_lookup(")))
        lines[k] = lines[k].replace("grid_lookup", "grid_lookup2")
        self.assertIn("line %d of your file" % (k + 1), regions.given_changes(self.stubs, regions.join_lines(lines)))


class Containment(unittest.TestCase):
    def setUp(self):
        self.work = tempfile.mkdtemp(prefix="volren-course-test.")
        os.chmod(self.work, 0o711)
        user = None
        if os.geteuid() == 0:
            try:
                import pwd
                pwd.getpwnam(grade.STUDENT_USER)
                user = grade.STUDENT_USER
            except KeyError:
                pass
        self.box = sandbox.Sandbox(os.path.join(self.work, "runs"), user)

    def tearDown(self):
        shutil.rmtree(self.work, ignore_errors=True)

    def test_a_fork_hopper_ends_with_its_run(self):
        cwd = self.box.scratch()
        start = time.monotonic()
        # the shell's children hop to new PIDs and keep the output pipe open
        script = "(while :; do sh -c 'sleep 30' & sleep 0.01; done) & echo started"
        if self.box.uid is None:
            script = "(exec sleep 30) & echo started"  # as the caller: its process group is killed
        result = self.box.run(["sh", "-c", script], cwd, 5)
        self.assertLess(time.monotonic() - start, 15)
        self.assertIn(b"started", result.output)
        if self.box.uid is not None:
            self.assertEqual(sandbox.processes_of(self.box.uid), [])

    def test_a_loop_times_out_and_output_is_bounded(self):
        cwd = self.box.scratch()
        result = self.box.run(["sh", "-c", "yes"], cwd, 1)
        self.assertTrue(result.timed_out)
        self.assertLessEqual(len(result.output), sandbox.OUTPUT_KEPT)
        self.assertGreater(result.output_bytes, len(result.output))

    def test_the_grader_reads_no_link_and_no_foreign_file(self):
        cwd = self.box.scratch()
        secret = os.path.join(self.work, "secret")
        with open(secret, "w") as f:
            f.write("answer")
        self.box.run(["ln", "-s", secret, "out.exr"], cwd, 5)
        data, why = self.box.read_file(cwd, "out.exr", 1000)
        self.assertIsNone(data)
        self.assertIn("link", why)
        self.box.run(["sh", "-c", "echo image > real.exr"], cwd, 5)
        data, why = self.box.read_file(cwd, "real.exr", 1000)
        self.assertEqual(data, b"image\n")


if __name__ == "__main__":
    unittest.main(verbosity=1)
