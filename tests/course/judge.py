"""The grader's verdict on one test (docs/assignments.md, "Grading"): the
values a student's build of the test wrote, judged against the values the
lecturer's solution wrote at the same drawn inputs. Both lists come from
tests/probe.h, a line a value:

    probe NAME             the test begins
    N TOL VALUE LABEL      passes where |yours - solution's| <= 2 TOL
    R TOL VALUE LABEL      passes where |yours - solution's| <= 2 TOL max(1, |solution's|)
    I 0 VALUE LABEL        passes where equal
    S SE VALUE LABEL       a mean and its standard error: a z-test of the two means
    C EXPECTED COUNT LABEL a histogram's bin, a run of them with one label
                           a histogram: a chi-square test of the student's
                           counts against the solution's expected counts
    W TOL VALUE MISTAKE    what a known wrong solution computes for the
                           value (a channel a line) before it: no verdict,
                           but where the student's values are those, the
                           message names the mistake
    F 0 0 LABEL            the test failed there (fail_msg)
    end COUNT              the test ran to its end

Each test's tolerance TOL is the suite's own: a cmocka assertion passes
within TOL of the exact value, so two right answers lie within 2 TOL of
each other. Nothing here runs student code; the student's lines are data,
and only the solution's labels are ever shown."""

import math
from dataclasses import dataclass

KINDS = "NRISCFW"
MAX_VALUES = 200000  # more values than any test writes: the rest is not read
Z_LIMIT = 4.5        # a z-test's bound: a right answer exceeds it once in 150,000 tests
CHI_ALPHA = 1e-4     # a chi-square test's false alarm rate
MIN_EXPECTED = 5.0   # bins expecting fewer samples are pooled with their neighbours


@dataclass
class Value:
    kind: str
    a: float      # TOL, SE or EXPECTED
    value: float
    label: str


@dataclass
class Probe:
    name: str = ""
    values: list = None
    ended: bool = False
    problem: str = ""  # why the lines could not be read, or ""


def number(word):
    try:
        return float(word)
    except ValueError:
        return None


def parse(data):
    """The values of a probe's output (bytes), read as data: a line that is
    not a value ends the reading, with the reason in problem."""
    probe = Probe(values=[])
    lines = data.split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    for index, raw in enumerate(lines):
        words = raw.decode("ascii", "replace").split(" ", 3)
        if index == 0:
            if len(words) != 2 or words[0] != "probe":
                probe.problem = "its first line is not the test's name"
                return probe
            probe.name = words[1]
            continue
        if words[0] == "end" and len(words) == 2:
            probe.ended = index == len(lines) - 1
            if not probe.ended:
                probe.problem = "it wrote more after the test's end"
            return probe
        if len(words) != 4 or words[0] not in KINDS or number(words[1]) is None or number(words[2]) is None:
            probe.problem = "line %d is not a value" % (index + 1)
            return probe
        if len(probe.values) >= MAX_VALUES:
            probe.problem = "it wrote more than %d values" % MAX_VALUES
            return probe
        probe.values.append(Value(words[0], number(words[1]), number(words[2]), words[3]))
    probe.problem = "it stopped before the test's end"
    return probe


# ---- the statistics

def upper_gamma(a, x):
    """The regularized upper incomplete gamma function Q(a, x): the
    probability that a chi-square of 2a degrees of freedom exceeds 2x.
    The series for x < a + 1, else the continued fraction (Lentz)."""
    if x <= 0:
        return 1.0
    log_front = a * math.log(x) - x - math.lgamma(a)
    if x < a + 1:
        term = total = 1.0 / a
        n = a
        for _ in range(1000):
            n += 1
            term *= x / n
            total += term
            if abs(term) < abs(total) * 1e-15:
                break
        return max(0.0, 1.0 - total * math.exp(log_front))
    tiny = 1e-300
    b = x + 1 - a
    c, d = 1 / tiny, 1 / b
    h = d
    for i in range(1, 1000):
        an = -i * (i - a)
        b += 2
        d = an * d + b
        d = tiny if abs(d) < tiny else d
        c = b + an / c
        c = tiny if abs(c) < tiny else c
        d = 1 / d
        delta = d * c
        h *= delta
        if abs(delta - 1) < 1e-15:
            break
    return math.exp(log_front) * h


def chi_square(expected, observed):
    """(statistic, degrees of freedom, p-value) of observed counts against
    expected ones, bins expecting fewer than MIN_EXPECTED pooled in order."""
    pooled, e_sum, o_sum = [], 0.0, 0.0
    for e, o in zip(expected, observed):
        e_sum += e
        o_sum += o
        if e_sum >= MIN_EXPECTED:
            pooled.append((e_sum, o_sum))
            e_sum = o_sum = 0.0
    if pooled and (e_sum or o_sum):
        e, o = pooled.pop()
        pooled.append((e + e_sum, o + o_sum))
    if len(pooled) < 2:
        return 0.0, 0, 1.0
    statistic = sum((o - e) ** 2 / e for e, o in pooled)
    dof = len(pooled) - 1
    return statistic, dof, upper_gamma(dof / 2.0, statistic / 2.0)


def same(x, y):
    return x == y or (math.isnan(x) and math.isnan(y))


def shown(x):
    return "%.6g" % x


# ---- the verdict

