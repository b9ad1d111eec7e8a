/* tests/test_volren.c - volren's cmocka suite. It includes volren.c to reach
   the static math, so each test can check one equation of docs/theory.md
   against a closed form or an independent quadrature. Run: make test */
#define VR_TEST_ALLOC  /* alloc_countdown makes an allocation of volren.c fail */
#include "../volren.c"

#include <dirent.h>
#include <fcntl.h>
#include <setjmp.h>
#include <stddef.h>
#include <sys/wait.h>
#ifdef VR_PROBE
#include "probe.h"  /* the grader's build: each assertion writes its value */
#else
#include <cmocka.h>
/* Values the grader compares with the solution's at inputs it draws
   (tests/probe.h); in this build they are not computed. */
#define probe_value(label, x, tol) ((void)sizeof(x), (void)sizeof(tol))  /* named, not computed */
#define probe_mean(label, mean, se) ((void)sizeof(mean), (void)sizeof(se))
#define probe_count(label, observed, expected) ((void)sizeof(observed), (void)sizeof(expected))
static double drawn(double lo, double hi) { return 0.5 * (lo + hi); }
#endif

/* A check of a noisy quantity (a mean, a histogram) against its closed
   form. The grader's build does not make it: there the test writes the
   quantity (probe_mean), and the grader z-tests it against the solution's
   at the same drawn inputs, where the closed form no longer holds. */
#ifdef VR_PROBE
#define check_noisy(cond, ...) ((void)0)
#else
#define check_noisy(cond, ...) do { if (!(cond)) fail_msg(__VA_ARGS__); } while (0)
#endif
#include <stb_image.h>

#include "scene_check.h"

/* ----------------------------------------------------------------------
   helpers
   ---------------------------------------------------------------------- */

