/* tests/probe.h - the suite's tests as the grader runs them (docs/assignments.md,
   "Grading"). Built with -DVR_PROBE, tests/test_volren.c includes this header in
   place of cmocka's, and each assertion, rather than judging, writes the
   value it was given to the grader:

       assert_near(actual, expected, tol)   writes actual and tol
       assert_rgb_near(actual, expected, tol)   the three channels
       assert_true(c), assert_int_equal(a, e), ...   c, a
       fail_msg(...)                        that the test failed, and ends it

   The expected values are never computed. The grader runs the same test,
   with the same drawn inputs, in a build of the lecturer's solution, and
   compares the two lists of values in a process of its own: the code under
   test computes, the grader judges (tests/course/grade.py).

   The inputs are drawn per run: `probe NAME SEED` seeds drawn(), and
   scene_of() scales each medium's coefficients and each light by factors
   drawn near 1, so that a printed constant is no answer.

   The values go to file descriptor 3 where the grader opened it, and to
   stdout otherwise, a line each:
       probe NAME             the test begins
       N TOL VALUE LABEL      a number: |yours - solution's| <= 2 TOL passes
       R TOL VALUE LABEL      a number: ... <= 2 TOL max(1, |solution's|)
       I 0 VALUE LABEL        an integer or a truth value: equal passes
       S SE VALUE LABEL       a mean of SE standard error: a z-test passes
       C EXPECTED COUNT LABEL a histogram's bin: a chi-square test passes
       W TOL VALUE MISTAKE    what a known wrong solution computes for the
                              value before it (a channel a line): where
                              yours is that, the grader names the mistake
       F 0 0 LABEL            fail_msg(): the test failed here
       end COUNT              the test ran to its end, COUNT values */
#ifndef VR_PROBE_H
#define VR_PROBE_H

#include <setjmp.h>
#include <stdarg.h>

struct CMUnitTest {
    const char *name;
    void (*test_func)(void **state);
    int (*setup_func)(void **state);
    int (*teardown_func)(void **state);
    void *initial_state;
};
#define cmocka_unit_test(f) {#f, f, NULL, NULL, NULL}

static FILE   *probe_out;    /* where the values go */
static long    probe_count;  /* values written */
static jmp_buf probe_abort;  /* fail_msg() ends the test here */
static uint64_t probe_state; /* drawn()'s stream */
static int     probe_on;     /* a test is being probed */

/* The label is the test's own expression, as the solution's build wrote it:
   spaces made '~' and control bytes '?', so that a line stays one line of
   four words. */
static void probe_line(char kind, double tol, double value, const char *label)
{
    char text[120];
    size_t i, n = label ? strlen(label) : 0;
    if (n > sizeof text - 1) n = sizeof text - 1;
    memcpy(text, label ? label : "", n);
    text[n] = '\0';
    for (i = 0; text[i]; i++)
        if (text[i] == ' ') text[i] = '~';
        else if ((unsigned char)text[i] < ' ' || (unsigned char)text[i] >= 127) text[i] = '?';
    fprintf(probe_out, "%c %.17g %.17g %s\n", kind, tol, value, text[0] ? text : "-");
    fflush(probe_out);
    probe_count++;
}

/* A number drawn in [lo, hi) from the run's seed, the same sequence in the
   student's build and in the solution's (splitmix64). Outside the grader's
   runs, the middle of the range. */
static double drawn(double lo, double hi)
{
    uint64_t z;
    if (!probe_on) return 0.5 * (lo + hi);
    z = (probe_state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    z ^= z >> 31;
    return lo + (hi - lo) * ((double)(z >> 11) / 9007199254740992.0);
}

static void probe_rgb(double tol, vr_vec3 v, const char *label)
{
    probe_line('R', tol, v.x, label);
    probe_line('R', tol, v.y, label);
    probe_line('R', tol, v.z, label);
}

static void probe_fail(const char *format, ...)
{
    (void)format;
    probe_line('F', 0, 0, "fail_msg");
    longjmp(probe_abort, 1);
}

#define PROBE_NUMBER(x) ((double)(x))
#define assert_near(actual, expected, tol) probe_line('N', (tol), PROBE_NUMBER(actual), #actual)
#define assert_rgb_near(actual, expected, tol) probe_rgb((tol), (actual), #actual)
#define assert_float_equal(a, b, eps) probe_line('N', (eps), PROBE_NUMBER(a), #a)
#define assert_true(c) probe_line('I', 0, (c) ? 1 : 0, #c)
#define assert_false(c) probe_line('I', 0, (c) ? 0 : 1, #c)
#define assert_int_equal(a, b) probe_line('I', 0, (double)(long long)(a), #a)
#define assert_in_range(v, lo, hi) probe_line('I', 0, (double)(long long)(v), #v)
#define assert_string_equal(a, b) probe_line('I', 0, strcmp((a), (b)) == 0, #a)
#define assert_memory_equal(a, b, n) probe_line('I', 0, memcmp((a), (b), (n)) == 0, #a)
#define assert_non_null(p) do { if (!(p)) probe_fail(#p); probe_line('I', 0, 1, #p); } while (0)
#define assert_null(p) probe_line('I', 0, (p) == NULL, #p)
#define fail_msg probe_fail
#define fail() probe_fail("fail")
#define skip() probe_fail("skip")
/* a value the grader compares, at inputs it draws (graded_value in test_volren.c) */
#define probe_value(label, x, tol) probe_line('N', (tol), PROBE_NUMBER(x), (label))
/* a mean and its standard error, which the grader z-tests against the solution's */
#define probe_mean(label, mean, se) probe_line('S', (se), PROBE_NUMBER(mean), (label))
/* a histogram's bin: the grader's chi-square takes the count observed from the
   student's build and the count expected from the solution's */
#define probe_count(label, observed, expected) probe_line('C', (expected), PROBE_NUMBER(observed), (label))

static void cmocka_set_test_filter(const char *pattern) { (void)pattern; }

/* probe NAME SEED [OUT]: runs the test NAME of tests[], its inputs drawn
   from SEED. Exit status 0 once it ran to its end (whatever its values),
   2 for no such test. */
static int probe_run(struct CMUnitTest *tests, int n, int argc, char **argv)
{
    void *state = NULL;
    int i;
    if (argc != 4 || strcmp(argv[1], "probe") != 0) {
        fprintf(stderr, "usage: %s probe TEST SEED: the values TEST computes at inputs drawn from SEED\n", argv[0]);
        return 2;
    }
    probe_out = fdopen(3, "w");
    if (!probe_out) probe_out = stdout;
    for (i = 0; i < n && strcmp(tests[i].name, argv[2]) != 0; i++) continue;
    if (i == n) {
        fprintf(stderr, "%s: no test %s\n", argv[0], argv[2]);
        return 2;
    }
    probe_state = strtoull(argv[3], NULL, 10);
    probe_on = 1;
    fprintf(probe_out, "probe %s\n", tests[i].name);
    if (!setjmp(probe_abort)) {
        if (tests[i].setup_func && tests[i].setup_func(&state) != 0) probe_fail("setup");
        tests[i].test_func(&state);
    }
    fprintf(probe_out, "end %ld\n", probe_count);
    fflush(probe_out);
    if (tests[i].teardown_func) tests[i].teardown_func(&state);
    return 0;
}
#define cmocka_run_group_tests(tests, setup, teardown) probe_run(tests, (int)COUNT(tests), argc, argv)

#endif