@dataclass
class Verdict:
    passed: bool
    message: str = ""


def label(v):
    return v.label.replace("~", " ")


def value_place(i, n, v):
    return "value %d of %d (%s)" % (i + 1, n, label(v))


def values_and_mistakes(values):
    """The values without their W lines, and for each value's index the
    known wrong solutions of its group: [(mistake, [values], group)], the
    group being the values (as many as the W lines of one mistake) before."""
    kept, mistakes = [], {}
    i = 0
    while i < len(values):
        v = values[i]
        if v.kind != "W":
            kept.append(v)
            i += 1
            continue
        j = i
        while j < len(values) and values[j].kind == "W" and values[j].label == v.label:
            j += 1
        group = list(range(max(0, len(kept) - (j - i)), len(kept)))
        for k in group:
            mistakes.setdefault(k, []).append((label(v), [w.value for w in values[i:j]], group))
        i = j
    return kept, mistakes


def named_mistake(mistakes, i, got):
    """The mistake whose wrong values the student's values of i's group are."""
    for mistake, wrong, group in mistakes.get(i, []):
        if len(wrong) != len(group) or group[-1] >= len(got):
            continue
        mine = [got[k].value for k in group]
        if all(abs(m - w) <= 1e-9 * max(1.0, abs(w)) for m, w in zip(mine, wrong)):
            return mistake
    return None


def judge(solution, student, why_stopped=None):
    """The verdict on a student's probe (a Probe) given the solution's, with
    a message that names the first value that differs. why_stopped: how
    the student's run ended, where it did not end as it should."""
    if solution.problem or not solution.ended:
        raise RuntimeError("the solution's probe of %s did not run to its end (%s)"
                           % (solution.name, solution.problem or "no end line"))
    want, mistakes = values_and_mistakes(solution.values)
    got, _ = values_and_mistakes(student.values)
    n = len(want)
    if student.name and student.name != solution.name:
        return Verdict(False, "the test run was not %s" % solution.name)
    i = 0
    while i < n:
        w = want[i]
        if i >= len(got):
            stop = why_stopped or student.problem or "it stopped"
            return Verdict(False, "the test stopped after %d of its %d values: %s" % (i, n, stop))
        g = got[i]
        if g.kind == "F":
            return Verdict(False, "the test failed at %s, where the solution went on" % value_place(i, n, w))
        if g.kind != w.kind:
            return Verdict(False, "%s is not the kind of value the test writes there" % value_place(i, n, w))
        if w.kind == "C":
            j = i
            while j < n and want[j].kind == "C" and want[j].label == w.label:
                j += 1
            if len(got) < j or any(v.kind != "C" for v in got[i:j]):
                return Verdict(False, "the histogram of %s has not its %d bins" % (label(w), j - i))
            expected = [v.a for v in want[i:j]]
            observed = [v.value for v in got[i:j]]
            if any(not math.isfinite(o) or o < 0 for o in observed):
                return Verdict(False, "the histogram of %s holds a count that is not a count" % label(w))
            drawn, wanted = sum(observed), sum(v.value for v in want[i:j])
            if drawn != wanted:
                return Verdict(False, "the histogram of %s counts %s samples, where the test draws %s"
                               % (label(w), shown(drawn), shown(wanted)))
            statistic, dof, p = chi_square(expected, observed)
            if p < CHI_ALPHA:
                return Verdict(False, "the samples of %s do not follow the pdf: chi-square %.1f for %d degrees of "
                               "freedom (p = %.2g, below %g)" % (label(w), statistic, dof, p, CHI_ALPHA))
            i = j
            continue
        failed = None
        if w.kind == "I":
            if not same(g.value, w.value):
                failed = "yours is %s, the solution's %s" % (shown(g.value), shown(w.value))
        elif w.kind in "NR":
            bound = 2 * w.a * (max(1.0, abs(w.value)) if w.kind == "R" else 1.0)
            if not same(g.value, w.value) and not abs(g.value - w.value) <= bound:
                failed = "yours is %s, the solution's %s (the test allows %s either way)" % (
                    shown(g.value), shown(w.value), "%.2g" % bound)
        elif w.kind == "S":
            se = math.sqrt(w.a ** 2 + min(abs(g.a), 2 * w.a) ** 2) if math.isfinite(g.a) else float("nan")
            z = abs(g.value - w.value) / se if se > 0 else (0.0 if same(g.value, w.value) else float("inf"))
            if not z < Z_LIMIT:
                failed = "your estimate %s, the solution's %s +- %s: %.1f standard errors apart (the test allows %g)" % (
                    shown(g.value), shown(w.value), "%.2g" % w.a, z, Z_LIMIT)
        elif w.kind == "F":
            raise RuntimeError("the solution's probe of %s failed at value %d" % (solution.name, i + 1))
        if failed:
            mistake = named_mistake(mistakes, i, got)
            if mistake:
                failed += ": probably %s" % mistake
            return Verdict(False, "%s: %s" % (value_place(i, n, w), failed))
        i += 1
    if len(got) > n:
        return Verdict(False, "the test wrote %d values, where it writes %d" % (len(got), n))
    if not student.ended:
        return Verdict(False, "the test did not reach its end: %s" % (why_stopped or student.problem or "it stopped"))
    return Verdict(True)