#ifndef VR_PROBE  /* there, tests/probe.h defines them */
#define assert_near(actual, expected, tol)                                             \
    do {                                                                               \
        double a_ = (actual), e_ = (expected), t_ = (tol);                             \
        if (!(fabs(a_ - e_) <= t_))                                                    \
            fail_msg("%s = %.15g, expected %.15g (tolerance %g)", #actual, a_, e_, t_); \
    } while (0)

#define assert_rgb_near(actual, expected, tol)              \
    do {                                                    \
        vr_vec3 av_ = (actual), ev_ = (expected);           \
        assert_near(av_.x, ev_.x, (tol) * fmax(1, fabs(ev_.x))); \
        assert_near(av_.y, ev_.y, (tol) * fmax(1, fabs(ev_.y))); \
        assert_near(av_.z, ev_.z, (tol) * fmax(1, fabs(ev_.z))); \
    } while (0)
#endif

#ifdef VR_PROBE
/* The grader's drawn inputs: each medium's coefficients and emission, each
   light's intensity and position, scaled or moved a little. The factor of
   medium i (or light i) depends on i and the run's seed alone, so that two
   scenes of one test that share a medium share its change. */
static double drawn_for(int what, int i, int channel, double lo, double hi)
{
    uint64_t saved = probe_state;
    double x;
    probe_state ^= 0xD1B54A32D192ED03ull * (uint64_t)(1 + what * 1000 + i * 10 + channel);
    x = drawn(lo, hi);
    probe_state = saved;
    return x;
}

/* one factor for the three channels: a grey medium stays grey */
static vr_vec3 drawn_scale(vr_vec3 v, int what, int i) { return scale(v, drawn_for(what, i, 0, 0.8, 1.25)); }

static void perturb(vr_scene *s)
{
    int i;
    for (i = 0; i < s->n_media; i++) {
        s->media[i].sigma_a = drawn_scale(s->media[i].sigma_a, 1, i);
        s->media[i].sigma_s = drawn_scale(s->media[i].sigma_s, 2, i);
        s->media[i].emission = drawn_scale(s->media[i].emission, 3, i);
    }
    for (i = 0; i < s->n_lights; i++) {
        s->lights[i].intensity = drawn_scale(s->lights[i].intensity, 4, i);
        s->lights[i].position = add(s->lights[i].position, v3(drawn_for(5, i, 0, -0.1, 0.1),
                                    drawn_for(5, i, 1, -0.1, 0.1), drawn_for(5, i, 2, -0.1, 0.1)));
    }
}
#endif

static vr_scene *scene_of(const char *text)
{
    vr_scene *s = NULL;
    vr_error err;
    vr_status st = vr_scene_parse(text, (long)strlen(text), "test.scene", &s, &err);
    if (st != VR_OK) fail_msg("scene did not parse: %d: %s", err.line, err.message);
#ifdef VR_PROBE
    perturb(s);
#endif
    return s;
}

static ray ray_of(double ox, double oy, double oz, double dx, double dy, double dz)
{
    ray r;
    r.origin = v3(ox, oy, oz);
    r.dir = normalize(v3(dx, dy, dz));
    return r;
}

#define CAM_LIT "image 16 12\nspp 2\ncamera eye 0 0 5 target 0 0 0\nlight point position 2 2 2 intensity 5 5 5\n"

/* The render context a test's calls share (one scene at a time): its
   statistics add up over the calls, as a render thread's do. */
static render_context tc;
static render_context *ctx(const vr_scene *s)
{
    if (tc.scene != s) tc = context_of(s, NULL, NULL);
    roulette_weight(&tc, 0);  /* no roulette: the lecture's plain marches */
    return &tc;
}

/* The same context as a render's pixel holds it: the random numbers rnd,
   and the roulette of light that counts weight in (0, 1] (1: a camera ray's). */
static render_context *ctx_rr(const vr_scene *s, rng *rnd, double weight)
{
    render_context *c = ctx(s);
    c->rnd = rnd;
    roulette_weight(c, weight);
    return c;
}

static vr_vec3 exp_neg(vr_vec3 tau) { return vexp(scale(tau, -1)); }

/* What a known wrong solution computes, and the mistake it makes: a test
   that fails with that value says what is probably wrong (expect_rgb). */
typedef struct {
    vr_vec3     value;
    const char *mistake;
} wrong_solution;

static int rgb_close(vr_vec3 a, vr_vec3 e, double tol)
{
    return fabs(a.x - e.x) <= tol * fmax(1, fabs(e.x)) && fabs(a.y - e.y) <= tol * fmax(1, fabs(e.y)) &&
           fabs(a.z - e.z) <= tol * fmax(1, fabs(e.z));
}

/* assert_rgb_near(got, expected, tol), whose message names the mistake of
   the first wrong solution that got matches. */
static void expect_rgb(const char *what, vr_vec3 got, vr_vec3 expected, double tol, const wrong_solution *wrong,
                       int n_wrong)
{
    int i;
#ifdef VR_PROBE
    (void)expected;
    probe_rgb(tol, got, what);
    for (i = 0; i < n_wrong; i++) {
        probe_line('W', tol, wrong[i].value.x, wrong[i].mistake);
        probe_line('W', tol, wrong[i].value.y, wrong[i].mistake);
        probe_line('W', tol, wrong[i].value.z, wrong[i].mistake);
    }
    return;
#endif
    if (rgb_close(got, expected, tol)) return;
    for (i = 0; i < n_wrong; i++)
        if (!rgb_close(wrong[i].value, expected, tol) && rgb_close(got, wrong[i].value, 1e-9))
            fail_msg("%s = (%.9g %.9g %.9g), expected (%.9g %.9g %.9g): probably %s", what, got.x, got.y, got.z,
                     expected.x, expected.y, expected.z, wrong[i].mistake);
    fail_msg("%s = (%.9g %.9g %.9g), expected (%.9g %.9g %.9g) (relative tolerance %g)", what, got.x, got.y, got.z,
             expected.x, expected.y, expected.z, tol);
}

/* What a known wrong solution computes for a number, and the mistake it
   makes (expect_near, graded_value). Each mistake's text is at most 119
   characters, what the grader's build writes of it. */
typedef struct {
    double      value;
    const char *mistake;
} wrong_number;

static int number_close(double a, double e, double rel) { return fabs(a - e) <= rel * fmax(1, fabs(e)); }

/* The mistakes of the wrong solutions whose value got is, and not the
   right one's: "A", or "A, or B" where two give the same value here.
   NULL where there is none. */
static const char *matching_mistakes(double got, double expected, double tol, const wrong_number *wrong, int n_wrong)
{
    static char text[512];
    int i;
    text[0] = '\0';
    for (i = 0; i < n_wrong; i++)
        if (!(fabs(wrong[i].value - expected) <= tol) && number_close(got, wrong[i].value, 1e-9))
            snprintf(text + strlen(text), sizeof text - strlen(text), "%s%s", text[0] ? ", or " : "", wrong[i].mistake);
    return text[0] ? text : NULL;
}

/* The grader's build: after a value, the W lines of the wrong solutions,
   one for each value that they give (where two give the same, one line
   names both), so that the grader names the mistake where the student's
   value is one of them. */
#ifdef VR_PROBE
static void probe_wrong_numbers(double tol, const wrong_number *wrong, int n_wrong)
{
    int i, j;
    for (i = 0; i < n_wrong; i++) {
        char text[512] = "";
        for (j = 0; j < i && !number_close(wrong[i].value, wrong[j].value, 1e-9); j++) continue;
        if (j < i) continue;  /* named with the first that gives it */
        for (j = i; j < n_wrong; j++)
            if (number_close(wrong[j].value, wrong[i].value, 1e-9))
                snprintf(text + strlen(text), sizeof text - strlen(text), "%s%s", text[0] ? ", or " : "",
                         wrong[j].mistake);
        probe_line('W', tol, wrong[i].value, text);
    }
}
#endif

/* assert_near(got, expected, tol), whose message names the mistake of the
   wrong solutions that got matches. */
static void expect_near(const char *what, double got, double expected, double tol, const wrong_number *wrong,
                        int n_wrong)
{
    const char *mistake;
#ifdef VR_PROBE
    (void)expected, (void)mistake;
    probe_line('N', tol, got, what);
    probe_wrong_numbers(tol, wrong, n_wrong);
    return;
#endif
    if (fabs(got - expected) <= tol) return;
    mistake = matching_mistakes(got, expected, tol, wrong, n_wrong);
    if (mistake) fail_msg("%s = %.15g, expected %.15g: probably %s", what, got, expected, mistake);
    fail_msg("%s = %.15g, expected %.15g (tolerance %g)", what, got, expected, tol);
}

/* probe_value(label, x, tol), a value the grader compares with the
   solution's at inputs it draws, with what wrong solutions give for it. */
static void graded_value(const char *label, double x, double tol, const wrong_number *wrong, int n_wrong)
{
#ifdef VR_PROBE
    probe_line('N', tol, x, label);
    probe_wrong_numbers(tol, wrong, n_wrong);
#else
    (void)label, (void)x, (void)tol, (void)wrong, (void)n_wrong;
#endif
}

static vr_scene *small_scene(const char *path, int width, int height, int spp)
{
    vr_scene *s = NULL;
    vr_error err;
    if (vr_scene_load(path, &s, &err) != VR_OK) fail_msg("%s:%d: %s", err.file, err.line, err.message);
    s->width = width;
    s->height = height;
    s->spp = spp;
    return s;
}

/* RMSE of a against b, relative to b's mean. */
static double relative_rmse(const float *a, const float *b, size_t n)
{
    double se = 0, mean = 0;
    size_t i;
    for (i = 0; i < n; i++) {
        se += ((double)a[i] - b[i]) * ((double)a[i] - b[i]);
        mean += b[i];
    }
    return sqrt(se / n) / (mean / n);
}

static float *render_with(const vr_scene *s, int threads, uint64_t seed)
{
    vr_options opt;
    vr_error err;
    float *rgb = malloc((size_t)s->width * s->height * 3 * sizeof *rgb);
    memset(&opt, 0, sizeof opt);
    opt.threads = threads;
    opt.seed = seed;
    assert_non_null(rgb);
    assert_int_equal(vr_render(s, &opt, rgb, &err), VR_OK);
    return rgb;
}

/* ----------------------------------------------------------------------
   >>march: transmittance (Beer-Lambert) and the jittered quadrature
   ---------------------------------------------------------------------- */

/* A slab x in [0, 2] of sigma_t = (0.5, 0.6, 0.7), seen along +x. */
static const char slab_scene[] =
    "camera eye -5 0 0 target 0 0 0\n"
    "medium m sigma_a 0.3 0.5 0.7 sigma_s 0.2 0.1 0\n"
    "box min 0 -1 -1 max 2 1 1 medium m\n";

/* The optical depth along r from t_min to t_max as optical_depth() sums
   it, at the steps of its march (march_begin, constant spans whole),
     tau = sum_j sum_k d_k(z_j) sigma_t,k dz_j,
   from density_at() and the media's coefficients alone (constant and
   noise densities: given code); or as a known wrong solution sums it. */
enum {
    TAU_RIGHT,
    TAU_DT_FOR_DZ,     /* every step's length taken as dt (m.step) */
    TAU_LAST_STEP,     /* tau = the last step's, not the sum */
    TAU_SIGNED,        /* tau summed with a minus */
    TAU_SIGMA_A,       /* sigma_a where sigma_t = sigma_a + sigma_s belongs */
    TAU_FIRST_MEDIUM   /* the span's first medium alone */
};
static vr_vec3 tau_summed(const vr_scene *s, ray r, double t_min, double t_max, double dt, double xi, int how)
{
    render_context c = context_of(s, NULL, NULL);
    vr_vec3 sum = v3s(0);
    march m;
    march_begin(&m, &c, r, t_min, t_max, dt, xi, 1);
    while (march_next(&m)) {
        vr_vec3 x = ray_at(r, m.z), sigma = v3s(0), step;
        int k;
        for (k = 0; k < (how == TAU_FIRST_MEDIUM ? 1 : m.n); k++) {
            const vr_medium *med = m.medium[k];
            double d_k = density_at(NULL, med, m.object[k], x);
            sigma = add(sigma, scale(how == TAU_SIGMA_A ? med->sigma_a : add(med->sigma_a, med->sigma_s), d_k));
        }
        step = scale(sigma, how == TAU_DT_FOR_DZ ? m.step : m.dz);
        sum = how == TAU_LAST_STEP ? step : how == TAU_SIGNED ? sub(sum, step) : add(sum, step);
    }
    return sum;
}

/* What those wrong solutions give for tau along r, or for T = exp(-tau). */
static void wrong_optical_depths(wrong_solution wrong[5], const vr_scene *s, ray r, double t_min, double t_max,
                                 double dt, double xi, int as_T)
{
    static const char *const mistake[5] = {
        "tau summed over the step dt (m.step), where each step's own length dz (m.dz) belongs",
        "tau not summed: tau = the last step's sigma_t dz, not tau + sigma_t dz",
        "tau summed with its sign flipped: tau = integral sigma_t ds > 0, T = exp(-tau)",
        "sigma_a alone, where the extinction sigma_t = sigma_a + sigma_s belongs (extinction_at)",
        "the span's first medium alone: overlapping media add their sigma_t (extinction_at)"};
    int i;
    for (i = 0; i < 5; i++) {
        wrong[i].value = tau_summed(s, r, t_min, t_max, dt, xi, TAU_DT_FOR_DZ + i);
        if (as_T) wrong[i].value = exp_neg(wrong[i].value);
        wrong[i].mistake = mistake[i];
    }
}

static void transmittance_should_match_beer_lambert_for_any_step(void **state)
{
    static const double steps[] = {0.1, 0.3, 0.7, 1.3, 2.0, 2.5, 3.0};
    static const double xis[] = {0, 0.37, 0.999};
    vr_scene *s = scene_of(slab_scene);
    vr_vec3 expected = exp_neg(v3(0.5 * 2, 0.6 * 2, 0.7 * 2));
    ray r = ray_of(-5, 0, 0, 1, 0, 0);
    size_t i, j;
    (void)state;
    s->media[0].density.kind = VR_DENSITY_NOISE;  /* forces the march ... */
    s->media[0].density.amplitude = 0;            /* ... of a density that is 1 */
    for (i = 0; i < COUNT(steps); i++)
        for (j = 0; j < COUNT(xis); j++) {
            wrong_solution wrong[5];
            vr_vec3 T = exp_neg(optical_depth(ctx(s), r, 0, INFINITY, steps[i], xis[j]));
            wrong_optical_depths(wrong, s, r, 0, INFINITY, steps[i], xis[j], 1);
            expect_rgb("T = exp(-optical_depth())", T, expected, 1e-12, wrong, COUNT(wrong));
        }
    s->media[0].density.kind = VR_DENSITY_CONSTANT;  /* the closed-form span */
    assert_rgb_near(exp_neg(optical_depth(ctx(s), ray_of(-5, 0, 0, 1, 0, 0), 0, INFINITY, 0.1, 0.5)), expected, 1e-12);
    vr_scene_free(s);
}

static void transmittance_of_an_empty_segment_should_be_one(void **state)
{
    vr_scene *s = scene_of(slab_scene);
    (void)state;
    /* a ray that misses the medium */
    assert_rgb_near(exp_neg(optical_depth(ctx(s), ray_of(-5, 3, 0, 1, 0, 0), 0, INFINITY, 0.1, 0.5)), v3s(1), 0);
    /* a segment that ends before the medium, and one of zero length inside it */
    assert_rgb_near(exp_neg(optical_depth(ctx(s), ray_of(-5, 0, 0, 1, 0, 0), 0, 4.9, 0.1, 0.5)), v3s(1), 0);
    assert_rgb_near(exp_neg(optical_depth(ctx(s), ray_of(-5, 0, 0, 1, 0, 0), 6, 6, 0.1, 0.5)), v3s(1), 0);
    /* a medium with sigma_t = 0 */
    s->media[0].sigma_a = s->media[0].sigma_s = v3s(0);
    assert_rgb_near(exp_neg(optical_depth(ctx(s), ray_of(-5, 0, 0, 1, 0, 0), 0, INFINITY, 0.1, 0.5)), v3s(1), 0);
    vr_scene_free(s);
}

static void overlapping_media_should_add_their_coefficients(void **state)
{
    /* x in [0, 2] with sigma_t 1, x in [1, 3] with sigma_t 2: tau = 2 + 4 */
    vr_scene *s = scene_of("camera eye -5 0 0 target 0 0 0\n"
                           "medium a sigma_a 1 1 1 sigma_s 0 0 0\n"
                           "medium b sigma_a 1.5 1.5 1.5 sigma_s 0.5 0.5 0.5\n"
                           "box min 0 -1 -1 max 2 1 1 medium a\n"
                           "box min 1 -1 -1 max 3 1 1 medium b\n");
    ray r = ray_of(-5, 0, 0, 1, 0, 0);
    wrong_solution wrong[5];
    (void)state;
    wrong_optical_depths(wrong, s, r, 0, INFINITY, 0.3, 0.5, 0);
    expect_rgb("tau", optical_depth(ctx(s), r, 0, INFINITY, 0.3, 0.5), v3s(6), 1e-12, wrong, COUNT(wrong));
    /* T(a, c) = T(a, b) T(b, c): split at x = 1.5 (t = 6.5) */
    assert_rgb_near(add(optical_depth(ctx(s), ray_of(-5, 0, 0, 1, 0, 0), 0, 6.5, 0.3, 0.5),
                        optical_depth(ctx(s), ray_of(-5, 0, 0, 1, 0, 0), 6.5, INFINITY, 0.3, 0.5)),
                    v3s(6), 1e-12);
    vr_scene_free(s);
}

/* A sphere of radius 1, sigma_t 2, whose density is smooth noise (the
   given density, so that the tests of transmittance need no later
   assignment): the exact tau along the x axis through it, by Simpson's
   rule on density_at() with 20000 intervals. */
static const char noise_scene[] =
    "camera eye -5 0 0 target 0 0 0\n"
    "medium m sigma_a 1 1 1 sigma_s 1 1 1 density noise scale 1.2 octaves 2 amplitude 0.8 seed 3\n"
    "sphere center 0 0 0 radius 1 medium m\n";

static double simpson_weight(int i, int n) { return i == 0 || i == n ? 1 : (i % 2 ? 4 : 2); }

static double noise_tau_exact(const vr_scene *s)
{
    const int n = 20000;
    double sum = 0;
    int i;
    for (i = 0; i <= n; i++)
        sum += simpson_weight(i, n) * 2 * density_at(NULL, &s->media[0], &s->objects[0], v3(-1 + 2.0 * i / n, 0, 0));
    return sum * (2.0 / n) / 3;
}

static double noise_tau(const vr_scene *s, double step, double xi)
{
    return optical_depth(ctx(s), ray_of(-5, 0, 0, 1, 0, 0), 0, INFINITY, step, xi).x;
}

static void quadrature_error_should_shrink_with_the_step(void **state)
{
    vr_scene *s = scene_of(noise_scene);
    double exact = noise_tau_exact(s), previous = INFINITY;
    static const double steps[] = {0.4, 0.2, 0.1, 0.05, 0.025};
    size_t i;
    (void)state;
    for (i = 0; i < COUNT(steps); i++) {
        double error = fabs(noise_tau(s, steps[i], 0.5) - exact);
        probe_value("the quadrature's error", error, 1e-12);
        assert_true(error < previous);  /* midpoint rule: error ~ step^2 */
        previous = error;
    }
    assert_true(previous < 1e-3);
    vr_scene_free(s);
}

static void jittered_quadrature_should_be_unbiased_over_xi(void **state)
{
    /* E_xi[sum_j f(a + (j + xi) dz_j) dz_j] = integral f, for any step: the
       mean over evenly spread xi matches the integral, one fixed xi does not. */
    vr_scene *s = scene_of(noise_scene);
    double exact = noise_tau_exact(s), mean = 0;
    int k, K = 2000;
    (void)state;
    for (k = 0; k < K; k++) mean += noise_tau(s, 0.3, (k + 0.5) / K) / K;
    assert_near(mean, exact, 1e-6);
    assert_true(fabs(noise_tau(s, 0.3, 0.0) - exact) > 1e-3);
    vr_scene_free(s);
}

/* The mean of T = exp(-tau_est) over evenly spread xi: the expectation
   of the jittered quadrature's transmittance through the sphere (step dt). */
static double quadrature_mean_T(const vr_scene *s, double dt)
{
    double mean = 0;
    int k, K = 4000;
    for (k = 0; k < K; k++) mean += exp(-noise_tau(s, dt, (k + 0.5) / K)) / K;
    return mean;
}

static void quadrature_transmittance_bias_should_shrink_with_the_step(void **state)
{
    /* tau_est is unbiased, but E[exp(-tau_est)] > exp(-E[tau_est]) (Jensen):
       T is biased upwards, by about Var(tau_est) T / 2, which shrinks like dt^2. */
    vr_scene *s = scene_of(noise_scene);
    double exact = exp(-noise_tau_exact(s)), previous = INFINITY;
    static const double steps[] = {0.8, 0.4, 0.2, 0.1};
    size_t i;
    (void)state;
    for (i = 0; i < COUNT(steps); i++) {
        double bias = quadrature_mean_T(s, steps[i]) - exact;
        probe_value("the transmittance's bias", bias, 1e-12);
        assert_true(bias > 0);
        assert_true(bias < previous / 3);  /* about 4x per halving */
        previous = bias;
    }
    assert_true(previous < 1e-4 * exact);
    vr_scene_free(s);
}

static void camera_transmittance_should_use_each_steps_length(void **state)
{
    /* The slab's span of 2 is no multiple of these steps, so its last step
       is shorter (dz_j < dt): T_camera = exp(-sigma_t 2) all the same, at
       any offset, and exp(-sigma_t 0.9) for a segment ending inside. */
    static const double steps[] = {0.3, 0.7, 1.3, 0.45};
    vr_scene *s = scene_of(slab_scene);
    vr_vec3 sigma_t = add(s->media[0].sigma_a, s->media[0].sigma_s);  /* the scene's: the grader's runs scale it */
    size_t i;
    int k;
    (void)state;
    s->media[0].density.kind = VR_DENSITY_NOISE;  /* forces the march ... */
    s->media[0].density.amplitude = 0;            /* ... of a density that is 1 */
    for (i = 0; i < COUNT(steps); i++)
        for (k = 0; k < 3; k++) {
            rng rnd = rng_for_pixel(5, (uint64_t)k), first = rnd;
            ray_terms T;
            double t_max[2] = {INFINITY, 5.9}, depth[2] = {2, 0.9};
            int j;
            s->march.step = steps[i];
            for (j = 0; j < 2; j++) {
                /* the wrong solutions, at the camera march's own steps */
                wrong_solution wrong[3] = {
                    {{1, 1, 1}, "each step attenuated over the step dt (m.step), where its own length dz (m.dz) belongs"},
                    {{0, 0, 0}, "T = exp(-sigma_t dz) of the last step alone: T is the running product T exp(-sigma_t dz)"},
                    {{1, 1, 1}, "T multiplied by exp(+sigma_t dz): each step attenuates, T = T exp(-sigma_t dz)"}};
                double xi = rng_uniform(&first);
                march m;
                march_begin(&m, ctx(s), ray_of(-5, 0, 0, 1, 0, 0), 0, t_max[j], steps[i], xi, 0);
                while (march_next(&m)) {
                    wrong[0].value = mul(wrong[0].value, exp_neg(scale(sigma_t, m.step)));
                    wrong[1].value = exp_neg(scale(sigma_t, m.dz));
                    wrong[2].value = mul(wrong[2].value, vexp(scale(sigma_t, m.dz)));
                }
                march_camera_ray(ctx_rr(s, &rnd, 1), ray_of(-5, 0, 0, 1, 0, 0), 0, t_max[j], &T);
                expect_rgb("T_camera", T.T_camera, exp_neg(scale(v3(0.5, 0.6, 0.7), depth[j])), 1e-12, wrong,
                           COUNT(wrong));
                first = rnd;
            }
        }
    vr_scene_free(s);
}

/* The mean and standard error of n ratio-tracking estimates of T along r
   over [0, t1], per channel, for a shadow ray whose camera ray has T_camera
   left (its roulette's weight). */
static vr_vec3 vsqrt(vr_vec3 a) { return v3(sqrt(a.x), sqrt(a.y), sqrt(a.z)); }

static void ratio_mean(const vr_scene *s, ray r, double t1, int n, uint64_t seed, double T_camera,
                       vr_vec3 *mean, vr_vec3 *se)
{
    vr_vec3 sum = v3s(0), sum2 = v3s(0);
    int k;
    for (k = 0; k < n; k++) {
        rng rnd = rng_for_pixel(seed, (uint64_t)k);
        roulette rr = roulette_of(&rnd, T_camera);
        vr_vec3 T = ratio_tracking(ctx(s), r, 0, t1, &rr);
        sum = add(sum, T);
        sum2 = add(sum2, mul(T, T));
    }
    *mean = scale(sum, 1.0 / n);
    *se = scale(vsqrt(sub(scale(sum2, 1.0 / n), mul(*mean, *mean))), 1 / sqrt(n - 1.0));
}

static void ratio_tracking_should_be_unbiased(void **state)
{
    /* A chromatic puff off-centre: at distance b from the centre the chord
       has half length h = sqrt(R^2 - b^2) and tau = sigma_t 16 h^5 / (15 R^4). */
    vr_scene *s = scene_of("camera eye -5 0 0 target 0 0 0\nmarch transmittance ratio\n"
                           "medium m sigma_a 0.5 1 2 sigma_s 0.5 1 1 density puff\n"
                           "medium n sigma_a 0.4 0.4 0.4 sigma_s 0.4 0.4 0.4 density noise scale 2 amplitude 1.5\n"
                           "sphere center 0 0 0 radius 1 medium m\n"
                           "sphere center 0 0 5 radius 1 medium n\n");
    const int N = 40000, K = 4000;
    double h = sqrt(1 - 0.3 * 0.3), chord = 16 * pow(h, 5) / 15, quadrature = 0;
    vr_vec3 exact = exp_neg(scale(v3(1, 2, 3), chord)), mean, se, T_noise;
    ray r = ray_of(-2, 0.3, 0, 1, 0, 0), through_noise = ray_of(-2, 0.2, 5, 1, 0, 0.1);
    uint64_t steps_before, steps_low;
    int k;
    (void)state;
    ratio_mean(s, r, 4, N, 21, 1, &mean, &se);
    assert_near(mean.x, exact.x, 4.5 * se.x);
    assert_near(mean.y, exact.y, 4.5 * se.y);
    assert_near(mean.z, exact.z, 4.5 * se.z);
    assert_true(se.z > 0 && se.z < 0.01 * exact.x);  /* it is a random estimate, and a tight test */
    /* the quadrature's bias is small for a smooth medium (0.001 at step 1,
       about one standard error here), but at step 1.6 for this chord of 1.9
       it is about 100: a march in disguise would fail this test */
    for (k = 0; k < K; k++) quadrature += exp(-optical_depth(ctx(s), r, 0, 4, 1.6, (k + 0.5) / K).z) / K;
    assert_true(quadrature - exact.z > 4.5 * se.z);
    /* noise: against a fine midpoint march, whose tau is exact to ~1e-8 */
    T_noise = exp_neg(optical_depth(ctx(s), through_noise, 0, 4, 1e-4, 0.5));
    ratio_mean(s, through_noise, 4, N, 22, 1, &mean, &se);
    assert_true(T_noise.x > 0.05 && T_noise.x < 0.9);
    assert_near(mean.x, T_noise.x, 4.5 * se.x);
    /* and with T_camera = 0.02 the roulette plays from T < 0.5 on: fewer
       lookups, the same mean */
    steps_before = tc.stats.shadow_steps;
    ratio_mean(s, through_noise, 4, N, 23, 0.02, &mean, &se);
    assert_near(mean.x, T_noise.x, 4.5 * se.x);
    steps_low = tc.stats.shadow_steps - steps_before;
    steps_before = tc.stats.shadow_steps;
    ratio_mean(s, through_noise, 4, N, 23, 1, &mean, &se);
    assert_true(steps_low < 0.85 * (double)(tc.stats.shadow_steps - steps_before));  /* about 0.74 */
    vr_scene_free(s);
}

/* Ratio tracking takes a span of constant media whole: exp(-sigma_t L),
   exactly and without a random number, times the T of the spans before it.
   Two constant boxes, a gap between them: T is the product of theirs. Its
   roulette in such spans stays unbiased (T_camera 0.1 plays once T < 0.1
   in the second box): a stopped shadow ray counts 0, the others T / q. */
static void ratio_tracking_should_multiply_constant_spans(void **state)
{
    vr_scene *s = scene_of("camera eye 0 0 5 target 0 0 0\n"
                           "medium a sigma_a 1 1 1 sigma_s 1 1 1\nmedium b sigma_a 0.5 1 2 sigma_s 0.5 0.5 0.5\n"
                           "box min -2 -1 -1 max -1 1 1 medium a\nbox min 0.5 -1 -1 max 1.5 1 1 medium b\n");
    ray r = ray_of(-3, 0, 0, 1, 0, 0);
    vr_vec3 exact = exp_neg(v3(2 + 1, 2 + 1.5, 2 + 2.5)), T, mean, se;
    rng rnd = rng_for_pixel(5, 0);
    roulette none = roulette_of(&rnd, 0);
    (void)state;
    T = ratio_tracking(ctx(s), r, 0, 5, &none);
    assert_rgb_near(T, exact, 1e-14);
    ratio_mean(s, r, 5, 20000, 24, 0.1, &mean, &se);
    assert_true(se.x > 0);  /* the roulette played */
    assert_near(mean.x, exact.x, 4.5 * se.x);
    assert_near(mean.z, exact.z, 4.5 * se.z);
    vr_scene_free(s);
}

/* ----------------------------------------------------------------------
   >>integrator: emission, in-scattering, surfaces
   ---------------------------------------------------------------------- */

/* The emission of a homogeneous medium as the camera march gathers it at
   its steps, sum_j T_j e w_j, with T_{j+1} = T_j exp(-sigma_t dz_j), or
   as a known wrong solution gathers it. */
enum {
    EMISSION_DZ,           /* the step weight w = dz */
    EMISSION_NO_T,         /* e w, not attenuated by T */
    EMISSION_T_AFTER,      /* attenuated by T_{j+1}, after the step's own update */
    EMISSION_SIGMA_A,      /* e sigma_a w */
    EMISSION_NO_WEIGHT,    /* T e, without a weight */
    EMISSION_UNDIVIDED,    /* w = 1 - exp(-sigma_t dz), not divided by sigma_t */
    EMISSION_ZERO_AT_0,    /* w = 0 where sigma_t = 0 */
    EMISSION_WRONGS
};
static const char *const emission_mistakes[EMISSION_WRONGS] = {
    "the step weight dz: step_weight() is (1 - exp(-sigma_t dz)) / sigma_t, exact at any step",
    "the emission not attenuated: each step's is seen through the media before it, T_j e w_j",
    "the emission attenuated by T after the step's own update: T_j before it, T_{j+1} after",
    "the emission times sigma_a: e(x) is radiance added per unit length, d e",
    "the emission T e without its step weight w = (1 - exp(-sigma_t dz)) / sigma_t",
    "the step weight not divided by sigma_t: (1 - exp(-sigma_t dz)) / sigma_t",
    "the step weight 0 where sigma_t = 0: there it is dz (the limit of (1 - exp(-sigma_t dz)) / sigma_t)"};

static double emission_weight(int how, double sigma_t, double dz)
{
    if (how == EMISSION_DZ) return dz;
    if (how == EMISSION_NO_WEIGHT) return 1;
    if (!(sigma_t > 0)) return how == EMISSION_ZERO_AT_0 ? 0 : dz;
    return how == EMISSION_UNDIVIDED ? -expm1(-sigma_t * dz) : -expm1(-sigma_t * dz) / sigma_t;
}

static void wrong_emissions(wrong_solution wrong[EMISSION_WRONGS], const vr_scene *s, ray r, double xi)
{
    const vr_medium *med = &s->media[0];
    vr_vec3 sigma_t = add(med->sigma_a, med->sigma_s);
    render_context c = context_of(s, NULL, NULL);
    int how;
    for (how = 0; how < EMISSION_WRONGS; how++) {
        vr_vec3 T = v3s(1), L = v3s(0), e = how == EMISSION_SIGMA_A ? mul(med->emission, med->sigma_a) : med->emission;
        march m;
        march_begin(&m, &c, r, 0, INFINITY, s->march.step, xi, 0);
        while (march_next(&m)) {
            vr_vec3 w = v3(emission_weight(how, sigma_t.x, m.dz), emission_weight(how, sigma_t.y, m.dz),
                           emission_weight(how, sigma_t.z, m.dz));
            vr_vec3 T_next = mul(T, exp_neg(scale(sigma_t, m.dz)));
            L = add(L, mul(how == EMISSION_NO_T ? v3s(1) : how == EMISSION_T_AFTER ? T_next : T, mul(e, w)));
            T = T_next;
        }
        wrong[how].value = L;
        wrong[how].mistake = emission_mistakes[how];
    }
}

static void emission_absorption_should_match_closed_form(void **state)
{
    /* L = e / sigma_t (1 - exp(-sigma_t d)); e d where sigma_t = 0 */
    static const double steps[] = {0.05, 0.3, 0.7, 3.0};
    vr_scene *s = scene_of("camera eye -5 0 0 target 0 0 0\n"
                           "medium m sigma_a 0.8 0 2 sigma_s 0 0 0 emission 1 2 3\n"
                           "box min 0 -1 -1 max 2 1 1 medium m\n");
    vr_vec3 expected = v3(1 / 0.8 * (1 - exp(-0.8 * 2)), 2 * 2, 3 / 2.0 * (1 - exp(-2.0 * 2)));
    size_t i;
    int k;
    (void)state;
    for (i = 0; i < COUNT(steps); i++)
        for (k = 0; k < 3; k++) {
            rng rnd = rng_for_pixel(7, (uint64_t)k), first = rnd;
            wrong_solution wrong[EMISSION_WRONGS];
            ray_terms T;
            vr_vec3 L;
            s->march.step = steps[i];
            wrong_emissions(wrong, s, ray_of(-5, 0, 0, 1, 0, 0), march_offset(s, &first));
            L = march_camera_ray(ctx_rr(s, &rnd, 1), ray_of(-5, 0, 0, 1, 0, 0), 0, INFINITY, &T);
            expect_rgb("L", L, expected, 1e-12, wrong, COUNT(wrong));
            assert_rgb_near(T.T_camera, v3(exp(-1.6), 1, exp(-4)), 1e-12);
            assert_rgb_near(T.emission, expected, 1e-12);  /* no light: all of it emission */
            assert_rgb_near(T.tau, v3(1.6, 0, 4), 1e-12);
        }
    vr_scene_free(s);
}

static void camera_inside_an_emitting_medium_should_see_its_closed_form(void **state)
{
    /* from the centre of a sphere of radius 1: L = e / sigma_t (1 - exp(-sigma_t)) any way */
    vr_scene *s = scene_of("camera eye 0 0 0 target 1 0 0\n"
                           "medium m sigma_a 1.5 1.5 1.5 sigma_s 0 0 0 emission 2 2 2\n"
                           "sphere center 0 0 0 radius 1 medium m\n");
    rng rnd = rng_for_pixel(1, 2);
    (void)state;
    assert_rgb_near(radiance(s, ray_of(0, 0, 0, 0.3, -0.5, 0.8), &rnd), v3s(2 / 1.5 * (1 - exp(-1.5))), 1e-12);
    vr_scene_free(s);
}

static void emission_should_follow_the_density_of_overlapping_media(void **state)
{
    /* Two overlapping emitters, one of noise density. The march's emission
       is, at its own steps (jitter off: each z_j in the middle of its step),
         L_e = sum_j T_j e(z_j) w_j,   e = sum_k d_k(z_j) e_k,
         T_{j+1} = T_j exp(-sigma_t(z_j) dz_j),   w_j = (1 - exp(-sigma_t dz_j)) / sigma_t
       computed here from density_at() alone. */
    vr_scene *s = scene_of("camera eye -5 0 0 target 0 0 0\nmarch step 0.15 jitter off\n"
                           "medium a sigma_a 0.4 0.6 0.8 sigma_s 0 0 0 emission 1 2 3 "
                           "density noise scale 2 octaves 2 amplitude 0.9 seed 7\n"
                           "medium b sigma_a 0.5 0.5 0.5 sigma_s 0 0 0 emission 2 1 0.5\n"
                           "box min 0 -1 -1 max 2 1 1 medium a\n"
                           "box min 1.2 -1 -1 max 3.1 1 1 medium b\n");
    ray r = ray_of(-5, 0.2, 0.1, 1, 0, 0);
    vr_vec3 T = v3s(1), expected = v3s(0);
    wrong_solution no_d = {v3s(0), "the emission of each medium without its density d_k here (e = sum_k d_k e_k)"};
    rng rnd = rng_for_pixel(0, 0);
    ray_terms out;
    march m;
    (void)state;
    march_begin(&m, ctx(s), r, 0, INFINITY, 0.15, 0.5, 0);
    while (march_next(&m)) {
        vr_vec3 x = ray_at(r, m.z), sigma_t = v3s(0), e = v3s(0), e_no_d = v3s(0), w;
        int k;
        for (k = 0; k < m.n; k++) {
            double d_k = density_at(NULL, m.medium[k], m.object[k], x);
            sigma_t = add(sigma_t, scale(add(m.medium[k]->sigma_a, m.medium[k]->sigma_s), d_k));
            e = add(e, scale(m.medium[k]->emission, d_k));
            e_no_d = add(e_no_d, m.medium[k]->emission);
        }
        assert_true(min3(sigma_t) > 0);
        w = v3(-expm1(-sigma_t.x * m.dz) / sigma_t.x, -expm1(-sigma_t.y * m.dz) / sigma_t.y,
               -expm1(-sigma_t.z * m.dz) / sigma_t.z);
        expected = add(expected, mul(T, mul(e, w)));
        no_d.value = add(no_d.value, mul(T, mul(e_no_d, w)));
        T = mul(T, exp_neg(scale(sigma_t, m.dz)));
    }
    march_camera_ray(ctx_rr(s, &rnd, 1), r, 0, INFINITY, &out);
    assert_true(expected.x > 0.5 && expected.z > 0.5);
    expect_rgb("L_e", out.emission, expected, 1e-12, &no_d, 1);
    assert_rgb_near(out.T_camera, T, 1e-12);
    vr_scene_free(s);
}

/* Single scattering in a sphere (radius 1, centre 0) of density d, lit by
   a point light outside it, along a camera ray from (-4, 0.3, 0) along +x:
     L = integral_{t0}^{t1} T_camera(t) d(x) sigma_s f_p I T_shadow(x) / r(x)^2 dt
     T_camera(t) = exp(-sigma_t integral_{t0}^{t} d),  T_shadow(x) = exp(-sigma_t integral_x^exit d)
   with d = 1 (homogeneous) or smooth noise (the given density, read with
   density_at()). Reference: Simpson's rule, the shadow ray's optical depth
   by a nested Simpson rule. */
static const vr_scene *reference_scene;  /* NULL: d = 1 */

/* Henyey-Greenstein, written out again so that no reference here rests on
   the phase_hg() it tests. */
static double hg_reference(double g, double cos_theta)
{
    return (1 - g * g) / (4 * PI * pow(1 + g * g + 2 * g * cos_theta, 1.5));
}
static double reference_density(int noise, vr_vec3 x)
{
    if (!noise) return 1;
    return dot(x, x) <= 1 ? density_at(NULL, &reference_scene->media[0], &reference_scene->objects[0], x) : 0;
}

static double single_scattering_reference(int noise, double sigma_a, double sigma_s, double g, vr_vec3 light, double I)
{
    const double oy = 0.3, t0 = 4 - sqrt(1 - oy * oy), t1 = 4 + sqrt(1 - oy * oy);
    const double sigma_t = sigma_a + sigma_s;
    const int n = 4000, m = 200;
    double sum = 0, h = (t1 - t0) / n, tau_view = 0;
    int i, j;
    for (i = 0; i <= n; i++) {
        double t = t0 + i * h;
        vr_vec3 x = v3(-4 + t, oy, 0), to = sub(light, x);
        double r = length(to), b, l, tau_shadow = 0, f;
        vr_vec3 w = scale(to, 1 / r);
        if (i > 0)  /* trapezoid on the fine grid is enough for a smooth d: O(h^2) ~ 1e-7 */
            tau_view += sigma_t * 0.5 * h * (reference_density(noise, v3(-4 + t - h, oy, 0)) + reference_density(noise, x));
        b = dot(x, w);
        l = -b + sqrt(b * b - (dot(x, x) - 1));  /* exit of x + l w from the unit sphere */
        for (j = 0; j <= m; j++)
            tau_shadow += sigma_t * reference_density(noise, add(x, scale(w, l * j / m))) * simpson_weight(j, m) * l / m / 3;
        f = exp(-tau_view) * reference_density(noise, x) * sigma_s *
            hg_reference(g, dot(v3(-1, 0, 0), w)) * I * exp(-tau_shadow) / (r * r);
        sum += f * simpson_weight(i, n);
    }
    return sum * h / 3;
}

static void single_scattering_should_match_a_high_order_quadrature(void **state)
{
    static const double gs[] = {0.0, 0.6, -0.4};
    static const vr_vec3 lights[] = {{0.5, 3, 0.2}, {3, 0.5, -0.5}};
    size_t gi, li;
    int noise;
    (void)state;
    for (noise = 0; noise <= 1; noise++)
        for (gi = 0; gi < COUNT(gs); gi++)
            for (li = 0; li < COUNT(lights); li++) {
                char text[512];
                vr_scene *s;
                double mean = 0, expected;
                int k, K = 64;
                snprintf(text, sizeof text,
                         "camera eye -4 0.3 0 target 0 0.3 0\n"
                         "march step 0.01 shadow_step 0.02\n"
                         "light point position %.17g %.17g %.17g intensity 10 10 10\n"
                         "medium m sigma_a 0.1 0.1 0.1 sigma_s 0.5 0.5 0.5 g %g density %s\n"
                         "sphere center 0 0 0 radius 1 medium m\n",
                         lights[li].x, lights[li].y, lights[li].z, gs[gi],
                         noise ? "noise scale 1.2 octaves 2 amplitude 0.8 seed 3" : "constant");
                s = scene_of(text);
                reference_scene = s;
                expected = single_scattering_reference(noise, 0.1, 0.5, gs[gi], lights[li], 10);
                for (k = 0; k < K; k++) {
                    rng rnd = rng_for_pixel(3, (uint64_t)k);
                    ray_terms T;
                    mean += march_camera_ray(ctx_rr(s, &rnd, 1), ray_of(-4, 0.3, 0, 1, 0, 0), 0, INFINITY, &T).y / K;
                }
                assert_true(expected > 1e-3);
                assert_near(mean, expected, 2e-3 * expected);
                vr_scene_free(s);
            }
}

/* The chord length from x, inside a sphere (centre c, radius R), to where
   x + l w leaves it. */
static double chord_to_exit(vr_vec3 x, vr_vec3 w, vr_vec3 c, double R)
{
    vr_vec3 p = sub(x, c);
    double b = dot(p, w);
    return -b + sqrt(b * b - (dot(p, p) - R * R));
}

static void in_scattering_should_match_its_formula_at_a_point(void **state)
{
    /* Two overlapping constant media of other sigma_s and g, two lights,
       and the densities d_k = 0.7 and 1.3 passed in at a point x:
         S = sum_lights I / r^2 T_shadow sum_k d_k sigma_s,k f_p,k(dot(w_camera, w_light))
       with T_shadow = exp(-sum_k sigma_t,k (chord from x out of sphere k)). */
    vr_scene *s = scene_of("camera eye -5 0 0 target 0 0 0\n"
                           "light point position 0.3 3 0.2 intensity 10 20 30\n"
                           "light point position -2 -0.5 1 intensity 5 5 5\n"
                           "light point position 0.25 1.125 0.0625 intensity 0.5 0.5 0.5\n"
                           "light point position 0.25 0.125 0.0625 intensity 2e-8 3e-8 4e-8\n"
                           "light point position 0.25 0.125 0.0625 intensity 7 7 7\n"
                           "medium a sigma_a 0.2 0.2 0.2 sigma_s 0.5 0.6 0.7 g 0.6\n"
                           "medium b sigma_a 0.1 0.1 0.1 sigma_s 0.3 0.3 0.3 g -0.3\n"
                           "sphere center 0 0 0 radius 1 medium a\n"
                           "sphere center 0.5 0 0 radius 1 medium b\n");
    /* the third light 1 above x; the fourth nearer to x than
       LIGHT_MIN_DISTANCE, where r is that distance; the fifth at x itself,
       where it has no direction and adds nothing */
    vr_vec3 x = v3(0.25, 0.125, 0.0625), w_camera = v3(-1, 0, 0), expected = v3s(0);
    wrong_solution wrong[7] = {{{0, 0, 0}, "no 1/r^2: the light's intensity I falls off with the squared distance"},
                               {{0, 0, 0}, "the sign of g flipped, or cos_theta taken as dot(w_light, -w_camera)"},
                               {{0, 0, 0}, "sigma_s of each medium without its density d_k"},
                               {{0, 0, 0}, "r not clamped: a light nearer than LIGHT_MIN_DISTANCE counts as at that distance"},
                               {{0, 0, 0}, "the light's L without T_shadow: L = I T_shadow / r^2 (next_light)"},
                               {{0, 0, 0}, "g ignored: each medium's f_p is Henyey-Greenstein of its own g, not 1 / (4 pi)"},
                               {{0, 0, 0}, "1/r where 1/r^2 belongs: the light's I falls off with the squared distance"}};
    double d[2] = {0.7, 1.3};
    vr_vec3 sigma_t_a, sigma_t_b, sigma_s_a, sigma_s_b;  /* the scene's: the grader's runs scale them */
    rng rnd = rng_for_pixel(0, 0);
    march m;
    int i;
    (void)state;
    sigma_s_a = s->media[0].sigma_s, sigma_t_a = add(s->media[0].sigma_a, sigma_s_a);
    sigma_s_b = s->media[1].sigma_s, sigma_t_b = add(s->media[1].sigma_a, sigma_s_b);
    s->lights[3].position = add(x, v3(0, 0.5 * LIGHT_MIN_DISTANCE, 0));
    s->lights[4].position = x;  /* (the grader's runs move each light a little) */
    march_begin(&m, ctx(s), ray_of(-5, 0.125, 0.0625, 1, 0, 0), 0, INFINITY, 0.1, 0.5, 0);
    do assert_true(march_next(&m));
    while (m.n < 2);  /* the span where both media are */
    for (i = 0; i < s->n_lights - 1; i++) {
        vr_vec3 to_light = sub(s->lights[i].position, x), w_light = normalize(to_light), f = v3s(0);
        double r2 = max2(dot(to_light, to_light), LIGHT_MIN_DISTANCE * LIGHT_MIN_DISTANCE);
        vr_vec3 tau = add(scale(sigma_t_a, chord_to_exit(x, w_light, v3(0, 0, 0), 1)),
                          scale(sigma_t_b, chord_to_exit(x, w_light, v3(0.5, 0, 0), 1)));
        if (i == 3) tau = scale(add(sigma_t_a, sigma_t_b), length(to_light));  /* the fourth light is inside both */
        f = add(scale(sigma_s_a, d[0] * hg_reference(0.6, dot(w_camera, w_light))),
                scale(sigma_s_b, d[1] * hg_reference(-0.3, dot(w_camera, w_light))));
        expected = add(expected, mul(f, mul(scale(s->lights[i].intensity, 1 / r2), exp_neg(tau))));
        wrong[0].value = add(wrong[0].value, mul(f, mul(s->lights[i].intensity, exp_neg(tau))));
        f = add(scale(sigma_s_a, d[0] * hg_reference(-0.6, dot(w_camera, w_light))),
                scale(sigma_s_b, d[1] * hg_reference(0.3, dot(w_camera, w_light))));
        wrong[1].value = add(wrong[1].value, mul(f, mul(scale(s->lights[i].intensity, 1 / r2), exp_neg(tau))));
        f = add(scale(sigma_s_a, hg_reference(0.6, dot(w_camera, w_light))),
                scale(sigma_s_b, hg_reference(-0.3, dot(w_camera, w_light))));
        wrong[2].value = add(wrong[2].value, mul(f, mul(scale(s->lights[i].intensity, 1 / r2), exp_neg(tau))));
        f = add(scale(sigma_s_a, d[0] * hg_reference(0.6, dot(w_camera, w_light))),
                scale(sigma_s_b, d[1] * hg_reference(-0.3, dot(w_camera, w_light))));
        wrong[3].value = add(wrong[3].value, mul(f, mul(scale(s->lights[i].intensity, 1 / dot(to_light, to_light)),
                                                        exp_neg(tau))));
        wrong[4].value = add(wrong[4].value, mul(f, scale(s->lights[i].intensity, 1 / r2)));
        wrong[6].value = add(wrong[6].value, mul(f, mul(scale(s->lights[i].intensity, 1 / sqrt(r2)), exp_neg(tau))));
        f = scale(add(scale(sigma_s_a, d[0]), scale(sigma_s_b, d[1])), 1 / (4 * PI));
        wrong[5].value = add(wrong[5].value, mul(f, mul(scale(s->lights[i].intensity, 1 / r2), exp_neg(tau))));
    }
    assert_true(min3(expected) > 0.01);
    /* and the shadow rays march: with jitter off, the midpoint of each step */
    s->media[1].density.kind = VR_DENSITY_NOISE;
    s->march.jitter = 0;
    s->march.shadow_step = 0.3;
    for (i = 0; i < s->n_lights - 1; i++) {
        vr_vec3 to_light = sub(s->lights[i].position, x);
        double dist = length(to_light);
        ray r = {x, scale(to_light, 1 / dist)};
        rng drawing = rnd;  /* what a shadow ray that draws its offset draws */
        wrong_solution shadow[3] = {
            {{0, 0, 0}, "the shadow ray marched with the camera's step (march step), not its own shadow_step"},
            {{0, 0, 0}, "the shadow ray's offset xi drawn with jitter off, where it is 0.5"},
            {{0, 0, 0}, "T_shadow = exp(+tau): the shadow ray's T is exp(-tau)"}};
        vr_vec3 tau = tau_summed(s, r, 0, dist, 0.3, 0.5, TAU_RIGHT), T;
        shadow[0].value = exp_neg(tau_summed(s, r, 0, dist, s->march.step, 0.5, TAU_RIGHT));
        shadow[1].value = exp_neg(tau_summed(s, r, 0, dist, 0.3, rng_uniform(&drawing), TAU_RIGHT));
        shadow[2].value = vexp(tau);
        T = shadow_transmittance(ctx_rr(s, &rnd, 1), x, r.dir, dist);
        expect_rgb("T_shadow", T, exp_neg(tau), 1e-12, shadow, COUNT(shadow));
    }
    {
        /* and with jitter on, each shadow ray draws its own offset xi: T
           differs from one ray to the next */
        vr_vec3 to_light = sub(s->lights[0].position, x);
        double dist = length(to_light), first = 0;
        int k, differ = 0, shadow_rays_draw_their_own_offset;
        render_context *c = ctx_rr(s, &rnd, 1);
        roulette_weight(c, 0);  /* no roulette: its T would differ anyway */
        s->march.jitter = 1;
        for (k = 0; k < 16; k++) {
            double T = shadow_transmittance(c, x, scale(to_light, 1 / dist), dist).x;
            if (k == 0) first = T;
            else differ += T != first;
        }
        shadow_rays_draw_their_own_offset = differ >= 8;
        check_noisy(shadow_rays_draw_their_own_offset, "T_shadow is the same for %d of 15 shadow rays with jitter on:"
                    " each shadow ray draws its own offset xi (rng_uniform(ctx->rnd)), not a fixed one", 15 - differ);
        assert_true(shadow_rays_draw_their_own_offset);
    }
    s->media[1].density.kind = VR_DENSITY_CONSTANT;
    s->march.jitter = 1;
    ctx_rr(s, &rnd, 1);  /* m's context */
    expect_rgb("S", in_scattering(&m, d, x, w_camera), expected, 1e-12, wrong, COUNT(wrong));
    vr_scene_free(s);
}

static void lambertian_surface_should_match_closed_form(void **state)
{
    /* L = albedo / pi * sum_lights I cos_theta / r^2 at the point p, seen
       straight from above; the third light is below the floor, behind its
       surface; the fourth lies exactly 1 above p; the fifth is at p itself,
       where it has no direction and adds nothing */
    vr_scene *s = scene_of("camera eye 0 5 0 target 0 0 0 up 0 0 -1\n"
                           "light point position 2 2 0 intensity 8 8 8\n"
                           "light point position -1 3 1 intensity 1 2 3\n"
                           "light point position 0 -0.5 0 intensity 9 9 9\n"
                           "light point position 0.5 1 -0.25 intensity 0.5 0.5 0.5\n"
                           "light point position 0.5 0 -0.25 intensity 4 4 4\n"
                           "material white diffuse 0.5 0.25 1\n"
                           "box min -10 -1 -10 max 10 0 10 material white\n");
    rng rnd = rng_for_pixel(0, 0);
    vr_vec3 p = v3(0.5, 0, -0.25), expected = v3s(0), albedo = s->materials[0].albedo;
    wrong_solution wrong[5] = {
        {{0, 0, 0}, "cos_theta not clamped: a light behind the surface (cos_theta <= 0) brings nothing"},
        {{0, 0, 0}, "no cos_theta: Lambert's cosine dot(n, w_light) weights each light's I T / r^2"},
        {{0, 0, 0}, "cos_theta = dot(n, to_light), to_light not normalised: w_light is its unit vector"},
        {{0, 0, 0}, "cos_theta = dot(n, -w_light): w_light points from the surface to the light"},
        {{0, 0, 0}, "the last light alone: shade_surface() sums the light of every light"}};
    int i;
    (void)state;
    s->lights[3].position = add(p, v3(0, 1, 0));
    s->lights[4].position = p;  /* (the grader's runs move each light a little) */
    for (i = 0; i < 4; i++) {
        vr_vec3 to_light = sub(s->lights[i].position, p);
        double r2 = dot(to_light, to_light), cos_theta = to_light.y / sqrt(r2);
        if (cos_theta > 0) expected = add(expected, scale(s->lights[i].intensity, cos_theta / r2));
    }
    for (i = 0; i < s->n_lights; i++) {  /* the wrong solutions' sums: nothing shadows a light of the floor's */
        vr_vec3 to_light = sub(s->lights[i].position, p), I = s->lights[i].intensity;
        double dist = length(to_light), cos_theta = to_light.y / dist, r2 = max2(dist, LIGHT_MIN_DISTANCE);
        r2 *= r2;
        if (dist == 0) continue;
        wrong[0].value = add(wrong[0].value, scale(I, cos_theta / r2));
        wrong[1].value = add(wrong[1].value, scale(I, 1 / r2));
        if (to_light.y > 0) wrong[2].value = add(wrong[2].value, scale(I, to_light.y / r2));
        if (-cos_theta > 0) wrong[3].value = add(wrong[3].value, scale(I, -cos_theta / r2));
        if (cos_theta > 0) wrong[4].value = scale(I, cos_theta / r2);
    }
    for (i = 0; i < 5; i++) wrong[i].value = scale(mul(albedo, wrong[i].value), 1 / PI);
    expect_rgb("L", radiance(s, ray_of(0.5, 5, -0.25, 0, -1, 0), &rnd), scale(mul(v3(0.5, 0.25, 1), expected), 1 / PI),
               1e-12, wrong, COUNT(wrong));
    vr_scene_free(s);
}

static void surface_inside_fog_should_be_attenuated_both_ways(void **state)
{
    /* an absorbing slab y in [0.5, 1.5] lies on the camera ray and on the
       shadow ray: L = exp(-0.7) * albedo/pi * I/r^2 * exp(-0.7) */
    vr_scene *s = scene_of("camera eye 0 5 0 target 0 0 0 up 0 0 -1\n"
                           "light point position 0 2 0 intensity 8 8 8\n"
                           "material white diffuse 0.5 0.5 0.5\n"
                           "medium fog sigma_a 0.7 0.7 0.7 sigma_s 0 0 0\n"
                           "box min -10 -1 -10 max 10 0 10 material white\n"
                           "box min -10 0.5 -10 max 10 1.5 10 medium fog\n");
    rng rnd = rng_for_pixel(0, 0);
    vr_vec3 T = exp_neg(add(s->media[0].sigma_a, s->media[0].sigma_s));  /* 1 thick: the grader's runs scale sigma */
    wrong_solution once = {{0, 0, 0}, "the surface's light attenuated once: t->surface is T_camera times shade_surface()"};
    (void)state;
    s->lights[0].position = v3(0, 2, 0);  /* (the grader's runs move each light a little) */
    once.value = mul(T, scale(mul(s->materials[0].albedo, s->lights[0].intensity), 1 / (4 * PI)));
    expect_rgb("L", radiance(s, ray_of(0, 5, 0, 0, -1, 0), &rnd), v3s(exp(-1.4) * 0.5 / PI * 8 / 4), 1e-12, &once, 1);
    vr_scene_free(s);
}

static void opaque_blockers_should_cast_hard_shadows(void **state)
{
    vr_scene *s = scene_of("camera eye 0 5 0 target 0 0 0 up 0 0 -1\n"
                           "light point position 0 2 0 intensity 8 8 8\n"
                           "material white diffuse 0.5 0.5 0.5\n"
                           "medium fog sigma_a 0 0 0 sigma_s 1 1 1\n"
                           "box min -10 -1 -10 max 10 0 10 material white\n"
                           "sphere center 0 1 0 radius 0.2 material white\n"
                           "sphere center 0.5 1.5 0 radius 0.1 medium fog\n");
    rng rnd = rng_for_pixel(0, 0);
    march m;
    double d[1] = {1};
    (void)state;
    /* in-scattering at a point whose light is blocked is 0 */
    march_begin(&m, ctx(s), ray_of(0.5, 1.5, -1, 0, 0, 1), 0, INFINITY, 0.1, 0.5, 0);
    assert_true(march_span(&m));
    assert_int_equal(m.n, 1);
    ctx_rr(s, &rnd, 1);  /* m's context */
    assert_rgb_near(in_scattering(&m, d, v3(0, 0.5, 0), v3(0, 1, 0)), v3s(0), 0);
    assert_true(in_scattering(&m, d, v3(0.5, 1.5, 0), v3(0, 1, 0)).x > 0);
    vr_scene_free(s);
}

static void surfaces_should_be_dark_behind_an_opaque_blocker(void **state)
{
    vr_scene *s = scene_of("camera eye 0 5 0 target 0 0 0 up 0 0 -1\n"
                           "light point position 0 2 0 intensity 8 8 8\n"
                           "material white diffuse 0.5 0.5 0.5\n"
                           "box min -10 -1 -10 max 10 0 10 material white\n"
                           "sphere center 0 1 0 radius 0.2 material white\n");
    rng rnd = rng_for_pixel(0, 0);
    (void)state;
    /* the floor below the blocker is dark; a point beside it is lit */
    assert_rgb_near(shade_surface(ctx_rr(s, &rnd, 1), &(hit){0, v3(0, 0, 0), v3(0, 1, 0), 0}), v3s(0), 0);
    assert_true(shade_surface(ctx_rr(s, &rnd, 1), &(hit){0, v3(3, 0, 0), v3(0, 1, 0), 0}).x > 0);
    vr_scene_free(s);
}

static void radiance_should_add_attenuated_background(void **state)
{
    /* pure absorber in front of a background: L = T * background */
    vr_scene *s = scene_of("camera eye -5 0 0 target 0 0 0\nbackground 0.5 1 2\n"
                           "medium m sigma_a 0.3 0.5 0.7 sigma_s 0 0 0\n"
                           "box min 0 -1 -1 max 2 1 1 medium m\n");
    rng rnd = rng_for_pixel(0, 0);
    vr_vec3 tau = scale(s->media[0].sigma_a, 2);  /* the scene's: the grader's runs scale it */
    wrong_solution wrong[2] = {{{0, 0, 0}, "the background not attenuated: it is seen through the media, T_camera times it"},
                               {{0, 0, 0}, "T_camera = exp(+tau): the media attenuate the background, T = exp(-tau)"}};
    (void)state;
    wrong[0].value = s->background;
    wrong[1].value = mul(s->background, vexp(tau));
    expect_rgb("L", radiance(s, ray_of(-5, 0, 0, 1, 0, 0), &rnd), mul(v3(0.5, 1, 2), exp_neg(v3(0.6, 1.0, 1.4))), 1e-12,
               wrong, COUNT(wrong));
    vr_scene_free(s);
}

/* The midpoint rule along noise_scene's chord, t in [4, 6], its steps laid
   out as the march lays them (step_count, step_length): the test's own
   sum, not optical_depth()'s. */
static double noise_tau_midpoint(const vr_scene *s, double dt)
{
    double step = dt, sum = 0;
    long j, n = step_count(2.0, &step);
    for (j = 0; j < n; j++) {
        double dz = step_length(j, n, 2.0, step), t = 4 + (double)j * step + 0.5 * dz;
        sum += 2 * density_at(NULL, &s->media[0], &s->objects[0], v3(t - 5, 0, 0)) * dz;
    }
    return sum;
}

static void jitter_off_should_use_the_midpoint(void **state)
{
    vr_scene *s = scene_of(noise_scene);
    rng a = rng_for_pixel(1, 1), b = rng_for_pixel(99, 5);
    ray_terms T1, T2;
    (void)state;
    s->march.jitter = 0;
    s->march.step = 0.3;
    march_camera_ray(ctx_rr(s, &a, 1), ray_of(-5, 0, 0, 1, 0, 0), 0, INFINITY, &T1);
    march_camera_ray(ctx_rr(s, &b, 1), ray_of(-5, 0, 0, 1, 0, 0), 0, INFINITY, &T2);
    assert_true(T1.T_camera.x == T2.T_camera.x);  /* no random numbers involved */
    assert_true(T1.T_camera.x < 0.5);
    assert_near(T1.T_camera.x, exp(-noise_tau_midpoint(s, 0.3)), 1e-12);
    vr_scene_free(s);
}

/* Russian roulette must not change what the march converges to: the mean
   of many roulette marches equals the plain march within 5 standard
   errors, while they take fewer steps. */
static void russian_roulette_should_keep_the_camera_march_unbiased(void **state)
{
    /* an emitting slab of optical depth 40: L = e / sigma_t (1 - exp(-40)) */
    vr_scene *s = scene_of("camera eye -5 0 0 target 0 0 0\nmarch step 0.05\n"
                           "medium m sigma_a 20 20 20 sigma_s 0 0 0 emission 5 5 5\n"
                           "box min 0 -1 -1 max 2 1 1 medium m\n");
    const int N = 20000;
    double sum = 0, sum2 = 0, mean, se;
    double steps = 0;
    int k;
    (void)state;
    for (k = 0; k < N; k++) {
        rng rnd = rng_for_pixel(11, (uint64_t)k);
        ray_terms T;
        double L = march_camera_ray(ctx_rr(s, &rnd, 1), ray_of(-5, 0, 0, 1, 0, 0), 0, INFINITY, &T).x;
        sum += L;
        sum2 += L * L;
        steps += T.steps;
    }
    mean = sum / N;
    se = sqrt((sum2 / N - mean * mean) / (N - 1));
    assert_near(mean, 5 / 20.0 * (1 - exp(-40)), 5 * se + 1e-12);
    assert_true(steps / N < 10);  /* of 40 */
    vr_scene_free(s);
}

/* The camera's T is a running product that carries the roulette's weight:
   a march that survives the roulette goes on with T / q. The mean T of
   many marches through an absorber of optical depth 6 (T = exp(-6) <
   RR_THRESHOLD, so the roulette plays) is exp(-6) within 5 standard
   errors. A T recomputed from the optical depth, exp(-tau), drops the 1/q
   and comes out low. */
static void camera_roulette_should_keep_the_transmittance_unbiased(void **state)
{
    vr_scene *s = scene_of("camera eye -5 0 0 target 0 0 0\nmarch step 0.05\n"
                           "medium m sigma_a 3 3 3 sigma_s 0 0 0\n"
                           "box min 0 -1 -1 max 2 1 1 medium m\n");
    const int N = 20000;
    const double expected = exp(-6);
    double sum = 0, sum2 = 0, mean, se;
    int k;
    (void)state;
    for (k = 0; k < N; k++) {
        rng rnd = rng_for_pixel(13, (uint64_t)k);
        ray_terms T;
        march_camera_ray(ctx_rr(s, &rnd, 1), ray_of(-5, 0, 0, 1, 0, 0), 0, INFINITY, &T);
        sum += T.T_camera.x;
        sum2 += T.T_camera.x * T.T_camera.x;
    }
    mean = sum / N;
    se = sqrt(fmax(sum2 / N - mean * mean, 0) / (N - 1));
    probe_mean("the mean T_camera", mean, se);
    check_noisy(fabs(mean - expected) <= 5 * se + 1e-12, "the mean T_camera of %d marches through an optical depth of 6 is %.6g, expected exp(-6) = %.6g"
                 " (standard error %.2g)%s", N, mean, expected, se,
                 mean < expected && mean > 0 ? ": probably T recomputed as exp(-tau), which loses the roulette's"
                 " weight 1/q; T is a running product, multiplied by each step's exp(-sigma_t dz)" : "");
    vr_scene_free(s);
}

static void russian_roulette_should_keep_shadow_transmittance_unbiased(void **state)
{
    /* through a noise sphere of tau about 6, sample positions fixed; a
       shadow ray whose camera ray has T_camera = 0.05 left plays from
       T < 0.01 / 0.05 on: shorter, and unbiased all the same */
    vr_scene *s = scene_of("camera eye -5 0 0 target 0 0 0\nmarch shadow_step 0.05 jitter off\n"
                           "medium m sigma_a 1.5 1.5 1.5 sigma_s 1.5 1.5 1.5 density noise scale 1.2 octaves 2 amplitude 0.8 seed 3\n"
                           "sphere center 0 0 0 radius 1 medium m\n");
    const int N = 100000;
    const double T_camera[2] = {1, 0.05}, max_steps[2] = {38, 21};  /* of 40; about 36 and 18 */
    ray r = ray_of(-1.5, 0, 0, 1, 0, 0);
    double plain = exp(-optical_depth(ctx(s), r, 0, 4.5, 0.05, 0.5).x);
    int i, k;
    (void)state;
    for (i = 0; i < 2; i++) {
        uint64_t steps_before = tc.stats.shadow_steps;
        double sum = 0, sum2 = 0, mean, se;
        for (k = 0; k < N; k++) {
            rng rnd = rng_for_pixel(12, (uint64_t)k);
            double T = shadow_transmittance(ctx_rr(s, &rnd, T_camera[i]), r.origin, r.dir, 4.5).x;
            sum += T;
            sum2 += T * T;
        }
        mean = sum / N;
        se = sqrt((sum2 / N - mean * mean) / (N - 1));
        assert_true(se > 0);  /* the roulette did play */
        assert_near(mean, plain, 5 * se);
        assert_true((double)(tc.stats.shadow_steps - steps_before) / N < max_steps[i]);
    }
    vr_scene_free(s);
}

/* ----------------------------------------------------------------------
   >>cache
   ---------------------------------------------------------------------- */

/* A puff lit from the side; cache_scene adds a ball whose hard shadow
   crosses it. */
#define PUFF_SCENE "image 24 18\nspp 4\ncamera eye 0 0 4 target 0 0 0 fov 40\n"        \
                   "march step 0.02 shadow_step 0.02 jitter off light_cache 32\n"          \
                   "light point position 3 1 0 intensity 200 200 200\n"                   \
                   "medium m sigma_a 0.5 0.5 0.5 sigma_s 2 2 2 density puff\n"            \
                   "sphere center 0 0 0 radius 1 medium m\n"
static const char cache_scene[] = PUFF_SCENE "material ball diffuse 0.5 0.5 0.5\n"
                                             "sphere center 1.8 0.6 0 radius 0.25 material ball\n";

static void cache_nodes_should_hold_the_marched_shadow_transmittance(void **state)
{
    /* inside the medium, a node holds exp(-tau) of the plain march to the
       light (jitter off: xi = 0.5 too), the media only: in the ball's
       shadow it is the same as beside it, for the lookup tests the light's
       visibility itself */
    vr_scene *s = scene_of(cache_scene);
    struct vr_cache *cache = cache_build(s, 2);
    const cache_grid *g = &cache->grid[0];
    int i, j, k, res = g->res, shadowed = 0, skipped = 0;
    (void)state;
    assert_int_equal(res, 32);
    for (k = 0; k < res; k += 7)
        for (j = 0; j < res; j += 5)
            for (i = 0; i < res; i += 3) {
                vr_vec3 x = add(g->lo, mul(sub(g->hi, g->lo), v3(i / 31.0, j / 31.0, k / 31.0)));
                vr_vec3 w = normalize(sub(s->lights[0].position, x)), T;
                float tau[CACHE_FLOATS];
                double dist = length(sub(s->lights[0].position, x));
                ray r;
                if (length(x) > 1) {  /* outside the medium: continued values, or none (node_reach) */
                    skipped += length(x) > 1 + sqrt(12) / 31;
                    continue;
                }
                r.origin = x;
                r.dir = w;
                interpolated_tau(g, x, tau);  /* at a node: the node's own value */
                T = vexp(v3(-tau[0], -tau[1], -tau[2]));
                assert_rgb_near(T, exp_neg(optical_depth(ctx(s), r, 0, dist, 0.02, 0.5)), 1e-6);
                shadowed += nearest_surface(s, r, hit_epsilon(x), dist, NULL);
            }
    assert_true(shadowed > 0);  /* the ball's shadow is in the grid */
    assert_true(skipped > 0);   /* and some of the box's corners were skipped */
    cache_free(cache, s->n_objects);
    vr_scene_free(s);
}

static void cached_transmittance_should_interpolate_trilinearly(void **state)
{
    /* a grid holding tau = -0.4 + 0.2 x + 0.3 y + 0.15 z returns exp(-tau)
       everywhere inside where tau >= 0, 1 where it is below (the nodes
       outside a medium may hold negative values), and the nearest face's
       values outside; its cells are 1, 2 and 0.5 units long along x, y, z */
    cache_grid g;
    float node[CACHE_FLOATS * 4 * 4 * 4];
    vr_vec3 T;
    int n, clamped = 0;
    rng rnd = rng_for_pixel(4, 4);
    (void)state;
    g.lo = v3(0, 0, 2);
    g.hi = v3(3, 6, 3.5);
    g.cells = v3(1, 0.5, 2);
    g.res = 4;
    g.node = node;
    g.marched = NULL;  /* no cell is marched */
    for (n = 0; n < 64; n++) {
        vr_vec3 x = add(g.lo, v3(n % 4, 2 * (n / 4 % 4), 0.5 * (n / 16)));
        node[CACHE_FLOATS * n] = node[CACHE_FLOATS * n + 1] = node[CACHE_FLOATS * n + 2] =
            (float)(-0.4 + 0.2 * x.x + 0.3 * x.y + 0.15 * (x.z - 2));
    }
    for (n = 0; n < 1000; n++) {
        vr_vec3 x = add(g.lo, v3(3 * rng_uniform(&rnd), 6 * rng_uniform(&rnd), 1.5 * rng_uniform(&rnd)));
        double tau = -0.4 + 0.2 * x.x + 0.3 * x.y + 0.15 * (x.z - 2);
        assert_true(cached_transmittance(&g, x, &T));
        assert_near(T.y, exp(-fmax(tau, 0)), 1e-6);
        clamped += tau < 0;
    }
    assert_true(clamped > 10);
    assert_true(cached_transmittance(&g, v3(9, 1, 3), &T));
    assert_near(T.x, exp(-(-0.4 + 0.2 * 3 + 0.3 * 1 + 0.15 * 1)), 1e-6);
    assert_true(cached_transmittance(&g, v3(1, -4, 9), &T));
    assert_near(T.x, exp(-(-0.4 + 0.2 * 1 + 0.15 * 1.5)), 1e-6);
}

static void light_cache_image_should_match_brute_force_within_one_percent(void **state)
{
    /* jitter off and a thin medium (no roulette): both renders draw the same
       random numbers, so their difference is the cache's own error */
    vr_scene *s = scene_of(PUFF_SCENE);
    vr_stats stats;
    vr_options opt;
    vr_error err;
    size_t i, n = (size_t)24 * 18 * 3;
    float *cached = malloc(n * sizeof *cached), *brute;
    double error, mean = 0;
    (void)state;
    memset(&opt, 0, sizeof opt);
    opt.stats = &stats;
    assert_int_equal(vr_render(s, &opt, cached, &err), VR_OK);
    /* O(N): T_shadow comes from the grid but in the cells that are marked
       (a few march steps each), where brute force marches about 50 a camera step */
    if (!(stats.shadow_steps < 2 * stats.camera_steps))
        fail_msg("%.2f shadow steps a camera step", (double)stats.shadow_steps / (double)stats.camera_steps);
    s->march.light_cache = 0;
    brute = render_with(s, 0, 0);
    for (i = 0; i < n; i++) mean += brute[i] / n;
    error = relative_rmse(cached, brute, n);
    if (!(mean > 0.05 && error < 0.01 && error > 0))  /* error > 0: it is an approximation */
        fail_msg("mean %g, relative RMSE of the cache %g", mean, error);
    free(cached); free(brute);
    vr_scene_free(s);
}

/* The light cache's own error in an image: each pixel's centre ray (jitter
   off) is marched once, and at every step the in-scattering that a render
   with the cache computes (in_scattering) is set against the same light
   with T_shadow exact: the light's visibility times exp(-tau), tau marched
   from the step with no roulette. No random number is drawn, so the two
   images differ by the cache's error alone. Returns their relative RMSE
   (the scene's one medium is isotropic, so S = sigma_s I T_shadow / (4 pi r^2)). */
static double cache_error_in_image(const char *text)
{
    vr_scene *s = scene_of(text);
    struct vr_cache *cache = cache_build(s, 2);
    render_context cached = context_of(s, cache, NULL), exact = context_of(s, NULL, NULL);
    camera_frame cam = camera_frame_of(s);
    const vr_medium *fog = &s->media[0];
    double se = 0, sum = 0, n;
    int x, y;
    assert_non_null(cache);
    assert_true(fog->g == 0);
    for (y = 0; y < s->height; y++)
        for (x = 0; x < s->width; x++) {
            ray r = camera_ray(&cam, x + 0.5, y + 0.5);
            hit h;
            march m;
            double d[VR_MAX_OBJECTS], L_cached = 0, L_exact = 0, T = 1;
            int on_surface = nearest_surface(s, r, hit_epsilon(r.origin), INFINITY, &h);
            march_begin(&m, &cached, r, 0, on_surface ? h.t : INFINITY, s->march.step, 0.5, 0);
            while (march_next(&m)) {
                vr_vec3 p = ray_at(r, m.z), to = sub(s->lights[0].position, p);
                vr_vec3 sigma_t = extinction_at(&m, p, d);
                double dist = length(to), weight = step_weight(sigma_t.y, m.dz), T_shadow;
                rng rnd = rng_for_pixel(0, 0);
                ray shadow;
                shadow.origin = p;
                shadow.dir = scale(to, 1 / dist);
                T_shadow = nearest_surface(s, shadow, hit_epsilon(p), dist, NULL) ? 0 :
                           exp(-optical_depth(&exact, shadow, 0, dist, s->march.shadow_step, 0.5).y);
                cached.rnd = &rnd;  /* and no roulette: its weight is 0 */
                L_cached += T * in_scattering(&m, d, p, scale(r.dir, -1)).y * weight;
                L_exact += T * d[0] * fog->sigma_s.y / (4 * PI) * s->lights[0].intensity.y / (dist * dist) *
                           T_shadow * weight;
                T *= exp(-sigma_t.y * m.dz);
            }
            se += (L_cached - L_exact) * (L_cached - L_exact);
            sum += L_exact;
        }
    n = (double)s->width * s->height;
    cache_free(cache, s->n_objects);
    vr_scene_free(s);
    return sqrt(se / n) / (sum / n);
}

/* sigma_t 20 in a ball of radius 1 lit from the side: the light goes in
   about 1 / sigma_t = 0.05, less than a cell (0.065), so the image is the
   lit rim, where tau has a kink at the boundary (0 outside the medium). */
static void light_cache_should_match_exact_shadows_at_a_dense_lit_boundary(void **state)
{
    double error = cache_error_in_image(
        "image 32 24\ncamera eye 0 0 4 target 0 0 0 fov 40\n"
        "march step 0.005 shadow_step 0.005 jitter off light_cache 32\n"
        "light point position 4 1 0 intensity 100 100 100\n"
        "medium m sigma_a 2 2 2 sigma_s 18 18 18\nsphere center 0 0 0 radius 1 medium m\n");
    (void)state;
    if (!(error < 0.01)) fail_msg("relative RMSE of the cache %.4f", error);
}

/* An opaque ball inside fog, lit from above: its shadow in the fog is
   where the light's visibility is 0, an edge that no grid of nodes can
   hold sharper than a cell. */
static void light_cache_should_keep_an_opaque_balls_shadow_in_fog(void **state)
{
    double error = cache_error_in_image(
        "image 32 24\ncamera eye 0 0 5 target 0 0 0 fov 40\n"
        "march step 0.02 shadow_step 0.02 jitter off light_cache 16\n"
        "light point position 0.3 1.8 0.2 intensity 20 20 20\nmaterial ball diffuse 0.5 0.5 0.5\n"
        "medium m sigma_a 0.2 0.2 0.2 sigma_s 1 1 1\n"
        "box min -1.5 -1.5 -0.5 max 1.5 1.5 0.5 medium m\nsphere center 0 0.6 0 radius 0.3 material ball\n");
    (void)state;
    if (!(error < 0.01)) fail_msg("relative RMSE of the cache %.4f", error);
}

/* ----------------------------------------------------------------------
   >>phase
   ---------------------------------------------------------------------- */

/* Henyey-Greenstein as known wrong solutions of phase_hg() write it; and
   HG_TESTED, phase_hg() itself. */
enum { HG_SIGN, HG_NO_4PI, HG_NUMERATOR, HG_POWER_1, HG_SQRT, HG_2PI, HG_WRONGS, HG_TESTED = HG_WRONGS };
static const char *const hg_mistakes[HG_WRONGS] = {
    "the sign of g cos_theta flipped (cos_theta = dot(w_camera, w_light) is -1 for light going straight on)",
    "no 1 / (4 pi): f_p integrates to 1 over the sphere",
    "(1 + g^2) in the numerator, where (1 - g^2) belongs",
    "pow(denom, 3/2), which is pow(denom, 1) in C (integer division): the exponent is 1.5",
    "sqrt(denom) alone, where denom^(3/2) = denom sqrt(denom) belongs",
    "1 / (2 pi) where 1 / (4 pi) belongs"};

static double hg_as(int how, double g, double cos_theta)
{
    double denom = 1 + g * g + 2 * g * cos_theta, flipped = 1 + g * g - 2 * g * cos_theta;
    switch (how) {
    case HG_SIGN: return (1 - g * g) / (4 * PI * flipped * sqrt(flipped));
    case HG_NO_4PI: return (1 - g * g) / (denom * sqrt(denom));
    case HG_NUMERATOR: return (1 + g * g) / (4 * PI * denom * sqrt(denom));
    case HG_POWER_1: return (1 - g * g) / (4 * PI * denom);
    case HG_SQRT: return (1 - g * g) / (4 * PI * sqrt(denom));
    case HG_2PI: return (1 - g * g) / (2 * PI * denom * sqrt(denom));
    default: return phase_hg(g, cos_theta);
    }
}

/* What each wrong solution gives for a value of Henyey-Greenstein, computed
   by f(how, g, arg) as the test computes the value from phase_hg() (how =
   HG_TESTED). */
static void wrong_hg(wrong_number wrong[HG_WRONGS], double (*f)(int how, double g, const void *arg), double g,
                     const void *arg)
{
    int how;
    for (how = 0; how < HG_WRONGS; how++) {
        wrong[how].value = f(how, g, arg);
        wrong[how].mistake = hg_mistakes[how];
    }
}

/* 2 pi integral_{-1}^{1} f(mu) w(mu) dmu by Simpson's rule with 200000
   intervals, w = 1, or -mu where *weight_by_cosine. */
static double integrate_over_sphere(int how, double g, const void *weight_by_cosine)
{
    const int n = 200000;
    double sum = 0, h = 2.0 / n;
    int i;
    for (i = 0; i <= n; i++) {
        double mu = -1 + i * h, f = hg_as(how, g, mu) * (*(const int *)weight_by_cosine ? -mu : 1);
        sum += f * (i == 0 || i == n ? 1 : (i % 2 ? 4 : 2));
    }
    return 2 * PI * sum * h / 3;
}

static double hg_at(int how, double g, const void *cos_theta) { return hg_as(how, g, *(const double *)cos_theta); }

static void phase_functions_should_integrate_to_one(void **state)
{
    static const int unweighted = 0;
    int k;
    (void)state;
    for (k = -9; k <= 9; k++) {
        double g = k / 10.0 + drawn(-0.04, 0.04), cos_theta;
        wrong_number wrong[HG_WRONGS];
        wrong_hg(wrong, integrate_over_sphere, g, &unweighted);
        expect_near("the integral of phase_hg(g, .) over the sphere", integrate_over_sphere(HG_TESTED, g, &unweighted),
                    1.0, 1e-6, wrong, COUNT(wrong));
        cos_theta = drawn(-1, 1);
        wrong_hg(wrong, hg_at, g, &cos_theta);
        graded_value("phase_hg(g, cos_theta) at a drawn cos_theta", phase_hg(g, cos_theta), 1e-12, wrong, COUNT(wrong));
    }
    {
        wrong_number wrong[3] = {{2, "1 / (2 pi) where 1 / (4 pi) belongs"},
                                 {PI * PI, "1.0 / 4 * PI, which is pi / 4: 1 / (4 pi) is 1.0 / (4 * PI)"},
                                 {4 * PI, "1, without 1 / (4 pi): f_p integrates to 1 over the sphere"}};
        expect_near("4 pi phase_isotropic()", 4 * PI * phase_isotropic(), 1.0, 1e-15, wrong, COUNT(wrong));
    }
}

/* The midpoint sum over a 2D (theta, phi) grid of directions w of
   f_p(g, dot(w_camera, w)) sin(theta) dtheta dphi. */
static double sum_over_directions(int how, double g, const void *w_camera)
{
    const int n_theta = 800, n_phi = 400;
    double sum = 0;
    int i, j;
    for (i = 0; i < n_theta; i++)
        for (j = 0; j < n_phi; j++) {
            double theta = (i + 0.5) * PI / n_theta, phi = (j + 0.5) * 2 * PI / n_phi;
            vr_vec3 w = v3(sin(theta) * cos(phi), sin(theta) * sin(phi), cos(theta));
            sum += hg_as(how, g, dot(*(const vr_vec3 *)w_camera, w)) * sin(theta) * (PI / n_theta) * (2 * PI / n_phi);
        }
    return sum;
}

static void phase_should_integrate_to_one_over_directions(void **state)
{
    /* a 2D (theta, phi) grid around an arbitrary w_camera: the dot product
       convention, not only the 1D formula, integrates to 1 */
    static const double gs[] = {-0.5, 0, 0.3, 0.7};
    vr_vec3 w_camera = normalize(v3(0.3, -0.5, 0.8));
    size_t gi;
    (void)state;
    for (gi = 0; gi < COUNT(gs); gi++) {
        double g = gs[gi] + drawn(-0.04, 0.04), cos_theta;
        wrong_number wrong[HG_WRONGS];
        wrong_hg(wrong, sum_over_directions, g, &w_camera);
        expect_near("the sum of phase_hg(g, dot(w_camera, w)) over directions w",
                    sum_over_directions(HG_TESTED, g, &w_camera), 1.0, 1e-4, wrong, COUNT(wrong));
        cos_theta = dot(w_camera, normalize(v3(drawn(-1, 1), drawn(-1, 1), drawn(-1, 1))));
        wrong_hg(wrong, hg_at, g, &cos_theta);
        graded_value("phase_hg(g, dot(w_camera, w_light)) at a drawn w_light", phase_hg(g, cos_theta), 1e-12, wrong,
                     COUNT(wrong));
    }
}

static void hg_mean_cosine_should_equal_g(void **state)
{
    static const int weighted = 1;
    int k;
    (void)state;
    /* mean of the deflection cosine, -dot(w_camera, w_light) */
    for (k = -9; k <= 9; k++) {
        double g = k / 10.0 + drawn(-0.04, 0.04);
        wrong_number wrong[HG_WRONGS];
        wrong_hg(wrong, integrate_over_sphere, g, &weighted);
        expect_near("the mean cosine of phase_hg(g, .)", integrate_over_sphere(HG_TESTED, g, &weighted), g, 1e-6, wrong,
                    COUNT(wrong));
    }
}

static void hg_at_g_zero_should_equal_isotropic(void **state)
{
    int k;
    (void)state;
    for (k = -10; k <= 10; k++) assert_near(phase_hg(0, k / 10.0), phase_isotropic(), 1e-15);
}

static void positive_g_should_scatter_forward(void **state)
{
    /* light travelling straight on: w_camera = -w_light, cos_theta = -1 */
    (void)state;
    if (phase_hg(0.7, 1) > phase_hg(0.7, -1))
        fail_msg("phase_hg(0.7, cos_theta) is larger at cos_theta = 1 (back to the light) than at -1 (straight on):"
                 " probably the sign of g cos_theta flipped (cos_theta = dot(w_camera, w_light))");
    assert_true(phase_hg(0.7, -1) > 100 * phase_hg(0.7, 1));
    assert_true(phase_hg(-0.7, 1) > 100 * phase_hg(-0.7, -1));
    assert_near(phase_hg(0.7, -1), phase_hg(-0.7, 1), 1e-12);  /* mirror symmetry */
    {
        double g = drawn(0.2, 0.9), cos_theta = -1;
        wrong_number wrong[HG_WRONGS];
        wrong_hg(wrong, hg_at, g, &cos_theta);
        graded_value("phase_hg(g, -1) at a drawn g", phase_hg(g, -1), 1e-12, wrong, COUNT(wrong));
        wrong_hg(wrong, hg_at, -g, &cos_theta);
        graded_value("phase_hg(-g, -1) at a drawn g", phase_hg(-g, -1), 1e-12, wrong, COUNT(wrong));
    }
}

/* ----------------------------------------------------------------------
   >>geometry
   ---------------------------------------------------------------------- */

static void ray_sphere_should_hit_from_outside_and_inside(void **state)
{
    double t0, t1;
    (void)state;
    assert_true(ray_sphere(ray_of(-5, 0, 0, 1, 0, 0), v3(0, 0, 0), 2, &t0, &t1));
    assert_near(t0, 3, 1e-12);
    assert_near(t1, 7, 1e-12);
    assert_true(ray_sphere(ray_of(0.5, 0, 0, 1, 0, 0), v3(0, 0, 0), 2, &t0, &t1));
    assert_near(t0, -2.5, 1e-12);
    assert_near(t1, 1.5, 1e-12);
    assert_false(ray_sphere(ray_of(-5, 2.01, 0, 1, 0, 0), v3(0, 0, 0), 2, &t0, &t1));
    /* a sphere behind the ray gives t1 < 0: no surface is hit */
    assert_true(ray_sphere(ray_of(5, 0, 0, 1, 0, 0), v3(0, 0, 0), 2, &t0, &t1));
    assert_true(t1 < 0);
}

static void ray_box_should_hit_from_outside_and_inside(void **state)
{
    double t0, t1;
    vr_vec3 lo = v3(-1, -2, -3), hi = v3(1, 2, 3);
    (void)state;
    assert_true(ray_box(ray_of(-5, 0, 0, 1, 0, 0), lo, hi, &t0, &t1));
    assert_near(t0, 4, 1e-12);
    assert_near(t1, 6, 1e-12);
    assert_true(ray_box(ray_of(0, 0, 0, 0, 0, -1), lo, hi, &t0, &t1));
    assert_near(t0, -3, 1e-12);
    assert_near(t1, 3, 1e-12);
    assert_true(ray_box(ray_of(-5, -5, 0, 1, 1, 0), lo, hi, &t0, &t1));  /* diagonal */
    assert_near(t0, 4 * sqrt(2), 1e-12);
    assert_near(t1, 6 * sqrt(2), 1e-12);
    assert_false(ray_box(ray_of(-5, 2.5, 0, 1, 0, 0), lo, hi, &t0, &t1));
    /* parallel to a slab, outside it / inside it, and exactly on a face */
    assert_false(ray_box(ray_of(-5, 0, 3.5, 1, 0, 0), lo, hi, &t0, &t1));
    assert_true(ray_box(ray_of(-5, 0, 2.9, 1, 0, 0), lo, hi, &t0, &t1));
    assert_true(ray_box(ray_of(-5, 2, 0, 1, 0, 0), lo, hi, &t0, &t1));
    assert_near(t1 - t0, 2, 1e-12);
}

static void surfaces_should_be_hit_from_inside_with_a_facing_normal(void **state)
{
    vr_scene *s = scene_of("camera eye 0 0 0 target 0 0 1\nmaterial m diffuse 1 1 1\n"
                           "sphere center 0 0 0 radius 2 material m\nbox min 5 -1 -1 max 6 1 1 material m\n");
    hit h;
    (void)state;
    assert_true(nearest_surface(s, ray_of(0, 0, 0, 0, 0, 1), HIT_EPSILON, INFINITY, &h));
    assert_near(h.t, 2, 1e-12);
    assert_rgb_near(h.normal, v3(0, 0, -1), 1e-12);  /* faces the origin, inside */
    assert_true(nearest_surface(s, ray_of(3, 0, 0, 1, 0, 0), HIT_EPSILON, INFINITY, &h));
    assert_near(h.t, 2, 1e-12);
    assert_int_equal(h.object, 1);
    assert_rgb_near(h.normal, v3(-1, 0, 0), 1e-12);
    assert_false(nearest_surface(s, ray_of(3, 0, 0, 1, 0, 0), HIT_EPSILON, 1.5, &h));  /* beyond t_max */
    vr_scene_free(s);
}

/* ----------------------------------------------------------------------
   >>density
   ---------------------------------------------------------------------- */

/* The puff as known wrong solutions of puff_profile() compute it, at p
   relative to o's centre. */
enum { PUFF_NOT_SQUARED, PUFF_LINEAR_R, PUFF_RADIUS_NOT_SQUARED, PUFF_NO_RADIUS, PUFF_FULL_EXTENTS, PUFF_NOT_CLAMPED,
       PUFF_WRONGS };
static const char *const puff_mistakes[PUFF_WRONGS] = {
    "(1 - r^2) not squared: the puff is (1 - r^2)^2",
    "(1 - r)^2 where (1 - r^2)^2 belongs",
    "r^2 = |p|^2 / R, where R^2 belongs",
    "r = |p| not divided by the radius R",
    "the box divided by its full extents, where its half extents belong (in_half_extents)",
    "not 0 outside (r >= 1), where (1 - r^2)^2 grows again"};

static double puff_as(int how, const vr_object *o, vr_vec3 p)
{
    double r2;
    if (o->shape == VR_SPHERE) {
        double R2 = how == PUFF_RADIUS_NOT_SQUARED ? o->radius : how == PUFF_NO_RADIUS ? 1 : o->radius * o->radius;
        r2 = dot(p, p) / R2;
    } else {
        vr_vec3 h = scale(sub(o->max, o->min), how == PUFF_FULL_EXTENTS ? 1 : 0.5), q = v3(p.x / h.x, p.y / h.y, p.z / h.z);
        r2 = dot(q, q);
    }
    if (!(r2 < 1) && how != PUFF_NOT_CLAMPED) return 0;
    if (how == PUFF_NOT_SQUARED) return 1 - r2;
    if (how == PUFF_LINEAR_R) return (1 - sqrt(r2)) * (1 - sqrt(r2));
    return (1 - r2) * (1 - r2);
}

static void wrong_puffs(wrong_number wrong[PUFF_WRONGS], const vr_object *o, vr_vec3 x)
{
    int how;
    for (how = 0; how < PUFF_WRONGS; how++) {
        wrong[how].value = puff_as(how, o, sub(x, o->center));
        wrong[how].mistake = puff_mistakes[how];
    }
}

/* assert_near(density_at(x), expected, tol) for a puff of object o, naming
   the wrong solutions of puff_profile(). */
static void expect_puff(const vr_medium *m, const vr_object *o, vr_vec3 x, double expected, double tol)
{
    char what[96];
    wrong_number wrong[PUFF_WRONGS];
    snprintf(what, sizeof what, "the puff at (%g, %g, %g)", x.x, x.y, x.z);
    wrong_puffs(wrong, o, x);
    expect_near(what, density_at(NULL, m, o, x), expected, tol, wrong, COUNT(wrong));
}

static void puff_should_be_one_at_the_centre_and_zero_at_the_boundary(void **state)
{
    vr_scene *s = scene_of("camera eye 0 0 5 target 0 0 0\nmedium m sigma_a 1 1 1 sigma_s 0 0 0 density puff\n"
                           "sphere center 1 2 3 radius 2 medium m\nbox min 0 0 0 max 2 4 8 medium m\n");
    const vr_object *sphere = &s->objects[0], *box = &s->objects[1];
    wrong_number wrong[PUFF_WRONGS];
    vr_vec3 x;
    (void)state;
    expect_puff(&s->media[0], sphere, v3(1, 2, 3), 1, 0);
    expect_puff(&s->media[0], sphere, v3(2, 2, 3), 0.5625, 1e-15);  /* r = 1/2: (3/4)^2 */
    expect_puff(&s->media[0], sphere, v3(3, 2, 3), 0, 0);
    expect_puff(&s->media[0], box, v3(1, 2, 4), 1, 0);
    expect_puff(&s->media[0], box, v3(1, 2, 8), 0, 0);   /* on a face */
    expect_puff(&s->media[0], box, v3(0.5, 2, 4), 0.5625, 1e-15);
    x = v3(drawn(-1, 3), drawn(0, 4), drawn(1, 5));
    wrong_puffs(wrong, sphere, x);
    graded_value("the sphere's puff at a drawn point", density_at(NULL, &s->media[0], sphere, x), 1e-12, wrong,
                 COUNT(wrong));
    x = v3(drawn(0, 2), drawn(0, 4), drawn(0, 8));
    wrong_puffs(wrong, box, x);
    graded_value("the box's puff at a drawn point", density_at(NULL, &s->media[0], box, x), 1e-12, wrong, COUNT(wrong));
    vr_scene_free(s);
    /* a box away from the origin, half extents 2, 3, 4 about (1, 4, 6): off
       its axes q = (0.5, 0.5, 0.25) gives (1 - 0.5625)^2; a corner, where
       |q| > 1 (here 1.22), is 0 */
    s = scene_of("camera eye 0 0 5 target 0 0 0\nmedium m sigma_a 1 1 1 sigma_s 0 0 0 density puff\n"
                 "box min -1 1 2 max 3 7 10 medium m\n");
    expect_puff(&s->media[0], &s->objects[0], v3(2, 5.5, 7), 0.4375 * 0.4375, 1e-15);
    expect_puff(&s->media[0], &s->objects[0], v3(2.6, 6.1, 7.2), 0, 0);
    expect_puff(&s->media[0], &s->objects[0], v3(0, 2.5, 5), 0.4375 * 0.4375, 1e-15);
    vr_scene_free(s);
}

static void puff_optical_depth_should_match_its_closed_form(void **state)
{
    /* a puff sphere of radius 1 and sigma_t 2: at distance b from the centre
       the chord has half length h = sqrt(1 - b^2) and tau = 2 * 16 h^5 / 15 */
    vr_scene *s = scene_of("camera eye -5 0 0 target 0 0 0\n"
                           "medium m sigma_a 1 1 1 sigma_s 1 1 1 density puff\n"
                           "sphere center 0 0 0 radius 1 medium m\n");
    static const double b[] = {0, 0.3, 0.8};
    size_t i;
    (void)state;
    for (i = 0; i < COUNT(b); i++) {
        double h = sqrt(1 - b[i] * b[i]);
        assert_near(optical_depth(ctx(s), ray_of(-5, b[i], 0, 1, 0, 0), 0, INFINITY, 0.001, 0.5).x,
                    2 * 16 * pow(h, 5) / 15, 1e-6);
    }
    vr_scene_free(s);
}

static void noise_density_should_be_smooth_nonnegative_and_seeded(void **state)
{
    vr_scene *s = scene_of("camera eye 0 0 5 target 0 0 0\n"
                           "medium a sigma_a 1 1 1 sigma_s 0 0 0 density noise scale 3 octaves 5 amplitude 4 seed 1\n"
                           "medium b sigma_a 1 1 1 sigma_s 0 0 0 density noise scale 3 octaves 5 amplitude 4 seed 2\n"
                           "sphere center 0 0 0 radius 1 medium a\n");
    const vr_object *o = &s->objects[0];
    double differ = 0, sum = 0, max_jump = 0, lo = 0, hi = 0;
    int i, zeros = 0;
    rng rnd = rng_for_pixel(5, 5);
    (void)state;
    for (i = 0; i < 20000; i++) {
        vr_vec3 x = v3(2 * rng_uniform(&rnd) - 1, 2 * rng_uniform(&rnd) - 1, 2 * rng_uniform(&rnd) - 1);
        double da = density_at(NULL, &s->media[0], o, x), db = density_at(NULL, &s->media[1], o, x);
        double next = density_at(NULL, &s->media[0], o, add(x, v3s(1e-6)));
        double f = fbm(scale(x, 3), 5, 1);
        assert_true(da >= 0);
        assert_true(f > -1.5 && f < 1.5);
        lo = fmin(lo, f);
        hi = fmax(hi, f);
        zeros += da == 0;
        differ += fabs(da - db);
        sum += da;
        max_jump = fmax(max_jump, fabs(next - da));
        assert_true(da == density_at(NULL, &s->media[0], o, x));  /* deterministic */
    }
    assert_true(differ / 20000 > 0.1);   /* the seed changes the field */
    assert_true(zeros > 100);            /* amplitude 4 clamps some regions to 0 */
    assert_near(sum / 20000, 1, 0.5);     /* fluctuates around 1 */
    assert_true(max_jump < 1e-3);        /* continuous */
    assert_true(lo < -0.3 && hi > 0.3);  /* and it does vary */
    assert_near(fbm(v3(3, -7, 12), 1, 9), 0, 1e-15);  /* 0 on the lattice */
    for (i = 0; i < 100; i++) {  /* fBm is the weighted sum of its octaves, whichever lane computes them */
        vr_vec3 x = v3(4 * rng_uniform(&rnd), 4 * rng_uniform(&rnd) - 2, 4 * rng_uniform(&rnd) - 9);
        double octave_sum = 0, weight = 0;
        int k;
        for (k = 0; k < 6; k++) {
            octave_sum += ldexp(fbm(scale(x, ldexp(1, k)), 1, 7 + (uint32_t)k), -k);
            weight += ldexp(1, -k);
        }
        assert_near(fbm(x, 6, 7), octave_sum / weight, 1e-6);
        assert_true(fbm(x, 6, 7) != fbm(x, 5, 7));  /* the sixth octave, in the second pass, counts */
    }
    vr_scene_free(s);
}

/* fade on wears the noise away towards the boundary: it keeps the plain
   noise at the centre, never adds density, is 0 on the boundary, is the
   puff without noise (amplitude 0), and fills less of the space the nearer
   the boundary, so the edge is lumpy, not the puff's smooth ellipsoid. */
static void fade_should_wear_the_noise_away_towards_the_boundary(void **state)
{
    vr_scene *s = scene_of("camera eye 0 0 5 target 0 0 0\n"
                           "medium plain sigma_a 1 1 1 sigma_s 0 0 0 density noise scale 2 octaves 4 amplitude 5 seed 3\n"
                           "medium faded sigma_a 1 1 1 sigma_s 0 0 0 density noise scale 2 octaves 4 amplitude 5 seed 3 fade on\n"
                           "medium puff sigma_a 1 1 1 sigma_s 0 0 0 density puff\n"
                           "medium flat sigma_a 1 1 1 sigma_s 0 0 0 density noise amplitude 0 fade on\n"
                           "sphere center 0 0 0 radius 1 medium plain\n");
    const vr_object *o = &s->objects[0];
    int filled[3] = {0, 0, 0}, tried[3] = {0, 0, 0}, i;
    rng rnd = rng_for_pixel(9, 9);
    (void)state;
    assert_true(density_at(NULL, &s->media[1], o, v3(0, 0, 0)) == density_at(NULL, &s->media[0], o, v3(0, 0, 0)));
    for (i = 0; i < 30000; i++) {
        vr_vec3 dir = normalize(v3(rng_uniform(&rnd) - 0.5, rng_uniform(&rnd) - 0.5, rng_uniform(&rnd) - 0.5));
        double r = rng_uniform(&rnd);
        vr_vec3 x = scale(dir, r);
        double plain = density_at(NULL, &s->media[0], o, x), faded = density_at(NULL, &s->media[1], o, x);
        double f = density_at(NULL, &s->media[2], o, x);
        int shell = r < 0.3 ? 0 : r < 0.6 ? 1 : r < 0.9 ? 2 : -1;
        assert_true(faded >= 0 && faded <= plain * f + 1e-12);  /* never more than the plain noise times the puff */
        assert_true(density_at(NULL, &s->media[1], o, dir) < 1e-12);  /* 0 on the boundary */
        assert_true(density_at(NULL, &s->media[3], o, x) == f);        /* amplitude 0: the puff */
        if (shell < 0) continue;
        tried[shell]++;
        filled[shell] += faded > 0;
    }
    /* less and less of each shell outwards: 86%, 51% and 20% of its points */
    assert_true(filled[0] > 0.6 * tried[0]);
    assert_true(filled[1] < 0.9 * filled[0] * tried[1] / tried[0]);
    assert_true(filled[2] < 0.6 * filled[1] * tried[2] / tried[1]);
    assert_true(filled[2] > 0.02 * tried[2]);  /* worn away, not cut off */
    vr_scene_free(s);
}

static void noise_should_be_isotropic(void **state)
{
    /* The gradient picks its two axes by the hash's third, each pair
       (x, y), (x, z), (y, z) a third of the time, so every axis carries a
       gradient component two thirds of the time and the noise varies as
       much along x as along y and z: the mean squared slope along each
       axis agrees within 3% (the standard error is about 0.5%). */
    const int N = 100000;
    const double h = 1e-3;
    double slope2[3] = {0, 0, 0}, mean;
    rng rnd = rng_for_pixel(8, 8);
    int i, a;
    (void)state;
    for (i = 0; i < N; i++) {
        vr_vec3 x = v3(60 * rng_uniform(&rnd), 60 * rng_uniform(&rnd), 60 * rng_uniform(&rnd));
        double f = fbm(x, 1, 3);
        for (a = 0; a < 3; a++) {
            vr_vec3 e = v3(a == 0 ? h : 0, a == 1 ? h : 0, a == 2 ? h : 0);
            double slope = (fbm(add(x, e), 1, 3) - f) / h;
            slope2[a] += slope * slope / N;
        }
    }
    mean = (slope2[0] + slope2[1] + slope2[2]) / 3;
    for (a = 0; a < 3; a++) assert_near(slope2[a] / mean, 1, 0.03);
}

/* The fast noise (>>lanes) against the plain one that the lecture's part
   reads: at 10^6 random points, half near the origin and half out to
   +-40000 (past the noise's period, 2^15, so the wrap is crossed), with 1
   to VR_MAX_OCTAVES octaves and random seeds, equal bit for bit. */
static void lanes_should_equal_the_plain_noise(void **state)
{
    rng rnd = rng_for_pixel(5, 6);
    struct noise_memos memo;
    long i;
    (void)state;
    memset(&memo, 0, sizeof memo);
    for (i = 0; i < 1000000; i++) {
        double range = i % 2 ? 8 : 80000, plain, lanes;
        vr_vec3 p = v3((rng_uniform(&rnd) - 0.5) * range, (rng_uniform(&rnd) - 0.5) * range,
                       (rng_uniform(&rnd) - 0.5) * range);
        int octaves = 1 + (int)(rng_uniform(&rnd) * VR_MAX_OCTAVES);
        uint32_t seed = (uint32_t)rng_next(&rnd);
        plain = fbm(p, octaves, seed);
        lanes = fbm_lanes(&memo, p, octaves, seed);
        if (memcmp(&plain, &lanes, sizeof plain) != 0)
            fail_msg("point %ld (%g %g %g), %d octaves, seed %u: fbm %.17g, fbm_lanes %.17g", i, p.x, p.y, p.z,
                     octaves, seed, plain, lanes);
    }
}

static void noise_memo_should_not_change_the_noise(void **state)
{
    /* Along a line in small steps, the noise with the memo as the last
       lookup left it (warm) must equal, bit for bit, the noise with the
       memo emptied first (cold). Seeds 3 and 3 + 4 NOISE_MEMOS share a
       memo, in turns, so each finds the other's hashes there (the seed
       is part of the key); seed 4 has a memo of its own, which it reuses
       while the line stays in the same cells (the cells are the key). */
    static const double frequency[NOISE_LANES] = {1, 2, 4, 8};
    const uint32_t first[3] = {3, 3 + NOISE_LANES * NOISE_MEMOS, 4};
    struct noise_memos memos;
    int i, j, l, reused = 0;
    (void)state;
    memset(&memos, 0, sizeof memos);
    for (i = 0; i < 3000; i++) {
        vr_vec3 x = v3(0.013 * i - 7, 0.011 * i + 0.5, -0.017 * i);  /* crosses cells on every axis */
        for (j = 0; j < 3; j++) {
            uint32_t seed[NOISE_LANES];
            noise_memo *m = &memos.memo[first[j] / NOISE_LANES % NOISE_MEMOS], before = *m;
            float warm[NOISE_LANES], cold[NOISE_LANES];
            for (l = 0; l < NOISE_LANES; l++) seed[l] = first[j] + (uint32_t)l;
            gradient_noise_lanes(&memos, x, frequency, seed, warm);
            reused += memcmp(&before, m, sizeof before) == 0;
            m->filled = 0;
            gradient_noise_lanes(&memos, x, frequency, seed, cold);
            assert_memory_equal(warm, cold, sizeof warm);
        }
    }
    assert_in_range(reused, 1000, 2900);  /* seed 4 reused its memo, but not always */
}

/* ----------------------------------------------------------------------
   >>camera and render loop
   ---------------------------------------------------------------------- */

static void camera_rays_should_follow_the_documented_convention(void **state)
{
    vr_scene *s = scene_of("image 200 100\ncamera eye 0 0 0 target 0 0 -1 up 0 1 0 fov 90\n");
    camera_frame c = camera_frame_of(s);
    (void)state;
    assert_rgb_near(c.right, v3(1, 0, 0), 1e-15);
    assert_rgb_near(camera_ray(&c, 100, 50).dir, v3(0, 0, -1), 1e-15);
    /* pixel (0, 0) is top-left: forward + (-1)(1)(2) right + (1)(1) up' */
    assert_rgb_near(camera_ray(&c, 0, 0).dir, normalize(v3(-2, 1, -1)), 1e-15);
    assert_rgb_near(camera_ray(&c, 200, 100).dir, normalize(v3(2, -1, -1)), 1e-15);
    vr_scene_free(s);
}

static void thread_count_should_not_change_the_image(void **state)
{
    vr_scene *s;
    size_t bytes = (size_t)40 * 30 * 3 * sizeof(float);
    float *one, *two, *five;
    (void)state;
#ifndef _OPENMP
    print_message("skipped: this build has no OpenMP, so every render has one thread\n");
    skip();
#endif
    s = small_scene("scenes/default.scene", 40, 30, 2);
    one = render_with(s, 1, 42), two = render_with(s, 2, 42), five = render_with(s, 5, 42);
    assert_memory_equal(one, two, bytes);
    assert_memory_equal(one, five, bytes);
    free(one); free(two); free(five);
    vr_scene_free(s);
}

static void seed_should_select_the_noise(void **state)
{
    vr_scene *s = small_scene("scenes/default.scene", 40, 30, 2);
    size_t i, n = (size_t)40 * 30 * 3, differ = 0;
    float *a = render_with(s, 0, 1), *b = render_with(s, 0, 1), *c = render_with(s, 0, 2);
    (void)state;
    assert_memory_equal(a, b, n * sizeof(float));
    for (i = 0; i < n; i++) differ += a[i] != c[i];
    assert_true(differ > n / 4);
    for (i = 0; i < n; i++) assert_true(isfinite(a[i]) && a[i] >= 0);
    free(a); free(b); free(c);
    vr_scene_free(s);
}

static void render_should_stop_when_cancelled(void **state)
{
    vr_scene *s = small_scene("scenes/default.scene", 40, 30, 1);
    volatile sig_atomic_t cancel = 1;
    vr_options opt;
    vr_error err;
    float *rgb = malloc((size_t)40 * 30 * 3 * sizeof *rgb);
    char range[64];
    (void)state;
    memset(&opt, 0, sizeof opt);
    opt.cancel = &cancel;
    memset(&err, 0, sizeof err);
    assert_int_equal(vr_render(s, &opt, rgb, &err), VR_ERR_CANCEL);
    assert_non_null(strstr(err.message, "interrupted"));
    opt.cancel = NULL;
    opt.spp = VR_MAX_SPP + 1;
    memset(&err, 0, sizeof err);
    assert_int_equal(vr_render(s, &opt, rgb, &err), VR_ERR_USAGE);
    snprintf(range, sizeof range, "out of range: 1..%d", VR_MAX_SPP);
    assert_non_null(strstr(err.message, range));
    free(rgb);
    vr_scene_free(s);
}

/* Extreme but legal scenes: every pixel must stay finite and >= 0. */
static const char *const extreme_scenes[] = {
    /* sigma_t = 1e6 and 1e-9 */
    CAM_LIT "medium m sigma_a 5e5 5e5 5e5 sigma_s 5e5 5e5 5e5 emission 1 1 1\nsphere center 0 0 0 radius 1 medium m\n",
    CAM_LIT "medium m sigma_a 1e-9 0 0 sigma_s 0 1e-9 0\nsphere center 0 0 0 radius 1 medium m\n",
    /* g = +-0.999 */
    CAM_LIT "medium m sigma_a 0 0 0 sigma_s 1 1 1 g 0.999\nsphere center 0 0 0 radius 1 medium m\n",
    CAM_LIT "medium m sigma_a 0 0 0 sigma_s 1 1 1 g -0.999\nsphere center 0 0 0 radius 1 medium m\n",
    /* a light inside a medium, on the camera's central ray */
    "image 16 12\nspp 2\ncamera eye 0 0 5 target 0 0 0\nlight point position 0 0 0 intensity 1e3 1e3 1e3\n"
    "medium m sigma_a 0 0 0 sigma_s 1 1 1\nsphere center 0 0 0 radius 1 medium m\n",
    /* a light exactly on a surface */
    "image 16 12\nspp 2\ncamera eye 0 2 5 target 0 0 0\nlight point position 0 0 0 intensity 5 5 5\n"
    "material w diffuse 1 1 1\nbox min -2 -1 -2 max 2 0 2 material w\nsphere center 0 0 1 radius 1 material w\n",
    /* the camera inside a medium, and inside an opaque object */
    "image 16 12\nspp 2\ncamera eye 0 0 0 target 0 0 -1\nlight point position 0 0.5 0 intensity 5 5 5\n"
    "medium m sigma_a 0.1 0.1 0.1 sigma_s 1 1 1 density noise\nsphere center 0 0 0 radius 2 medium m\n",
    "image 16 12\nspp 2\ncamera eye 0 0 0 target 0 0 -1\nlight point position 0 5 0 intensity 5 5 5\n"
    "material w diffuse 1 1 1\nsphere center 0 0 0 radius 2 material w\n",
    /* zero-radius and huge objects */
    CAM_LIT "material w diffuse 1 1 1\nmedium m sigma_a 1 1 1 sigma_s 1 1 1\n"
    "sphere center 0 0 0 radius 0 material w\nsphere center 0 0 0 radius 0 medium m\n"
    "sphere center 0 -1e9 0 radius 999999998 material w\n",
    CAM_LIT "march step 0.5 shadow_step 0.5\nmedium m sigma_a 0.001 0.001 0.001 sigma_s 0.01 0.01 0.01\n"
    "sphere center 0 0 0 radius 1000 medium m\n",
    /* grazing rays along box faces: the camera in the plane of a face */
    "image 16 12\nspp 2\ncamera eye -5 1 0 target 0 1 0\nlight point position 0 1 0 intensity 5 5 5\n"
    "material w diffuse 1 1 1\nmedium m sigma_a 0.1 0.1 0.1 sigma_s 1 1 1\n"
    "box min -1 0 -1 max 1 1 1 medium m\nbox min -1 1 -1 max 1 2 1 material w\n",
};

static void extreme_but_legal_scenes_should_render_finite_images(void **state)
{
    size_t i, j;
    (void)state;
    for (i = 0; i < COUNT(extreme_scenes); i++) {
        vr_scene *s = scene_of(extreme_scenes[i]);
        float *rgb = render_with(s, 0, 1);
        for (j = 0; j < (size_t)s->width * s->height * 3; j++)
            if (!(isfinite(rgb[j]) && rgb[j] >= 0)) fail_msg("scene %zu, value %zu is %g", i, j, rgb[j]);
        free(rgb);
        vr_scene_free(s);
    }
}

/* A lit floor with a ball on it and the ball's shadow, moved by offset o
   along every axis. Legal coordinates reach VR_MAX_MAGNITUDE, where a
   double resolves 1.2e-4: a fixed hit epsilon (1e-6) would be below the
   rounding of a hit point, and the floor would shadow itself in specks. */
static vr_scene *far_scene(double o)
{
    char text[1024];
    snprintf(text, sizeof text,
             "image 48 36\nspp 2\ncamera eye %.17g %.17g %.17g target %.17g %.17g %.17g fov 50\n"
             "light point position %.17g %.17g %.17g intensity 30 30 30\nmaterial w diffuse 0.8 0.8 0.8\n"
             "box min %.17g %.17g %.17g max %.17g %.17g %.17g material w\n"
             "sphere center %.17g %.17g %.17g radius 0.75 material w\n",
             o, o + 3, o + 4, o, o, o, o + 1, o + 3, o + 1, o - 4, o - 1, o - 4, o + 4, o, o + 4,
             o, o + 0.75, o);
    return scene_of(text);
}

static void a_scene_far_from_the_origin_should_look_as_at_the_origin(void **state)
{
    static const double offsets[] = {1e9, 1e11, VR_MAX_MAGNITUDE - 8};  /* the scene reaches o + 4 */
    vr_scene *near = far_scene(0);
    size_t i, n = (size_t)near->width * near->height * 3;
    float *expected = render_with(near, 0, 7);
    (void)state;
    for (i = 0; i < COUNT(offsets); i++) {
        vr_scene *far = far_scene(offsets[i]);
        float *rgb = render_with(far, 0, 7);
        double error = relative_rmse(rgb, expected, n);
        if (error > 0.02) fail_msg("offset %g: relative RMSE %.3f against the scene at the origin", offsets[i], error);
        free(rgb);
        vr_scene_free(far);
    }
    free(expected);
    vr_scene_free(near);
}

/* ----------------------------------------------------------------------
   >>parser: every scene parses, every kind of bad input is refused
   ---------------------------------------------------------------------- */

static void every_scene_should_parse(void **state)
{
    static const char *const required[] = {"default", "fog-shafts", "smoke", "fireball",
                                           "phase", "chromatic", "inside-fog", "plume", "cloud"};
    DIR *dir = opendir("scenes");
    struct dirent *e;
    int parsed = 0;
    size_t i;
    (void)state;
    assert_non_null(dir);
    while ((e = readdir(dir))) {
        char path[512];
        vr_scene *s = NULL;
        vr_error err;
        if (!ends_with(e->d_name, ".scene")) continue;
        snprintf(path, sizeof path, "scenes/%s", e->d_name);
        if (vr_scene_load(path, &s, &err) != VR_OK) fail_msg("%s:%d: %s", err.file, err.line, err.message);
        vr_scene_free(s);
        parsed++;
    }
    closedir(dir);
    assert_true(parsed >= (int)COUNT(required));
    for (i = 0; i < COUNT(required); i++) {
        char path[512];
        snprintf(path, sizeof path, "scenes/%s.scene", required[i]);
        if (access(path, R_OK) != 0) fail_msg("missing %s", path);
    }
}

typedef struct {
    const char *text;     /* scene text after the camera line */
    int         line;     /* the line the error must name */
    const char *message;  /* a piece of the message */
} bad_input;

#define CAM "camera eye 0 0 5 target 0 0 0\n"

static const bad_input bad_inputs[] = {
    {CAM "sphre center 0 0 0 radius 1 medium m\n", 2, "did you mean 'sphere'"},
    {CAM "camera eye 0 0 5 target 0 0 0\n", 2, "second 'camera' line (the first is line 1)"},
    {"image 320 240\n" CAM "light point position 0 0 0 intensity 1 1 1 colour 1\n", 3, "unknown attribute 'colour'"},
    {"camera eye 0 0 target 0 0 0\n", 1, "'eye' needs X Y Z, got 2 values"},
    {"camera eye 0 0 5 target 0 0 0 fov\n", 1, "'fov' needs an angle in degrees, got 0 values"},
    {"camera eye 0 0 5 7 target 0 0 0\n", 1, "extra value '7'"},
    {"image 320 240 100\n" CAM, 1, "'image' takes 2 values"},
    {"image 320\n" CAM, 1, "'image' takes 2 values"},
    {"image 320 abc\n" CAM, 1, "'abc' is not a finite number"},
    {"image 320.5 240\n" CAM, 1, "not a whole number"},
    {CAM "light point position nan 0 0 intensity 1 1 1\n", 2, "'nan' is not a finite number"},
    {CAM "light point position 0 0 0 intensity inf 1 1\n", 2, "'inf' is not a finite number"},
    {CAM "background 1e999 0 0\n", 2, "'1e999' is too large"},
    {CAM "light point position 1 1e308 0 intensity 1 1 1\n", 2, "'1e308' is too large (scene numbers lie within +-1e12)"},
    {"image 1e13 10\n" CAM, 1, "'1e13' is too large"},
    {CAM "medium m sigma_a -1 0 0 sigma_s 0 0 0\n", 2, "must not be negative"},
    {CAM "medium m sigma_a 0 0 0 sigma_s 0 0 0 emission 0 -0.1 0\n", 2, "must not be negative"},
    {CAM "light point position 0 0 0 intensity -1 1 1\n", 2, "must not be negative"},
    {CAM "background 0 -1 0\n", 2, "must not be negative"},
    {CAM "material m diffuse 0.5 1.5 0.5\n", 2, "[0, 1]"},
    {CAM "medium m sigma_a 1 1 1 sigma_s 1 1 1\nsphere center 0 0 0 radius -1 medium m\n", 3, "'radius' must not be negative"},
    {CAM "medium m sigma_a 1 1 1 sigma_s 1 1 1 g 1\n", 2, "-1 < g < 1"},
    {CAM "medium m sigma_a 1 1 1 sigma_s 1 1 1 g -1.5\n", 2, "-1 < g < 1"},
    {CAM "material m diffuse 1 1 1\nbox min 0 0 0 max 1 0 1 material m\n", 3, "'min' must be smaller than 'max'"},
    {CAM "sphere center 0 0 0 radius 1 material stone\n", 2, "undefined material 'stone'"},
    {CAM "sphere center 0 0 0 radius 1 medium fog\nmedium fog sigma_a 1 1 1 sigma_s 0 0 0\n", 2, "undefined medium 'fog'"},
    {CAM "material m diffuse 1 1 1\nmaterial m diffuse 0 0 0\n", 3, "defined twice"},
    {CAM "medium f sigma_a 1 1 1 sigma_s 0 0 0\n\n# a comment\nmedium f sigma_a 1 1 1 sigma_s 0 0 0\n", 5, "defined twice"},
    {CAM "material m diffuse 1 1 1\nmedium f sigma_a 1 1 1 sigma_s 0 0 0\n"
         "sphere center 0 0 0 radius 1 material m medium f\n", 4, "not both"},
    {CAM "box min 0 0 0 max 1 1 1\n", 2, "needs 'material NAME' (opaque) or 'medium NAME'"},
    {CAM "material m diffuse 1 1 1\nsphere center 0 0 0 center 1 1 1 radius 1 material m\n", 3, "given twice"},
    {"image 100000 100\n" CAM, 1, "out of range"},
    {"image 0 10\n" CAM, 1, "out of range"},
    {"image 16384 16384\n" CAM, 1, "out of range"},
    {CAM "spp 0\n", 2, "out of range"},
    {CAM "spp 1000000\n", 2, "out of range"},
    {CAM "spp 2.5\n", 2, "not a whole number"},
    {"image 320 240\n", 0, "no 'camera' line"},
    {"camera eye 0 0 5 target 0 0 5\n", 1, "the same point"},
    {"camera eye 0 0 5 target 0 0 0 up 0 0 1\n", 1, "parallel to the view direction"},
    {"camera eye 0 0 5 target 0 0 0 fov 180\n", 1, "between 0 and 180"},
    {CAM "march step 0\n", 2, "greater than 0"},
    {CAM "march jitter maybe\n", 2, "'jitter' is 'on' or 'off'"},
    {CAM "march transmittance exact\n", 2, "'transmittance' is 'quadrature' or 'ratio'"},
    {CAM "medium m sigma_a 1 1 1 sigma_s 0 0 0 density grid scale 2\n", 2, "needs a file name before 'scale'"},
    {CAM "march transmittance ratio\nmedium m sigma_a 1e6 1 1 sigma_s 0 0 0 density puff\n"
         "sphere center 0 0 0 radius 1 medium m\n", 2, "ratio tracking would take 2e+06 collisions"},
    {CAM "march light_cache 1\n", 2, "'light_cache' is 0 (off) or from 2 to 256"},
    {CAM "march light_cache 256\nlight point position 0 3 0 intensity 1 1 1\n"
         "medium m sigma_a 1 1 1 sigma_s 1 1 1\nsphere center 0 0 0 radius 1 medium m\n"
         "sphere center 2 0 0 radius 1 medium m\nsphere center 4 0 0 radius 1 medium m\n", 2,
     "light_cache 256 needs 5.03e+07 nodes"},
    {CAM "march step 1e-9\nmedium m sigma_a 1 1 1 sigma_s 0 0 0\nsphere center 0 0 0 radius 1 medium m\n", 2,
     "would take 2e+09 steps"},
    {CAM "march shadow_step 1e-7\nmedium m sigma_a 1 1 1 sigma_s 0 0 0 density puff\n"
         "sphere center 0 0 0 radius 1 medium m\n", 2, "would take 2e+07 steps"},
    {CAM "march step 0.05\nmedium m sigma_a 1 1 1 sigma_s 1 1 1 density noise\n"
         "sphere center 0 0 0 radius 19999 medium m\nlight point position 1 3 0 intensity 5 5 5\n",
     2, "one camera sample could take 3.2e+11 march steps"},
    {CAM "light point position 0 300 0 intensity 1 1 1\nmedium m sigma_a 1 1 1 sigma_s 1 1 1 density noise\n"
         "sphere center 0 0 0 radius 200 medium m\n", 4, "one camera sample could take 3.2e+07 march steps"},
    {CAM "light spot position 0 0 0 intensity 1 1 1\n", 2, "point lights only"},
    {CAM "medium m sigma_a 1 1 1 sigma_s 0 0 0 octaves 3\n", 2, "belongs to 'density noise'"},
    {CAM "medium m sigma_a 1 1 1 sigma_s 0 0 0 density noise octaves 0\n", 2, "'octaves' must be from 1"},
    {CAM "medium m sigma_a 1 1 1 sigma_s 0 0 0 density noise octaves 2.5\n", 2, "not a whole number"},
    {CAM "medium m sigma_a 1 1 1 sigma_s 0 0 0 density noise octaves -1e10\n", 2, "'octaves' must be from 1"},
    {"image 0x20 0x18\n" CAM, 1, "'0x20' is not a finite number"},
    {"camera eye 0 Infinity 5 target 0 0 0\n", 1, "'Infinity' is not a finite number"},
    {"camera eye 0 0 5 target 0 0 INF\n", 1, "'INF' is not a finite number"},
    {CAM "medium m sigma_a 1 1 1 sigma_s 0 0 0 density cloud\n", 2, "unknown density 'cloud'"},
    {CAM "medium m sigma_a 1 1 1\n", 2, "needs 'sigma_a R G B' and 'sigma_s R G B'"},
    {CAM "medium 9lives sigma_a 1 1 1 sigma_s 0 0 0\n", 2, "needs a name first"},
    {CAM "material\n", 2, "needs a name"},
};

static void every_kind_of_bad_input_should_name_its_line(void **state)
{
    size_t i;
    (void)state;
    for (i = 0; i < COUNT(bad_inputs); i++) {
        vr_scene *s = NULL;
        vr_error err;
        vr_status st;
        memset(&err, 0, sizeof err);
        st = vr_scene_parse(bad_inputs[i].text, (long)strlen(bad_inputs[i].text), "bad.scene", &s, &err);
        if (st != VR_ERR_SCENE) fail_msg("case %zu was accepted:\n%s", i, bad_inputs[i].text);
        assert_null(s);  /* out-parameter untouched */
        assert_string_equal(err.file, "bad.scene");
        if (err.line != bad_inputs[i].line || !strstr(err.message, bad_inputs[i].message))
            fail_msg("case %zu: got %d: %s\nexpected %d: ...%s...", i, err.line, err.message,
                     bad_inputs[i].line, bad_inputs[i].message);
    }
}

/* One line too many of a kind: refused on that line with the limit named.
   The scene starts with a camera and the material "m" (lines 1 and 2). */
static void counts_beyond_the_limits_should_be_refused(void **state)
{
    static const struct { const char *line; int accepted; const char *message; } kinds[] = {
        {"light point position 0 3 0 intensity 1 1 1\n", VR_MAX_LIGHTS, "too many lights (at most 64)"},
        {"sphere center 0 0 0 radius 1 material m\n", VR_MAX_OBJECTS, "too many objects (at most 256)"},
        {"material m%d diffuse 1 1 1\n", VR_MAX_NAMED - 1, "too many materials (at most 256)"},
        {"medium f%d sigma_a 1 1 1 sigma_s 0 0 0\n", VR_MAX_NAMED, "too many media (at most 256)"},
    };
    size_t k;
    (void)state;
    for (k = 0; k < COUNT(kinds); k++) {
        size_t size = 64 + (size_t)(kinds[k].accepted + 1) * 64, len;
        char *text = malloc(size);
        vr_scene *s = NULL;
        vr_error err;
        int i;
        len = (size_t)snprintf(text, size, CAM "material m diffuse 1 1 1\n");
        for (i = 0; i <= kinds[k].accepted; i++) len += (size_t)snprintf(text + len, size - len, kinds[k].line, i);
        assert_int_equal(vr_scene_parse(text, (long)len, "many.scene", &s, &err), VR_ERR_SCENE);
        assert_int_equal(err.line, 3 + kinds[k].accepted);
        assert_non_null(strstr(err.message, kinds[k].message));
        free(text);
    }
}

static void tiny_shadow_step_should_be_legal_where_nothing_is_marched(void **state)
{
    vr_scene *s = scene_of(CAM "march shadow_step 1e-9\nmedium m sigma_a 1 1 1 sigma_s 0 0 0\n"
                               "sphere center 0 0 0 radius 1 medium m\n");
    (void)state;
    vr_scene_free(s);
}

static void overlong_lines_and_binary_files_should_be_refused(void **state)
{
    char *text = malloc(VR_MAX_LINE + 64);
    vr_scene *s = NULL;
    vr_error err;
    (void)state;
    snprintf(text, VR_MAX_LINE + 64, "%s# ", CAM);
    memset(text + strlen(text), 'x', VR_MAX_LINE);
    text[strlen(CAM) + 2 + VR_MAX_LINE] = '\0';
    assert_int_equal(vr_scene_parse(text, (long)strlen(text), "long.scene", &s, &err), VR_ERR_SCENE);
    assert_int_equal(err.line, 2);
    assert_non_null(strstr(err.message, "characters long"));
    assert_int_equal(vr_scene_parse(CAM "\0x\n", (long)sizeof(CAM) + 2, "nul.scene", &s, &err), VR_ERR_SCENE);
    assert_int_equal(err.line, 2);
    assert_non_null(strstr(err.message, "NUL byte"));
    assert_int_equal(vr_scene_load("no/such/file.scene", &s, &err), VR_ERR_IO);
    assert_string_equal(err.file, "no/such/file.scene");
    assert_null(s);
    free(text);
}

static void printable_should_escape_other_bytes_and_cut_long_text(void **state)
{
    char buf[QUOTE_SIZE], small[8];
    char *text = malloc(3 * QUOTE_SIZE);
    (void)state;
    assert_string_equal(printable("sphere -1.5e3 '#'", buf, sizeof buf), "sphere -1.5e3 '#'");
    assert_string_equal(printable("\x1b[2J\t\x7f\xc3\xa9", buf, sizeof buf), "\\x1b[2J\\x09\\x7f\\xc3\\xa9");
    assert_string_equal(printable("1234567", small, sizeof small), "1234567");  /* fits exactly */
    assert_string_equal(printable("12345678", small, sizeof small), "1234...");
    assert_string_equal(printable("\x01\x02", small, sizeof small), "\\x01...");  /* no escape is split */
    memset(text, '\x1b', 3 * QUOTE_SIZE - 1);
    text[3 * QUOTE_SIZE - 1] = '\0';
    assert_int_equal(strlen(printable(text, buf, sizeof buf)), sizeof buf - 1);
    assert_true(all_printable(buf));
    free(text);
}

/* A scene of binary garbage: its bytes appear in messages as \xNN, never
   raw (an ESC sequence would reach the terminal that shows the message). */
static void scene_messages_should_show_control_bytes_as_escapes(void **state)
{
    static const struct { const char *text; const char *shown; } cases[] = {
        {CAM "\x1b[2J\x1b]0;owned\x07sphere center 0 0 0 radius 1\n", "unknown keyword '\\x1b[2J\\x1b]0;owned\\x07sphere'"},
        {CAM "march jitter \x1b[31mon\n", "'jitter' is 'on' or 'off', not '\\x1b[31mon'"},
        {CAM "march transmittance \x1b[5m\n", "not '\\x1b[5m'"},
        {"image 320 \x1b" "c\n" CAM, "'\\x1bc' is not a finite number"},
        {CAM "light point position 0 0 \x1b[A intensity 1 1 1\n", "'\\x1b[A' is not a finite number"},
        {CAM "light point position 0 0 0 intensity 1 1 1 \x1b[Acolour 1\n", "unknown attribute '\\x1b[Acolour'"},
        {CAM "sphere center 0 0 0 radius 1 material \x9b" "31m\n",
         "undefined material '\\x9b31m'; define it on a line above: 'material \\x9b31m diffuse R G B'"},
        {CAM "medium f\x7f" "og sigma_a 1 1 1 sigma_s 0 0 0\n", "name 'f\\x7fog' has the character '\\x7f'"},
        {CAM "medium m sigma_a 1 1 1 sigma_s 0 0 0 density \x1b[8m\n", "unknown density '\\x1b[8m'"},
        {CAM "medium m sigma_a 1 1 1 sigma_s 0 0 0 density grid \x1b[2J.vol\n", "grid \\x1b[2J.vol: cannot open it"},
    };
    char *text = malloc(VR_MAX_LINE + 64), q[QUOTE_SIZE];
    size_t i, len;
    vr_scene *s = NULL;
    vr_error err;
    (void)state;
    for (i = 0; i < COUNT(cases); i++) {
        memset(&err, 0, sizeof err);
        assert_int_equal(vr_scene_parse(cases[i].text, (long)strlen(cases[i].text), "bad.scene", &s, &err),
                         VR_ERR_SCENE);
        if (!strstr(err.message, cases[i].shown) || !all_printable(err.message))
            fail_msg("case %zu: got '%s'\nexpected ...%s...", i, printable(err.message, q, sizeof q),
                     cases[i].shown);
    }
    /* a long token of control bytes is cut, and the hint after it stays */
    len = (size_t)snprintf(text, VR_MAX_LINE + 64, "%s", CAM);
    memset(text + len, '\x01', VR_MAX_LINE - 16);
    len += VR_MAX_LINE - 16;
    len += (size_t)snprintf(text + len, 16, " 1 2\n");
    assert_int_equal(vr_scene_parse(text, (long)len, "bad.scene", &s, &err), VR_ERR_SCENE);
    assert_true(all_printable(err.message));
    assert_non_null(strstr(err.message, "\\x01\\x01...'; a line starts with one of: image spp camera"));
    assert_non_null(strstr(err.message, "sphere box"));
    /* so is the file name */
    assert_int_equal(vr_scene_parse("spp 0\n", 6, "evil\x1b]2;x\x07.scene", &s, &err), VR_ERR_SCENE);
    assert_string_equal(err.file, "evil\\x1b]2;x\\x07.scene");
    assert_null(s);
    free(text);
}

/* Every seed of the fuzzer and every input it once crashed on. */
static void fuzz_inputs_should_parse_or_fail_cleanly(void **state)
{
    static const char *const dirs[] = {"tests/fuzz-corpus", "tests/fuzz-regressions"};
    char *buf = malloc(VR_MAX_FILE + 1);
    size_t d;
    int replayed = 0;
    (void)state;
    for (d = 0; d < COUNT(dirs); d++) {
        DIR *dir = opendir(dirs[d]);
        struct dirent *e;
        assert_non_null(dir);
        while ((e = readdir(dir))) {
            char path[512];
            FILE *f;
            size_t n;
            if (e->d_name[0] == '.') continue;
            snprintf(path, sizeof path, "%s/%s", dirs[d], e->d_name);
            f = fopen(path, "rb");
            assert_non_null(f);
            n = fread(buf, 1, VR_MAX_FILE + 1, f);
            fclose(f);
            if (!scene_input_ok(buf, n)) fail_msg("%s: not handled cleanly", path);
            replayed++;
        }
        closedir(dir);
    }
    assert_true(replayed > 0);
    free(buf);
}

/* ----------------------------------------------------------------------
   Statistical image regression (docs/testing.md). Each scene, REF_WIDTH
   pixels wide, is rendered RUNS times with RUN_SPP samples and new seeds
   (48 runs: the fewest that still see 2% more sigma_s in the thick smoke);
   the runs' per-pixel mean and variance give, for every value,
       z = (mean - reference) / sqrt(var / RUNS + var * RUN_SPP / REF_SPP)
   (the second term is the reference's own noise). The scene passes when at
   least 99.5% of the pixels have |z| < 4.5 in all channels, and the
   image-wide z of each channel, sum(mean - ref) / sqrt(sum of variances),
   is below 5: the first catches a local change, the second a small change
   everywhere, which no single pixel's noise would reveal.
   With VR_SKIP_REGRESSION set (make check, make cross-check) both tests are
   skipped, for make test to run: they take nine tenths of the suite's CPU time.
   ---------------------------------------------------------------------- */

#ifndef REF_WIDTH
#define REF_WIDTH 48
#endif
#ifndef REF_SPP
#define REF_SPP 1024
#endif
#define RUNS 48
#define RUN_SPP 8

typedef struct {
    double pass_fraction;  /* pixels whose |z| < 4.5 in every channel */
    double z_image[3];     /* image-wide z of each channel */
} regression;

/* Per-pixel mean and variance of the mean of runs renders of spp samples
   each (seeds seed, seed + 1, ...): n = width * height * 3 values each. */
static void render_statistics(vr_scene *s, int runs, int spp, uint64_t seed, double *mean, double *var)
{
    size_t i, n = (size_t)s->width * s->height * 3;
    double *sum2 = calloc(n, sizeof *sum2);
    float *rgb = malloc(n * sizeof *rgb);
    vr_options opt;
    vr_error err;
    int k;
    assert_non_null(sum2);
    assert_non_null(rgb);
    memset(&opt, 0, sizeof opt);
    opt.spp = spp;
    for (i = 0; i < n; i++) mean[i] = 0;
    for (k = 0; k < runs; k++) {
        opt.seed = seed + (uint64_t)k;
        assert_int_equal(vr_render(s, &opt, rgb, &err), VR_OK);
        for (i = 0; i < n; i++) {
            mean[i] += rgb[i];
            sum2[i] += (double)rgb[i] * rgb[i];
        }
    }
    for (i = 0; i < n; i++) {
        mean[i] /= runs;
        var[i] = fmax(0, (sum2[i] - runs * mean[i] * mean[i]) / (runs - 1)) / runs;
    }
    free(sum2);
    free(rgb);
}

static regression compare_with_reference(vr_scene *s, const float *ref, uint64_t seed)
{
    size_t i, n = (size_t)s->width * s->height * 3;
    double *mean = calloc(n, sizeof *mean), *var = calloc(n, sizeof *var);
    double diff[3] = {0, 0, 0}, var_sum[3] = {0, 0, 0};
    regression result;
    int k, passed = 0;
    assert_true(mean && var);
    render_statistics(s, RUNS, RUN_SPP, seed, mean, var);
    for (i = 0; i < n; i += 3) {
        int c, pixel_ok = 1;
        for (c = 0; c < 3; c++) {
            /* var is that of the mean of the runs: var_run / RUNS */
            double var_diff = var[i + c] * (1 + (double)RUNS * RUN_SPP / REF_SPP);
            double d = mean[i + c] - ref[i + c];
            if (var_diff > 0) pixel_ok &= fabs(d) < 4.5 * sqrt(var_diff);
            else pixel_ok &= fabs(d) <= 1e-5 * (fabs(ref[i + c]) + 1e-6);  /* noiseless pixel */
            diff[c] += d;
            var_sum[c] += var_diff;
        }
        passed += pixel_ok;
    }
    result.pass_fraction = (double)passed / (double)(n / 3);
    for (k = 0; k < 3; k++) result.z_image[k] = var_sum[k] > 0 ? diff[k] / sqrt(var_sum[k]) : 0;
    free(mean); free(var);
    return result;
}

static int regression_passes(regression r)
{
    return r.pass_fraction >= 0.995 && fabs(r.z_image[0]) < 5 && fabs(r.z_image[1]) < 5 && fabs(r.z_image[2]) < 5;
}

/* Loads scenes/NAME.scene at the reference's size and its reference image. */
static vr_scene *scene_and_reference(const char *name, float **ref)
{
    char path[256];
    vr_scene *s;
    vr_error err;
    int w, h;
    snprintf(path, sizeof path, "scenes/%s.scene", name);
    s = small_scene(path, REF_WIDTH, 1, 1);
    snprintf(path, sizeof path, "tests/reference/%s.exr", name);
    if (vr_read_exr(path, &w, &h, ref, &err) != VR_OK)
        fail_msg("%s: %s (make references renders it)", path, err.message);
    assert_int_equal(w, REF_WIDTH);
    s->height = h;
    return s;
}

static const char *const regression_scenes[] = {"default", "fog-shafts", "smoke", "fireball",
                                                "phase", "chromatic", "inside-fog", "plume", "cloud"};

static void every_scene_should_match_its_reference_within_noise(void **state)
{
    size_t i;
    (void)state;
    if (getenv("VR_SKIP_REGRESSION")) skip();
    for (i = 0; i < COUNT(regression_scenes); i++) {
        float *ref;
        vr_scene *s = scene_and_reference(regression_scenes[i], &ref);
        regression r = compare_with_reference(s, ref, 1000);  /* the references used seed 977 */
        if (getenv("VR_SHOW_REGRESSION"))
            printf("%-10s new seed:  %.2f%% of pixels pass, image z = %5.2f %5.2f %5.2f\n", regression_scenes[i],
                   100 * r.pass_fraction, r.z_image[0], r.z_image[1], r.z_image[2]);
        if (!regression_passes(r))
            fail_msg("%s: %.2f%% of pixels pass, image z = %.2f %.2f %.2f", regression_scenes[i],
                     100 * r.pass_fraction, r.z_image[0], r.z_image[1], r.z_image[2]);
        free(ref);
        vr_scene_free(s);
    }
}

static void regression_should_catch_a_two_percent_change_of_sigma_s(void **state)
{
    size_t i;
    int m;
    (void)state;
    if (getenv("VR_SKIP_REGRESSION")) skip();
    for (i = 0; i < COUNT(regression_scenes); i++) {
        float *ref;
        vr_scene *s = scene_and_reference(regression_scenes[i], &ref);
        regression r;
        int scatters = 0;
        for (m = 0; m < s->n_media; m++) {
            scatters |= max3(s->media[m].sigma_s) > 0;
            s->media[m].sigma_s = scale(s->media[m].sigma_s, 1.02);
        }
        r = compare_with_reference(s, ref, 2000);
        if (getenv("VR_SHOW_REGRESSION"))
            printf("%-10s sigma_s +2%%: %.2f%% of pixels pass, image z = %5.2f %5.2f %5.2f\n", regression_scenes[i],
                   100 * r.pass_fraction, r.z_image[0], r.z_image[1], r.z_image[2]);
        if (scatters && regression_passes(r))
            fail_msg("%s: a 2%% change of sigma_s went unseen (%.2f%% pass, z = %.2f %.2f %.2f)",
                     regression_scenes[i], 100 * r.pass_fraction, r.z_image[0], r.z_image[1], r.z_image[2]);
        free(ref);
        vr_scene_free(s);
    }
}

/* ----------------------------------------------------------------------
   >>output and >>cli
   ---------------------------------------------------------------------- */

static char tmpdir[64];

static int setup_tmpdir(void **state)
{
    const char *base = getenv("TMPDIR");
    (void)state;
    if (!base || !*base || strlen(base) > 40 || strchr(base, '\'')) base = "/tmp";
    snprintf(tmpdir, sizeof tmpdir, "%s/volren-test-XXXXXX", base);
    return mkdtemp(tmpdir) ? 0 : -1;
}

static int teardown_tmpdir(void **state)
{
    char cmd[128];
    (void)state;
    snprintf(cmd, sizeof cmd, "rm -rf '%s'", tmpdir);
    return system(cmd) == 0 ? 0 : -1;
}

static int files_in(const char *dir)
{
    DIR *d = opendir(dir);
    struct dirent *e;
    int n = 0;
    if (!d) return -1;
    while ((e = readdir(d))) n += e->d_name[0] != '.';
    closedir(d);
    return n;
}

static void write_file(const char *path, const char *text)
{
    FILE *f = fopen(path, "wb");
    assert_non_null(f);
    fputs(text, f);
    fclose(f);
}

static int file_equals(const char *path, const char *text)
{
    char buf[256] = "";
    FILE *f = fopen(path, "rb");
    size_t n;
    if (!f) return 0;
    n = fread(buf, 1, sizeof buf - 1, f);
    fclose(f);
    buf[n] = '\0';
    return strcmp(buf, text) == 0;
}

static void diff_errors_should_match_hand_computed_values(void **state)
{
    /* two pixels; R: A = (1, 3) against B = (1, 1); G: A = (0.5, 0) against (1, 0); B: all black */
    static const float a[] = {1, 0.5f, 0, 3, 0, 0}, b[] = {1, 1, 0, 1, 0, 0};
    channel_errors r = errors_of(a, b, 2, 0), g = errors_of(a, b, 2, 1), k = errors_of(a, b, 2, 2);
    (void)state;
    assert_near(r.rmse, sqrt(2), 1e-12);
    assert_near(r.rel_rmse, sqrt(2), 1e-12);     /* mean(B) = 1 */
    assert_near(r.mean_abs, 1, 1e-12);
    assert_near(r.max_abs, 2, 1e-12);
    assert_near(r.rel_mse, 4 / 1.01 / 2, 1e-12); /* d^2 / (B^2 + 0.01), averaged */
    assert_near(r.bias, 1, 1e-12);
    assert_near(g.bias, -0.25, 1e-12);           /* signed: A is too dark */
    assert_near(g.rel_rmse, sqrt(0.125) / 0.5, 1e-12);
    assert_near(g.rel_mse, 0.25 / 1.01 / 2, 1e-12);
    assert_true(k.rmse == 0 && k.rel_rmse == 0 && k.rel_mse == 0);  /* black against black: no NaN */
}

static void png_and_exr_should_read_back_equal(void **state)
{
    const int w = 37, h = 21;  /* not a multiple of EXR's 16-line chunks */
    float *rgb = malloc((size_t)w * h * 3 * sizeof *rgb), *back = NULL;
    char png[128], exr[128];
    unsigned char *bytes;
    int i, bw = 0, bh = 0, channels = 0;
    vr_error err;
    (void)state;
    for (i = 0; i < w * h * 3; i++) rgb[i] = (float)(i % 97) / 40.0f - 0.3f;  /* -0.3 .. 2.1 */
    snprintf(png, sizeof png, "%s/t.png", tmpdir);
    snprintf(exr, sizeof exr, "%s/t.exr", tmpdir);
    assert_int_equal(vr_write_image(exr, w, h, rgb, &err), VR_OK);
    assert_int_equal(vr_read_exr(exr, &bw, &bh, &back, &err), VR_OK);
    assert_int_equal(bw, w);
    assert_int_equal(bh, h);
    assert_memory_equal(back, rgb, (size_t)w * h * 3 * sizeof *rgb);  /* float32, lossless */
    assert_int_equal(vr_write_image(png, w, h, rgb, &err), VR_OK);
    bytes = stbi_load(png, &bw, &bh, &channels, 3);
    assert_non_null(bytes);
    assert_int_equal(bw, w);
    assert_int_equal(bh, h);
    for (i = 0; i < w * h * 3; i++) assert_int_equal(bytes[i], srgb_byte(rgb[i]));
    /* the sRGB curve at its fixed points */
    assert_int_equal(srgb_byte(0.0f), 0);
    assert_int_equal(srgb_byte(1.0f), 255);
    assert_int_equal(srgb_byte(0.5f), 188);
    assert_int_equal(srgb_byte(NAN), 0);
    stbi_image_free(bytes);
    free(back);
    free(rgb);
    unlink(png);
    unlink(exr);
    assert_int_equal(files_in(tmpdir), 0);  /* no temporary file left */
}

static void failed_writes_should_leave_no_file(void **state)
{
    float rgb[3] = {1, 1, 1};
    char path[128];
    vr_error err;
    (void)state;
    assert_int_equal(vr_write_image("/no/such/folder/x.png", 1, 1, rgb, &err), VR_ERR_IO);
    assert_int_equal(vr_write_image("/no/such/folder/x.exr", 1, 1, rgb, &err), VR_ERR_IO);
    snprintf(path, sizeof path, "%s/x.bmp", tmpdir);
    assert_int_equal(vr_write_image(path, 1, 1, rgb, &err), VR_ERR_USAGE);
    assert_int_equal(files_in(tmpdir), 0);
}

/* vr_main with the arguments first and then those of ap, up to a NULL. */
static int run_cli_list(const char *first, va_list ap)
{
    char *argv[16];
    int argc = 0;
    const char *arg;
    argv[argc++] = (char *)"volren";
    for (arg = first; arg && argc < 15; arg = va_arg(ap, const char *)) argv[argc++] = (char *)arg;
    argv[argc] = NULL;
    return vr_main(argc, argv);
}

/* vr_main with the given arguments, a NULL-terminated list. */
static int run_cli(const char *first, ...)
{
    va_list ap;
    int status;
    va_start(ap, first);
    status = run_cli_list(first, ap);
    va_end(ap);
    return status;
}

/* run_cli, with what it writes to stream (stdout or stderr) caught in out
   (size bytes). */
static int run_cli_caught(FILE *stream, char *out, size_t size, const char *first, va_list ap)
{
    char path[128];
    FILE *f;
    int saved, fd, status, target = fileno(stream);
    size_t n;
    snprintf(path, sizeof path, "%s/caught-%d.txt", tmpdir, target);
    fflush(stream);
    saved = dup(target);
    fd = open(path, O_WRONLY | O_CREAT | O_TRUNC, 0600);
    assert_true(saved >= 0 && fd >= 0);
    dup2(fd, target);
    close(fd);
    status = run_cli_list(first, ap);
    fflush(stream);
    dup2(saved, target);
    close(saved);
    f = fopen(path, "rb");
    assert_non_null(f);
    n = fread(out, 1, size - 1, f);
    out[n] = '\0';
    fclose(f);
    unlink(path);
    return status;
}

static int run_cli_stderr(char *out, size_t size, const char *first, ...)
{
    va_list ap;
    int status;
    va_start(ap, first);
    status = run_cli_caught(stderr, out, size, first, ap);
    va_end(ap);
    return status;
}

/* run_cli, with what it writes to stdout caught in out (size bytes). */
static int run_cli_stdout(char *out, size_t size, const char *first, ...)
{
    va_list ap;
    int status;
    va_start(ap, first);
    status = run_cli_caught(stdout, out, size, first, ap);
    va_end(ap);
    return status;
}

/* 1 when out is one line, "volren: " and printable ASCII, as the CLI's every failure. */
static int one_printable_line(const char *out)
{
    size_t n = strlen(out);
    char line[1024];
    if (n == 0 || n >= sizeof line || out[n - 1] != '\n' || strncmp(out, "volren: ", 8) != 0) return 0;
    memcpy(line, out, n - 1);
    line[n - 1] = '\0';
    return all_printable(line);
}

/* ----------------------------------------------------------------------
   Voxel grids (density grid FILE, volren bake)
   ---------------------------------------------------------------------- */

/* Writes a grid file by hand: header fields and values as given. */
static void write_grid_file(const char *path, const char *magic, int version, uint32_t encoding,
                            const int32_t size[3], uint32_t channels, const float *values, size_t n)
{
    unsigned char head[48];
    FILE *f = fopen(path, "wb");
    size_t i;
    int a;
    assert_non_null(f);
    memset(head, 0, sizeof head);
    memcpy(head, magic, 3);
    head[3] = (unsigned char)version;
    put_u32(head + 4, encoding);
    for (a = 0; a < 3; a++) put_u32(head + 8 + 4 * a, (uint32_t)size[a]);
    put_u32(head + 20, channels);
    fwrite(head, 1, sizeof head, f);
    for (i = 0; i < n; i++) {
        unsigned char b[4];
        put_f32(b, values[i]);
        fwrite(b, 1, 4, f);
    }
    fclose(f);
}

static void bad_grid_files_should_be_refused_with_a_reason(void **state)
{
    static const struct { const char *magic; int version; uint32_t encoding, channels; int32_t size[3];
                          long values; float bad; const char *message; } cases[] = {
        {"VOX", 3, 1, 1, {2, 2, 2}, 8, 0, "does not start with 'VOL'"},
        {"VOL", 2, 1, 1, {2, 2, 2}, 8, 0, "version 2; volren reads version 3"},
        {"VOL", 3, 2, 1, {2, 2, 2}, 8, 0, "encoding 2; volren reads encoding 1"},
        {"VOL", 3, 1, 3, {2, 2, 2}, 24, 0, "3 channels; a density grid has 1"},
        {"VOL", 3, 1, 1, {2, 0, 2}, 0, 0, "size 0 along y"},
        {"VOL", 3, 1, 1, {2, -5, 2}, 0, 0, "size -5 along y"},
        {"VOL", 3, 1, 1, {2147483647, 2147483647, 2147483647}, 0, 0, "voxels; at most 67108864"},
        {"VOL", 3, 1, 1, {2, 2, 2}, 7, 0, "truncated: 2x2x2 voxels need 80 bytes, the file has 76"},
        {"VOL", 3, 1, 1, {2, 2, 2}, 9, 0, "longer than its header says"},
        {"VOL", 3, 1, 1, {2, 2, 2}, 8, NAN, "voxel (1, 1, 0) is nan"},
        {"VOL", 3, 1, 1, {2, 2, 2}, 8, -1, "voxel (1, 1, 0) is -1"},
        {"VOL", 3, 1, 1, {2, 2, 2}, 8, INFINITY, "voxel (1, 1, 0) is inf"},
    };
    char path[128], scene[512];
    size_t k;
    (void)state;
    snprintf(path, sizeof path, "%s/bad.vol", tmpdir);
    for (k = 0; k < COUNT(cases); k++) {
        float values[24] = {0};
        vr_scene *s = NULL;
        vr_error err;
        int i;
        for (i = 0; i < 24; i++) values[i] = 0.5f;
        if (cases[k].bad != 0 || isnan(cases[k].bad)) values[3] = cases[k].bad;
        write_grid_file(path, cases[k].magic, cases[k].version, cases[k].encoding, cases[k].size,
                        cases[k].channels, values, (size_t)cases[k].values);
        snprintf(scene, sizeof scene, CAM "medium m sigma_a 1 1 1 sigma_s 0 0 0 density grid %s\n"
                                          "sphere center 0 0 0 radius 1 medium m\n", path);
        assert_int_equal(vr_scene_parse(scene, (long)strlen(scene), "grid.scene", &s, &err), VR_ERR_SCENE);
        if (err.line != 2 || !strstr(err.message, cases[k].message) || !strstr(err.message, path))
            fail_msg("case %zu: %d: %s", k, err.line, err.message);
    }
    unlink(path);
    /* a missing file names the file and how the examples are made */
    snprintf(scene, sizeof scene, CAM "medium m sigma_a 1 1 1 sigma_s 0 0 0 density grid nope.vol\n");
    {
        vr_scene *s = NULL;
        vr_error err;
        assert_int_equal(vr_scene_parse(scene, (long)strlen(scene), "dir/grid.scene", &s, &err), VR_ERR_SCENE);
        assert_non_null(strstr(err.message, "grid dir/nope.vol: cannot open it"));  /* next to the scene */
    }
}

/* The two grids of these tests as known wrong solutions of grid_lookup()
   interpolate them, in closed form: their values are a sum of one function
   h per axis, v = i + 2 j + 4 k (h(i) = i, two voxels an axis) or v = i^2 +
   3 j^2 + 12 k^2 (h(i) = i^2), so their trilinear interpolation is the sum
   over the axes of h interpolated linearly, as in squares_interpolated(),
   at grid coordinates g from the fraction t of the box: g = t n - 1/2 in
   the right solution. */
enum { GRID_NO_OFFSET, GRID_CORNERS, GRID_NEAREST, GRID_WEIGHTS_SWAPPED, GRID_XZ_SWAPPED, GRID_WRONGS };
static const char *const grid_mistakes[GRID_WRONGS] = {
    "g without its -1/2: the values sit at the voxel centres",
    "g = (n - 1) (x - min) / (max - min): the values sit at the voxel centres, not the corners",
    "no interpolation: voxel i0's value, where the mix of the eight around x belongs",
    "the weights swapped: voxel i0 + 1 weighs f = g - i0, voxel i0 weighs 1 - f",
    "x and z swapped in the index v[x + nx (y + ny z)]"};

static double separable_grid_as(int how, int squares, const double t[3], const int32_t n[3])
{
    static const double weight[2][3] = {{1, 2, 4}, {1, 3, 12}};
    double sum = 0;
    int a;
    for (a = 0; a < 3; a++) {
        double g = how == GRID_CORNERS ? t[a] * (n[a] - 1) : how == GRID_NO_OFFSET ? t[a] * n[a] : t[a] * n[a] - 0.5;
        double c = fmin(fmax(g, 0), n[a] - 1), f, h0, h1;
        int i0 = (int)fmin(floor(c), n[a] - 2);
        if (n[a] < 2) continue;  /* one voxel, of h(0) = 0 */
        f = how == GRID_NEAREST ? 0 : how == GRID_WEIGHTS_SWAPPED ? 1 - (c - i0) : c - i0;
        h0 = squares ? i0 * i0 : i0;
        h1 = squares ? (i0 + 1) * (i0 + 1) : i0 + 1;
        sum += weight[squares][how == GRID_XZ_SWAPPED ? 2 - a : a] * (h0 + (h1 - h0) * f);
    }
    return sum;
}

/* What the wrong solutions give for m's grid held by o at x; x and z
   swapped only for the grid of two voxels an axis, whose values stay a sum
   per axis so read. Returns how many. */
static int wrong_grids(wrong_number wrong[GRID_WRONGS], int squares, const vr_medium *m, const vr_object *o, vr_vec3 x)
{
    double t[3];
    int a, how, n = squares ? GRID_WRONGS - 1 : GRID_WRONGS;
    for (a = 0; a < 3; a++) t[a] = (axis(x, a) - axis(o->min, a)) / (axis(o->max, a) - axis(o->min, a));
    for (how = 0; how < n; how++) {
        wrong[how].value = m->density.scale * separable_grid_as(how, squares, t, m->density.grid_size);
        wrong[how].mistake = grid_mistakes[how];
    }
    return n;
}

/* assert_near(density_at(x), expected, tol) for one of the two grids,
   naming the wrong solutions of grid_lookup(). */
static void expect_grid(int squares, const vr_medium *m, const vr_object *o, vr_vec3 x, double expected, double tol)
{
    char what[96];
    wrong_number wrong[GRID_WRONGS];
    int n = wrong_grids(wrong, squares, m, o, x);
    snprintf(what, sizeof what, "the grid's density at (%g, %g, %g)", x.x, x.y, x.z);
    expect_near(what, density_at(NULL, m, o, x), expected, tol, wrong, n);
}

static void grid_should_interpolate_between_voxel_centres(void **state)
{
    /* a 2x2x2 grid over the box [0, 2]^3: centres at 0.5 and 1.5 */
    static const float values[8] = {0, 1, 2, 3, 4, 5, 6, 7};  /* v = x + 2 y + 4 z (voxel indices) */
    char path[128], scene[512];
    vr_scene *s;
    const vr_medium *m;
    const vr_object *o;
    int32_t size[3] = {2, 2, 2};
    int i;
    (void)state;
    snprintf(path, sizeof path, "%s/ramp.vol", tmpdir);
    write_grid_file(path, "VOL", 3, 1, size, 1, values, 8);
    snprintf(scene, sizeof scene, CAM "medium m sigma_a 1 1 1 sigma_s 0 0 0 density grid %s scale 2\n"
                                      "box min 0 0 0 max 2 2 2 medium m\n", path);
    s = scene_of(scene);
    m = &s->media[0];
    o = &s->objects[0];
    expect_grid(0, m, o, v3(0.5, 0.5, 0.5), 2 * 0, 1e-12);      /* centres: the values */
    expect_grid(0, m, o, v3(1.5, 0.5, 0.5), 2 * 1, 1e-12);
    expect_grid(0, m, o, v3(1.5, 1.5, 1.5), 2 * 7, 1e-12);
    expect_grid(0, m, o, v3(1, 1, 1), 2 * 3.5, 1e-12);          /* midpoint: the mean */
    expect_grid(0, m, o, v3(1, 0.5, 1.5), 2 * 4.5, 1e-12);
    expect_grid(0, m, o, v3(0.1, 0.2, 0.0), 2 * 0, 1e-12);      /* edges: clamped */
    expect_grid(0, m, o, v3(2, 1, 0.3), 2 * (1 + 2 * 0.5), 1e-12);
    for (i = 0; i < 2; i++) {
        vr_vec3 x = v3(drawn(0, 2), drawn(0, 2), drawn(0, 2));
        wrong_number wrong[GRID_WRONGS];
        int n = wrong_grids(wrong, 0, m, o, x);
        graded_value("the density at a drawn point", density_at(NULL, m, o, x), 1e-12, wrong, n);
    }
    vr_scene_free(s);
    unlink(path);
}

/* Trilinear interpolation of v(i, j, k) = i^2 + 3 j^2 + 12 k^2 at grid
   coordinates g: a sum of one function per axis, so per axis the linear
   interpolation between voxels i0 = min(floor(g), n - 2) and i0 + 1 of
   i^2, which is i0^2 + (2 i0 + 1) f with f = g - i0; g is clamped to
   [0, n - 1], and an axis of one voxel contributes its value 0. */
static double squares_interpolated(const double g[3], const int32_t size[3])
{
    static const double weight[3] = {1, 3, 12};
    double sum = 0;
    int a;
    for (a = 0; a < 3; a++) {
        double c = fmin(fmax(g[a], 0), size[a] - 1);
        int i0 = size[a] > 1 ? (int)fmin(floor(c), size[a] - 2) : 0;
        sum += weight[a] * (size[a] > 1 ? i0 * i0 + (2 * i0 + 1) * (c - i0) : 0);
    }
    return sum;
}

static void grid_should_interpolate_a_grid_of_other_sizes_along_each_axis(void **state)
{
    /* grids of 3x4x5 and 3x1x2 voxels over the box [-1, 5] x [0, 2] x [2, 12]
       (voxels 2 x 0.5 x 2 wide for the first): at x the grid coordinates
       are g = (x - min) / (max - min) n - 1/2 */
    static const int32_t sizes[2][3] = {{3, 4, 5}, {3, 1, 2}};
    static const double lo[3] = {-1, 0, 2}, hi[3] = {5, 2, 12};
    static const double points[][3] = {{0.3, 0.6, 5.1}, {4.2, 1.7, 3.3}, {2, 1, 7}, {-0.9, 0.1, 11.9},
                                       {1.1, 1.9, 2.2}, {3.7, 0.3, 9.4}, {5, 2, 12}};
    float values[60];
    char path[128], scene[512];
    size_t i, p;
    int a;
    (void)state;
    for (i = 0; i < COUNT(sizes); i++) {
        const int32_t *n = sizes[i];
        vr_scene *s;
        for (p = 0; p < (size_t)(n[0] * n[1] * n[2]); p++) {
            size_t x = p % n[0], y = p / n[0] % n[1], z = p / n[0] / n[1];
            values[p] = (float)(x * x + 3 * y * y + 12 * z * z);
        }
        snprintf(path, sizeof path, "%s/squares.vol", tmpdir);
        write_grid_file(path, "VOL", 3, 1, n, 1, values, (size_t)(n[0] * n[1] * n[2]));
        snprintf(scene, sizeof scene, CAM "medium m sigma_a 1 1 1 sigma_s 0 0 0 density grid %s\n"
                                          "box min -1 0 2 max 5 2 12 medium m\n", path);
        s = scene_of(scene);
        for (p = 0; p < COUNT(points); p++) {
            double g[3];
            for (a = 0; a < 3; a++) g[a] = (points[p][a] - lo[a]) / (hi[a] - lo[a]) * n[a] - 0.5;
            expect_grid(1, &s->media[0], &s->objects[0], v3(points[p][0], points[p][1], points[p][2]),
                        squares_interpolated(g, n), 1e-9);
        }
        {
            vr_vec3 x = v3(drawn(-1, 5), drawn(0, 2), drawn(2, 12));
            wrong_number wrong[GRID_WRONGS];
            int n_wrong = wrong_grids(wrong, 1, &s->media[0], &s->objects[0], x);
            graded_value("the density at a drawn point", density_at(NULL, &s->media[0], &s->objects[0], x), 1e-9, wrong,
                         n_wrong);
        }
        vr_scene_free(s);
        unlink(path);
    }
}

static void grid_files_should_round_trip_bit_for_bit(void **state)
{
    char scene[128], out[128];
    vr_scene *s;
    vr_error err;
    float *back = NULL, values[5 * 3 * 2];
    int size[3] = {5, 3, 2}, got[3], i, x, y, z;
    rng rnd = rng_for_pixel(8, 8);
    (void)state;
    snprintf(out, sizeof out, "%s/rt.vol", tmpdir);
    for (i = 0; i < 30; i++) values[i] = (float)rng_uniform(&rnd) * 10;
    assert_int_equal(vr_grid_write(out, size, values, v3(0, 0, 0), v3(1, 1, 1), &err), VR_OK);
    assert_int_equal(vr_grid_read(out, got, &back, &err), VR_OK);
    assert_memory_equal(got, size, sizeof size);
    assert_memory_equal(back, values, sizeof values);
    free(back);
    /* volren bake: the grid holds d at the voxel centres, bit for bit */
    snprintf(scene, sizeof scene, "%s/bake.scene", tmpdir);
    write_file(scene, CAM "medium m sigma_a 1 1 1 sigma_s 0 0 0 density noise octaves 3 fade on\n"
                          "box min -1 0 -2 max 1 1 2 medium m\n");
    assert_int_equal(run_cli("bake", scene, "m", "6", out, NULL), 0);
    assert_int_equal(vr_grid_read(out, got, &back, &err), VR_OK);
    s = scene_of(CAM "medium m sigma_a 1 1 1 sigma_s 0 0 0 density noise octaves 3 fade on\n"
                     "box min -1 0 -2 max 1 1 2 medium m\n");
    for (z = 0; z < 6; z++)
        for (y = 0; y < 6; y++)
            for (x = 0; x < 6; x++) {
                vr_vec3 p = add(s->objects[0].min, mul(sub(s->objects[0].max, s->objects[0].min),
                                                       scale(v3(x + 0.5, y + 0.5, z + 0.5), 1.0 / 6)));
                assert_true(back[(z * 6 + y) * 6 + x] == (float)density_at(NULL, &s->media[0], &s->objects[0], p));
            }
    assert_int_equal(run_cli("bake", scene, "fog", "6", out, NULL), 2);  /* no such medium */
    free(back);
    vr_scene_free(s);
    unlink(scene); unlink(out);
}

/* The same lit sphere of medium, its density given as TEXT. */
static vr_scene *lit_sphere(const char *density)
{
    char text[512];
    snprintf(text, sizeof text, "image 24 18\nspp 8\ncamera eye 0 0 4 target 0 0 0 fov 40\n"
                                "light point position 2 2 2 intensity 40 40 40\n"
                                "medium m sigma_a 0.5 0.5 0.5 sigma_s 2 2 2 %s\n"
                                "sphere center 0 0 0 radius 1 medium m\n", density);
    return scene_of(text);
}

static void constant_grid_should_render_like_the_homogeneous_medium(void **state)
{
    char path[128], density[256];
    float ones[64];
    int32_t size[3] = {4, 4, 4};
    vr_scene *grid, *homogeneous;
    float *a, *b;
    double error;
    int i;
    (void)state;
    for (i = 0; i < 64; i++) ones[i] = 1;
    snprintf(path, sizeof path, "%s/ones.vol", tmpdir);
    write_grid_file(path, "VOL", 3, 1, size, 1, ones, 64);
    snprintf(density, sizeof density, "density grid %s", path);
    grid = lit_sphere(density);
    homogeneous = lit_sphere("density constant");
    /* With the light cache and jitter off the shadow rays draw no random
       numbers (the grid's nodes are marched, the homogeneous ones take
       sigma_t L), so both renders draw the same ones. Rounding tells them
       apart, and so does a cell that the cache marks in one (its check is
       a threshold) and reads in the other: both within CACHE_TOLERANCE. */
    grid->march.light_cache = homogeneous->march.light_cache = 16;
    grid->march.jitter = homogeneous->march.jitter = 0;
    a = render_with(grid, 0, 3);
    b = render_with(homogeneous, 0, 3);
    error = relative_rmse(a, b, (size_t)24 * 18 * 3);
    unlink(path);
    if (!(error < 1e-3)) fail_msg("relative RMSE %g", error);
    free(a); free(b);
    vr_scene_free(grid); vr_scene_free(homogeneous);
}

static void baked_grid_should_render_like_its_procedural_density(void **state)
{
    char scene[128], out[128], density[256];
    vr_scene *grid, *procedural;
    float *a, *b;
    double error;
    (void)state;
    snprintf(scene, sizeof scene, "%s/puff.scene", tmpdir);
    snprintf(out, sizeof out, "%s/puff.vol", tmpdir);
    write_file(scene, "camera eye 0 0 4 target 0 0 0\n"
                      "medium m sigma_a 0.5 0.5 0.5 sigma_s 2 2 2 density noise scale 1.5 fade on\n"
                      "sphere center 0 0 0 radius 1 medium m\n");
    assert_int_equal(run_cli("bake", scene, "m", "64", out, NULL), 0);
    snprintf(density, sizeof density, "density grid %s", out);
    grid = lit_sphere(density);
    procedural = lit_sphere("density noise scale 1.5 fade on");
    a = render_with(grid, 0, 5);
    b = render_with(procedural, 0, 5);
    error = relative_rmse(a, b, (size_t)24 * 18 * 3);
    if (!(error < 0.02)) fail_msg("a 64^3 bake renders %.2f%% away from its procedural density", 100 * error);
    free(a); free(b);
    vr_scene_free(grid); vr_scene_free(procedural);
    unlink(scene); unlink(out);
}

static void aov_radiance_layers_should_add_up_to_the_beauty_image(void **state)
{
    /* fog with a light, a surface, emission and a background: every term */
    vr_scene *s = scene_of("image 24 18\nspp 4\ncamera eye 0 1 5 target 0 0.5 0\nbackground 0.1 0.2 0.3\n"
                           "light point position 1 3 1 intensity 20 20 20\nmaterial w diffuse 0.6 0.6 0.6\n"
                           "medium fog sigma_a 0.2 0.2 0.2 sigma_s 1 1 1 emission 0.3 0.1 0 density puff\n"
                           "box min -3 -1 -3 max 3 0 3 material w\nsphere center 0 0.8 0 radius 0.8 medium fog\n");
    size_t i, n = (size_t)24 * 18;
    float *rgb = malloc(n * 3 * sizeof *rgb), *aov = malloc(n * VR_AOV_CHANNELS * sizeof *aov), *back = NULL;
    double sums[4] = {0, 0, 0, 0};
    vr_options opt;
    vr_error err;
    exr_context_t ctx;
    const exr_attr_chlist_t *channels;
    char path[128];
    int c, w, h;
    (void)state;
    memset(&opt, 0, sizeof opt);
    opt.aov = aov;
    assert_int_equal(vr_render(s, &opt, rgb, &err), VR_OK);
    for (i = 0; i < n; i++)
        for (c = 0; c < 3; c++) {
            const float *px = aov + VR_AOV_CHANNELS * i;
            double terms = (double)px[c] + px[3 + c] + px[6 + c] + px[9 + c];
            assert_near(terms, rgb[3 * i + c], 1e-5 * fmax(1, rgb[3 * i + c]));
            assert_true(px[12 + c] >= 0 && px[12 + c] <= 1);  /* transmittance */
            assert_true(px[15 + c] >= 0 && px[18] >= 0);      /* optical depth, steps */
            sums[0] += px[c]; sums[1] += px[3 + c]; sums[2] += px[6 + c]; sums[3] += px[9 + c];
        }
    for (c = 0; c < 4; c++) assert_true(sums[c] > 0);  /* the scene has every term */
    /* the EXR holds 3 + 19 channels, the beauty among them unchanged */
    snprintf(path, sizeof path, "%s/aov.exr", tmpdir);
    assert_int_equal(vr_write_aov(path, 24, 18, rgb, aov, &err), VR_OK);
    assert_int_equal(vr_read_exr(path, &w, &h, &back, &err), VR_OK);
    assert_memory_equal(back, rgb, n * 3 * sizeof *rgb);
    assert_int_equal(exr_start_read(&ctx, path, NULL), EXR_ERR_SUCCESS);
    assert_int_equal(exr_get_channels(ctx, 0, &channels), EXR_ERR_SUCCESS);
    assert_int_equal(channels->num_channels, 3 + VR_AOV_CHANNELS);
    exr_finish(&ctx);
    assert_int_equal(vr_write_aov("x.png", 24, 18, rgb, aov, &err), VR_ERR_USAGE);
    unlink(path);
    free(rgb); free(aov); free(back);
    vr_scene_free(s);
}

/* Runs call, an expression of type vr_status that fills err, with its 1st,
   2nd, ... allocation failing (alloc_countdown), until it makes fewer
   allocations than that and succeeds: each failing run must return
   VR_ERR_NOMEM with a printable message in err, and free what it took (the
   sanitizer build reports a leak). */
#define assert_each_failed_allocation_reported(call, err)                                    \
    do {                                                                                     \
        long n_;                                                                             \
        vr_status st_;                                                                       \
        for (n_ = 1;; n_++) {                                                                \
            memset(&(err), 0, sizeof(err));                                                  \
            alloc_countdown = n_;                                                            \
            st_ = (call);                                                                    \
            if (alloc_countdown > 0) break;  /* fewer than n_ allocations: none failed */    \
            if (st_ != VR_ERR_NOMEM || !(err).message[0] || !all_printable((err).message))   \
                fail_msg("%s, allocation %ld failing: status %d, message '%s'", #call, n_,   \
                         (int)st_, (err).message);                                           \
        }                                                                                    \
        alloc_countdown = 0;                                                                 \
        assert_int_equal(st_, VR_OK);                                                        \
        if (n_ == 1) fail_msg("%s allocates nothing", #call);                                \
    } while (0)

static void failed_allocations_should_return_nomem_with_a_message(void **state)
{
    vr_scene *s = scene_of(PUFF_SCENE), *loaded = NULL;  /* its light cache is allocated by vr_render */
    size_t n = (size_t)24 * 18;
    float *rgb = calloc(n * 3, sizeof *rgb), *aov = calloc(n * VR_AOV_CHANNELS, sizeof *aov);
    float *back = NULL, *values = NULL, ones[8] = {1, 1, 1, 1, 1, 1, 1, 1};
    int32_t size[3] = {2, 2, 2};
    char exr[128], png[128], grid[128], scene[128], text[512];
    int w, h, dims[3];
    vr_error err;
    (void)state;
    snprintf(exr, sizeof exr, "%s/nomem.exr", tmpdir);
    snprintf(png, sizeof png, "%s/nomem.png", tmpdir);
    snprintf(grid, sizeof grid, "%s/nomem.vol", tmpdir);
    snprintf(scene, sizeof scene, "%s/nomem.scene", tmpdir);
    write_grid_file(grid, "VOL", 3, 1, size, 1, ones, 8);
    snprintf(text, sizeof text, CAM "medium m sigma_a 1 1 1 sigma_s 0 0 0 density grid %s\n"
                                    "sphere center 0 0 0 radius 1 medium m\n", grid);
    write_file(scene, text);
    assert_each_failed_allocation_reported(vr_render(s, NULL, rgb, &err), err);
    assert_each_failed_allocation_reported(vr_write_aov(exr, 24, 18, rgb, aov, &err), err);
    assert_each_failed_allocation_reported(write_heat_image(png, 24, 18, rgb, rgb, &err), err);
    assert_each_failed_allocation_reported(vr_write_image(png, 24, 18, rgb, &err), err);
    assert_each_failed_allocation_reported(vr_read_exr(exr, &w, &h, &back, &err), err);
    assert_each_failed_allocation_reported(vr_grid_read(grid, dims, &values, &err), err);
    assert_each_failed_allocation_reported(vr_scene_load(scene, &loaded, &err), err);  /* text, scene, grid */
    free(back); free(values); free(rgb); free(aov);
    vr_scene_free(loaded);
    vr_scene_free(s);
    unlink(exr); unlink(png); unlink(grid); unlink(scene);
    assert_int_equal(files_in(tmpdir), 0);  /* no temporary file left */
}

static const char tiny_scene[] = "image 8 6\nspp 1\ncamera eye 0 1 5 target 0 0 0\n"
                                 "light point position 0 3 0 intensity 5 5 5\n"
                                 "medium fog sigma_a 0.1 0.1 0.1 sigma_s 1 1 1\n"
                                 "sphere center 0 0 0 radius 1 medium fog\n";

static void cli_should_exit_with_documented_codes(void **state)
{
    char scene[128], bad[128], out[128], exr[128];
    int w, h, channels, i;
    unsigned char *img;
    (void)state;
    snprintf(scene, sizeof scene, "%s/tiny.scene", tmpdir);
    snprintf(bad, sizeof bad, "%s/bad.scene", tmpdir);
    snprintf(out, sizeof out, "%s/out.png", tmpdir);
    snprintf(exr, sizeof exr, "%s/out.exr", tmpdir);
    write_file(scene, tiny_scene);
    write_file(bad, "camera eye 0 0 5 target 0 0 0\nsphere radius 1\n");
    write_file(out, "old image");
    {
        char help[8192];
        assert_int_equal(run_cli_stdout(help, sizeof help, "--help", NULL), 0);
        assert_non_null(strstr(help, "\n  march step "));  /* both integrators, as a scene writes them */
        assert_non_null(strstr(help, "\n  integrator path max_depth "));
    }
    assert_int_equal(run_cli(NULL), 2);
    assert_int_equal(run_cli("--bogus", scene, NULL), 2);
    assert_int_equal(run_cli("--spp", "0", scene, NULL), 2);
    assert_int_equal(run_cli("--threads", "x", scene, NULL), 2);
    assert_int_equal(run_cli("--seed", "-1", scene, NULL), 2);
    assert_int_equal(run_cli("-o", "x.bmp", scene, NULL), 2);
    assert_int_equal(run_cli("-o", out, "/no/such.scene", NULL), 1);
    assert_int_equal(run_cli("-o", "/no/such/folder/x.png", scene, NULL), 1);
    /* a bad scene: exit 2, the old image untouched, nothing new */
    assert_int_equal(run_cli("-q", "-o", out, bad, NULL), 2);
    assert_true(file_equals(out, "old image"));
    assert_int_equal(files_in(tmpdir), 3);
    /* a good one replaces it with a real PNG, and EXR works too */
    assert_int_equal(run_cli("-q", "-o", out, "--seed", "3", scene, NULL), 0);
    img = stbi_load(out, &w, &h, &channels, 3);
    assert_non_null(img);
    assert_int_equal(w, 8);
    assert_int_equal(h, 6);
    stbi_image_free(img);
    assert_int_equal(run_cli("-q", "-o", exr, scene, NULL), 0);
    assert_int_equal(files_in(tmpdir), 4);  /* scene, bad, out.png, out.exr: no temporaries */
    /* volren diff: an image against itself; a PNG is no EXR; wrong use */
    assert_int_equal(run_cli("diff", exr, exr, NULL), 0);
    assert_int_equal(run_cli("diff", exr, out, NULL), 1);
    assert_int_equal(run_cli("diff", exr, NULL), 2);
    assert_int_equal(run_cli("diff", exr, exr, "-o", out, NULL), 0);  /* no error: a black heat image */
    img = stbi_load(out, &w, &h, &channels, 3);
    assert_non_null(img);
    assert_int_equal(w, 8);
    for (i = 0; i < 8 * 6 * 3; i++) assert_int_equal(img[i], 0);
    stbi_image_free(img);
    assert_true(heat_colour(0).x == 0 && heat_colour(1).x == 1 && heat_colour(0.5).x > heat_colour(0.4).x);
    unlink(scene); unlink(bad); unlink(out); unlink(exr);
}

/* Arguments, and a scene, of control bytes and escape sequences: every
   message is one line of printable ASCII, the bytes shown as \xNN. */
static void cli_messages_should_show_control_bytes_as_escapes(void **state)
{
    char scene[128], evil[128], out[128], bad_out[128], q[QUOTE_SIZE], err[1024];
    (void)state;
    snprintf(scene, sizeof scene, "%s/tiny.scene", tmpdir);
    snprintf(evil, sizeof evil, "%s/evil.scene", tmpdir);
    snprintf(out, sizeof out, "%s/out.png", tmpdir);
    snprintf(bad_out, sizeof bad_out, "%s/out\x1b[2J.jpg", tmpdir);
    write_file(scene, tiny_scene);
    write_file(evil, "camera eye 0 0 5 target 0 0 0\n\x1b]0;owned\x07 center 0 0 0\n");
#define EXPECT_MESSAGE(status, piece, ...)                                                      \
    do {                                                                                        \
        assert_int_equal(run_cli_stderr(err, sizeof err, __VA_ARGS__, NULL), status);         \
        if (!one_printable_line(err) || !strstr(err, piece))                                    \
            fail_msg("got '%s'\nexpected one line with ...%s...", printable(err, q, sizeof q), piece); \
    } while (0)
    EXPECT_MESSAGE(2, "volren: unknown option '--\\x1b[31mbogus' (see volren --help)", "--\x1b[31mbogus", scene);
    EXPECT_MESSAGE(2, "one scene at a time ('\\x9b" "31m' is a second one)", scene, "\x9b" "31m");
    EXPECT_MESSAGE(2, "--seed needs a whole number from 0 to 18446744073709551615, not '7\\x07'", "--seed", "7\x07", scene);
    EXPECT_MESSAGE(2, "cannot tell the format of '", "-o", bad_out, scene);
    EXPECT_MESSAGE(2, "out\\x1b[2J.jpg': name it .png or .exr", "-o", bad_out, scene);
    EXPECT_MESSAGE(1, "/no/such\\x1b]0;x\\x07.scene: cannot open the scene", "-o", out, "/no/such\x1b]0;x\x07.scene");
    EXPECT_MESSAGE(2, "evil.scene:2: unknown keyword '\\x1b]0;owned\\x07'", "-q", "-o", out, evil);
    EXPECT_MESSAGE(2, "bake: RES is a whole number from 1 to", "bake", scene, "fog", "\x1b[5m", out);
    EXPECT_MESSAGE(2, "not '\\x1b[5m'", "bake", scene, "fog", "\x1b[5m", out);
    EXPECT_MESSAGE(2, "tiny.scene: no object holds a medium named 'f\\x1bog'", "bake", scene, "f\x1bog", "8", out);
    EXPECT_MESSAGE(1, "such\\x1b[0m.exr: cannot read it", "diff", "/no/such\x1b[0m.exr", "/no/such.exr");
#undef EXPECT_MESSAGE
    unlink(scene); unlink(evil);
    assert_int_equal(files_in(tmpdir), 0);  /* no image written */
}

/* Each limit of the command line, from its VR_MAX_* constant. */
static void cli_usage_errors_should_name_the_limits(void **state)
{
    char scene[128], out[128], err[1024], piece[128];
    (void)state;
    snprintf(scene, sizeof scene, "%s/tiny.scene", tmpdir);
    snprintf(out, sizeof out, "%s/out.vol", tmpdir);
    write_file(scene, tiny_scene);
    assert_int_equal(run_cli_stderr(err, sizeof err, "--spp", "0", scene, NULL), 2);
    snprintf(piece, sizeof piece, "--spp needs a whole number from 1 to %d (see volren --help)", VR_MAX_SPP);
    assert_non_null(strstr(err, piece));
    assert_int_equal(run_cli_stderr(err, sizeof err, "--width", "0", scene, NULL), 2);
    snprintf(piece, sizeof piece, "--width needs a whole number from 1 to %d", VR_MAX_SIDE);
    assert_non_null(strstr(err, piece));
    snprintf(piece, sizeof piece, "%d", VR_MAX_SIDE);  /* 8x6 at the widest side: too many pixels */
    assert_int_equal(run_cli_stderr(err, sizeof err, "--width", piece, scene, NULL), 2);
    snprintf(piece, sizeof piece, "each side is 1..%d, at most %ld pixels in all", VR_MAX_SIDE, (long)VR_MAX_PIXELS);
    assert_non_null(strstr(err, piece));
    assert_int_equal(run_cli_stderr(err, sizeof err, "--threads", "0", scene, NULL), 2);
    snprintf(piece, sizeof piece, "--threads needs a whole number from 1 to %d", VR_MAX_THREADS);
    assert_non_null(strstr(err, piece));
    snprintf(piece, sizeof piece, "%d", VR_MAX_BAKE_RES + 1);
    assert_int_equal(run_cli_stderr(err, sizeof err, "bake", scene, "fog", piece, out, NULL), 2);
    snprintf(piece, sizeof piece, "bake: RES is a whole number from 1 to %d, not '%d'", VR_MAX_BAKE_RES,
             VR_MAX_BAKE_RES + 1);
    assert_non_null(strstr(err, piece));
    /* bake's largest grid is one that 'density grid' reads back */
    assert_true(pow(VR_MAX_BAKE_RES, 3) <= (double)VR_MAX_GRID_VOXELS);
    assert_true(pow(VR_MAX_BAKE_RES + 1, 3) > (double)VR_MAX_GRID_VOXELS);
    unlink(scene);
    assert_int_equal(files_in(tmpdir), 0);
}

/* The command line with each of its allocations failing in turn: exit 1,
   and one line that says what it could not allocate. */
static void cli_should_report_each_failed_allocation_in_one_line(void **state)
{
    char scene[128], out[128], exr[128], heat[128], grid[128], err[1024], q[QUOTE_SIZE];
    const char *const runs[][6] = {
        {"-q", "-o", out, scene, NULL},
        {"-q", "--aov", "-o", exr, scene, NULL},
        {"diff", exr, exr, "-o", heat, NULL},
        {"bake", scene, "fog", "4", grid, NULL},
    };
    size_t r;
    (void)state;
    snprintf(scene, sizeof scene, "%s/tiny.scene", tmpdir);
    snprintf(out, sizeof out, "%s/out.png", tmpdir);
    snprintf(exr, sizeof exr, "%s/out.exr", tmpdir);
    snprintf(heat, sizeof heat, "%s/heat.png", tmpdir);
    snprintf(grid, sizeof grid, "%s/fog.vol", tmpdir);
    write_file(scene, tiny_scene);
    for (r = 0; r < COUNT(runs); r++) {
        long n;
        int status;
        for (n = 1;; n++) {
            alloc_countdown = n;
            status = run_cli_stderr(err, sizeof err, runs[r][0], runs[r][1], runs[r][2], runs[r][3], runs[r][4],
                                    runs[r][5]);
            if (alloc_countdown > 0) break;  /* fewer than n allocations: none failed */
            if (status != 1 || !one_printable_line(err) || !strstr(err, "no memory"))
                fail_msg("run %zu, allocation %ld failing: exit %d, '%s'", r, n, status, printable(err, q, sizeof q));
        }
        alloc_countdown = 0;
        assert_int_equal(status, 0);
        assert_true(n > 1);
    }
    unlink(scene); unlink(out); unlink(exr); unlink(heat); unlink(grid);
    assert_int_equal(files_in(tmpdir), 0);
}

static void signals_during_a_render_should_leave_the_old_image(void **state)
{
    static const int signals[] = {SIGTERM, SIGINT};
    char scene[128], out[128];
    size_t i;
    (void)state;
    snprintf(scene, sizeof scene, "%s/slow.scene", tmpdir);
    snprintf(out, sizeof out, "%s/slow.png", tmpdir);
    write_file(scene, "image 400 300\nspp 4096\ncamera eye 0 1 5 target 0 0 0\n"
                      "light point position 0 3 0 intensity 5 5 5\n"
                      "medium fog sigma_a 0.1 0.1 0.1 sigma_s 1 1 1 density noise\n"
                      "sphere center 0 0 0 radius 1 medium fog\n");
    for (i = 0; i < COUNT(signals); i++) {
        pid_t pid;
        int status;
        write_file(out, "old image");
        pid = fork();
        assert_true(pid >= 0);
        if (pid == 0) {  /* the real program: libgomp is not fork-safe once used */
            execl("./volren", "volren", "-q", "-o", out, scene, (char *)NULL);
            _exit(127);
        }
        nanosleep(&(struct timespec){0, 300 * 1000 * 1000}, NULL);
        kill(pid, signals[i]);
        assert_int_equal(waitpid(pid, &status, 0), pid);
        assert_true(WIFEXITED(status));
        assert_int_equal(WEXITSTATUS(status), 1);
        assert_true(file_equals(out, "old image"));
        assert_int_equal(files_in(tmpdir), 2);  /* the scene and the old image: no temporary */
    }
    unlink(scene); unlink(out);
}

/* ----------------------------------------------------------------------
   >>path: the volumetric path tracer (integrator path). Each test checks
   an estimator against what it must equal in expectation: the march's
   single scattering, a closed form, a quadrature, a distribution.
   ---------------------------------------------------------------------- */

/* Mean and variance of n independent estimates, per channel. */
typedef struct {
    vr_vec3 sum, sum2;
    long    n;
} estimate;

static void estimate_add(estimate *e, vr_vec3 x)
{
    e->sum = add(e->sum, x);
    e->sum2 = add(e->sum2, mul(x, x));
    e->n++;
}

/* z of channel c of the mean against the expected value; 0 when both are
   the same without noise. */
static double estimate_z(const estimate *e, int c, double expected)
{
    double mean = axis(e->sum, c) / e->n;
    double var = fmax(0, (axis(e->sum2, c) - e->n * mean * mean) / (e->n - 1)) / e->n;
    if (var == 0) return fabs(mean - expected) <= 1e-12 * fmax(1, fabs(expected)) ? 0 : INFINITY;
    return (mean - expected) / sqrt(var);
}

static void assert_estimate_unbiased(const estimate *e, vr_vec3 expected, const char *what)
{
    int c;
    for (c = 0; c < 3; c++) {
        double z = estimate_z(e, c, axis(expected, c)), mean = axis(e->sum, c) / e->n;
        probe_mean(what, mean, sqrt(fmax(0, (axis(e->sum2, c) - e->n * mean * mean) / (e->n - 1)) / e->n));
        check_noisy(fabs(z) < 4.5, "%s, channel %d: mean %.6g, expected %.6g (z = %.2f over %ld samples)", what, c,
                     axis(e->sum, c) / e->n, axis(expected, c), z, e->n);
    }
}

/* n paths along r, their radiance's mean and variance. */
static estimate path_estimate(const vr_scene *s, ray r, long n, uint64_t seed)
{
    estimate e;
    rng rnd = rng_for_pixel(seed, 0);
    long i;
    memset(&e, 0, sizeof e);
    for (i = 0; i < n; i++) {
        ray_terms t;
        estimate_add(&e, path_terms(ctx_rr(s, &rnd, 1), r, &t));
    }
    return e;
}

/* A lit ball of fog over a floor, a stone ball between it and the first
   light (its shadow falls into the fog), a second, bluer light on the other
   side, a background of 0: all light comes from the point lights, so the
   path tracer's max_depth 1 is the march's single scattering (and the
   floor's direct light) exactly, with every light's share. */
#define DEPTH_ONE_SCENE(density)                                                  \
    "image 12 9\ncamera eye 0 0.4 4 target 0 -0.2 0 fov 45\n"                      \
    "march step 0.01 transmittance ratio\n"                                       \
    "light point position 1.5 2.5 1 intensity 12 12 12\n"                          \
    "light point position -2 1.5 2 intensity 3 4 6\n"                              \
    "material floor diffuse 0.6 0.6 0.6\nbox min -4 -1.6 -4 max 4 -1 4 material floor\n" \
    "sphere center 0.87 1.45 0.58 radius 0.3 material floor\n"                   \
    "medium m sigma_a 0.3 0.3 0.3 sigma_s 1.5 1.5 1.5 g 0.5 density " density "\n" \
    "sphere center 0 0 0 radius 1 medium m\n"

/* A fire ball for DEPTH_ONE_SCENE, left of the fog: it emits and absorbs. */
#define FIRE_BALL "medium fire sigma_a 2 2 2 sigma_s 0 0 0 emission 6 3 1 density puff\n" \
                  "sphere center -1.7 0 0.3 radius 0.6 medium fire\n"

/* Two renders m and p (the march's and the path tracer's, say), pixel by
   pixel, as compare_with_reference: at least 98% of the pixels (all but 2 of 108)
   within 4.5 sigma of the difference in every channel, and each channel's
   image-wide z below 5. Both are averaged over 32 runs, so both noises are
   measured, each variance well enough that a correct pair rarely has a
   value beyond 4.5 sigma (the t of 31 degrees of freedom: 1e-4). A pixel
   under 1e-4 of the image's brightest value (a grazing ray through the
   fog's rim, where 1024 paths may all fly through without a collision,
   so their variance reads 0) counts in the image-wide z alone. */
static void renders_should_agree(vr_scene *m, vr_scene *p, const char *what)
{
    size_t i, n = (size_t)m->width * m->height * 3;
    double *mean_m = malloc(n * sizeof(double)), *var_m = malloc(n * sizeof(double));
    double *mean_p = malloc(n * sizeof(double)), *var_p = malloc(n * sizeof(double));
    double diff[3] = {0, 0, 0}, var[3] = {0, 0, 0}, brightest = 0;
    int passed = 0, c;
    assert_true(mean_m && var_m && mean_p && var_p);
    render_statistics(m, 32, 32, 100, mean_m, var_m);
    render_statistics(p, 32, 32, 200, mean_p, var_p);
    for (i = 0; i < n; i++) brightest = fmax(brightest, fmax(mean_m[i], mean_p[i]));
    for (i = 0; i < n; i += 3) {
        int ok = 1;
        for (c = 0; c < 3; c++) {
            double d = mean_p[i + c] - mean_m[i + c], v = var_p[i + c] + var_m[i + c];
            if (fmax(mean_m[i + c], mean_p[i + c]) >= 1e-4 * brightest)
                ok &= v > 0 ? fabs(d) < 4.5 * sqrt(v) : fabs(d) <= 1e-6;
            diff[c] += d;
            var[c] += v;
        }
        passed += ok;
    }
    for (c = 0; c < 3; c++) {
        double sum_p = 0, var_sum_p = 0;
        for (i = (size_t)c; i < n; i += 3) {
            sum_p += mean_p[i];
            var_sum_p += var_p[i];
        }
        (void)what;
    probe_mean("the second image's mean", sum_p / (n / 3), sqrt(var_sum_p) / (n / 3));
        check_noisy(var[c] > 0 && fabs(diff[c] / sqrt(var[c])) < 5 && passed >= 0.98 * (double)(n / 3),
                    "%s: %d of %zu pixels pass, image z = %.2f", what, passed, n / 3,
                    var[c] > 0 ? diff[c] / sqrt(var[c]) : 0.0);
    }
    free(mean_m); free(var_m); free(mean_p); free(var_p);
}

static void path_should_match_march(const char *march_text, const char *path_text)
{
    vr_scene *m = scene_of(march_text), *p = scene_of(path_text);
    renders_should_agree(m, p, "path max_depth 1 against the march");
    vr_scene_free(m);
    vr_scene_free(p);
}

/* A ball of smoke inside DEPTH_ONE_SCENE's fog ball, of another albedo and
   of a g of the other sign: where both overlap, each scattering event
   takes the phase function and the albedo of the medium it happens in. */
#define SMOKE_INSIDE "medium smoke sigma_a 0.05 0.05 0.05 sigma_s 4 4 4 g -0.7 density constant\n" \
                     "sphere center 0.2 0.25 0.3 radius 0.55 medium smoke\n"

static void path_depth_one_should_equal_the_march_single_scattering(void **state)
{
    (void)state;
    path_should_match_march(DEPTH_ONE_SCENE("constant"), DEPTH_ONE_SCENE("constant") "integrator path max_depth 1\n");
    path_should_match_march(DEPTH_ONE_SCENE("puff"), DEPTH_ONE_SCENE("puff") "integrator path max_depth 1\n");
    path_should_match_march(DEPTH_ONE_SCENE("constant") SMOKE_INSIDE,
                            DEPTH_ONE_SCENE("constant") SMOKE_INSIDE "integrator path max_depth 1\n");
}

/* max_depth N bounds the interactions of light on its way from its source
   to the camera: each scattering event, and the point of a medium that
   emits it (pbrt-v4's depth < maxDepth for medium emission).
   Where the integrators must agree: a fire ball (emits and absorbs)
   beside the lit fog ball over a floor of DEPTH_ONE_SCENE, background 0.
   At max_depth 1 the path tracer holds the march's terms and no more; the
   fire's light that the fog and the floor scatter has two interactions,
   which neither holds.
   Where they must not: far inside two unbounded homogeneous media that
   overlap, a fire that emits e and absorbs and a fog that absorbs and
   scatters, together of albedo a = sigma_s / sigma_t, the light
   emitted and then scattered k times arrives as L_k = a L_(k-1), with
   L_0 = e / sigma_t, from every direction and for any g, so max_depth N
   sees
     L_N = e / sigma_t (1 - a^N) / (1 - a)
   of which the march holds L_1 = e / sigma_t alone: N = 0, 1, 2 and 5,
   chromatic, within 4.5 standard errors of 20000 paths. */
static double emitted_up_to(double e, double sigma_t, double albedo, int max_depth)
{
    return e / sigma_t * (1 - pow(albedo, max_depth)) / (1 - albedo);
}

static void max_depth_should_count_medium_emission_as_an_interaction(void **state)
{
    static const int depth[] = {0, 1, 2, 5};
    vr_vec3 e = v3(0.3, 0.2, 0.4), sigma_t = v3(1, 1, 1.6), albedo = v3(0.5, 0.8, 0.9375);
    vr_scene *s = scene_of("camera eye 0 0 -5 target 0 0 0\nintegrator path\n"
                           "medium fire sigma_a 0.2 0.1 0.05 sigma_s 0 0 0 emission 0.3 0.2 0.4\n"
                           "medium fog sigma_a 0.3 0.1 0.05 sigma_s 0.5 0.8 1.5 g 0.6\n"
                           "box min -100 -100 -100 max 100 100 100 medium fire\n"
                           "box min -100 -100 -100 max 100 100 100 medium fog\n");
    size_t i;
    (void)state;
    path_should_match_march(DEPTH_ONE_SCENE("puff") FIRE_BALL, DEPTH_ONE_SCENE("puff") FIRE_BALL "integrator path max_depth 1\n");
    for (i = 0; i < COUNT(depth); i++) {
        char what[128];
        vr_vec3 expected = v3(emitted_up_to(e.x, sigma_t.x, albedo.x, depth[i]),
                              emitted_up_to(e.y, sigma_t.y, albedo.y, depth[i]),
                              emitted_up_to(e.z, sigma_t.z, albedo.z, depth[i]));
        estimate est;
        s->integrator.max_depth = depth[i];
        est = path_estimate(s, ray_of(0, 0, 0, 0.3, 0.4, 0.5 * sqrt(3)), 20000, 31 + i);
        snprintf(what, sizeof what, "max_depth %d in an unbounded emitting medium (emission after the last vertex?)",
                 depth[i]);
        assert_estimate_unbiased(&est, expected, what);
    }
    vr_scene_free(s);
}

/* The furnace: a ball that scatters every bit of light it meets (albedo
   1), in a uniform background of 1 and without lights, looks like the
   background, 1 everywhere, whatever sigma_s and g: light is neither made
   nor lost. Grey media give exactly 1 per path; chromatic sigma_s and a
   puff (null collisions) are weighted by spectral tracking, unbiased. */
static void path_furnace_should_converge_to_one(void **state)
{
    static const char *const sigma_s[] = {"0.5 0.5 0.5", "3 3 3", "0.5 1.5 4"};
    static const double g[] = {-0.9, 0, 0.9};
    static const char *const density[] = {"constant", "puff"};
    size_t i, j, k;
    (void)state;
    for (i = 0; i < COUNT(sigma_s); i++)
        for (j = 0; j < COUNT(g); j++)
            for (k = 0; k < COUNT(density); k++) {
                char text[512], what[128];
                vr_scene *s;
                int px, py;
                snprintf(text, sizeof text, "camera eye 0 0 4 target 0 0 0 fov 30\nbackground 1 1 1\n"
                         "integrator path max_depth 1024\nmedium m sigma_a 0 0 0 sigma_s %s g %g density %s\n"
                         "sphere center 0 0 0 radius 1 medium m\n", sigma_s[i], g[j], density[k]);
                s = scene_of(text);
                for (py = 0; py < 3; py++)
                    for (px = 0; px < 3; px++) {
                        camera_frame cam = camera_frame_of(s);
                        ray r = camera_ray(&cam, s->width * (0.4 + 0.1 * px), s->height * (0.4 + 0.1 * py));
                        estimate e = path_estimate(s, r, 400, (uint64_t)(px + 3 * py));
                        snprintf(what, sizeof what, "sigma_s %s, g %g, %s, pixel %d %d", sigma_s[i], g[j],
                                 density[k], px, py);
                        assert_estimate_unbiased(&e, v3s(1), what);
                    }
                vr_scene_free(s);
            }
}

/* Wilson and Hilferty's approximation of the chi-square distribution with
   k degrees of freedom: P(X > x), good to about 1e-3 for k > 20. */
static double chi_square_p_value(double x, int k)
{
    double m = 1 - 2.0 / (9 * k), sd = sqrt(2.0 / (9 * k));
    return 0.5 * erfc((cbrt(x / k) - m) / sd / sqrt(2));
}

/* A unit vector at (cos_theta, phi) in the frame (u, v, w) of the test's own. */
static vr_vec3 in_frame(vr_vec3 u, vr_vec3 v, vr_vec3 w, double cos_theta, double phi)
{
    double sin_theta = sqrt(fmax(0, 1 - cos_theta * cos_theta));
    return add(scale(w, cos_theta), add(scale(u, sin_theta * cos(phi)), scale(v, sin_theta * sin(phi))));
}

/* Henyey-Greenstein sampling, as Mitsuba's and Nori's tests of a sampler:
   N directions binned in (cos_theta, phi) around w_camera; each bin's
   expected count, N times the integral of hg_pdf over it (Simpson), bins
   expecting fewer than 5 pooled into one; Pearson's chi-square and its
   p-value against a significance level of 1%, Sidak-corrected for the five
   values of g. Also: hg_pdf equals hg_eval, and both integrate to 1. */
/* hg_sample_mu() as known wrong solutions write it. */
enum { HG_MU_SIGN_OF_G, HG_MU_NEGATED, HG_MU_ISOTROPIC, HG_MU_NOT_SQUARED, HG_MU_WRONGS };
static const char *const hg_mu_mistakes[HG_MU_WRONGS] = {
    "g's sign flipped: g > 0 scatters forward, mu near 1",
    "mu negated: mu is the cosine of the deflection, 1 straight on (-cos_theta of >>phase)",
    "g ignored: mu = 2 xi - 1 is isotropic",
    "((1 - g^2) / (1 - g + 2 g xi)) not squared in mu = (1 + g^2 - (...)^2) / (2 g)"};

static double hg_mu_as(int how, double g, double xi)
{
    double c = 2 * xi - 1, a, mu;
    if (how == HG_MU_SIGN_OF_G) g = -g;
    a = 1 + g * c;
    mu = (2 * c * (1 + g * g) + g * (3 + c * c) + g * g * g * (c * c - 1)) / (2 * a * a);
    if (how == HG_MU_NEGATED) mu = -mu;
    if (how == HG_MU_ISOTROPIC) mu = c;
    if (how == HG_MU_NOT_SQUARED) mu = (1 + g * g - (1 - g * g) / (1 - g + 2 * g * xi)) / (2 * g);
    return fmin(fmax(mu, -1), 1);  /* clamped, as hg_sample_mu() clamps */
}

/* A mean of standard error se that the grader z-tests against the
   solution's (probe_mean), and what wrong solutions give for it with the
   same random numbers; in this build, the mistakes of those that mean
   is (for a message), or NULL. */
static const char *mean_and_mistakes(const char *what, double mean, double se, const wrong_number *wrong, int n_wrong)
{
#ifdef VR_PROBE
    probe_mean(what, mean, se);
    probe_wrong_numbers(se, wrong, n_wrong);
    return NULL;
#else
    (void)what, (void)se;
    return matching_mistakes(mean, NAN, 0, wrong, n_wrong);
#endif
}

#define HG_COS_BINS 20
#define HG_PHI_BINS 40
#define HG_SAMPLES  200000
#define HG_SIMPSON_COS 128  /* Simpson intervals per bin: the peak of g = 0.9 is 0.006 wide in cos_theta */
#define HG_SIMPSON_PHI 2    /* (the pdf does not depend on phi) */
static void hg_sampling_should_follow_its_pdf(void **state)
{
    static const double g[] = {-0.9, -0.3, 0, 0.3, 0.9};
    const double alpha = 1 - pow(1 - 0.01, 1.0 / COUNT(g));  /* Sidak */
    vr_vec3 w = normalize(v3(0.3, -0.5, 0.8)), u = normalize(cross(w, v3(1, 0, 0))), v = cross(w, u);
    size_t i;
    (void)state;
    for (i = 0; i < COUNT(g); i++) {
        static double observed[HG_COS_BINS * HG_PHI_BINS], expected[HG_COS_BINS * HG_PHI_BINS];
        double chi2 = 0, pooled_o = 0, pooled_e = 0, total = 0, p, gi = g[i] + drawn(-0.04, 0.04);
        double sum = 0, sum2 = 0, mean;
        wrong_number wrong[HG_MU_WRONGS];
        const char *mistake;
        rng rnd = rng_for_pixel(7, i);
        int b, a, kept = 0, n, how;
        for (b = 0; b < HG_COS_BINS * HG_PHI_BINS; b++) {
            int ic = b / HG_PHI_BINS, ip = b % HG_PHI_BINS, sc, sp;
            double c0 = -1 + 2.0 * ic / HG_COS_BINS, dc = 2.0 / HG_COS_BINS / HG_SIMPSON_COS;
            double dp = 2 * PI / HG_PHI_BINS / HG_SIMPSON_PHI;
            observed[b] = 0;
            expected[b] = 0;
            for (sc = 0; sc <= HG_SIMPSON_COS; sc++)
                for (sp = 0; sp <= HG_SIMPSON_PHI; sp++) {
                    vr_vec3 dir = in_frame(u, v, w, c0 + sc * dc, 2 * PI * ip / HG_PHI_BINS + sp * dp);
                    double f = hg_pdf(gi, w, dir);
                    if (f != hg_eval(gi, w, dir)) fail_msg("g %g: hg_pdf %g != hg_eval %g", gi, f, hg_eval(gi, w, dir));
                    expected[b] += simpson_weight(sc, HG_SIMPSON_COS) * simpson_weight(sp, HG_SIMPSON_PHI) * f * dc * dp / 9;
                }
            total += expected[b];
            expected[b] *= HG_SAMPLES;
        }
        assert_near(total, 1, 1e-3);  /* the pdf integrates to 1 */
        for (how = 0; how < HG_MU_WRONGS; how++) {
            wrong[how].value = 0;
            wrong[how].mistake = hg_mu_mistakes[how];
        }
        for (n = 0; n < HG_SAMPLES; n++) {
            double xi1 = rng_uniform(&rnd), xi2 = rng_uniform(&rnd);
            vr_vec3 dir = hg_sample(gi, w, xi1, xi2);
            double cos_theta = fmin(1, fmax(-1, dot(dir, w))), phi = atan2(dot(dir, v), dot(dir, u));
            int ic = (int)((cos_theta + 1) / 2 * HG_COS_BINS), ip = (int)((phi < 0 ? phi + 2 * PI : phi) / (2 * PI) * HG_PHI_BINS);
            if (!(fabs(length(dir) - 1) <= 1e-12)) fail_msg("g %g: a sampled direction of length %.17g", gi, length(dir));
            observed[(ic < HG_COS_BINS ? ic : HG_COS_BINS - 1) * HG_PHI_BINS + (ip < HG_PHI_BINS ? ip : HG_PHI_BINS - 1)]++;
            sum += cos_theta;
            sum2 += cos_theta * cos_theta;
            for (how = 0; how < HG_MU_WRONGS; how++) wrong[how].value -= hg_mu_as(how, gi, xi1) / HG_SAMPLES;
        }
        /* the mean cosine (-g) of the directions, and the wrong solutions' of
           the same xi (cos_theta = -mu about -w_camera) */
        mean = sum / HG_SAMPLES;
        mistake = mean_and_mistakes("the mean cosine of the sampled directions", mean,
                                    sqrt(fmax(0, sum2 / HG_SAMPLES - mean * mean) / HG_SAMPLES), wrong, COUNT(wrong));
        for (a = 0; a < HG_COS_BINS * HG_PHI_BINS; a++) probe_count("g", observed[a], expected[a]);
        for (a = 0; a < HG_COS_BINS * HG_PHI_BINS; a++) {
            if (expected[a] < 5) {
                pooled_o += observed[a];
                pooled_e += expected[a];
                continue;
            }
            chi2 += (observed[a] - expected[a]) * (observed[a] - expected[a]) / expected[a];
            kept++;
        }
        if (pooled_e >= 5) {
            chi2 += (pooled_o - pooled_e) * (pooled_o - pooled_e) / pooled_e;
            kept++;
        } else {
            check_noisy(pooled_o <= 10, "g %g: %g samples where the pdf expects %g%s%s", gi, pooled_o, pooled_e,
                        mistake ? ": probably " : "", mistake ? mistake : "");
        }
        p = chi_square_p_value(chi2, kept - 1);
        check_noisy(p > alpha, "g %g: chi^2 = %.1f over %d bins, p = %.3g < %.3g%s%s", gi, chi2, kept, p, alpha,
                    mistake ? ": probably " : "", mistake ? mistake : "");
        (void)p, (void)alpha, (void)mistake;
    }
}

/* The path tracer of path_terms with the directions drawn uniformly
   instead of by importance: at a medium vertex uniformly over the sphere
   (pdf 1 / (4 pi)) with the weight f_p / pdf = 4 pi hg_eval, at a surface
   uniformly over the hemisphere (pdf 1 / (2 pi)) with the weight
   (albedo / pi) cos_theta / pdf = 2 albedo cos_theta. Everything else is
   path_terms' own: free_flight, next-event estimation, max_depth (no
   emission after the last vertex), no roulette. The same expectation,
   another variance: what the directions that path_terms samples must
   agree with. */
static vr_vec3 path_with_uniform_directions(render_context *c, ray r, rng *rnd)
{
    const vr_scene *s = c->scene;
    c->rnd = rnd;
    vr_vec3 L = v3s(0), beta = v3s(1);
    int depth;
    for (depth = 0;; depth++) {
        hit h = {0};
        int on_surface = nearest_surface(s, r, hit_epsilon(r.origin), INFINITY, &h), end;
        vr_vec3 L_e = v3s(0), w_camera = scale(r.dir, -1), x;
        double t_hit = 0, g = 0, cos_theta = 1 - 2 * rng_uniform(rnd), phi = 2 * PI * rng_uniform(rnd);
        long collisions = 0;
        end = free_flight(c, r, on_surface ? h.t : INFINITY, &beta, &L_e, rnd, &t_hit, &g, &collisions);
        if (depth < s->integrator.max_depth) L = add(L, L_e);
        if (end == FLIGHT_ABSORBED) break;
        if (end == FLIGHT_LEAVES && !on_surface) {
            L = add(L, mul(beta, s->background));
            break;
        }
        if (depth == s->integrator.max_depth) break;
        if (end == FLIGHT_SCATTERS) {
            x = ray_at(r, t_hit);
            roulette_weight(c, 1);
            L = add(L, mul(beta, light_at_medium(c, x, w_camera, g)));
            r.dir = direction_around(scale(w_camera, -1), cos_theta, phi);
            beta = scale(beta, 4 * PI * hg_eval(g, w_camera, r.dir));
        } else {
            vr_vec3 albedo = s->materials[s->objects[h.object].material].albedo;
            x = h.point;
            roulette_weight(c, 1);
            L = add(L, mul(beta, shade_surface(c, &h)));
            r.dir = direction_around(h.normal, fabs(cos_theta), phi);
            beta = mul(beta, scale(albedo, 2 * fabs(cos_theta)));
        }
        r.origin = x;
    }
    return L;
}

/* Light that scattered up to 3 times (max_depth 3) in a chromatic fog that
   scatters forward (g 0.6), off a floor and a wall of other colours, lit
   by a point light and a sky: along four rays (into the fog, at the floor
   beside it and below it, at the wall), the mean of 40000 paths of
   path_terms, which samples Henyey-Greenstein and the cosine, agrees per
   channel with that of 80000 paths whose directions are uniform, weighted
   by f / pdf (path_with_uniform_directions), within 4.5 standard errors of
   their difference. From the second vertex on, what the paths find
   depends on the directions sampled, so a path that never deflects, a
   bounce along the normal, or Henyey-Greenstein sampled with -g each
   moves the mean of path_terms alone. */
static void sampled_directions_should_agree_with_uniform_ones_weighted_by_f_over_pdf(void **state)
{
    vr_scene *s = scene_of("camera eye 0 1 4 target 0 0.5 0 fov 40\nbackground 0.1 0.15 0.2\n"
                           "integrator path max_depth 3\nlight point position 1.5 3 1 intensity 20 20 20\n"
                           "material floor diffuse 0.7 0.5 0.3\nmaterial wall diffuse 0.3 0.6 0.8\n"
                           "medium fog sigma_a 0.1 0.2 0.3 sigma_s 1.5 1.2 1 g 0.6\n"
                           "box min -3 -1 -3 max 3 0 3 material floor\nbox min -3 0 -3 max -1.2 3 3 material wall\n"
                           "sphere center 0 0.8 0 radius 0.8 medium fog\n");
    static const double target[][3] = {{0, 0.8, 0}, {1.2, 0, 0.6}, {-0.5, 0, 1.2}, {-1.2, 0.6, 0.5}};
    render_context c = context_of(s, NULL, NULL);
    vr_vec3 eye = s->camera.eye;
    size_t i;
    (void)state;
    for (i = 0; i < COUNT(target); i++) {
        vr_vec3 to = sub(v3(target[i][0], target[i][1], target[i][2]), eye);
        ray r;
        estimate sampled, uniform;
        rng rnd = rng_for_pixel(37, i);
        int k, ch;
        r.origin = eye;
        r.dir = normalize(to);
        sampled = path_estimate(s, r, 40000, 41 + i);
        memset(&uniform, 0, sizeof uniform);
        for (k = 0; k < 80000; k++)  /* twice the paths: uniform directions are noisier */
            estimate_add(&uniform, path_with_uniform_directions(&c, r, &rnd));
        for (ch = 0; ch < 3; ch++) {
            double m1 = axis(sampled.sum, ch) / sampled.n, m2 = axis(uniform.sum, ch) / uniform.n;
            double v1 = fmax(0, axis(sampled.sum2, ch) / sampled.n - m1 * m1) / (sampled.n - 1);
            double v2 = fmax(0, axis(uniform.sum2, ch) / uniform.n - m2 * m2) / (uniform.n - 1);
            double z = (m1 - m2) / sqrt(v1 + v2);
            if (getenv("VR_SHOW_DIRECTIONS"))
                printf("ray %zu channel %d: sampled %.5f +- %.5f, uniform %.5f +- %.5f, z %.2f\n", i, ch, m1, sqrt(v1),
                       m2, sqrt(v2), z);
            if (!(fabs(z) < 4.5))
                fail_msg("ray %zu, channel %d: paths of sampled directions give %.5f, of uniform ones %.5f (z = %.2f): "
                         "does the path deflect at each vertex by the phase function, and bounce off a surface by "
                         "the cosine?", i, ch, m1, m2, z);
        }
    }
    vr_scene_free(s);
}

/* A closed form where the directions matter: an unbounded homogeneous
   medium (sigma_a, sigma_s, Henyey-Greenstein g) whose emission grows
   linearly along x, e(x) = E (1 + x / D). The radiance there is linear in
   the position and in the direction,
     L(x, w) = E (1 + x / D) / sigma_a - E (w . x^) / (D sigma_a sigma_tr),
     sigma_tr = sigma_a + sigma_s (1 - g)
   (put it into w . grad L = -sigma_t L + sigma_s int f_p L + e: HG's mean
   cosine g makes int f_p(w, w') w' dw' = g w, and each power of x and of
   w balances). So at the centre a camera looking along d sees
     L = E / sigma_a (1 + d_x / (D sigma_tr))
   more where it looks up the gradient, by how far light travels before
   its direction is forgotten, which is where g and the sampled directions
   show: a path that never deflects acts as g = 1 (sigma_tr = sigma_a), a
   flipped g as -g. The medium: a constant fog overlapping an emitter of
   density 1 + x / 5 (a grid of 64 voxels along x, linear between its
   centres), both filling a box 5 units from the camera each way, 8 and
   more diffusion lengths 1 / sqrt(3 sigma_a sigma_tr) in every channel,
   so the box's walls change L by less than 1e-3. Chromatic: each channel
   its own sigma_a, sigma_s and sigma_tr; four directions, 40000 paths
   each, within 4.5 standard errors per channel. */
static void path_radiance_in_an_emission_gradient_should_match_its_closed_form(void **state)
{
    static const double dir[][3] = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0.6, -0.48, 0.64}};
    vr_vec3 E = v3(0.4, 0.3, 0.5), sigma_a = v3(1, 0.8, 1.2), sigma_s = v3(1, 1.2, 0.6);
    const double g = 0.6, D = 8;
    vr_vec3 sigma_tr = add(sigma_a, scale(sigma_s, 1 - g));
    float values[128];
    int32_t size[3] = {128, 1, 1};
    char path[128], text[1024];
    vr_scene *s;
    size_t i;
    (void)state;
    for (i = 0; i < 128; i++) values[i] = (float)(1 + (-8 + 16 * (i + 0.5) / 128) / D);  /* the voxel centres */
    snprintf(path, sizeof path, "%s/gradient.vol", tmpdir);
    write_grid_file(path, "VOL", 3, 1, size, 1, values, 128);
    snprintf(text, sizeof text, "camera eye 0 0 -1 target 0 0 0\nintegrator path\n"
             "medium fog sigma_a 1 0.8 1.2 sigma_s 1 1.2 0.6 g %g\n"
             "medium glow sigma_a 0 0 0 sigma_s 0 0 0 emission 0.4 0.3 0.5 density grid %s\n"
             "box min -8 -8 -8 max 8 8 8 medium fog\nbox min -8 -8 -8 max 8 8 8 medium glow\n", g, path);
    s = scene_of(text);
    for (i = 0; i < COUNT(dir); i++) {
        double d_x = dir[i][0];
        vr_vec3 expected = v3(E.x / sigma_a.x * (1 + d_x / (D * sigma_tr.x)),
                              E.y / sigma_a.y * (1 + d_x / (D * sigma_tr.y)),
                              E.z / sigma_a.z * (1 + d_x / (D * sigma_tr.z)));
        estimate e = path_estimate(s, ray_of(0, 0, 0, dir[i][0], dir[i][1], dir[i][2]), 40000, 43 + i);
        char what[160];
        snprintf(what, sizeof what, "looking along (%g, %g, %g) up an emission gradient (does the path deflect "
                 "by the phase function of its g?)", dir[i][0], dir[i][1], dir[i][2]);
        if (getenv("VR_SHOW_DIRECTIONS"))
            printf("direction %zu: z %.2f %.2f %.2f; %.5f %.5f %.5f, expected %.5f %.5f %.5f\n", i, estimate_z(&e, 0, expected.x), estimate_z(&e, 1, expected.y), estimate_z(&e, 2, expected.z), e.sum.x / e.n, e.sum.y / e.n,
                   e.sum.z / e.n, expected.x, expected.y, expected.z);
        assert_estimate_unbiased(&e, expected, what);
    }
    vr_scene_free(s);
    unlink(path);
}

/* The path tracer's image regression (docs/testing.md, "The path tracer's
   image"): tests/path.scene, surfaces and a forward-scattering fog, is
   rendered once with seed 4242 at its own size and spp and graded as a
   hand-in, by volren diff --z against tests/reference/path.exr (the mean
   and sd of 256 renders, make references): it passes. The same render with
   the fog's g 0.55 for 0.6 fails, so the grading can see a change of the
   phase function that small. */
static void path_image_should_match_its_reference_within_noise(void **state)
{
    const char *ref = "tests/reference/path.exr";
    vr_scene *s = NULL;
    vr_options opt;
    vr_error err;
    char exr[128], out[1024];
    float *rgb;
    int status, k;
    (void)state;
    snprintf(exr, sizeof exr, "%s/path.exr", tmpdir);
    assert_int_equal(vr_scene_load("tests/path.scene", &s, &err), VR_OK);
    rgb = malloc((size_t)s->width * s->height * 3 * sizeof *rgb);
    assert_non_null(rgb);
    memset(&opt, 0, sizeof opt);
    opt.seed = 4242;
    for (k = 0; k < 2; k++) {
        assert_int_equal(vr_render(s, &opt, rgb, &err), VR_OK);
        assert_int_equal(vr_write_image(exr, s->width, s->height, rgb, &err), VR_OK);
        status = run_cli_stdout(out, sizeof out, "diff", "--z", exr, ref, NULL);
        if (getenv("VR_SHOW_REGRESSION")) printf("g %g: %s", s->media[0].g, out);
        if (k == 0 && status != 0)
            fail_msg("the path tracer's image differs from its reference by more than its noise: %s", out);
        if (k == 1 && status != 1)
            fail_msg("g 0.55 for 0.6 went unseen by the grading: %s", out);
        s->media[0].g = 0.55;
    }
    free(rgb);
    vr_scene_free(s);
    unlink(exr);
}

/* A box of fog 200 units wide, the ray from its centre. */
static const char flight_scene[] = "camera eye 0 0 -5 target 0 0 0\n"
                                   "medium m sigma_a 0.4 0.4 0.4 sigma_s 0.6 0.6 0.6 density %s\n"
                                   "box min -100 -100 -100 max 100 100 100 medium m\n";

/* Free flights in a homogeneous medium of sigma_t = 1 follow the
   exponential P(t) = 1 - exp(-sigma_t t): the Kolmogorov-Smirnov distance
   of 4000 of them stays below the 0.1% critical value 1.95 / sqrt(n). Once
   with the span taken as constant (sigma_bar = sigma_t), once as noise of
   amplitude 0 (d = 1) under a majorant of 4, so three in four tentative
   collisions are null. */
#define FLIGHTS 4000
static int compare_doubles(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

static void free_flights_should_be_exponential_in_a_homogeneous_medium(void **state)
{
    static const char *const density[] = {"constant", "noise amplitude 0"};
    size_t i;
    (void)state;
    for (i = 0; i < COUNT(density); i++) {
        static double t[FLIGHTS];
        char text[512];
        vr_scene *s;
        rng rnd = rng_for_pixel(11, i);
        double D = 0;
        int n;
        snprintf(text, sizeof text, flight_scene, density[i]);
        s = scene_of(text);
        if (i == 1) s->media[0].density.bound = 4;
        for (n = 0; n < FLIGHTS; n++) {
            vr_vec3 beta = v3s(1), L_e = v3s(0);
            double g = 0;
            long collisions = 0;
            t[n] = INFINITY;
            free_flight(ctx(s), ray_of(0, 0, 0, 1, 0.2, 0.1), INFINITY, &beta, &L_e, &rnd, &t[n], &g, &collisions);
            if (i == 0 && collisions > 1)  /* a constant density's bound is 1: sigma_bar = sigma_t, none is null */
                fail_msg("constant: a flight with %ld tentative collisions; is the constant density's bound "
                         "(density_bound) above 1?", collisions);
        }
        qsort(t, FLIGHTS, sizeof t[0], compare_doubles);
        {
            double sum = 0, sum2 = 0;
            for (n = 0; n < FLIGHTS; n++) {
                double P = 1 - exp(-t[n]);  /* sigma_t = 1 */
                D = fmax(D, fmax(fabs((n + 1.0) / FLIGHTS - P), fabs((double)n / FLIGHTS - P)));
                sum += t[n] < 20 ? t[n] : 20;
                sum2 += (t[n] < 20 ? t[n] : 20) * (t[n] < 20 ? t[n] : 20);
            }
            probe_mean("the mean free path", sum / FLIGHTS, sqrt((sum2 / FLIGHTS - sum * sum / FLIGHTS / FLIGHTS) / FLIGHTS));
            (void)sum2;
        }
        check_noisy(D < 1.95 / sqrt(FLIGHTS), "%s: Kolmogorov-Smirnov distance %.4f >= %.4f", density[i], D,
                    1.95 / sqrt(FLIGHTS));
        if (i == 0 && tc.stats.majorant_exceeded[0] != 0)  /* d = 1 is its bound, not above it */
            fail_msg("constant: %llu densities counted above their bound (check_majorant)",
                     (unsigned long long)tc.stats.majorant_exceeded[0]);
        vr_scene_free(s);
    }
}

/* The probability that a free flight leaves a puff (a heterogeneous
   medium) is its transmittance: the flights' mean equals exp(-tau), tau
   by Simpson's rule on density_at(). With chromatic coefficients, spectral
   tracking's weight beta of the flights that leave estimates each
   channel's transmittance. The cases: grey, chromatic, thin (a majorant
   below 1), and a second, constant medium overlapping the puff (the
   decision between two media). */
/* The flights of a grey puff held by a sphere, as known wrong solutions of
   collision_event() decide them, with the random numbers that
   free_flight() draws (track() is given code): a flight that leaves
   counts its beta, one that ends 0. In grey media every probability P_e
   and so every decision scales with the grey beta, which the test's flight
   therefore keeps as one number. */
enum { EVENT_SIGMA_N_IS_SIGMA_BAR, EVENT_ABSORPTION_NULL, EVENT_XI_UNSCALED, EVENT_WRONGS };
static const char *const event_mistakes[EVENT_WRONGS] = {
    "sigma_n = sigma_bar, where the null coefficient is sigma_bar - sigma_t",
    "an absorption taken as a null collision: absorption ends the path",
    "xi not scaled by the sum of the probabilities (xi *= total)"};

typedef struct {
    rng   *rnd;
    double beta;  /* grey */
    int    how;
} grey_flight;

static int grey_flight_collide(void *est, const march *m, double t, const majorant *maj)
{
    grey_flight *f = est;
    const vr_medium *med = m->medium[0];
    vr_vec3 p = sub(ray_at(m->r, t), m->object[0]->center);
    double q = dot(p, p) / (m->object[0]->radius * m->object[0]->radius), d = q < 1 ? (1 - q) * (1 - q) : 0;
    double absorb = med->sigma_a.x * d, scatter = d * med->sigma_s.x, null = (med->sigma_a.x + med->sigma_s.x) * d;
    double xi = rng_uniform(f->rnd);
    null = max2(maj->sigma_bar - null, 0);
    switch (f->how) {
    case EVENT_SIGMA_N_IS_SIGMA_BAR:  /* P_n of sigma_bar, a null collision weighted by total / sigma_bar */
        if (xi * (absorb + scatter + maj->sigma_bar) < absorb + scatter) return 0;
        f->beta *= (absorb + scatter + maj->sigma_bar) / maj->sigma_bar;
        return 1;
    case EVENT_ABSORPTION_NULL:  /* a scattering alone ends the flight */
        xi *= absorb + scatter + null;
        return !(xi >= absorb && xi - absorb < scatter);
    default:  /* xi in [0, 1) against P_a, P_s, P_n of 1 / scene unit */
        if (xi < absorb || xi - absorb < scatter || !(null > 0)) return 0;
        f->beta *= (absorb + scatter + null) / maj->sigma_bar;
        return 1;
    }
}

static double grey_flight_mean(const vr_scene *s, ray r, rng rnd, int n, int how)
{
    render_context c = context_of(s, NULL, NULL);
    grey_flight f;
    tracker tr = {grey_flight_collide, NULL, NULL, NULL};
    double sum = 0;
    int i;
    f.rnd = &rnd;
    f.how = how;
    tr.est = &f;
    for (i = 0; i < n; i++) {
        f.beta = 1;
        if (track(&c, r, 0, INFINITY, &rnd, &tr)) sum += f.beta;
    }
    return sum / n;
}

/* assert_estimate_unbiased(e, expected, what), whose message names the
   mistake of the wrong solution whose mean, of the same random numbers,
   the estimate's is; the grader's build writes each wrong solution's mean
   after the estimate's (W lines after its S lines). */
static void expect_unbiased(const estimate *e, vr_vec3 expected, const char *what, const wrong_solution *wrong,
                            int n_wrong)
{
    vr_vec3 mean = scale(e->sum, 1.0 / e->n);
    int c, i;
#ifdef VR_PROBE
    assert_estimate_unbiased(e, expected, what);
    for (i = 0; i < n_wrong; i++) {
        probe_line('W', 0, wrong[i].value.x, wrong[i].mistake);
        probe_line('W', 0, wrong[i].value.y, wrong[i].mistake);
        probe_line('W', 0, wrong[i].value.z, wrong[i].mistake);
    }
    (void)mean, (void)c;
    return;
#endif
    for (c = 0; c < 3; c++)
        if (!(fabs(estimate_z(e, c, axis(expected, c))) < 4.5))
            for (i = 0; i < n_wrong; i++)
                if (rgb_close(mean, wrong[i].value, 1e-9))
                    fail_msg("%s, channel %d: mean %.6g, expected %.6g (z = %.2f over %ld samples): probably %s", what, c,
                             axis(mean, c), axis(expected, c), estimate_z(e, c, axis(expected, c)), e->n,
                             wrong[i].mistake);
    assert_estimate_unbiased(e, expected, what);
}

static void delta_tracking_transmittance_should_be_unbiased(void **state)
{
    static const char *const scenes[] = {
        "medium m sigma_a 1.5 1.5 1.5 sigma_s 0.5 0.5 0.5 density puff\n",
        "medium m sigma_a 0.2 0.8 2.5 sigma_s 0.6 0.3 0.1 density puff\n",
        "medium m sigma_a 0.3 0.3 0.3 sigma_s 0.2 0.2 0.2 density puff\n",
        ("medium m sigma_a 0.2 0.2 0.2 sigma_s 1.2 1.2 1.2 density puff\n"
         "medium n sigma_a 0.1 0.1 0.1 sigma_s 0.7 0.7 0.7\nsphere center 0.4 0 0 radius 0.8 medium n\n")};
    size_t i;
    (void)state;
    for (i = 0; i < COUNT(scenes); i++) {
        char text[512];
        vr_scene *s;
        ray r = ray_of(-3, 0.3, -0.2, 1, 0, 0);
        rng rnd = rng_for_pixel(13, i);
        estimate e;
        vr_vec3 tau = v3s(0), T;
        wrong_solution wrong[EVENT_WRONGS];
        int n, o, how;
        snprintf(text, sizeof text, "camera eye 0 0 -5 target 0 0 0\n%ssphere center 0 0 0 radius 1 medium m\n", scenes[i]);
        s = scene_of(text);
        for (o = 0; o < s->n_objects; o++) {  /* Simpson's rule along each sphere's chord */
            const vr_object *obj = &s->objects[o];
            const vr_medium *med = &s->media[obj->medium];
            vr_vec3 c = sub(obj->center, v3(0, 0.3, -0.2));
            double h = sqrt(obj->radius * obj->radius - c.y * c.y - c.z * c.z), integral = 0;
            const int K = 20000;
            int k;
            for (k = 0; k <= K; k++)
                integral += simpson_weight(k, K) * density_at(NULL, med, obj, v3(obj->center.x - h + 2 * h * k / K, 0.3, -0.2));
            tau = add(tau, scale(add(med->sigma_a, med->sigma_s), integral * 2 * h / K / 3));
        }
        T = exp_neg(tau);
        assert_true(max3(T) < 0.9);
        memset(&e, 0, sizeof e);
        for (n = 0; n < 20000; n++) {
            vr_vec3 beta = v3s(1), L_e = v3s(0);
            double t = 0, g = 0;
            long collisions = 0;
            int end = free_flight(ctx(s), r, INFINITY, &beta, &L_e, &rnd, &t, &g, &collisions);
            estimate_add(&e, end == FLIGHT_LEAVES ? beta : v3s(0));
        }
        for (how = 0; how < EVENT_WRONGS && i == 0; how++) {  /* the grey puff */
            wrong[how].value = v3s(grey_flight_mean(s, r, rng_for_pixel(13, i), 20000, how));
            wrong[how].mistake = event_mistakes[how];
        }
        expect_unbiased(&e, T, scenes[i], wrong, i == 0 ? EVENT_WRONGS : 0);
        vr_scene_free(s);
    }
}

/* A majorant that is too low (a bug in density_bound(), made here by
   hand: the puff's bound 0.5 where its density reaches 1) is counted,
   for its medium, by delta tracking and by ratio tracking alike, and
   reported with the medium's name; with the true bound nothing is
   counted. Ratio tracking stays unbiased: its weight 1 - sigma_t /
   sigma_bar (sigma_t 2 to 2.5 against 1.25) goes below 0 in every
   channel where d > 0.625, which a roulette on max(T) would stop every
   time; it plays on |T|, so the mean of the runs matches exp(-tau) of
   the puff's closed form per channel (as ratio_tracking_should_be_unbiased;
   T_camera 0.05 makes the roulette play from |T| < 0.2 on). */
static void a_majorant_too_low_should_be_counted_and_ratio_tracking_stay_unbiased(void **state)
{
    vr_scene *s = scene_of("camera eye -5 0 0 target 0 0 0\n"
                           "medium m sigma_a 1 1.2 1.5 sigma_s 1 1 1 density puff\n"
                           "medium n sigma_a 0.1 0.1 0.1 sigma_s 0 0 0\n"
                           "sphere center 0 0 0 radius 1 medium m\nsphere center 0 0 9 radius 1 medium n\n");
    double h = sqrt(1 - 0.1 * 0.1), chord = 16 * pow(h, 5) / 15;
    vr_vec3 exact = exp_neg(scale(v3(2, 2.2, 2.5), chord));
    ray r = ray_of(-2, 0.1, 0, 1, 0, 0);
    render_context c = context_of(s, NULL, NULL);
    rng rnd = rng_for_pixel(29, 0);
    estimate e;
    char out[512] = "";
    FILE *f;
    int k;
    (void)state;
    for (k = 0; k < 2000; k++) {  /* the true bound: nothing to count */
        vr_vec3 beta = v3s(1), L_e = v3s(0);
        double t = 0, g = 0;
        long collisions = 0;
        roulette rr = roulette_of(&rnd, 1);
        free_flight(&c, r, INFINITY, &beta, &L_e, &rnd, &t, &g, &collisions);
        (void)ratio_tracking(&c, r, 0, 4, &rr);
    }
    assert_true(report_majorants(NULL, s, &c.stats) == 0);
    s->media[0].density.bound = 0.5;
    for (k = 0; k < 2000; k++) {
        vr_vec3 beta = v3s(1), L_e = v3s(0);
        double t = 0, g = 0;
        long collisions = 0;
        free_flight(&c, r, INFINITY, &beta, &L_e, &rnd, &t, &g, &collisions);
    }
    if (!(c.stats.majorant_exceeded[0] > 100 && c.stats.majorant_exceeded[1] == 0))
        fail_msg("delta tracking counted %llu densities above a bound of 0.5 in a puff that reaches 1 (and %llu "
                 "in the other medium): is check_majorant() called at each tentative collision?",
                 (unsigned long long)c.stats.majorant_exceeded[0], (unsigned long long)c.stats.majorant_exceeded[1]);
    memset(&c.stats, 0, sizeof c.stats);
    memset(&e, 0, sizeof e);
    for (k = 0; k < 40000; k++) {
        roulette rr = roulette_of(&rnd, 0.05);
        estimate_add(&e, ratio_tracking(&c, r, 0, 4, &rr));
    }
    assert_true(c.stats.majorant_exceeded[0] > 1000);
    assert_estimate_unbiased(&e, exact, "ratio tracking under a majorant too low (does the roulette kill T < 0?)");
    f = fmemopen(out, sizeof out - 1, "w");
    assert_non_null(f);
    assert_true(report_majorants(f, s, &c.stats) == c.stats.majorant_exceeded[0]);
    fclose(f);
    if (!strstr(out, "warning: medium 'm' had a density above its majorant") || strstr(out, "'n'"))
        fail_msg("the warning should name medium m alone: %s", out);
    vr_scene_free(s);
}

/* Emission and absorption in path mode: a slab of length L seen along x
   in front of a background b gives
     L = e / sigma_t (1 - exp(-sigma_t L)) + exp(-sigma_t L) b
   and a slab that emits without attenuating L = e L + b (its flights get
   collisions from the emission's majorant alone). */
static void path_emission_absorption_should_match_closed_form(void **state)
{
    static const char *const media[] = {"sigma_a 0.5 0.5 0.5 sigma_s 0 0 0", "sigma_a 0 0 0 sigma_s 0 0 0"};
    size_t i;
    (void)state;
    for (i = 0; i < COUNT(media); i++) {
        char text[512];
        vr_scene *s;
        estimate e;
        double sigma_t = i == 0 ? 0.5 : 0, T = exp(-2 * sigma_t);
        vr_vec3 emission = v3(0.3, 0.2, 0.1), b = v3(0.2, 0.4, 0.6), expected;
        snprintf(text, sizeof text, "camera eye -5 0 0 target 0 0 0\nbackground 0.2 0.4 0.6\n"
                 "integrator path\nmedium m %s emission 0.3 0.2 0.1\nbox min 0 -1 -1 max 2 1 1 medium m\n", media[i]);
        s = scene_of(text);
        expected = add(scale(emission, sigma_t > 0 ? -expm1(-2 * sigma_t) / sigma_t : 2), scale(b, T));
        e = path_estimate(s, ray_of(-5, 0.1, 0.2, 1, 0, 0), 20000, 17 + i);
        assert_estimate_unbiased(&e, expected, media[i]);
        vr_scene_free(s);
    }
}

/* A chromatic puff that absorbs, scatters and emits, each channel its own:
   at max_depth 0 (no interaction at all) the path tracer's mean is the
   background through the march's transmittance at a fine step, per
   channel; at max_depth 1 without lights or background, the march's
   emission (the emission of one interaction, per channel). */
static void path_chromatic_media_should_be_unbiased_per_channel(void **state)
{
    vr_scene *s = scene_of("camera eye -5 0 0 target 0 0 0\nbackground 0.5 0.3 0.2\n"
                           "march step 0.0005 jitter off\nintegrator path max_depth 0\n"
                           "medium m sigma_a 0.2 1.5 3 sigma_s 2 0.5 0.1 emission 0.6 1.2 0.4 density puff\n"
                           "sphere center 0 0 0 radius 1 medium m\n");
    ray r = ray_of(-5, 0.2, 0.1, 1, 0, 0);
    ray_terms t;
    rng rnd = rng_for_pixel(19, 0);
    vr_vec3 expected = march_camera_ray(ctx_rr(s, &rnd, 1), r, 0, INFINITY, &t);
    estimate e;
    (void)state;
    assert_true(max3(t.T_camera) < 0.9 && min3(t.emission) > 0.05);  /* a reference with something in it */
    assert_true(max3(sub(expected, t.emission)) == 0);  /* no lights: the march's L is its emission */
    e = path_estimate(s, r, 40000, 23);
    assert_estimate_unbiased(&e, mul(t.T_camera, s->background), "chromatic puff, max_depth 0: the background");
    s->integrator.max_depth = 1;
    s->background = v3s(0);
    e = path_estimate(s, r, 40000, 24);
    assert_estimate_unbiased(&e, t.emission, "chromatic puff, max_depth 1: the emission");
    vr_scene_free(s);
}

/* Emission in spans of constant media is counted along the flight's
   track, exactly between collisions (flight_track_emission), elsewhere
   at the tentative collisions. Along one ray, three media that absorb and
   scatter, each channel its own, and two of them emit, overlap so that the
   ray crosses five spans: constant A, A with constant B, B alone (which
   does not emit), B with a puff C, C alone; so the track's emission is
   handed on from a constant span to a constant one, to one that emits
   nothing, to a varying one and back, and ends where the ray leaves. At max_depth 1, without lights or background, the path
   tracer's mean is the emission seen straight on: the march's at a fine
   step (a track cut short at a span's end, or counted twice, or with the
   throughput after a collision's decision, is off). And a medium that
   emits but neither absorbs nor scatters gives every path exactly e L. */
static void path_emission_should_be_counted_along_the_track_in_constant_spans(void **state)
{
    vr_scene *s = scene_of("camera eye -5 0 0 target 0 0 0\n"
                           "march step 0.0005 jitter off\nintegrator path max_depth 1\n"
                           "medium a sigma_a 0.2 0.6 1.2 sigma_s 0.8 0.3 0.1 emission 0.5 0.2 0.3\n"
                           "medium b sigma_a 0.4 0.1 0.3 sigma_s 0.2 0.9 0.4\n"
                           "medium c sigma_a 1 0.5 0.2 sigma_s 0.5 1 2 emission 0.7 0.1 0.5 density puff\n"
                           "box min -2 -1 -1 max 0 1 1 medium a\n"
                           "box min -1 -1 -1 max 1.5 1 1 medium b\n"
                           "sphere center 1.8 0 0 radius 0.8 medium c\n");
    vr_scene *bare = scene_of("camera eye -5 0 0 target 0 0 0\nintegrator path\n"
                              "medium m sigma_a 0 0 0 sigma_s 0 0 0 emission 0.3 0.2 0.1\n"
                              "box min 0 -1 -1 max 2 1 1 medium m\n");
    ray r = ray_of(-5, 0.1, 0.05, 1, 0, 0), r_bare = ray_of(-5, 0.1, 0.2, 1, 0, 0);
    ray_terms t;
    rng rnd = rng_for_pixel(29, 0);
    estimate e;
    int i;
    (void)state;
    march_camera_ray(ctx_rr(s, &rnd, 1), r, 0, INFINITY, &t);
    assert_true(min3(t.emission) > 0.1 && max3(t.T_camera) < 0.5);  /* a reference with something in it */
    e = path_estimate(s, r, 40000, 30);
    assert_estimate_unbiased(&e, t.emission, "five spans, constant and not, max_depth 1: the emission seen straight on");
    for (i = 0; i < 100; i++) {
        vr_vec3 L = path_terms(ctx_rr(bare, &rnd, 1), r_bare, &t), expected = v3(0.6, 0.4, 0.2);
        if (!(max3(vabs(sub(L, expected))) < 1e-12))
            fail_msg("an emitting medium without attenuation: %g %g %g, expected exactly %g %g %g"
                     " (is the track's emission lost where the flight leaves?)",
                     L.x, L.y, L.z, expected.x, expected.y, expected.z);
    }
    vr_scene_free(s);
    vr_scene_free(bare);
}


/* ----------------------------------------------------------------------
   >>majorant: the majorant grid and the walk through its cells
   ---------------------------------------------------------------------- */

/* A medium of each kind that has a majorant grid, held by a box or a
   sphere, after "medium m sigma_a 1 1 1 sigma_s 2 2 2 ". */
static const char *const majorant_media[] = {
    "density puff\nsphere center 0.2 -0.1 0 radius 1.3 medium m\n",
    "density puff\nbox min -1 -0.5 -2 max 1.5 0.5 1 medium m\n",
    "density noise scale 1.7 octaves 5 seed 3 amplitude 2.5 fade on\nbox min -1.8 -0.9 -1.2 max 1.8 0.9 1.2 medium m\n",
    "density noise scale 2 octaves 4 seed 7 amplitude 1 fade on\nsphere center 0 0 0 radius 1 medium m\n",
    "density noise scale 1.3 octaves 3 seed 5 amplitude 6 fade on\nsphere center 0 0.3 0 radius 1.2 medium m\n",
    "density plume scale 2 octaves 4 seed 1 amplitude 1.5\nbox min -1 0 -1 max 1 3 1 medium m\n",
    "density grid scenes/grids/cloud.vol\nbox min -1.8 -0.9 -1.2 max 1.8 0.9 1.2 medium m\n",
    "density grid scenes/grids/plume.vol scale 2\nsphere center 0 1 0 radius 1.5 medium m\n",
};

/* A grid of sparse random voxels (95% of them 0), of sizes odd and unlike the
   majorant grid's along each axis, so that neighbouring cells' bounds
   differ and the voxels a cell's lookups mix straddle its faces unevenly
   (fewer voxels than cells along y); with RANDOM_GRID_MEDIUM below. */
enum { RANDOM_NX = 23, RANDOM_NY = 7, RANDOM_NZ = 41 };
static void write_random_grid(const char *path, float *values)
{
    static const int32_t size[3] = {RANDOM_NX, RANDOM_NY, RANDOM_NZ};
    rng rnd = rng_for_pixel(77, 0);
    size_t i, n = (size_t)RANDOM_NX * RANDOM_NY * RANDOM_NZ;
    for (i = 0; i < n; i++) values[i] = rng_uniform(&rnd) < 0.95 ? 0 : (float)rng_uniform(&rnd);
    write_grid_file(path, "VOL", 3, 1, size, 1, values, n);
}
#define RANDOM_GRID_MEDIUM "density grid %s scale 1.5\nbox min -1.3 -0.2 -0.7 max 0.9 1.1 2.3 medium m\n"

/* check(s, its medium object, a random stream, the medium's text) for each
   of majorant_media, and for the random grid. */
static void for_each_majorant_medium(void (*check)(vr_scene *, const vr_object *, rng *, const char *), uint64_t seed)
{
    static float values[RANDOM_NX * RANDOM_NY * RANDOM_NZ];
    char path[128], random_medium[256];
    size_t i;
    snprintf(path, sizeof path, "%s/random.vol", tmpdir);
    write_random_grid(path, values);
    snprintf(random_medium, sizeof random_medium, RANDOM_GRID_MEDIUM, path);
    for (i = 0; i <= COUNT(majorant_media); i++) {
        const char *medium = i < COUNT(majorant_media) ? majorant_media[i] : random_medium;
        char text[512];
        vr_scene *s;
        rng rnd = rng_for_pixel(seed, i);
        snprintf(text, sizeof text, "camera eye 0 0 6 target 0 0 0\nmedium m sigma_a 1 1 1 sigma_s 2 2 2 %s", medium);
        s = scene_of(text);
        assert_non_null(s->objects[0].majorant);
        check(s, &s->objects[0], &rnd, medium);
        vr_scene_free(s);
    }
    unlink(path);
}

/* A point of the object's box at fractions u of it along each axis. */
static vr_vec3 box_point(const vr_object *o, double ux, double uy, double uz)
{
    return add(o->min, mul(sub(o->max, o->min), v3(ux, uy, uz)));
}

/* Each cell's bound is a true bound: d(x) at 64 random points of every
   cell (its faces included) never exceeds it; and the grid is worth its
   walk: its cells' mean bound is below the medium's one bound. */
static void cells_should_bound(vr_scene *s, const vr_object *o, rng *rnd, const char *what)
{
    double worst = 0, mean_bound = 0;
    int cell, k, a;
    for (cell = 0; cell < MAJORANT_CELLS; cell++) {
        int at[3];
        at[0] = cell % MAJORANT_RES, at[1] = cell / MAJORANT_RES % MAJORANT_RES, at[2] = cell / (MAJORANT_RES * MAJORANT_RES);
        mean_bound += o->majorant[cell] / (double)MAJORANT_CELLS;
        for (k = 0; k < 64; k++) {
            double u[3];
            for (a = 0; a < 3; a++) u[a] = (at[a] + (k < 8 ? (k >> a & 1) : rng_uniform(rnd))) / MAJORANT_RES;  /* the corners first */
            worst = fmax(worst, density_at(NULL, &s->media[0], o, box_point(o, u[0], u[1], u[2])) /
                                    fmax(o->majorant[cell], DBL_MIN));
        }
    }
    if (!(worst <= 1))
        fail_msg("%s: a density %.4g times its cell's bound: is a cell bound in cell_bound() too low?", what, worst);
    if (!(mean_bound < s->media[0].density.bound))
        fail_msg("%s: the cells' mean bound %.4g is not below the medium's %.4g: the grid gains nothing", what,
                 mean_bound, s->media[0].density.bound);
}

static void majorant_grid_should_bound_every_cell(void **state)
{
    (void)state;
    for_each_majorant_medium(cells_should_bound, 7);
}

/* The puff's cell bound is its value at the cell's point nearest the
   centre, which the cell reaches: 9^3 points of the cell, its faces
   included, come within 0.03 of it (their spacing moves the puff by at most
   0.02 here). A looser bound would hold too, but cost null collisions. */
static void puff_cells_should_be_tight(vr_scene *s, const vr_object *o, rng *rnd, const char *what)
{
    int cell, i, j, k;
    (void)rnd;
    if (s->media[0].density.kind != VR_DENSITY_PUFF) return;
    for (cell = 0; cell < MAJORANT_CELLS; cell++) {
        int x = cell % MAJORANT_RES, y = cell / MAJORANT_RES % MAJORANT_RES, z = cell / (MAJORANT_RES * MAJORANT_RES);
        double most = 0;
        for (k = 0; k <= 8; k++)
            for (j = 0; j <= 8; j++)
                for (i = 0; i <= 8; i++)
                    most = fmax(most, density_at(NULL, &s->media[0], o,
                                                 box_point(o, (x + i / 8.0) / MAJORANT_RES, (y + j / 8.0) / MAJORANT_RES,
                                                           (z + k / 8.0) / MAJORANT_RES)));
        if (!(o->majorant[cell] - most <= 0.03))
            fail_msg("%s: cell (%d, %d, %d) has the bound %.4g, its densities reach %.4g: is puff_bound() "
                     "taking another point than the cell's nearest to the centre?", what, x, y, z, o->majorant[cell], most);
    }
}

/* Along one axis of a grid of n voxels, the voxels that grid_lookup mixes
   for some point u in [lo, hi] of the unit interval, found by trying 4097
   points of it: at g = u n - 1/2, clamped to [0, n - 1], the pair i0 =
   min(floor(g), n - 2) and i0 + 1 (the one voxel where n = 1). */
static void voxels_mixed(double lo, double hi, int n, int *first, int *last)
{
    int p;
    *first = n;
    *last = -1;
    for (p = 0; p <= 4096; p++) {
        double g = fmin(fmax((lo + (hi - lo) * p / 4096) * n - 0.5, 0), n - 1);
        int i0 = n == 1 ? 0 : (int)fmin(floor(g), n - 2);
        if (i0 < *first) *first = i0;
        if (i0 + (n > 1) > *last) *last = i0 + (n > 1);
    }
}

/* A voxel grid's cell bounds are exact: each is the largest voxel that a
   lookup somewhere in the cell (and its MAJORANT_OVERLAP) mixes, times the
   grid's scale (1.5), raised by MAJORANT_MARGIN and rounded up to a float. A
   bound that leaves out a voxel is too low at some point, one that takes a
   voxel more costs null collisions for nothing; the random grid, whose
   cells each see other voxels, tells the two from the right one. */
static void grid_cells_should_bound_exactly_their_voxels(void **state)
{
    static float values[RANDOM_NX * RANDOM_NY * RANDOM_NZ];
    static const int n[3] = {RANDOM_NX, RANDOM_NY, RANDOM_NZ};
    char path[128], text[512];
    int first[3][MAJORANT_RES], last[3][MAJORANT_RES], a, c, cell;
    vr_scene *s;
    (void)state;
    snprintf(path, sizeof path, "%s/random.vol", tmpdir);
    write_random_grid(path, values);
    snprintf(text, sizeof text, "camera eye 0 0 6 target 0 0 0\nmedium m sigma_a 1 1 1 sigma_s 2 2 2 " RANDOM_GRID_MEDIUM, path);
    s = scene_of(text);
    for (a = 0; a < 3; a++)
        for (c = 0; c < MAJORANT_RES; c++)
            voxels_mixed((c - MAJORANT_OVERLAP) / MAJORANT_RES, (c + 1 + MAJORANT_OVERLAP) / MAJORANT_RES, n[a],
                         &first[a][c], &last[a][c]);
    for (cell = 0; cell < MAJORANT_CELLS; cell++) {
        int at[3], i, j, k;
        float most = 0;
        double expected;
        at[0] = cell % MAJORANT_RES, at[1] = cell / MAJORANT_RES % MAJORANT_RES, at[2] = cell / (MAJORANT_RES * MAJORANT_RES);
        for (k = first[2][at[2]]; k <= last[2][at[2]]; k++)
            for (j = first[1][at[1]]; j <= last[1][at[1]]; j++)
                for (i = first[0][at[0]]; i <= last[0][at[0]]; i++) most = fmaxf(most, values[(k * RANDOM_NY + j) * RANDOM_NX + i]);
        expected = 1.5 * most * (1 + MAJORANT_MARGIN);
        if (!(fabs(s->objects[0].majorant[cell] - expected) <= 2e-7 * expected))
            fail_msg("cell (%d, %d, %d) of a %dx%dx%d grid: bound %.9g, its voxels' largest %.9g (x %d..%d, y %d..%d, "
                     "z %d..%d): does grid_bound() take the voxels on either side of each coordinate, clamped as "
                     "grid_lookup() clamps?", at[0], at[1], at[2], n[0], n[1], n[2], s->objects[0].majorant[cell],
                     expected, first[0][at[0]], last[0][at[0]], first[1][at[1]], last[1][at[1]], first[2][at[2]],
                     last[2][at[2]]);
    }
    vr_scene_free(s);
    unlink(path);
}

static void puff_cells_should_be_as_tight_as_their_densities(void **state)
{
    (void)state;
    for_each_majorant_medium(puff_cells_should_be_tight, 0);
}

/* The walk finds each point's cell: along random rays through the box, at
   random points of every segment, d(x) is under the segment's bound, and
   sigma_bar is the bound times the largest sigma_t; the segments tile the
   ray's crossing of the box without a gap. */
static void segments_should_bound(vr_scene *s, const vr_object *o, rng *rnd, const char *what)
{
    int n, k;
    for (n = 0; n < 300; n++) {
        vr_vec3 from = box_point(o, 3 * rng_uniform(rnd) - 1, 3 * rng_uniform(rnd) - 1, 3 * rng_uniform(rnd) - 1);
        vr_vec3 to = box_point(o, rng_uniform(rnd), rng_uniform(rnd), rng_uniform(rnd));
        majorant_walk walk;
        double t0, t1, covered = 0;
        ray r;
        r.origin = from;
        r.dir = normalize(sub(to, from));
        if (!ray_object(o, r, &t0, &t1)) continue;
        walk_begin(&walk, ctx(s), r, 0, INFINITY);
        while (walk_next(&walk)) {
            assert_near(walk.maj.sigma_bar, 3 * walk.maj.bound[0], 1e-12 * walk.maj.sigma_bar);
            covered += walk.t1 - walk.t0;
            for (k = 0; k < 8; k++) {
                double t = walk.t0 + rng_uniform(rnd) * (walk.t1 - walk.t0);
                double d = density_at(NULL, &s->media[0], o, ray_at(r, t));
                if (!(d <= walk.maj.bound[0]))
                    fail_msg("%s: d = %.6g above its segment's bound %.6g at t = %.6g of [%.6g, %.6g): "
                             "does the walk (dda_begin, dda_advance) lose track of its cell?",
                             what, d, walk.maj.bound[0], t, walk.t0, walk.t1);
            }
        }
        assert_near(covered, t1 - fmax(t0, 0), 1e-9 * (t1 - t0));
    }
}

static void majorant_walk_should_bound_every_segment(void **state)
{
    (void)state;
    for_each_majorant_medium(segments_should_bound, 11);
}

/* A plume of voxels over a floor, lit, in a sky: every estimator of the
   path tracer walks its grid (delta tracking, ratio tracking). */
#define GRID_PATH_FORMAT                                                                     \
    "image 12 9\ncamera eye 0 1.6 5.5 target 0 1.3 0 fov 40\nbackground 0.2 0.25 0.3\n"      \
    "integrator path\nlight point position 2 5 3 intensity 80 76 70\n"                       \
    "material floor diffuse 0.6 0.6 0.6\nbox min -6 -1 -6 max 6 0 6 material floor\n"        \
    "medium smoke sigma_a 1 1 1 sigma_s 10 10 10 g 0.3 density grid %s\n"               \
    "box min -1 0 -1 max 1 3 1 medium smoke\n"

/* The scene above with the plume's grid file at path. */
static vr_scene *grid_path_scene(const char *path)
{
    char text[1024];
    snprintf(text, sizeof text, GRID_PATH_FORMAT, path);
    return scene_of(text);
}

/* The path tracer's image with the majorant grid is the one with a single
   majorant per medium (the grids taken away), in distribution. */
static void majorant_grid_should_leave_path_images_unchanged_in_distribution(void **state)
{
    vr_scene *with = grid_path_scene("scenes/grids/plume.vol"), *without = grid_path_scene("scenes/grids/plume.vol");
    (void)state;
    free(without->objects[1].majorant);
    without->objects[1].majorant = NULL;
    renders_should_agree(without, with, "the path tracer with the majorant grid against one majorant");
    vr_scene_free(with);
    vr_scene_free(without);
}

/* Most tentative collisions in the plume are null under one majorant
   (its mean density is a few % of its largest voxel); with the grid, under
   0.7 of them are, and --stats reports the fraction. */
static void majorant_grid_should_cut_the_null_collisions(void **state)
{
    vr_scene *with = grid_path_scene("scenes/grids/plume.vol"), *without = grid_path_scene("scenes/grids/plume.vol");
    vr_stats stats[2];
    vr_options opt;
    vr_error err;
    float rgb[12 * 9 * 3];
    char path[256], exr[256], out[4096], grid[2048], text[sizeof grid + 1024];
    double null[2];
    int k;
    (void)state;
    free(without->objects[1].majorant);
    without->objects[1].majorant = NULL;
    memset(&opt, 0, sizeof opt);
    for (k = 0; k < 2; k++) {
        opt.stats = &stats[k];
        assert_int_equal(vr_render(k ? with : without, &opt, rgb, &err), VR_OK);
        assert_true(stats[k].null_collisions <= stats[k].flight_collisions);
        null[k] = (double)stats[k].null_collisions / (double)stats[k].flight_collisions;
    }
    if (!(null[0] > 0.9 && null[1] < 0.7))
        fail_msg("null collisions: %.3f of all with one majorant, %.3f with the grid; expected above 0.9 and "
                 "below 0.7: does track() use the cells' bounds?", null[0], null[1]);
    snprintf(path, sizeof path, "%s/grid.scene", tmpdir);
    snprintf(exr, sizeof exr, "%s/grid.exr", tmpdir);
    assert_non_null(getcwd(grid, sizeof grid - 32));
    strcat(grid, "/scenes/grids/plume.vol");
    snprintf(text, sizeof text, GRID_PATH_FORMAT, grid);
    write_file(path, text);
    assert_int_equal(run_cli_stdout(out, sizeof out, "-q", "--stats", "-o", exr, path, NULL), 0);
    assert_non_null(strstr(out, " null_fraction 0."));
    unlink(path);
    unlink(exr);
    vr_scene_free(with);
    vr_scene_free(without);
}

/* 'integrator march' is the default: the same image bit for bit. Path
   mode's image does not depend on the thread count. */
static void integrator_march_should_be_the_default_and_path_thread_independent(void **state)
{
    vr_scene *plain = scene_of(DEPTH_ONE_SCENE("puff"));
    vr_scene *marched = scene_of(DEPTH_ONE_SCENE("puff") "integrator march\n");
    vr_scene *path = scene_of(DEPTH_ONE_SCENE("puff") "integrator path\n");
    size_t n = (size_t)plain->width * plain->height * 3;
    float *a = render_with(plain, 2, 5), *b = render_with(marched, 2, 5), *c = render_with(path, 1, 5),
          *d = render_with(path, 3, 5);
    (void)state;
    assert_int_equal(plain->integrator.path, 0);
    assert_int_equal(path->integrator.max_depth, VR_DEFAULT_MAX_DEPTH);
    assert_memory_equal(a, b, n * sizeof *a);
    assert_memory_equal(c, d, n * sizeof *c);
    assert_true(memcmp(a, c, n * sizeof *a) != 0);  /* the path tracer is another estimator */
    free(a); free(b); free(c); free(d);
    vr_scene_free(plain); vr_scene_free(marched); vr_scene_free(path);
}

static const bad_input bad_integrators[] = {
    {CAM "integrator\n", 2, "'integrator' needs a kind"},
    {CAM "integrator pathh\n", 2, "unknown integrator 'pathh' (did you mean 'path'?)"},
    {CAM "integrator march max_depth 3\n", 2, "'max_depth' belongs to 'integrator path'"},
    {CAM "integrator path max_depth 1025\n", 2, "'max_depth' must be from 0 to 1024"},
    {CAM "integrator path max_depth -1\n", 2, "'max_depth' must be from 0 to 1024"},
    {CAM "integrator path max_depth 2.5\n", 2, "not a whole number"},
    {CAM "integrator path max_depth\n", 2, "'max_depth' needs a whole number of scattering events, got 0 values"},
    {CAM "integrator path depth 3\n", 2, "unknown attribute 'depth'"},
    {CAM "integrator path\nintegrator march\n", 3, "second 'integrator' line (the first is line 2)"},
    {CAM "integrator path\nmedium m sigma_a 1e7 1 1 sigma_s 0 0 0 density puff\n"
         "sphere center 0 0 0 radius 1 medium m\n", 2, "path tracing would take 2e+07 tentative collisions"},
};

static void bad_integrator_statements_should_name_their_line(void **state)
{
    size_t i;
    (void)state;
    for (i = 0; i < COUNT(bad_integrators); i++) {
        vr_scene *s = NULL;
        vr_error err;
        memset(&err, 0, sizeof err);
        if (vr_scene_parse(bad_integrators[i].text, (long)strlen(bad_integrators[i].text), "bad.scene", &s, &err) !=
            VR_ERR_SCENE)
            fail_msg("case %zu was accepted:\n%s", i, bad_integrators[i].text);
        assert_null(s);
        if (err.line != bad_integrators[i].line || !strstr(err.message, bad_integrators[i].message))
            fail_msg("case %zu: got %d: %s\nexpected %d: ...%s...", i, err.line, err.message,
                     bad_integrators[i].line, bad_integrators[i].message);
    }
}

/* ----------------------------------------------------------------------
   Grading hand-ins (docs/testing.md, "Grading hand-ins"): volren --runs N
   writes the mean of N seeds and an sd layer, the noise of one render
   against that mean; volren diff --z grades a render by its z per pixel.
   ---------------------------------------------------------------------- */

static void runs_should_write_the_mean_and_sd_of_the_renders(void **state)
{
    enum { RUNS_N = 5 };
    char scene[128], exr[128];
    vr_scene *s;
    vr_error err;
    vr_options opt;
    float *mean = NULL, *sd = NULL, *rgb[RUNS_N];
    int w, h, ws, hs, k, noisy = 0;
    size_t i, n;
    (void)state;
    snprintf(scene, sizeof scene, "%s/runs.scene", tmpdir);
    snprintf(exr, sizeof exr, "%s/runs.exr", tmpdir);
    write_file(scene, "image 12 9\nspp 2\ncamera eye 0 1 5 target 0 0 0\nbackground 0.2 0.3 0.4\n"
                      "light point position 0 3 0 intensity 5 5 5\n"
                      "medium fog sigma_a 0.1 0.2 0.3 sigma_s 1 1 1 density noise\n"
                      "sphere center 0 0 0 radius 1 medium fog\n");
    assert_int_equal(run_cli("-q", "--runs", "5", "--seed", "11", "-o", exr, scene, NULL), 0);
    assert_int_equal(vr_read_exr(exr, &w, &h, &mean, &err), VR_OK);
    assert_int_equal(vr_read_exr_layer(exr, "sd", &ws, &hs, &sd, &err), VR_OK);
    assert_int_equal(w, 12); assert_int_equal(h, 9); assert_int_equal(ws, 12); assert_int_equal(hs, 9);
    assert_int_equal(vr_scene_load(scene, &s, &err), VR_OK);
    n = (size_t)w * (size_t)h * 3;
    memset(&opt, 0, sizeof opt);
    for (k = 0; k < RUNS_N; k++) {  /* the same renders, by hand: seeds 11..15 */
        rgb[k] = malloc(n * sizeof *rgb[k]);
        opt.seed = 11 + (uint64_t)k;
        assert_int_equal(vr_render(s, &opt, rgb[k], &err), VR_OK);
    }
    for (i = 0; i < n; i++) {
        double m = 0, ss = 0, sd_expected;
        for (k = 0; k < RUNS_N; k++) m += rgb[k][i];
        m /= RUNS_N;
        for (k = 0; k < RUNS_N; k++) ss += (rgb[k][i] - m) * (rgb[k][i] - m);
        sd_expected = sqrt(ss / (RUNS_N - 1)) * sqrt(1 + 1.0 / RUNS_N);  /* one render's pixel minus the mean */
        assert_float_equal(mean[i], m, 1e-6 * fabs(m) + 1e-9);
        assert_float_equal(sd[i], sd_expected, 1e-5 * sd_expected + 1e-9);
        noisy += sd_expected > 0.01 * m;
    }
    assert_true(noisy > (int)(n / 10));  /* the test has noise to measure */
    {  /* the fewest, and the line that says what the image holds */
        char line[512];
        assert_int_equal(run_cli_stderr(line, sizeof line, "--runs", "2", "--seed", "7", "-o", exr, scene, NULL), 0);
        assert_non_null(strstr(line, "(the mean and sd of 2 runs, seeds 7 to 8, 12x9, 2 spp) in "));
    }
    for (k = 0; k < RUNS_N; k++) free(rgb[k]);
    free(mean); free(sd);
    vr_scene_free(s);
    unlink(scene); unlink(exr);
    assert_int_equal(files_in(tmpdir), 0);  /* no temporary file left */
}

/* volren --runs N --stats reports the sum of the N renders' statistics,
   summed by the same stats_add as a render's threads: every counter, the
   path tracer's scattering events included. */
static void runs_statistics_should_be_the_sum_of_the_renders(void **state)
{
    vr_scene *s = scene_of("image 8 6\nspp 2\ncamera eye 0 0 4 target 0 0 0\nbackground 0.2 0.3 0.4\n"
                           "integrator path\nlight point position 0 3 0 intensity 5 5 5\n"
                           "medium fog sigma_a 0.1 0.1 0.1 sigma_s 2 2 2 density puff\n"
                           "sphere center 0 0 0 radius 1 medium fog\n");
    size_t n = (size_t)s->width * s->height * 3;
    float *mean = malloc(n * sizeof *mean), *sd = malloc(n * sizeof *sd), *rgb = malloc(n * sizeof *rgb);
    vr_stats runs, one, sum;
    vr_options opt;
    vr_error err;
    int k;
    (void)state;
    assert_true(mean && sd && rgb);
    memset(&opt, 0, sizeof opt);
    memset(&sum, 0, sizeof sum);
    opt.seed = 40;
    opt.stats = &runs;
    assert_int_equal(vr_render_runs(s, &opt, 3, mean, sd, &err), VR_OK);
    opt.stats = &one;
    for (k = 0; k < 3; k++) {  /* the same renders, one at a time */
        opt.seed = 40 + (uint64_t)k;
        assert_int_equal(vr_render(s, &opt, rgb, &err), VR_OK);
        stats_add(&sum, &one);
    }
    assert_true(sum.path_vertices > 0 && sum.shadow_rays > 0);  /* the counters have something to sum */
    assert_int_equal(runs.samples, sum.samples);
    assert_int_equal(runs.camera_steps, sum.camera_steps);
    assert_int_equal(runs.shadow_rays, sum.shadow_rays);
    assert_int_equal(runs.shadow_steps, sum.shadow_steps);
    assert_int_equal(runs.density_lookups, sum.density_lookups);
    if (runs.path_vertices != sum.path_vertices)
        fail_msg("--runs summed %llu scattering events of %llu: does it leave a counter out of its sum?",
                 (unsigned long long)runs.path_vertices, (unsigned long long)sum.path_vertices);
    free(mean); free(sd); free(rgb);
    vr_scene_free(s);
}

/* A hand-in scene with its committed reference: another seed passes, the
   same render 3% brighter fails; a reference without noise needs 1e-5. */
static void diff_z_should_pass_another_seed_and_fail_a_scaled_image(void **state)
{
    const char *ref = "tests/reference/handin/emission.exr";
    char exr[128], flat[128], out[1024];
    float *rgb = NULL, *sd;
    int w, h, status;
    size_t i, n;
    vr_error err;
    (void)state;
    snprintf(exr, sizeof exr, "%s/handin.exr", tmpdir);
    snprintf(flat, sizeof flat, "%s/flat.exr", tmpdir);
    assert_int_equal(run_cli("-q", "--seed", "31337", "-o", exr, "scenes/handin/emission.scene", NULL), 0);
    status = run_cli_stdout(out, sizeof out, "diff", "--z", exr, ref, NULL);
    if (status != 0 || strncmp(out, "PASS: ", 6) != 0 || strchr(out, '\n') != out + strlen(out) - 1)
        fail_msg("another seed: status %d, '%s'", status, out);
    assert_int_equal(vr_read_exr(exr, &w, &h, &rgb, &err), VR_OK);
    n = (size_t)w * (size_t)h * 3;
    for (i = 0; i < n; i++) rgb[i] *= 1.03f;
    assert_int_equal(vr_write_image(exr, w, h, rgb, &err), VR_OK);
    status = run_cli_stdout(out, sizeof out, "diff", "--z", exr, ref, NULL);
    if (status != 1 || strncmp(out, "FAIL (", 6) != 0 || strchr(out, '\n') != out + strlen(out) - 1)
        fail_msg("3%% brighter: status %d, '%s'", status, out);
    /* sd = 0 everywhere: within 1e-5 relative passes, 1e-4 fails */
    sd = calloc(n, sizeof *sd);
    assert_int_equal(vr_write_mean_sd(flat, w, h, rgb, sd, &err), VR_OK);
    for (i = 0; i < n; i++) rgb[i] *= 1 + 1e-6f;
    assert_int_equal(vr_write_image(exr, w, h, rgb, &err), VR_OK);
    assert_int_equal(run_cli_stdout(out, sizeof out, "diff", "--z", exr, flat, NULL), 0);
    for (i = 0; i < n; i++) rgb[i] *= 1 + 1e-4f;
    assert_int_equal(vr_write_image(exr, w, h, rgb, &err), VR_OK);
    assert_int_equal(run_cli_stdout(out, sizeof out, "diff", "--z", exr, flat, NULL), 1);
    free(rgb); free(sd);
    unlink(exr); unlink(flat);
}

static void runs_and_diff_z_misuse_should_give_one_line_and_exit_2(void **state)
{
    char scene[128], exr[128], png[128], small[128], err[1024];
    (void)state;
    snprintf(scene, sizeof scene, "%s/tiny.scene", tmpdir);
    snprintf(exr, sizeof exr, "%s/plain.exr", tmpdir);
    snprintf(png, sizeof png, "%s/plain.png", tmpdir);
    snprintf(small, sizeof small, "%s/small.exr", tmpdir);
    write_file(scene, tiny_scene);
    assert_int_equal(run_cli("-q", "-o", exr, scene, NULL), 0);  /* R G B and no sd layer */
    assert_int_equal(run_cli("-q", "--width", "4", "--runs", "2", "-o", small, scene, NULL), 0);
#define assert_misuse(piece, ...)                                                                \
    do {                                                                                         \
        int status_ = run_cli_stderr(err, sizeof err, __VA_ARGS__, NULL);                        \
        if (status_ != 2 || !one_printable_line(err) || !strstr(err, piece))                     \
            fail_msg("status %d, '%s' (expected 2 and one line with '%s')", status_, err, piece); \
    } while (0)
    assert_misuse("volren --runs 64 -o", "diff", "--z", exr, exr);      /* no sd layer: how to make one */
    assert_misuse("render the hand-in at the scene's own size", "diff", "--z", exr, small);
    assert_misuse("usage: volren diff --z HANDIN.exr REF.exr", "diff", "--z", exr);
    assert_misuse("usage: volren diff --z HANDIN.exr REF.exr", "diff", "--z", exr, exr, exr);
    assert_misuse("need an EXR file: use -o NAME.exr", "--runs", "4", "-o", png, scene);
    assert_misuse("need an EXR file: use -o NAME.exr", "--runs", "4", scene);  /* the default is .png */
    assert_misuse("from 2 to " STRING_OF(VR_MAX_RUNS), "--runs", "1", "-o", exr, scene);
    assert_misuse("from 2 to " STRING_OF(VR_MAX_RUNS), "--runs", "4097", "-o", exr, scene);
    assert_misuse("do not go together", "--runs", "4", "--aov", "-o", exr, scene);
    assert_misuse("grades EXR files, not", "diff", "--z", png, small);
#undef assert_misuse
    snprintf(png, sizeof png, "%s/missing.exr", tmpdir);
    assert_int_equal(run_cli_stderr(err, sizeof err, "diff", "--z", png, small, NULL), 1);  /* unreadable: 1 */
    assert_true(one_printable_line(err));
    unlink(scene); unlink(exr); unlink(small);
    assert_int_equal(files_in(tmpdir), 0);
}

/* Two renders of the plume hand-in (seeds 12 and 27) with a chunk whose
   zlib output is exactly as long as the raw chunk, which OpenEXR's ZIP
   encoder stores as if it were raw (zip_chunk in volren.c):
   each must read back bit for bit. */
static void exr_chunks_that_zip_does_not_shrink_should_read_back_equal(void **state)
{
    static const uint64_t seeds[] = {12, 27};
    char exr[128];
    vr_scene *s;
    vr_error err;
    vr_options opt;
    float *rgb, *back;
    int w, h;
    size_t i, k, n;
    (void)state;
    snprintf(exr, sizeof exr, "%s/zip.exr", tmpdir);
    assert_int_equal(vr_scene_load("scenes/handin/plume.scene", &s, &err), VR_OK);
    n = (size_t)s->width * (size_t)s->height * 3;
    rgb = malloc(n * sizeof *rgb);
    memset(&opt, 0, sizeof opt);
    for (k = 0; k < COUNT(seeds); k++) {
        opt.seed = seeds[k];
        assert_int_equal(vr_render(s, &opt, rgb, &err), VR_OK);
        assert_int_equal(vr_write_image(exr, s->width, s->height, rgb, &err), VR_OK);
        assert_int_equal(vr_read_exr(exr, &w, &h, &back, &err), VR_OK);
        for (i = 0; i < n && memcmp(&back[i], &rgb[i], sizeof *rgb) == 0; i++) continue;
        if (i < n) fail_msg("seed %d: row %d of %d reads back %g, not %g", (int)seeds[k], (int)(i / 3 / (size_t)w), h,
                            back[i], rgb[i]);
        free(back);
    }
    free(rgb);
    vr_scene_free(s);
    unlink(exr);
}

static void runs_and_its_files_should_report_each_failed_allocation(void **state)
{
    vr_scene *s = scene_of(PUFF_SCENE);
    size_t n = (size_t)24 * 18 * 3;
    float *mean = calloc(n, sizeof *mean), *sd = calloc(n, sizeof *sd), *back = NULL;
    char exr[128];
    int w, h;
    vr_error err;
    (void)state;
    snprintf(exr, sizeof exr, "%s/nomem.exr", tmpdir);
    assert_each_failed_allocation_reported(vr_render_runs(s, NULL, 3, mean, sd, &err), err);
    assert_each_failed_allocation_reported(vr_write_mean_sd(exr, 24, 18, mean, sd, &err), err);
    assert_each_failed_allocation_reported(vr_read_exr_layer(exr, "sd", &w, &h, &back, &err), err);
    assert_int_equal(vr_render_runs(s, NULL, 1, mean, sd, &err), VR_ERR_USAGE);
    free(mean); free(sd); free(back);
    vr_scene_free(s);
    unlink(exr);
    assert_int_equal(files_in(tmpdir), 0);
}

/* A lecturer's hidden tests (docs/assignments.md, "Hidden tests"): where
   tests/hidden/tests.c exists, the Makefile defines VR_HIDDEN_TESTS and
   that file is compiled in here; it defines its tests and HIDDEN_TESTS,
   their list of cmocka_unit_test() entries. make assignment never copies it. */
#ifdef VR_HIDDEN_TESTS
#include "hidden/tests.c"
#else
#define HIDDEN_TESTS
#endif

/* ./tests/test_volren [PATTERN]: all tests, or those whose name matches
   the glob PATTERN (tests/assignment.sh runs one assignment's tests). Each
   test runs in a temporary folder of its own (tmpdir), removed after it
   whether it passed or not, so that one failure leaves nothing behind for
   the next test to trip over. */
int main(int argc, char **argv)
{
    struct CMUnitTest tests[] = {
        HIDDEN_TESTS
        cmocka_unit_test(transmittance_should_match_beer_lambert_for_any_step),
        cmocka_unit_test(transmittance_of_an_empty_segment_should_be_one),
        cmocka_unit_test(overlapping_media_should_add_their_coefficients),
        cmocka_unit_test(quadrature_error_should_shrink_with_the_step),
        cmocka_unit_test(jittered_quadrature_should_be_unbiased_over_xi),
        cmocka_unit_test(quadrature_transmittance_bias_should_shrink_with_the_step),
        cmocka_unit_test(camera_transmittance_should_use_each_steps_length),
        cmocka_unit_test(ratio_tracking_should_be_unbiased),
        cmocka_unit_test(ratio_tracking_should_multiply_constant_spans),
        cmocka_unit_test(emission_absorption_should_match_closed_form),
        cmocka_unit_test(camera_inside_an_emitting_medium_should_see_its_closed_form),
        cmocka_unit_test(emission_should_follow_the_density_of_overlapping_media),
        cmocka_unit_test(single_scattering_should_match_a_high_order_quadrature),
        cmocka_unit_test(in_scattering_should_match_its_formula_at_a_point),
        cmocka_unit_test(lambertian_surface_should_match_closed_form),
        cmocka_unit_test(surface_inside_fog_should_be_attenuated_both_ways),
        cmocka_unit_test(opaque_blockers_should_cast_hard_shadows),
        cmocka_unit_test(surfaces_should_be_dark_behind_an_opaque_blocker),
        cmocka_unit_test(radiance_should_add_attenuated_background),
        cmocka_unit_test(jitter_off_should_use_the_midpoint),
        cmocka_unit_test(russian_roulette_should_keep_the_camera_march_unbiased),
        cmocka_unit_test(camera_roulette_should_keep_the_transmittance_unbiased),
        cmocka_unit_test(russian_roulette_should_keep_shadow_transmittance_unbiased),
        cmocka_unit_test(cache_nodes_should_hold_the_marched_shadow_transmittance),
        cmocka_unit_test(cached_transmittance_should_interpolate_trilinearly),
        cmocka_unit_test(light_cache_image_should_match_brute_force_within_one_percent),
        cmocka_unit_test(light_cache_should_match_exact_shadows_at_a_dense_lit_boundary),
        cmocka_unit_test(light_cache_should_keep_an_opaque_balls_shadow_in_fog),
        cmocka_unit_test(phase_functions_should_integrate_to_one),
        cmocka_unit_test(phase_should_integrate_to_one_over_directions),
        cmocka_unit_test(hg_mean_cosine_should_equal_g),
        cmocka_unit_test(hg_at_g_zero_should_equal_isotropic),
        cmocka_unit_test(positive_g_should_scatter_forward),
        cmocka_unit_test(ray_sphere_should_hit_from_outside_and_inside),
        cmocka_unit_test(ray_box_should_hit_from_outside_and_inside),
        cmocka_unit_test(surfaces_should_be_hit_from_inside_with_a_facing_normal),
        cmocka_unit_test(puff_should_be_one_at_the_centre_and_zero_at_the_boundary),
        cmocka_unit_test(puff_optical_depth_should_match_its_closed_form),
        cmocka_unit_test(noise_density_should_be_smooth_nonnegative_and_seeded),
        cmocka_unit_test(fade_should_wear_the_noise_away_towards_the_boundary),
        cmocka_unit_test(camera_rays_should_follow_the_documented_convention),
        cmocka_unit_test(thread_count_should_not_change_the_image),
        cmocka_unit_test(seed_should_select_the_noise),
        cmocka_unit_test(noise_should_be_isotropic),
        cmocka_unit_test(lanes_should_equal_the_plain_noise),
        cmocka_unit_test(noise_memo_should_not_change_the_noise),
        cmocka_unit_test(render_should_stop_when_cancelled),
        cmocka_unit_test(extreme_but_legal_scenes_should_render_finite_images),
        cmocka_unit_test(a_scene_far_from_the_origin_should_look_as_at_the_origin),
        cmocka_unit_test(every_scene_should_parse),
        cmocka_unit_test(every_kind_of_bad_input_should_name_its_line),
        cmocka_unit_test(counts_beyond_the_limits_should_be_refused),
        cmocka_unit_test(tiny_shadow_step_should_be_legal_where_nothing_is_marched),
        cmocka_unit_test(overlong_lines_and_binary_files_should_be_refused),
        cmocka_unit_test(printable_should_escape_other_bytes_and_cut_long_text),
        cmocka_unit_test(scene_messages_should_show_control_bytes_as_escapes),
        cmocka_unit_test(fuzz_inputs_should_parse_or_fail_cleanly),
        cmocka_unit_test(every_scene_should_match_its_reference_within_noise),
        cmocka_unit_test(regression_should_catch_a_two_percent_change_of_sigma_s),
        cmocka_unit_test(bad_grid_files_should_be_refused_with_a_reason),
        cmocka_unit_test(grid_should_interpolate_between_voxel_centres),
        cmocka_unit_test(grid_should_interpolate_a_grid_of_other_sizes_along_each_axis),
        cmocka_unit_test(grid_files_should_round_trip_bit_for_bit),
        cmocka_unit_test(constant_grid_should_render_like_the_homogeneous_medium),
        cmocka_unit_test(baked_grid_should_render_like_its_procedural_density),
        cmocka_unit_test(aov_radiance_layers_should_add_up_to_the_beauty_image),
        cmocka_unit_test(diff_errors_should_match_hand_computed_values),
        cmocka_unit_test(png_and_exr_should_read_back_equal),
        cmocka_unit_test(failed_writes_should_leave_no_file),
        cmocka_unit_test(failed_allocations_should_return_nomem_with_a_message),
        cmocka_unit_test(cli_should_exit_with_documented_codes),
        cmocka_unit_test(cli_messages_should_show_control_bytes_as_escapes),
        cmocka_unit_test(cli_usage_errors_should_name_the_limits),
        cmocka_unit_test(cli_should_report_each_failed_allocation_in_one_line),
        cmocka_unit_test(signals_during_a_render_should_leave_the_old_image),
        cmocka_unit_test(path_depth_one_should_equal_the_march_single_scattering),
        cmocka_unit_test(max_depth_should_count_medium_emission_as_an_interaction),
        cmocka_unit_test(path_furnace_should_converge_to_one),
        cmocka_unit_test(hg_sampling_should_follow_its_pdf),
        cmocka_unit_test(sampled_directions_should_agree_with_uniform_ones_weighted_by_f_over_pdf),
        cmocka_unit_test(path_radiance_in_an_emission_gradient_should_match_its_closed_form),
        cmocka_unit_test(path_image_should_match_its_reference_within_noise),
        cmocka_unit_test(free_flights_should_be_exponential_in_a_homogeneous_medium),
        cmocka_unit_test(delta_tracking_transmittance_should_be_unbiased),
        cmocka_unit_test(a_majorant_too_low_should_be_counted_and_ratio_tracking_stay_unbiased),
        cmocka_unit_test(path_emission_absorption_should_match_closed_form),
        cmocka_unit_test(path_emission_should_be_counted_along_the_track_in_constant_spans),
        cmocka_unit_test(path_chromatic_media_should_be_unbiased_per_channel),
        cmocka_unit_test(majorant_grid_should_bound_every_cell),
        cmocka_unit_test(grid_cells_should_bound_exactly_their_voxels),
        cmocka_unit_test(puff_cells_should_be_as_tight_as_their_densities),
        cmocka_unit_test(majorant_walk_should_bound_every_segment),
        cmocka_unit_test(majorant_grid_should_leave_path_images_unchanged_in_distribution),
        cmocka_unit_test(majorant_grid_should_cut_the_null_collisions),
        cmocka_unit_test(integrator_march_should_be_the_default_and_path_thread_independent),
        cmocka_unit_test(bad_integrator_statements_should_name_their_line),
        cmocka_unit_test(runs_should_write_the_mean_and_sd_of_the_renders),
        cmocka_unit_test(runs_statistics_should_be_the_sum_of_the_renders),
        cmocka_unit_test(diff_z_should_pass_another_seed_and_fail_a_scaled_image),
        cmocka_unit_test(runs_and_diff_z_misuse_should_give_one_line_and_exit_2),
        cmocka_unit_test(runs_and_its_files_should_report_each_failed_allocation),
        cmocka_unit_test(exr_chunks_that_zip_does_not_shrink_should_read_back_equal),
    };
    int i, failed;
    for (i = 0; i < COUNT(tests); i++) {
        if (!tests[i].setup_func) tests[i].setup_func = setup_tmpdir;
        if (!tests[i].teardown_func) tests[i].teardown_func = teardown_tmpdir;
    }
    if (argc > 1) cmocka_set_test_filter(argv[1]);
    failed = cmocka_run_group_tests(tests, NULL, NULL);
    return failed;
}
