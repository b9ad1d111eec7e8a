/* volren.c - the renderer and its command line. Read volren.h first, then
   docs/theory.md next to this file: each equation there names the function
   here that implements it.

   Three parts (grep for the tags):

   Part I, the lecture, in its order: read alone, it is the whole lecture.
     >>config      the lecture's constants, each with its reason
     >>vec         vector math
     >>rng         random numbers: one stream per pixel
     >>geometry    rays against spheres and boxes
     >>density     media and their density fields d(x): puff, fBm noise, voxel grid
     >>phase       isotropic and Henyey-Greenstein phase functions
     >>march       the spans and steps of a ray, optical depth, shadow rays, the lights
     >>integrator  the simple volume integrator of one camera ray
   Part II, beyond the lecture: each optional, each tested against what it
   stands in for, each reaching Part I through a hook that Part I calls at
   one place (the path tracer: Part III's render loop), with its state in
   the render context:
                                                     hook            called in
     >>plume       the plume, a density of fBm       plume_profile   density_at
     >>roulette    Russian roulette for the marches  step_survives   march_camera_ray
                                                     tau_survives    optical_depth
     >>majorant    majorants: one per medium, a grid of them per object, the
                   walk of tentative collisions (for >>ratio and >>path)
     >>ratio       ratio tracking: unbiased shadow   shadow_tracked  shadow_transmittance
                   rays without a step
     >>noise       the gradient noise and fBm that   fbm             (a library)
                   >>density's densities call
     >>lanes       the fast noise: the same fBm,     fbm_of          density_at
                   four octaves at once
     >>cache       the light cache: the media's      cached_light    next_light
                   optical depth on a grid
     >>path        the path tracer: multiple         path_terms      render_pixel (Part III)
                   scattering (integrator path)
   Part III, the framework.
     >>errors      messages and allocations
     >>camera      pixels to camera rays
     >>render      a pixel's samples, the parallel render loop, runs of seeds
     >>parser      scene text to vr_scene, with FILE:LINE errors
     >>output      PNG and EXR, written atomically (and >>grid files, .vol)
     >>cli         the command line: render, diff (and diff --z, the grading), bake */
#define _POSIX_C_SOURCE 200809L
#include "volren.h"

#include <ctype.h>
#include <errno.h>
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <sys/stat.h>
#include <unistd.h>

#ifdef VR_STB_IMPLEMENTATION  /* the bare header, no libstb: its code goes here */
#define STB_IMAGE_WRITE_IMPLEMENTATION
#endif
#include <stb_image_write.h>
#include <openexr.h>
#ifdef _OPENMP
#include <omp.h>
#endif

/* ######################################################################
   Part I: the lecture. Everything a student reads next to the slides,
   in the lecture's order; alone, it is the whole lecture.
   ###################################################################### */

/* ======================================================================
   >>config
   ====================================================================== */

#define PI 3.14159265358979323846

/* A ray that leaves a point x ignores hits closer than hit_epsilon(x), so
   it does not find the surface it starts on again through rounding: the
   larger of HIT_EPSILON (scene units; scenes are 0.1 to 100 units across)
   and HIT_RELATIVE |x| (|x| its largest coordinate), about 450 times the
   rounding of a double, 2.2e-16 |x|: far from the origin a fixed epsilon
   would be below it, and a surface would shadow itself (acne). */
#define HIT_EPSILON 1e-6
#define HIT_RELATIVE 1e-13

/* Point lights are points, so 1/r^2 is unbounded next to one. Distances
   below this are taken as this when lighting, which keeps a sample that
   lands on a light finite (scene units). */
#define LIGHT_MIN_DISTANCE 1e-4

/* Two vectors whose normalized cross product is shorter than this are
   taken as parallel (the camera's up and forward). */
#define PARALLEL_EPSILON 1e-9

/* ======================================================================
   >>vec
   ====================================================================== */

static vr_vec3 v3(double x, double y, double z) { vr_vec3 v; v.x = x; v.y = y; v.z = z; return v; }
static vr_vec3 v3s(double s) { return v3(s, s, s); }
static vr_vec3 add(vr_vec3 a, vr_vec3 b) { return v3(a.x + b.x, a.y + b.y, a.z + b.z); }
static vr_vec3 sub(vr_vec3 a, vr_vec3 b) { return v3(a.x - b.x, a.y - b.y, a.z - b.z); }
static vr_vec3 mul(vr_vec3 a, vr_vec3 b) { return v3(a.x * b.x, a.y * b.y, a.z * b.z); }
static vr_vec3 scale(vr_vec3 a, double s) { return v3(a.x * s, a.y * s, a.z * s); }
static double dot(vr_vec3 a, vr_vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
static double length(vr_vec3 a) { return sqrt(dot(a, a)); }
static vr_vec3 normalize(vr_vec3 a) { return scale(a, 1.0 / length(a)); }
/* Comparisons, not fmax/fmin: those are library calls without
   -ffast-math, and these run at every march step (no NaN gets here). */
static double max2(double a, double b) { return a > b ? a : b; }
static double min2(double a, double b) { return a < b ? a : b; }
static double max3(vr_vec3 a) { return max2(a.x, max2(a.y, a.z)); }
static double min3(vr_vec3 a) { return min2(a.x, min2(a.y, a.z)); }
static vr_vec3 cross(vr_vec3 a, vr_vec3 b)
{
    return v3(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}
/* equal channels: grey media, the common case, need one exp, not three */
static int grey(vr_vec3 a) { return a.x == a.y && a.y == a.z; }
static vr_vec3 vexp(vr_vec3 a)
{
    if (grey(a)) return v3s(exp(a.x));
    return v3(exp(a.x), exp(a.y), exp(a.z));
}
static double axis(vr_vec3 a, int i) { return i == 0 ? a.x : i == 1 ? a.y : a.z; }
static vr_vec3 vabs(vr_vec3 a) { return v3(fabs(a.x), fabs(a.y), fabs(a.z)); }

/* ======================================================================
   >>rng  splitmix64: tiny, fast and good enough for sampling. Every pixel
   gets its own stream, seeded from (seed, pixel index), so the image does
   not depend on which thread renders which pixel.
   ====================================================================== */

typedef struct { uint64_t state; } rng;

static uint64_t mix64(uint64_t z)
{
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
}

static uint64_t rng_next(rng *r) { return mix64(r->state += 0x9e3779b97f4a7c15ULL); }

/* Uniform in [0, 1): the top 53 bits as a double. */
static double rng_uniform(rng *r) { return (double)(rng_next(r) >> 11) * (1.0 / 9007199254740992.0); }

static rng rng_for_pixel(uint64_t seed, uint64_t pixel)
{
    rng r;
    r.state = mix64(mix64(seed) ^ (pixel + 0x632be59bd9b4e019ULL));
    return r;
}

/* ======================================================================
   >>geometry
   ====================================================================== */

typedef struct { vr_vec3 origin, dir; } ray;  /* dir has unit length */

static vr_vec3 ray_at(ray r, double t) { return add(r.origin, scale(r.dir, t)); }

static double hit_epsilon(vr_vec3 x) { return max2(HIT_EPSILON, HIT_RELATIVE * max3(vabs(x))); }

/* |o + t d - c|^2 = R^2 with |d| = 1:  t = -b -+ sqrt(R^2 - |oc - b d|^2),
   b = d.(o - c). The perpendicular form of the discriminant keeps its
   precision for far-away origins. Returns 1 with the entry and exit
   parameters t0 <= t1 (t0 < 0 when the origin is inside), 0 on a miss. */
static int ray_sphere(ray r, vr_vec3 center, double radius, double *t0, double *t1)
{
    vr_vec3 oc = sub(r.origin, center);
    double b = dot(oc, r.dir);
    vr_vec3 perp = sub(oc, scale(r.dir, b));
    double disc = radius * radius - dot(perp, perp);
    double q;
    if (disc < 0) return 0;
    q = sqrt(disc);
    *t0 = -b - q;
    *t1 = -b + q;
    return 1;
}

/* Slab method: the ray is inside the box where it is inside all three
   slabs lo_a <= o_a + t d_a <= hi_a. A ray parallel to a slab is inside it
   for every t or for none (this avoids 0 * inf = NaN). */
static int ray_box(ray r, vr_vec3 lo, vr_vec3 hi, double *t0, double *t1)
{
    double t_enter = -INFINITY, t_exit = INFINITY;
    int a;
    for (a = 0; a < 3; a++) {
        double origin = axis(r.origin, a), dir = axis(r.dir, a);
        double ta, tb;
        if (dir == 0) {
            if (origin < axis(lo, a) || origin > axis(hi, a)) return 0;
            continue;
        }
        ta = (axis(lo, a) - origin) / dir;
        tb = (axis(hi, a) - origin) / dir;
        if (ta > tb) { double swap = ta; ta = tb; tb = swap; }
        if (ta > t_enter) t_enter = ta;
        if (tb < t_exit) t_exit = tb;
    }
    if (t_enter > t_exit) return 0;
    *t0 = t_enter;
    *t1 = t_exit;
    return 1;
}

static int ray_object(const vr_object *o, ray r, double *t0, double *t1)
{
    return o->shape == VR_SPHERE ? ray_sphere(r, o->center, o->radius, t0, t1)
                                 : ray_box(r, o->min, o->max, t0, t1);
}

/* Outward unit normal at a point p on the object's surface. For a box,
   the face whose plane is nearest to p. */
static vr_vec3 object_normal(const vr_object *o, vr_vec3 p)
{
    vr_vec3 n = v3s(0);
    double best = INFINITY;
    int a;
    if (o->shape == VR_SPHERE) {
        vr_vec3 radial = sub(p, o->center);
        double len = length(radial);
        return len > 0 ? scale(radial, 1.0 / len) : v3(0, 1, 0);  /* radius 0: any */
    }
    for (a = 0; a < 3; a++) {
        double to_lo = fabs(axis(p, a) - axis(o->min, a));
        double to_hi = fabs(axis(p, a) - axis(o->max, a));
        double dist = fmin(to_lo, to_hi), sign = to_lo < to_hi ? -1.0 : 1.0;
        if (dist < best) {
            best = dist;
            n = v3(a == 0 ? sign : 0, a == 1 ? sign : 0, a == 2 ? sign : 0);
        }
    }
    return n;
}

typedef struct {
    double  t;       /* ray parameter of the hit */
    vr_vec3 point;   /* hit position */
    vr_vec3 normal;  /* unit normal, turned to face the ray's origin */
    int     object;  /* index into scene->objects */
} hit;

/* The nearest opaque surface with t in (t_min, t_max). Media boundaries are
   invisible and never hit. h may be NULL when only "is there one?" matters. */
static int nearest_surface(const vr_scene *s, ray r, double t_min, double t_max, hit *h)
{
    int i, found = -1;
    double best = t_max;
    for (i = 0; i < s->n_objects; i++) {
        const vr_object *o = &s->objects[i];
        double t0, t1, t;
        if (o->material < 0 || !ray_object(o, r, &t0, &t1)) continue;
        t = t0 > t_min ? t0 : t1;   /* from inside, the far side is hit */
        if (t > t_min && t < best) {
            best = t;
            found = i;
            if (!h) return 1;
        }
    }
    if (found < 0) return 0;
    if (h) {
        h->t = best;
        h->point = ray_at(r, best);
        h->object = found;
        h->normal = object_normal(&s->objects[found], h->point);
        if (dot(h->normal, r.dir) > 0) h->normal = scale(h->normal, -1);
    }
    return 1;
}

/* ======================================================================
   >>density  A medium's coefficients at x are d(x) times its constants:
   sigma_a(x) = d(x) sigma_a, sigma_s(x) = d(x) sigma_s, e(x) = d(x) e.
   d is evaluated in object-local coordinates p = x - centre (scene units).
   docs/theory.md, "Densities", has the formulas and pictures.
   ====================================================================== */

/* p, relative to the centre of o's box, in units of its half extents h:
   the box is [-1, 1]^3 (the coordinates of the puff and the plume). */
static vr_vec3 in_half_extents(const vr_object *o, vr_vec3 p)
{
    vr_vec3 h = scale(sub(o->max, o->min), 0.5);
    return v3(p.x / h.x, p.y / h.y, p.z / h.z);
}

/* puff(p) = (1 - r^2)^2 for r < 1, else 0, with r = |p| / R for a sphere
   and r = |p / h| (h = half extents) for a box: 1 in the middle, falling
   smoothly (zero slope) to 0 at the boundary. */
static double puff_profile(const vr_object *o, vr_vec3 p)
{
    /* SOLUTION BEGIN heterogeneous */
    double r2;
    if (o->shape == VR_SPHERE) {
        if (o->radius <= 0) return 0;
        r2 = dot(p, p) / (o->radius * o->radius);
    } else {
        vr_vec3 q = in_half_extents(o, p);
        r2 = dot(q, q);
    }
    return r2 < 1 ? (1 - r2) * (1 - r2) : 0;
    /* SOLUTION END */
}

/* fBm(p), fractional Brownian motion: gradient noise (Perlin's improved
   noise, smooth and about [-1, 1], 0 at every point of an integer lattice)
   summed over octaves k < octaves, octave k at frequency 2^k and weight
   2^-k, with seed + k:
     fBm(p) = sum_k 2^-k noise_k(2^k p) / sum_k 2^-k
   detail at every scale, still in about [-1, 1]. Its internals (a lattice
   hash, gradients, fade curves) are not the lecture's: they are a library
   to it, in >>noise (Part II), beside their fast lanes (>>lanes). */
static double fbm(vr_vec3 p, int octaves, uint32_t seed);

/* Linear interpolation from a (t = 0) to b (t = 1). */
static double lerp(double a, double b, double t) { return a + t * (b - a); }

/* What one thread of a render owns, handed down to everything that looks
   at the scene: nothing else is written while a render runs, so threads
   share only the scene, which they read. */
struct noise_memos;
typedef struct {
    const vr_scene        *scene;
    rng                   *rnd;     /* the pixel's random numbers (>>rng) */
    double                 weight;  /* what light found from here on counts for in the pixel, in
                                       (0, 1], for the roulette (>>roulette); 0: no roulette */
    double                 tau_free;  /* the roulette's, for that weight (roulette_weight) */
    const struct vr_cache *cache;   /* the render's light cache (>>cache), or NULL */
    struct noise_memos    *memo;    /* the fast noise's memo (>>lanes), or NULL */
    vr_stats               stats;   /* what this thread did, summed by vr_render */
} render_context;

/* fBm as a render takes it, from the fast noise (>>lanes): fbm() bit for bit. */
static double fbm_of(render_context *ctx, vr_vec3 p, int octaves, uint32_t seed);

/* A rising plume in the object's box, a column of fBm (>>plume). */
static double plume_profile(render_context *ctx, const vr_density *density, const vr_object *o, vr_vec3 p);

/* A voxel grid spans the object's bounding box; its values sit at the voxel
   centres and are interpolated trilinearly between them, clamped to the
   edge voxels near the box's faces (Mitsuba 3's grid volume does the same;
   the file's own bounding box is ignored, as Mitsuba does by default). */
static double grid_lookup(const vr_density *density, const vr_object *o, vr_vec3 x)
{
    /* SOLUTION BEGIN heterogeneous */
    const float *v = density->grid;
    size_t nx = (size_t)density->grid_size[0], nxy = nx * (size_t)density->grid_size[1];
    size_t i0[3], i1[3];
    double f[3];
    int a;
    for (a = 0; a < 3; a++) {
        int n = density->grid_size[a];
        double g = (axis(x, a) - axis(o->min, a)) / (axis(o->max, a) - axis(o->min, a)) * n - 0.5;
        g = g < 0 ? 0 : g > n - 1 ? n - 1 : g;  /* the edge voxels reach to the faces */
        i0[a] = (size_t)g;
        if (i0[a] + 1 >= (size_t)n) i0[a] = n > 1 ? (size_t)n - 2 : 0;
        i1[a] = n > 1 ? i0[a] + 1 : 0;
        f[a] = g - (double)i0[a];
    }
    {
        /* the eight voxels around x: mixed along x, then y, then z */
        double c[2][2];
        int dy, dz;
        for (dz = 0; dz < 2; dz++)
            for (dy = 0; dy < 2; dy++) {
                size_t row = (dz ? i1[2] : i0[2]) * nxy + (dy ? i1[1] : i0[1]) * nx;
                c[dz][dy] = lerp(v[row + i0[0]], v[row + i1[0]], f[0]);
            }
        return lerp(lerp(c[0][0], c[0][1], f[1]), lerp(c[1][0], c[1][1], f[1]), f[2]);
    }
    /* SOLUTION END */
}

/* d(x) of a medium held by object o, at a point x inside it.
     constant: d = 1
     puff:     d = puff(p)
     noise:    d = max(0, 1 + amplitude fBm(scale p))
               fade on: d = max(0, 1 + amplitude (fBm(scale p) - 0.4 (1 - f))) f, f = puff(p):
               the noise lowered towards the boundary, so its edge is lumpy
     plume:    d = plume_profile(p)
     grid:     d = scale * trilinear(voxels, x)
   ctx (NULL outside a render) counts the lookup and holds the noise's memo. */
#define FADE_DEPTH 0.4  /* how far fade on lowers the fBm at the boundary */
static double density_at(render_context *ctx, const vr_medium *m, const vr_object *o, vr_vec3 x)
{
    const vr_density *density = &m->density;
    vr_vec3 p = sub(x, o->center);
    double value;
    if (ctx) ctx->stats.density_lookups++;
    switch (density->kind) {
    case VR_DENSITY_PUFF:
        return puff_profile(o, p);
    case VR_DENSITY_NOISE:
        value = fbm_of(ctx, scale(p, density->scale), density->octaves, density->seed);
        if (density->fade) {
            double f = puff_profile(o, p);
            value = (1 + density->amplitude * (value - FADE_DEPTH * (1 - f))) * f;
        } else {
            value = 1 + density->amplitude * value;
        }
        return value < 0 ? 0 : value;  /* a density cannot be negative */
    case VR_DENSITY_PLUME:
        return plume_profile(ctx, density, o, p);
    case VR_DENSITY_GRID:
        return density->scale * grid_lookup(density, o, x);
    default:
        return 1;
    }
}

/* ======================================================================
   >>phase  Both directions point away from the scattering point:
   w_camera towards the camera, w_light towards the light. Light going
   straight on has cos_theta = dot(w_camera, w_light) = -1.
   ====================================================================== */

/* f_p = 1 / (4 pi): every direction alike; integrates to 1 over the sphere. */
static double phase_isotropic(void)
{
    /* SOLUTION BEGIN phase */
    return 1.0 / (4.0 * PI);
    /* SOLUTION END */
}

/* Henyey-Greenstein:
     f_p(cos_theta) = (1 - g^2) / (4 pi (1 + g^2 + 2 g cos_theta)^(3/2))
   g > 0 forward, g < 0 backward, g = 0 isotropic; its mean cosine of the
   deflection angle (= -cos_theta) is g. Same convention as pbrt-v4 and
   Mitsuba 3. The denominator is >= (1 - |g|)^2 > 0 since |g| < 1. */
static double phase_hg(double g, double cos_theta)
{
    /* SOLUTION BEGIN phase */
    double denom = 1 + g * g + 2 * g * cos_theta;
    return (1 - g * g) / (4.0 * PI * denom * sqrt(denom));
    /* SOLUTION END */
}

/* ======================================================================
   >>march  Ray marching a segment [a, b] with step dt and one random
   offset xi in [0, 1) per ray (the lecture's jittered quadrature):
       integral_a^b f(s) ds  ~  sum_j f(z_j) dz_j,  z_j = a + j dt + xi dz_j
   Every step is dt long but the last, which is clipped to b, so the dz_j
   add up to b - a exactly: a homogeneous medium gives exactly
   exp(-sigma_t (b - a)) whatever the step.
   ====================================================================== */

/* The media objects a ray crosses between t_min and t_max, and the
   breakpoints where the set of media around the ray changes. Between two
   breakpoints the set is constant: a "span". Where no medium is, there is
   no span, so empty space costs nothing. */
typedef struct {
    int    n;                            /* media objects crossed */
    int    object[VR_MAX_OBJECTS];       /* their indices into scene->objects */
    double t0[VR_MAX_OBJECTS], t1[VR_MAX_OBJECTS];  /* each one's clipped interval */
    int    n_breaks;
    double breaks[2 * VR_MAX_OBJECTS];   /* sorted span boundaries */
} crossing;

static void find_media(const vr_scene *s, ray r, double t_min, double t_max, crossing *c)
{
    int i, j;
    c->n = c->n_breaks = 0;
    for (i = 0; i < s->n_objects; i++) {
        double t0, t1;
        if (s->objects[i].medium < 0 || !ray_object(&s->objects[i], r, &t0, &t1)) continue;
        t0 = max2(t0, t_min);
        t1 = min2(t1, t_max);
        if (!(t1 > t0)) continue;
        c->object[c->n] = i;
        c->t0[c->n] = t0;
        c->t1[c->n] = t1;
        c->n++;
        /* insertion sort keeps breaks ordered; a ray crosses few objects */
        for (j = c->n_breaks++; j > 0 && c->breaks[j - 1] > t0; j--) c->breaks[j] = c->breaks[j - 1];
        c->breaks[j] = t0;
        for (j = c->n_breaks++; j > 0 && c->breaks[j - 1] > t1; j--) c->breaks[j] = c->breaks[j - 1];
        c->breaks[j] = t1;
    }
}

/* The number of steps for a span of the given length with step *dt: the
   last may be shorter, none is empty. A step too small for the span (more
   than VR_MAX_STEPS, which the parser also refuses) is widened so a ray
   can never take forever. */
static long step_count(double span, double *dt)
{
    double n = ceil(span / *dt);
    if (n > VR_MAX_STEPS) { n = VR_MAX_STEPS; *dt = span / n; }
    if (n < 1) n = 1;
    while (n > 1 && (n - 1) * *dt >= span) n--;  /* rounding made one too many */
    return (long)n;
}

/* The length of step j of n; the last one is clipped to the span's end. */
static double step_length(long j, long n, double span, double dt)
{
    return j == n - 1 ? span - (double)j * dt : dt;
}

/* One march along a ray: the traversal that every estimator here walks
   (the camera march, the shadow march, ratio tracking). march_span moves
   to the next span that holds media; march_next yields the steps of the
   spans in turn, z_j = a + j dt + xi dz_j with length dz_j. A march made
   with whole_homogeneous takes a span whose media all have constant density
   as one step of the span's whole length: its sigma_t is the same
   everywhere, so that one step sums it exactly. */
typedef struct {
    render_context  *ctx;
    ray              r;
    crossing         c;                       /* the media and the span boundaries */
    int              whole_homogeneous;       /* a constant span is one step */
    double           dt, xi;                  /* the step and the offset in [0, 1) */
    /* the current span, from march_span */
    int              b;                       /* it runs from breaks[b] to breaks[b + 1] */
    double           a, end;                  /* its ends (ray parameter) */
    int              n;                       /* media in it */
    const vr_object *object[VR_MAX_OBJECTS];  /* their objects, in scene order */
    const vr_medium *medium[VR_MAX_OBJECTS];  /* and the media these hold */
    int              homogeneous;             /* 1 when all of them are constant */
    double           step;                    /* dt, widened where the span needs it */
    long             j, n_steps;              /* the next step and the span's count */
    int              marched;                 /* 0 for a constant span taken whole */
    /* the current step, from march_next */
    double           z, dz;                   /* its sample point (ray parameter) and length */
    long             steps;                   /* steps marched so far (a whole span is none) */
} march;

/* The offset xi in [0, 1) of one ray's march: drawn once per ray, or the
   steps' midpoints (0.5) where the scene turns jitter off. */
static double march_offset(const vr_scene *s, rng *rnd)
{
    return s->march.jitter ? rng_uniform(rnd) : 0.5;
}

static void march_begin(march *m, render_context *ctx, ray r, double t_min, double t_max,
                        double dt, double xi, int whole_homogeneous)
{
    const vr_scene *s = ctx->scene;
    m->ctx = ctx;
    m->r = r;
    m->dt = dt;
    m->xi = xi;
    m->whole_homogeneous = whole_homogeneous;
    m->b = -1;
    m->j = m->n_steps = m->steps = 0;
    find_media(s, r, t_min, t_max, &m->c);
}

/* The next span that holds media (tested at its middle); 0 past the last. */
static int march_span(march *m)
{
    const crossing *c = &m->c;
    while (++m->b + 1 < c->n_breaks) {
        double t = c->breaks[m->b] + 0.5 * (c->breaks[m->b + 1] - c->breaks[m->b]);
        int k;
        m->a = c->breaks[m->b];
        m->end = c->breaks[m->b + 1];
        if (!(m->end - m->a > 0)) continue;
        m->n = 0;
        m->homogeneous = 1;
        for (k = 0; k < c->n; k++)
            if (c->t0[k] <= t && t <= c->t1[k]) {
                const vr_object *o = &m->ctx->scene->objects[c->object[k]];
                m->object[m->n] = o;
                m->medium[m->n] = &m->ctx->scene->media[o->medium];
                m->homogeneous &= m->medium[m->n++]->density.kind == VR_DENSITY_CONSTANT;
            }
        if (m->n == 0) continue;
        m->step = m->dt;
        m->j = 0;
        m->n_steps = m->whole_homogeneous && m->homogeneous ? 1 : step_count(m->end - m->a, &m->step);
        m->marched = !(m->whole_homogeneous && m->homogeneous);  /* a whole span is no marched step */
        return 1;
    }
    return 0;
}

/* The next step of the march into m->z and m->dz; 0 past the last.
   (inline: it runs once a step, and a call would cost more than its body) */
static inline int march_next(march *m)
{
    while (m->j >= m->n_steps)
        if (!march_span(m)) return 0;
    m->dz = step_length(m->j, m->n_steps, m->end - m->a, m->step);
    m->z = m->a + (double)m->j * m->step + m->xi * m->dz;
    m->j++;
    m->steps += m->marched;
    return 1;
}

/* Sum of the extinction coefficients d(x) (sigma_a + sigma_s) of the
   span's media at x, and (optional) each one's density into d. */
static inline vr_vec3 extinction_at(const march *m, vr_vec3 x, double *d)
{
    vr_vec3 sigma_t = v3s(0);
    int k;
    for (k = 0; k < m->n; k++) {
        const vr_medium *med = m->medium[k];
        double d_k = density_at(m->ctx, med, m->object[k], x);
        sigma_t = add(sigma_t, scale(add(med->sigma_a, med->sigma_s), d_k));
        if (d) d[k] = d_k;
    }
    return sigma_t;
}

/* The hooks of Part II (beyond the lecture) in the march, as the table of
   contents lists them: the roulette at each step of the camera's march and
   of a shadow ray's, ratio tracking for a shadow ray, the light cache for
   a light's T_shadow. Each is optional and tested against what it stands
   in for. */
static int step_survives(render_context *ctx, vr_vec3 *T);
static int tau_survives(render_context *ctx, vr_vec3 *tau);
static int shadow_tracked(render_context *ctx, ray r, double dist, vr_vec3 *T);
static int cached_light(render_context *ctx, const vr_object *o, int light, vr_vec3 x, vr_vec3 w_light,
                        double dist, vr_vec3 *T);

/* Optical depth tau = integral_{t_min}^{t_max} sigma_t(s) ds along r, ray
   marched with step dt and offset xi; T = exp(-tau) (Beer-Lambert).
   docs/theory.md, "Attenuation". Surfaces are not considered here. In a
   render, a march whose light becomes negligible may stop early with
   tau = infinity (tau_survives, the roulette). */
static vr_vec3 optical_depth(render_context *ctx, ray r, double t_min, double t_max, double dt, double xi)
{
    /* FULL BEGIN transmittance */
    march m;
    vr_vec3 tau = v3s(0);
    march_begin(&m, ctx, r, t_min, t_max, dt, xi, 1);
    while (march_next(&m)) {
        /* SOLUTION BEGIN transmittance */
        tau = add(tau, scale(extinction_at(&m, ray_at(r, m.z), NULL), m.dz));
        /* SOLUTION END */
        if (!tau_survives(ctx, &tau)) break;  /* tau = infinity: the light is lost */
    }
    ctx->stats.shadow_steps += (uint64_t)m.steps;
    return tau;
    /* FULL END */
}

/* T_shadow from x to a light at distance dist along unit direction w_light:
   0 behind an opaque surface, else exp(-tau) marched with shadow_step, or
   estimated by ratio tracking where the scene asks for it. */
static vr_vec3 shadow_transmittance(render_context *ctx, vr_vec3 x, vr_vec3 w_light, double dist)
{
    /* FULL BEGIN in_scattering */
    const vr_scene *s = ctx->scene;
    vr_vec3 T;
    ray r;
    double xi;
    r.origin = x;
    r.dir = w_light;
    ctx->stats.shadow_rays++;
    if (nearest_surface(s, r, hit_epsilon(x), dist, NULL)) return v3s(0);  /* an opaque surface */
    if (shadow_tracked(ctx, r, dist, &T)) return T;
    /* SOLUTION BEGIN in_scattering */
    xi = s->march.jitter ? rng_uniform(ctx->rnd) : 0.5;
    return vexp(scale(optical_depth(ctx, r, 0, dist, s->march.shadow_step, xi), -1));
    /* SOLUTION END */
    /* FULL END */
}

/* The one loop over the point lights, as a point x sees them: made as
   {.ctx, .x} (with .normal on a surface, .object in a march), it yields
   from next_light() each light's direction w_light and the light it
   brings to x,
     L = I T_shadow / r^2              at a point in a medium,
     L = I cos_theta T_shadow / r^2    on a surface of unit normal n,
   with r at least LIGHT_MIN_DISTANCE. It skips a light exactly at x (no
   direction), behind the surface, or whose light does not arrive. In a
   march, object is the span's first medium object (which covers x), whose
   light cache may stand in for the shadow ray. */
typedef struct {
    render_context  *ctx;
    vr_vec3          x;
    const vr_vec3   *normal;   /* the surface's at x, or NULL in a medium */
    const vr_object *object;   /* the medium object x is in, or NULL */
    int              next;     /* the next light's index */
    vr_vec3          w_light;  /* the light's unit direction from x */
    vr_vec3          L;        /* the light it brings to x */
} light_loop;

static int next_light(light_loop *l)
{
    const vr_scene *s = l->ctx->scene;
    while (l->next < s->n_lights) {
        int i = l->next++;
        vr_vec3 to_light = sub(s->lights[i].position, l->x), T;
        double dist = length(to_light), cos_theta = 1, r;
        if (dist == 0) continue;  /* no direction to a light exactly here */
        l->w_light = scale(to_light, 1.0 / dist);
        if (l->normal) {
            /* SOLUTION BEGIN integrator */
            cos_theta = dot(*l->normal, l->w_light);
            if (cos_theta <= 0) continue;  /* the light is behind the surface */
            /* SOLUTION END */
        }
        if (!(l->object && cached_light(l->ctx, l->object, i, l->x, l->w_light, dist, &T)))
            T = shadow_transmittance(l->ctx, l->x, l->w_light, dist);
        /* SOLUTION BEGIN in_scattering */
        r = max2(dist, LIGHT_MIN_DISTANCE);
        l->L = mul(scale(s->lights[i].intensity, cos_theta / (r * r)), T);
        /* SOLUTION END */
        if (l->L.x != 0 || l->L.y != 0 || l->L.z != 0) return 1;  /* its light arrives */
    }
    return 0;
}

/* ======================================================================
   >>integrator  The simple volume integrator (docs/theory.md, "The
   integrator"): a camera ray gathers, attenuated on the way, the emission
   and in-scattering of every medium it crosses, then adds the first
   surface's direct light, or the background, times the transmittance of
   the whole way.
   ====================================================================== */

/* Light from point lights scattered at x towards the camera, per unit
   length (the lecture's sigma_s L_s):
     S(x) = sum_media d_k sigma_s,k sum_lights f_p,k(w_camera, w_light) I T_shadow / r^2 */
static vr_vec3 in_scattering(const march *m, const double *d, vr_vec3 x, vr_vec3 w_camera)
{
    vr_vec3 sum = v3s(0);
    light_loop l = {.ctx = m->ctx, .x = x, .object = m->object[0]};
    int k, scatters = 0;
    for (k = 0; k < m->n; k++) scatters |= d[k] > 0 && max3(m->medium[k]->sigma_s) > 0;
    if (!scatters) return sum;  /* nothing scatters here: no shadow rays needed */
    while (next_light(&l)) {
        vr_vec3 sigma_s_fp = v3s(0);
        /* SOLUTION BEGIN in_scattering */
        for (k = 0; k < m->n; k++) {
            const vr_medium *med = m->medium[k];
            double f_p = med->g == 0 ? phase_isotropic() : phase_hg(med->g, dot(w_camera, l.w_light));
            sigma_s_fp = add(sigma_s_fp, scale(med->sigma_s, d[k] * f_p));
        }
        /* SOLUTION END */
        sum = add(sum, mul(sigma_s_fp, l.L));
    }
    return sum;
}

/* Weight of one step of length dz under constant sigma_t:
     integral_0^dz exp(-sigma_t s) ds = (1 - exp(-sigma_t dz)) / sigma_t
   the average transmittance over the step times dz. It makes emission
   exact for a homogeneous medium at any step (in-scattering, whose light
   varies along the step, converges as the step shrinks), and it never
   exceeds dz or 1 / sigma_t, so a dense medium cannot overshoot. */
static double step_weight(double sigma_t, double dz)
{
    /* SOLUTION BEGIN emission */
    return sigma_t > 0 ? -expm1(-sigma_t * dz) / sigma_t : dz;
    /* SOLUTION END */
}

/* The terms of the simple volume integrator for one camera ray, the
   lecture's "add together", kept apart for the AOV layers (--aov):
     L = surface + background + emission + scattering */
typedef struct {
    vr_vec3 surface;     /* T_camera times the first surface's direct light */
    vr_vec3 background;  /* T_camera times the background, for a ray that leaves */
    vr_vec3 emission;    /* integral T e dz */
    vr_vec3 scattering;  /* integral T sigma_s L_s dz */
    vr_vec3 T_camera;    /* the camera ray's transmittance, of the whole way */
    vr_vec3 tau;         /* optical depth marched (until roulette stopped the march) */
    double  steps;       /* camera march steps */
} ray_terms;

/* The emission of the span's media at a point where their densities are
   d:  e(x) = sum_k d_k e_k  (radiance added per unit length). */
static vr_vec3 emission_at(const march *m, const double *d)
{
    vr_vec3 e = v3s(0);
    int k;
    /* SOLUTION BEGIN emission */
    for (k = 0; k < m->n; k++) e = add(e, scale(m->medium[k]->emission, d[k]));
    /* SOLUTION END */
    return e;
}

/* The step weight of each channel (step_weight); one for grey media. */
static vr_vec3 step_weights(vr_vec3 sigma_t, double dz)
{
    if (grey(sigma_t)) return v3s(step_weight(sigma_t.x, dz));
    return v3(step_weight(sigma_t.x, dz), step_weight(sigma_t.y, dz), step_weight(sigma_t.z, dz));
}

/* March a camera ray through the media between t_min and t_max:
     L = integral T(a, z) [e(z) + S(z)] dz  ~  sum_j T_j [e(z_j) + S(z_j)] w_j
     T_{j+1} = T_j exp(-sigma_t(z_j) dz_j)      (incremental transmittance)
   Returns L; *out receives its emission and scattering parts, the
   transmittance T_camera of the whole segment, the optical depth and steps. */
static vr_vec3 march_camera_ray(render_context *ctx, ray r, double t_min, double t_max, ray_terms *out)
{
    /* FULL BEGIN transmittance */
    const vr_scene *s = ctx->scene;
    march m;
    double d[VR_MAX_OBJECTS];  /* each of the span's media's density at the step */
    vr_vec3 L_e = v3s(0), L_s = v3s(0), T = v3s(1), tau = v3s(0), w_camera = scale(r.dir, -1);
    double xi = march_offset(s, ctx->rnd);  /* one offset per ray */
    march_begin(&m, ctx, r, t_min, t_max, s->march.step, xi, 0);
    while (march_next(&m)) {
        vr_vec3 x = ray_at(r, m.z);
        vr_vec3 sigma_t = extinction_at(&m, x, d);
        vr_vec3 S = in_scattering(&m, d, x, w_camera);
        vr_vec3 weight = step_weights(sigma_t, m.dz);
        /* SOLUTION BEGIN emission */
        L_e = add(L_e, mul(T, mul(emission_at(&m, d), weight)));
        /* SOLUTION END */
        /* SOLUTION BEGIN in_scattering */
        L_s = add(L_s, mul(T, mul(S, weight)));
        /* SOLUTION END */
        /* SOLUTION BEGIN transmittance */
        T = mul(T, vexp(scale(sigma_t, -m.dz)));
        /* SOLUTION END */
        tau = add(tau, scale(sigma_t, m.dz));  /* for the optical depth AOV */
        if (!step_survives(ctx, &T)) break;  /* T = 0: nothing behind can be seen */
    }
    out->emission = L_e;
    out->scattering = L_s;
    out->T_camera = T;
    out->tau = tau;
    out->steps = (double)m.steps;
    return add(L_e, L_s);
    /* FULL END */
}

/* Lambertian surface lit by the point lights:
     L = albedo / pi * sum_lights I max(0, cos_theta) / r^2 * T_shadow */
static vr_vec3 shade_surface(render_context *ctx, const hit *h)
{
    const vr_scene *s = ctx->scene;
    const vr_material *mat = &s->materials[s->objects[h->object].material];
    vr_vec3 sum = v3s(0);
    light_loop l = {.ctx = ctx, .x = h->point, .normal = &h->normal};
    /* SOLUTION BEGIN integrator */
    while (next_light(&l)) sum = add(sum, l.L);
    /* SOLUTION END */
    return scale(mul(mat->albedo, sum), 1.0 / PI);
}

/* Radiance arriving at the ray's origin from direction -r.dir, and its
   terms into *t:
     L = L_media + T_camera * (L_surface or background) */
static vr_vec3 radiance_terms(render_context *ctx, ray r, ray_terms *t)
{
    /* FULL BEGIN transmittance */
    const vr_scene *s = ctx->scene;
    hit h = {0};  /* set on a hit; zeroed so no compiler thinks it is read unset */
    int on_surface = nearest_surface(s, r, hit_epsilon(r.origin), INFINITY, &h);
    vr_vec3 L = march_camera_ray(ctx, r, 0, on_surface ? h.t : INFINITY, t);
    t->surface = t->background = v3s(0);
    if (max3(t->T_camera) <= 0) return L;  /* opaque media: no shadow rays for what is hidden */
    if (on_surface) {
        /* SOLUTION BEGIN integrator */
        t->surface = mul(t->T_camera, shade_surface(ctx, &h));
        /* SOLUTION END */
    } else {
        /* SOLUTION BEGIN transmittance */
        t->background = mul(t->T_camera, s->background);
        /* SOLUTION END */
    }
    return add(L, add(t->surface, t->background));
    /* FULL END */
}

/* ######################################################################
   Part II: beyond the lecture. Each piece is optional, reaches Part I
   through the hook the table of contents names, and is tested against
   what it stands in for.
   ###################################################################### */

/* ======================================================================
   >>plume  The plume density (density plume; docs/theory.md,
   "Densities"): a column of fBm, built of the lecture's pieces.
   ====================================================================== */

/* A rising plume in the object's box, in coordinates u = p / h (h = half
   extents, so u is in [-1, 1]^3, y up) and height t = (u_y + 1) / 2:
     a column of radius R(t) = PLUME_RADIUS + PLUME_WIDENING t around an
     axis that fBm swirls sideways by up to PLUME_SWIRL t, with the puff
     profile (1 - r^2)^2 across it, rising from the floor of the box (over
     t < PLUME_RISE it fades in) and thinning to 0 at its top (sqrt(1 - t)),
     times the detail max(0, 1 + amplitude fBm(scale p)). */
#define PLUME_RADIUS      0.15  /* the column's radius at the floor, in half extents */
#define PLUME_WIDENING    0.6   /* what it widens by up to the top */
#define PLUME_SWIRL       0.5   /* how far the axis swirls sideways at the top, in half extents */
#define PLUME_SWIRL_SCALE 0.5   /* the swirls' fBm at half the detail's frequency: broader */
#define PLUME_SWIRL_SEEDS 101   /* the swirls' seeds, seed + 101 and + 202: apart from the detail's */
#define PLUME_RISE        0.08  /* the height over which it fades in above the floor */
static double plume_profile(render_context *ctx, const vr_density *density, const vr_object *o, vr_vec3 p)
{
    vr_vec3 u = in_half_extents(o, p), q = scale(p, density->scale);
    double t = 0.5 * (u.y + 1), radius = PLUME_RADIUS + PLUME_WIDENING * t, r2, across, detail;
    double swirl_x = PLUME_SWIRL * t * fbm_of(ctx, scale(q, PLUME_SWIRL_SCALE), density->octaves,
                                              density->seed + PLUME_SWIRL_SEEDS);
    double swirl_z = PLUME_SWIRL * t * fbm_of(ctx, scale(q, PLUME_SWIRL_SCALE), density->octaves,
                                              density->seed + 2 * PLUME_SWIRL_SEEDS);
    if (t <= 0 || t >= 1) return 0;
    r2 = ((u.x - swirl_x) * (u.x - swirl_x) + (u.z - swirl_z) * (u.z - swirl_z)) / (radius * radius);
    if (r2 >= 1) return 0;
    across = (1 - r2) * (1 - r2);
    detail = 1 + density->amplitude * fbm_of(ctx, q, density->octaves, density->seed);
    return detail <= 0 ? 0 : across * fmin(1, t / PLUME_RISE) * sqrt(1 - t) * detail;
}

/* ======================================================================
   >>roulette  Russian roulette (docs/theory.md, "Russian roulette"):
   a march whose light becomes negligible stops at random, and one that
   goes on counts for more, so the expected value is unchanged.
   ====================================================================== */

/* Russian roulette starts once a march's weight in the pixel, T_camera max(T),
   falls below this: the light still to come is at most 1% of what it would
   be unattenuated, not worth every step (docs/theory.md, "Russian roulette"). */
#define RR_THRESHOLD 0.01

/* A roulette's state: the light a march finds reaches the camera times
   T_camera T, with T the march's own transmittance so far and T_camera,
   in (0, 1], what its light counts for in the pixel (the render context's
   weight): 1 for a camera ray, the camera ray's T at the step for a shadow
   ray, so a shadow ray from deep in a medium plays early; 0: no roulette. */
typedef struct {
    rng   *rnd;
    double T_camera;
} roulette;

static roulette roulette_of(rng *rnd, double T_camera)
{
    roulette rr;
    rr.rnd = rnd;
    rr.T_camera = T_camera;
    return rr;
}

/* Below T_camera max|T| = RR_THRESHOLD the march goes on with probability
   q = T_camera max|T| / RR_THRESHOLD, with T divided by q, else it stops (returns
   0). E[result] = q (T / q) = T, so the march's expected value, and with it
   the quadrature, is unchanged. It plays on |T|: under a majorant that is
   too low, ratio tracking's weights go below 0, and E[result] = T holds
   for them too only if they play like the others rather than all stop. */
static int survives_roulette(vr_vec3 *T, const roulette *rr)
{
    double weight = rr->T_camera * max3(vabs(*T)), q;
    if (weight >= RR_THRESHOLD || rr->T_camera == 0) return 1;  /* q >= 1: no division at every step */
    q = weight / RR_THRESHOLD;
    /* a q below DBL_MIN survives only if xi = 0, and then 1 / q would
       overflow: such a march stops, losing less than 1e-308 of the pixel */
    if (q < DBL_MIN || rng_uniform(rr->rnd) >= q) return 0;
    *T = scale(*T, 1 / q);
    return 1;
}

/* The weight of the light found from here on (the render context's): 1
   for a camera ray, 0 for no roulette. Its tau_free is computed when a
   shadow march first needs it. */
static void roulette_weight(render_context *ctx, double weight)
{
    ctx->weight = weight;
    ctx->tau_free = -INFINITY;
}

/* The camera march's hook (march_camera_ray): the roulette on the camera
   ray's T after a step, whose light counts fully (T_camera = 1); a march
   that stops has T = 0. The T that survives weighs the light found from
   the next step on. */
static int step_survives(render_context *ctx, vr_vec3 *T)
{
    roulette rr;
    if (ctx->weight == 0) return 1;
    rr = roulette_of(ctx->rnd, 1);
    if (!survives_roulette(T, &rr)) {
        *T = v3s(0);
        return 0;
    }
    roulette_weight(ctx, max3(*T));
    return 1;
}

/* The shadow march's hook (optical_depth): the same on an optical depth,
   T = exp(-tau), so T / q is tau + log q, and a march that stops has tau
   = infinity. Below tau_free = log(T_camera / RR_THRESHOLD), q >= 1: no
   exp per step, and one log per weight. */
static int tau_survives(render_context *ctx, vr_vec3 *tau)
{
    double least = min3(*tau), q;
    if (least <= ctx->tau_free) return 1;
    if (ctx->tau_free == -INFINITY) {  /* a new weight */
        ctx->tau_free = ctx->weight > 0 ? log(ctx->weight / RR_THRESHOLD) : INFINITY;
        if (least <= ctx->tau_free) return 1;
    }
    q = exp(ctx->tau_free - least);  /* T_camera exp(-least) / RR_THRESHOLD */
    if (rng_uniform(ctx->rnd) >= q) {
        *tau = v3s(INFINITY);
        return 0;
    }
    *tau = add(*tau, v3s(ctx->tau_free - least));  /* + log q */
    return 1;
}

/* Allocations go through alloc() and alloc_zeroed() (>>errors, Part III),
   which the tests can make fail. */
static void *alloc(size_t size);
static void *alloc_zeroed(size_t n, size_t size);

/* ======================================================================
   >>majorant  Majorants (docs/theory.md, "The majorant grid"): upper
   bounds sigma_bar >= sigma_t(x) of the extinction, against which delta
   tracking (>>path) and ratio tracking (>>ratio) draw their tentative
   collisions. One bound per medium is true but loose: in a cloud whose
   mean density is 3% of its largest voxel, 97% of the tentative
   collisions are null, each a density lookup for nothing. So each medium
   object keeps a coarse grid of local bounds over its box, and track()
   walks a ray through its cells (a 3D DDA): the one loop of tentative
   collisions, which each estimator calls with its own decision at a
   collision (the design of pbrt-v4's SampleT_maj).
   ====================================================================== */

/* Each corner of the gradient noise is g . offset with two components of
   g +-1 and the offset's in [-1, 1], so |noise| <= 2, and so is |fBm|
   (its weights sum to 1). */
#define FBM_BOUND 2.0

/* An upper bound of d(x) over the whole medium: noise and plume
   d <= 1 + FBM_BOUND amplitude; a grid is bounded by its largest voxel,
   found in float as the voxels are stored: the same number as the largest
   voxel widened to double, and a loop that gcc 12.2 for aarch64 compiles
   (it crashes vectorizing a double fmax over float data). */
static double density_bound(const vr_density *density)
{
    float bound = 0;
    size_t i, n;
    switch (density->kind) {
    case VR_DENSITY_NOISE:
    case VR_DENSITY_PLUME:
        return 1 + FBM_BOUND * density->amplitude;
    case VR_DENSITY_GRID:
        n = (size_t)density->grid_size[0] * (size_t)density->grid_size[1] * (size_t)density->grid_size[2];
        for (i = 0; i < n; i++) bound = fmaxf(bound, density->grid[i]);
        return density->scale * bound;
    default:
        return 1;  /* constant and puff */
    }
}

/* A medium's majorant: its density bound times its largest extinction
   coefficient, so sigma_bar >= every channel of its sigma_t(x). */
static double medium_majorant(const vr_medium *m)
{
    return m->density.bound * max3(add(m->sigma_a, m->sigma_s));
}

/* The majorant grid of a medium object: MAJORANT_RES^3 cells over its
   bounding box (pbrt-v4's size), each with a bound of d(x) over the cell.
   A cell's bound covers MAJORANT_OVERLAP of a cell beyond its faces, so
   that a point which rounding puts into the neighbouring cell is still
   under it, and is raised by MAJORANT_MARGIN: a trilinear mix of voxels
   that all equal the largest can round a few ulps past it. */
#define MAJORANT_RES     16
#define MAJORANT_CELLS   (MAJORANT_RES * MAJORANT_RES * MAJORANT_RES)
#define MAJORANT_OVERLAP 1e-3
#define MAJORANT_MARGIN  1e-6

/* The distance of the interval [2 lo - 1, 2 hi - 1] from 0: the nearest
   a cell [lo, hi] of the unit cube comes to the box's centre along one
   axis, in half extents (the coordinates of the puff and the plume). */
static double nearest_to_centre(double lo, double hi)
{
    double q_lo = 2 * lo - 1, q_hi = 2 * hi - 1;
    return q_lo > 0 ? q_lo : q_hi < 0 ? -q_hi : 0;
}

/* The puff's largest value over a cell [lo, hi] of the unit cube (the
   object's box scaled to [0, 1]^3; a sphere's box is its centre +- R):
   the puff at the cell's point nearest the centre, in half extents: the
   puff of a sphere of radius 1 there. */
static double puff_bound(const double lo[3], const double hi[3])
{
    vr_object unit_sphere;
    memset(&unit_sphere, 0, sizeof unit_sphere);
    unit_sphere.shape = VR_SPHERE;
    unit_sphere.radius = 1;
    return puff_profile(&unit_sphere, v3(nearest_to_centre(lo[0], hi[0]), nearest_to_centre(lo[1], hi[1]),
                                         nearest_to_centre(lo[2], hi[2])));
}

/* The plume's largest value over a cell (plume_profile): its height t is
   the cell's y in the unit cube; the swirled axis lies within
   PLUME_SWIRL t_hi FBM_BOUND of the box's centre line along x and along z,
   so the cell is at least its distance from the line less that from the
   axis; across that distance the puff profile of the widest radius, times
   the fade-in at t_hi, sqrt(1 - t_lo) and the largest detail. */
static double plume_bound(const vr_density *density, const double lo[3], const double hi[3])
{
    double t_lo = max2(lo[1], 0), t_hi = min2(hi[1], 1), swirl = PLUME_SWIRL * t_hi * FBM_BOUND;
    double radius = PLUME_RADIUS + PLUME_WIDENING * t_hi, x, z, r2;
    if (!(t_hi > 0 && t_lo < 1)) return 0;
    x = max2(0, nearest_to_centre(lo[0], hi[0]) - swirl);
    z = max2(0, nearest_to_centre(lo[2], hi[2]) - swirl);
    r2 = (x * x + z * z) / (radius * radius);
    if (r2 >= 1) return 0;
    return (1 - r2) * (1 - r2) * min2(1, t_hi / PLUME_RISE) * sqrt(1 - t_lo) * (1 + FBM_BOUND * density->amplitude);
}

/* A voxel grid's largest value over a cell: the largest of the voxels that
   grid_lookup mixes for some point of it (the voxel on either side of
   each coordinate, clamped at the edges as grid_lookup clamps). */
static double grid_bound(const vr_density *density, const double lo[3], const double hi[3])
{
    size_t nx = (size_t)density->grid_size[0], nxy = nx * (size_t)density->grid_size[1], i, j, k;
    size_t first[3], last[3];
    float bound = 0;  /* float, as in density_bound(): gcc 12.2 for aarch64 crashes vectorizing a double fmax over float data */
    int a;
    for (a = 0; a < 3; a++) {
        int n = density->grid_size[a];
        double g_lo = lo[a] * n - 0.5, g_hi = hi[a] * n - 0.5;  /* grid_lookup's coordinates */
        first[a] = g_lo <= 0 ? 0 : g_lo >= n - 2 ? (size_t)max2(n - 2, 0) : (size_t)g_lo;
        last[a] = g_hi <= 0 ? (n > 1) : g_hi >= n - 2 ? (size_t)n - 1 : (size_t)g_hi + 1;
    }
    for (k = first[2]; k <= last[2]; k++)
        for (j = first[1]; j <= last[1]; j++)
            for (i = first[0]; i <= last[0]; i++) bound = fmaxf(bound, density->grid[k * nxy + j * nx + i]);
    return density->scale * bound;
}

/* The bound of d(x) over the cell [lo, hi] of the unit cube of a medium
   object's box, for each density but the constant. */
static double cell_bound(const vr_density *density, const double lo[3], const double hi[3])
{
    double f;
    switch (density->kind) {
    case VR_DENSITY_PUFF:
        return puff_bound(lo, hi);
    case VR_DENSITY_NOISE:  /* with fade on: (1 + A (fBm - FADE_DEPTH (1 - f))) f grows with f */
        f = puff_bound(lo, hi);
        return max2(0, (1 + density->amplitude * (FBM_BOUND - FADE_DEPTH * (1 - f))) * f);
    case VR_DENSITY_PLUME:
        return plume_bound(density, lo, hi);
    case VR_DENSITY_GRID:
        return grid_bound(density, lo, hi);
    default:
        return density->bound;
    }
}

/* 1 when a medium's objects get a majorant grid: not for a constant
   density (one step takes it whole), nor for noise without fade, whose
   bound is the same everywhere. */
static int has_majorant_grid(const vr_density *density)
{
    return density->kind != VR_DENSITY_CONSTANT && !(density->kind == VR_DENSITY_NOISE && !density->fade);
}

/* Builds o->majorant for the medium m it holds (NULL where
   has_majorant_grid says none): MAJORANT_CELLS floats, x fastest, each at
   least d(x) anywhere in its cell and at most m's own bound. Allocates
   (the scene frees it); 0 when out of memory. */
static int majorant_grid_build(const vr_medium *m, vr_object *o)
{
    int i, j, k, a;
    o->majorant = NULL;
    if (!has_majorant_grid(&m->density)) return 1;
    if (!(o->majorant = alloc(MAJORANT_CELLS * sizeof *o->majorant))) return 0;
    for (k = 0; k < MAJORANT_RES; k++)
        for (j = 0; j < MAJORANT_RES; j++)
            for (i = 0; i < MAJORANT_RES; i++) {
                int cell[3];
                double lo[3], hi[3], bound;
                float stored;
                cell[0] = i, cell[1] = j, cell[2] = k;
                for (a = 0; a < 3; a++) {
                    lo[a] = (cell[a] - MAJORANT_OVERLAP) / MAJORANT_RES;
                    hi[a] = (cell[a] + 1 + MAJORANT_OVERLAP) / MAJORANT_RES;
                }
                bound = min2(cell_bound(&m->density, lo, hi), m->density.bound) * (1 + MAJORANT_MARGIN);
                stored = (float)bound;
                if (stored < bound) stored = nextafterf(stored, INFINITY);  /* a float, rounded up */
                o->majorant[(k * MAJORANT_RES + j) * MAJORANT_RES + i] = stored;
            }
    return 1;
}

/* A ray's walk through one medium object's majorant grid, a 3D DDA
   (Amanatides and Woo 1987): the cell it is in, and the ray parameters at
   which it crosses into the next cell along each axis. */
typedef struct {
    const float *cells;                /* the object's majorant grid, or NULL: one bound */
    double sigma;                      /* the medium's largest sigma_t (or EMISSION_RATE), 1/scene unit */
    double limit;                      /* the medium's own bound of d: no cell's is above it */
    double bound;                      /* the bound of d in the current cell */
    int    cell[3], step[3];           /* the cell, and the way (+-1, or 0) along each axis */
    double t_next[3], t_width[3];      /* ray parameters: the next crossing per axis, a cell's width */
} dda;

/* The majorant of a medium that emits but does not attenuate, per scene
   unit at its density bound: its emission is counted at tentative
   collisions (>>path), so it needs some. */
#define EMISSION_RATE 1.0

/* The bound of d in the walk's current cell, at most the medium's own. */
static double dda_bound(const dda *w)
{
    return min2(w->limit, w->cells[(w->cell[2] * MAJORANT_RES + w->cell[1]) * MAJORANT_RES + w->cell[0]]);
}

/* The walk of r through the grid of object o, holding medium med, from
   the ray's point at t on. */
static void dda_begin(dda *w, const vr_object *o, const vr_medium *med, ray r, double t)
{
    vr_vec3 x = ray_at(r, t);
    int a;
    w->cells = o->majorant;
    w->sigma = max3(add(med->sigma_a, med->sigma_s));
    if (w->sigma == 0 && max3(med->emission) > 0) w->sigma = EMISSION_RATE;
    w->bound = w->limit = med->density.bound;
    w->t_next[0] = w->t_next[1] = w->t_next[2] = INFINITY;
    if (!w->cells) return;  /* one bound, no walk */
    for (a = 0; a < 3; a++) {
        double lo = axis(o->min, a), width = (axis(o->max, a) - lo) / MAJORANT_RES, d = axis(r.dir, a);
        double g = (axis(x, a) - lo) / width;
        int c = !(g > 0) ? 0 : g >= MAJORANT_RES - 1 ? MAJORANT_RES - 1 : (int)g;  /* rounding can leave the box; NaN: 0 */
        w->cell[a] = c;
        w->step[a] = d > 0 ? 1 : d < 0 ? -1 : 0;
        w->t_width[a] = d != 0 ? width / fabs(d) : INFINITY;
        w->t_next[a] = d == 0 ? INFINITY : (lo + (c + (d > 0)) * width - axis(r.origin, a)) / d;
    }
    w->bound = dda_bound(w);
}

/* Where the walk leaves its cell. */
static double dda_exit(const dda *w) { return min2(w->t_next[0], min2(w->t_next[1], w->t_next[2])); }

/* Into the next cell, across the face it leaves by first; past the grid's
   last cell on that axis it stays in it, which the span's end soon ends. */
static void dda_advance(dda *w)
{
    int a = w->t_next[0] <= w->t_next[1] ? (w->t_next[0] <= w->t_next[2] ? 0 : 2) : (w->t_next[1] <= w->t_next[2] ? 1 : 2);
    int c = w->cell[a] + w->step[a];
    if (c < 0 || c >= MAJORANT_RES) {
        w->t_next[a] = INFINITY;
        return;
    }
    w->cell[a] = c;
    w->t_next[a] += w->t_width[a];
    w->bound = dda_bound(w);
}

/* The majorant of a stretch of a ray: the rate sigma_bar of the tentative
   collisions there, and each of the span's media's bound of d there (for
   check_majorant). */
typedef struct {
    double sigma_bar;                /* >= sigma_t(x), 1/scene unit */
    double bound[VR_MAX_OBJECTS];    /* of each medium of the span, in its current cell */
} majorant;

/* A walk along a ray through the majorants of its spans (pbrt-v4's
   DDAMajorantIterator): each step is a segment [t0, t1) of one span
   within one cell of each of its media's grids, so one majorant holds
   over it. A constant span is one segment. */
typedef struct {
    march    m;                  /* the spans (march_span), m.homogeneous for the current one */
    dda      w[VR_MAX_OBJECTS];  /* each of the span's media's walk through its grid */
    int      in_span;            /* 0 before the first span */
    double   t0, t1;             /* the current segment (ray parameters) */
    majorant maj;                /* and its majorant, the sum of its media's bounds times their sigma_t */
} majorant_walk;

static void walk_begin(majorant_walk *walk, render_context *ctx, ray r, double t_min, double t_max)
{
    march_begin(&walk->m, ctx, r, t_min, t_max, 0, 0, 1);
    walk->in_span = 0;
    walk->t1 = t_min;
}

/* The next segment into walk->t0, t1 and maj; 0 past the last. */
static int walk_next(majorant_walk *walk)
{
    march *m = &walk->m;
    int k;
    if (!walk->in_span || walk->t1 >= m->end) {
        if (!march_span(m)) return 0;
        for (k = 0; k < m->n; k++) dda_begin(&walk->w[k], m->object[k], m->medium[k], m->r, m->a);
        walk->in_span = 1;
        walk->t1 = m->a;
    }
    walk->t0 = walk->t1;
    walk->t1 = m->end;
    walk->maj.sigma_bar = 0;
    for (k = 0; k < m->n; k++) {
        walk->t1 = min2(walk->t1, dda_exit(&walk->w[k]));
        walk->maj.sigma_bar += walk->w[k].sigma * walk->w[k].bound;
        walk->maj.bound[k] = walk->w[k].bound;
    }
    walk->t1 = max2(walk->t1, walk->t0);  /* a walk that rounding started behind its cell catches up */
    for (k = 0; k < m->n; k++)
        while (dda_exit(&walk->w[k]) <= walk->t1) dda_advance(&walk->w[k]);
    return 1;
}

/* An estimator that walks a ray with track(): what it does at a tentative
   collision, with a span of constant media (NULL: track it too), and as
   the walk enters a span (NULL: nothing). */
typedef struct {
    int    (*collide)(void *est, const march *m, double t, const majorant *maj);  /* 0: stop */
    int    (*whole)(void *est, const march *m);                                  /* 0: stop */
    double (*enter_span)(void *est, const march *m);  /* called at a span's first segment of a majorant above 0,
                                                         before its collisions; returns the least rate there */
    void   *est;
} tracker;

/* The tentative collisions along r from t_min to t_max (pbrt-v4's
   SampleT_maj): the events of a Poisson process whose rate is, in each
   segment of the walk, its majorant (at least the rate that enter_span
   returns, where it is not 0). An exponential optical
   depth -log(1 - xi) of the rate is walked off segment by segment: where
   it runs out is a tentative collision, handed to collide(), and the next
   one is drawn there (the process has no memory, so it carries on across
   segments and spans). A segment whose majorant is 0 holds no medium and
   costs no collision. Returns 0 when the estimator stopped the walk, 1 at
   t_max. */
static int track(render_context *ctx, ray r, double t_min, double t_max, rng *rnd, const tracker *tr)
{
    majorant_walk walk;
    double tau = -1;  /* the rate's optical depth to the next collision; drawn once needed */
    double least = 0;                         /* the least rate of the current span (enter_span) */
    int span = -1;
    walk_begin(&walk, ctx, r, t_min, t_max);
    while (walk_next(&walk)) {
        double t = walk.t0, rate = walk.maj.sigma_bar;
        if (walk.m.homogeneous && tr->whole) {  /* one segment, the whole span */
            if (!tr->whole(tr->est, &walk.m)) return 0;
            continue;
        }
        if (!(rate > 0)) continue;
        if (walk.m.b != span) least = tr->enter_span ? tr->enter_span(tr->est, &walk.m) : 0, span = walk.m.b;
        rate = max2(rate, least);
        walk.maj.sigma_bar = rate;
        if (tau < 0) tau = -log(1 - rng_uniform(rnd));
        while (tau < (walk.t1 - t) * rate) {
            t += tau / rate;
            if (!tr->collide(tr->est, &walk.m, t, &walk.maj)) return 0;
            tau = -log(1 - rng_uniform(rnd));
        }
        tau -= (walk.t1 - t) * rate;
    }
    return 1;
}

/* Densities within this fraction of their bound are no violation: a
   trilinear mix of voxels that all equal the largest can round a few ulps
   past it. */
#define MAJORANT_ROUNDING 1e-9

/* Delta and ratio tracking rely on sigma_bar >= sigma_t(x), so on every
   medium's d(x) <= its bound (pbrt-v4 checks sigma_n >= 0 at the same
   place). A density above its bound is a bug in the bound: it is counted
   for its medium (vr_stats.majorant_exceeded; volren warns and names the
   medium after the render), never passed over in silence. There delta
   tracking takes sigma_n as 0, which biases it, and ratio tracking's weight
   1 - sigma_t / sigma_bar goes below 0, which keeps it unbiased. d holds
   the span's densities at the tentative collision, maj the bounds that
   hold there (the cells' of the majorant grid, >>majorant). */
static void check_majorant(render_context *ctx, const march *m, const double *d, const majorant *maj)
{
    int k;
    for (k = 0; k < m->n; k++)
        if (d[k] > maj->bound[k] * (1 + MAJORANT_ROUNDING))
            ctx->stats.majorant_exceeded[m->medium[k] - ctx->scene->media]++;
}

/* ======================================================================
   >>ratio  Ratio tracking (docs/theory.md, "Ratio tracking"): an
   unbiased shadow transmittance without a step, against a majorant of
   the extinction.
   ====================================================================== */

/* Ratio tracking's estimate so far along a shadow ray. */
typedef struct {
    render_context *ctx;
    const roulette *rr;
    vr_vec3         T;                  /* the product of the null-collision probabilities */
    double          d[VR_MAX_OBJECTS];  /* each of the span's media's density at a collision */
} ratio_estimate;

/* A tentative collision: T *= 1 - sigma_t(x) / sigma_bar. */
static int ratio_collide(void *est, const march *m, double t, const majorant *maj)
{
    ratio_estimate *e = est;
    vr_vec3 sigma_t = extinction_at(m, ray_at(m->r, t), e->d);
    check_majorant(e->ctx, m, e->d, maj);
    e->T = mul(e->T, sub(v3s(1), scale(sigma_t, 1 / maj->sigma_bar)));
    e->ctx->stats.shadow_steps++;
    return survives_roulette(&e->T, e->rr);
}

/* A span of constant media: exactly exp(-sigma_t L). */
static int ratio_whole(void *est, const march *m)
{
    ratio_estimate *e = est;
    e->T = mul(e->T, vexp(scale(extinction_at(m, ray_at(m->r, m->a), NULL), m->a - m->end)));
    return survives_roulette(&e->T, e->rr);
}

/* Ratio tracking (Novak, Selle and Jarosz 2014): an unbiased estimate of
   T = exp(-integral_{t_min}^{t_max} sigma_t(s) ds) with no step at all.
   Tentative collisions come at the events of a Poisson process of rate
   sigma_bar >= sigma_t (track(), >>majorant); each one is a null
   collision with probability 1 - sigma_t(x) / sigma_bar, and T is the
   product of those probabilities:  E[T_est] = exp(-tau) exactly.
   docs/theory.md, "Ratio tracking". Constant spans take exp(-sigma_t L);
   roulette as in the march (rr->rnd also draws the free paths). */
static vr_vec3 ratio_tracking(render_context *ctx, ray r, double t_min, double t_max, const roulette *rr)
{
    ratio_estimate e;
    tracker tr;
    e.ctx = ctx;
    e.rr = rr;
    e.T = v3s(1);
    tr.collide = ratio_collide;
    tr.whole = ratio_whole;
    tr.enter_span = NULL;
    tr.est = &e;
    return track(ctx, r, t_min, t_max, rr->rnd, &tr) ? e.T : v3s(0);
}

/* The hook of shadow_transmittance(): a shadow ray that no surface blocks
   takes ratio tracking where the scene says 'transmittance ratio', and in
   the path tracer, which needs it unbiased; else it is marched (returns 0). */
static int shadow_tracked(render_context *ctx, ray r, double dist, vr_vec3 *T)
{
    roulette rr;
    if (!ctx->scene->march.ratio && !ctx->scene->integrator.path) return 0;
    rr = roulette_of(ctx->rnd, ctx->weight);
    *T = ratio_tracking(ctx, r, 0, dist, &rr);
    return 1;
}

/* ======================================================================
   >>noise  The gradient noise behind fbm() (>>density): Perlin's improved
   noise on an integer lattice, hashed per lattice point, and its sum over
   octaves. A library to the lecture, beside its fast lanes (>>lanes),
   which compute the same values bit for bit.
   ====================================================================== */

/* The integer hash of a lattice point (x, y, z), in three steps, so that
   the 8 corners of a cell share the x and y steps:
     hash = fmix(rotl13(rotl13(seed A ^ x B) ^ y C) ^ z D)
   with fmix the murmur3 finalizer, which spreads every input bit. */
static uint32_t rotl13(uint32_t h) { return (h << 13) | (h >> 19); }
static uint32_t hash_x(uint32_t seed, uint32_t x) { return rotl13(seed * 0x9e3779b1u ^ x * 0x85ebca6bu); }
static uint32_t hash_xy(uint32_t hx, uint32_t y) { return rotl13(hx ^ y * 0xc2b2ae35u); }
static uint32_t hash_xyz(uint32_t hxy, uint32_t z)
{
    uint32_t h = hxy ^ z * 0x27d4eb2fu;
    h ^= h >> 16; h *= 0x85ebca6bu;
    h ^= h >> 13; h *= 0xc2b2ae35u;
    return h ^ (h >> 16);
}

/* x with its sign bit flipped where sign has bit 31 set: -x or x, no branch. */
static float flip_sign(float x, uint32_t sign)
{
    uint32_t bits;
    memcpy(&bits, &x, sizeof bits);
    bits ^= sign & 0x80000000u;
    memcpy(&x, &bits, sizeof x);
    return x;
}

/* Dot product of the offset (x, y, z) from a lattice point with one of the
   12 cube-edge gradients (Perlin's improved noise), all equally likely:
   the hash's third, h < 2^32/3, < 2^32 2/3 or above, picks the two axes,
     (+-x +-y),  (+-x +-z)  or  (+-y +-z),
   and its bits 0 and 1 the two signs. Comparisons and bit flips, not a
   table or a modulo: they stay in SIMD registers (see gradient_noise_lanes). */
static float gradient_dot(uint32_t h, float x, float y, float z)
{
    float u = h < 0xaaaaaaabu ? x : y, v = h < 0x55555556u ? y : z;
    return flip_sign(u, h << 31) + flip_sign(v, h << 30);
}

/* Quintic fade 6t^5 - 15t^4 + 10t^3: zero first and second derivative at
   0 and 1, so the noise is smooth across cells. */
static float fade(float t) { return t * t * t * (t * (t * 6 - 15) + 10); }
static float lerpf(float a, float b, float t) { return a + t * (b - a); }

/* Noise coordinates are wrapped to (-2^15, 2^15): the noise repeats every
   2^15 units, and 2^15 times the highest octave's frequency (at most 2^15,
   lanes included) stays within int32, so finding the lattice cell is a plain
   conversion even for huge coordinates. Below 2^15 nothing changes. */
#define NOISE_PERIOD 32768.0
static double noise_wrap(double x) { return fabs(x) < NOISE_PERIOD ? x : fmod(x, NOISE_PERIOD); }

/* Gradient noise in about [-1, 1], 0 at every lattice point (Perlin's
   improved noise), of p scaled by frequency with the given seed: the
   lattice cell around the point, the gradients of its 8 corners dotted with
   the offsets from them, blended with the fade weights (trilinear
   interpolation). The offsets are floats: enough for a value in [-1, 1],
   and what the lanes of the fast noise compute in (>>lanes). */
static float gradient_noise(vr_vec3 p, double frequency, uint32_t seed)
{
    uint32_t cell[3];  /* the lattice corner of the point's cell */
    float offset[3];   /* the point's offset from it, in [0, 1) */
    float c[8], fx, fy, fz;  /* the fade weights along x, y, z */
    int a, k;
    for (a = 0; a < 3; a++) {
        double x = noise_wrap(axis(p, a)) * frequency, corner = floor(x);
        cell[a] = (uint32_t)(int32_t)corner;
        offset[a] = (float)(x - corner);
    }
    for (k = 0; k < 8; k++) {  /* corner k is +1 along axis a where bit a of k is set */
        uint32_t h = hash_xyz(hash_xy(hash_x(seed, cell[0] + (k & 1)), cell[1] + (k >> 1 & 1)), cell[2] + (k >> 2));
        c[k] = gradient_dot(h, offset[0] - (k & 1), offset[1] - (k >> 1 & 1), offset[2] - (k >> 2));
    }
    fx = fade(offset[0]), fy = fade(offset[1]), fz = fade(offset[2]);
    return lerpf(lerpf(lerpf(c[0], c[1], fx), lerpf(c[2], c[3], fx), fy),
                 lerpf(lerpf(c[4], c[5], fx), lerpf(c[6], c[7], fx), fy), fz);
}

/* fBm(p) = sum_k 2^-k noise_k(2^k p) / sum_k 2^-k over k < octaves, where
   octave k's noise has seed + k: detail at every scale, still in about
   [-1, 1]. */
static double fbm(vr_vec3 p, int octaves, uint32_t seed)
{
    double sum = 0, amplitude = 1, frequency = 1;
    int k;
    for (k = 0; k < octaves; k++, amplitude *= 0.5, frequency *= 2)
        sum += amplitude * gradient_noise(p, frequency, seed + (uint32_t)k);
    return sum / (2 - 2 * amplitude);  /* sum_{k < octaves} 2^-k = 2 - 2^(1 - octaves) */
}

/* ======================================================================
   >>lanes  The fast noise (beyond the lecture): gradient_noise() of many
   octaves at once, with a memo of the lattice hashes. fBm's octaves are
   independent noises, so they are computed side by side,
   NOISE_LANES at once: lane l is the noise of p scaled by frequency[l] with
   seed[l]. The loops do the same branch-free arithmetic in each lane, which
   the compiler turns into SIMD instructions (-O3): four octaves cost little
   more than one. Each lane does exactly what gradient_noise() does, in the
   same order, so the values are the same bit for bit.
   ====================================================================== */
#ifndef VR_PLAIN_NOISE  /* the whole section */
/* The noise's lane loops (gradient_noise_lanes) are compiled three times,
   for any x86-64 CPU, for one with AVX2 (x86-64-v3) and for one with
   AVX-512 (x86-64-v4), and the program picks one for the CPU it runs on
   when it starts (GCC's and clang's target_clones, which needs an ELF
   system's ifunc). So the portable build runs the noise at the speed of a
   -march=native one, and the Makefile's -ffp-contract=off keeps every
   version's floats the same, bit for bit. valgrind, which decodes no
   AVX-512, reports a CPU without it, and so gets the AVX2 version.
   Elsewhere (aarch64, macOS) there is one version. gcc 11's dispatcher
   knows the extensions but not the levels, so it gets AVX-512F and AVX2. */
#if defined(__x86_64__) && defined(__ELF__) && defined(__has_attribute)
#if __has_attribute(target_clones) && defined(__GNUC__) && !defined(__clang__) && __GNUC__ < 12
#define VR_SIMD_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#elif __has_attribute(target_clones)
#define VR_SIMD_CLONES __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#endif
#endif
#ifndef VR_SIMD_CLONES
#define VR_SIMD_CLONES
#endif

#define NOISE_LANES 4

/* A memo of the corner hashes of the cells the last lookup fell in, one
   per thread and per group of seeds. A march's next step is most often in
   the same cells of every lane, and then the 14 hashes a lane are not
   needed. It changes nothing
   but the time: noise_memo_should_not_change_the_noise. */
typedef struct {
    int      filled;                          /* 0 until the first lookup */
    uint32_t seed[NOISE_LANES];               /* the key: seeds and cells */
    uint32_t cell[3][NOISE_LANES];
    uint32_t hash[8][NOISE_LANES];            /* corner k's hash, lane l */
} noise_memo;
#define NOISE_MEMOS 8  /* by seed / NOISE_LANES: fBm's octave groups, the plume's 3 fields */
struct noise_memos { noise_memo memo[NOISE_MEMOS]; };  /* one a render thread, in its context */

VR_SIMD_CLONES
static void gradient_noise_lanes(struct noise_memos *memo, vr_vec3 p, const double frequency[NOISE_LANES],
                                 const uint32_t seed[NOISE_LANES], float out[NOISE_LANES])
{
    noise_memo *m = &memo->memo[seed[0] / NOISE_LANES % NOISE_MEMOS];
    uint32_t cell[3][NOISE_LANES];  /* the lattice corner of each lane's cell */
    float offset[3][NOISE_LANES];   /* and the point's offset from it, in [0, 1) */
    uint32_t changed = !m->filled;
    int a, k, l;
    for (a = 0; a < 3; a++) {
        double pa = noise_wrap(axis(p, a));
        for (l = 0; l < NOISE_LANES; l++) {
            double x = pa * frequency[l], corner = floor(x);
            cell[a][l] = (uint32_t)(int32_t)corner;
            offset[a][l] = (float)(x - corner);
        }
    }
    for (l = 0; l < NOISE_LANES; l++)
        changed |= (m->seed[l] ^ seed[l]) | (m->cell[0][l] ^ cell[0][l]) | (m->cell[1][l] ^ cell[1][l]) |
                   (m->cell[2][l] ^ cell[2][l]);
    if (changed) {  /* hash the 8 corners: corner k is +1 along axis a where bit a of k is set */
        for (l = 0; l < NOISE_LANES; l++) {
            uint32_t hx[2], hxy[4];  /* the x and the x, y steps the corners share */
            hx[0] = hash_x(seed[l], cell[0][l]);
            hx[1] = hash_x(seed[l], cell[0][l] + 1);
            for (k = 0; k < 4; k++) hxy[k] = hash_xy(hx[k & 1], cell[1][l] + (k >> 1));
            for (k = 0; k < 8; k++) m->hash[k][l] = hash_xyz(hxy[k & 3], cell[2][l] + (k >> 2));
            m->seed[l] = seed[l];
            for (a = 0; a < 3; a++) m->cell[a][l] = cell[a][l];
        }
        m->filled = 1;
    }
    for (l = 0; l < NOISE_LANES; l++) {
        float x = offset[0][l], y = offset[1][l], z = offset[2][l], c[8];
        float fx = fade(x), fy = fade(y), fz = fade(z);
        for (k = 0; k < 8; k++) c[k] = gradient_dot(m->hash[k][l], x - (k & 1), y - (k >> 1 & 1), z - (k >> 2));
        out[l] = lerpf(lerpf(lerpf(c[0], c[1], fx), lerpf(c[2], c[3], fx), fy),
                       lerpf(lerpf(c[4], c[5], fx), lerpf(c[6], c[7], fx), fy), fz);
    }
}

/* fbm(), its octaves NOISE_LANES at a time. Lanes past the last octave
   compute a value nobody adds. */
static double fbm_lanes(struct noise_memos *memo, vr_vec3 p, int octaves, uint32_t seed)
{
    static const double frequency[VR_MAX_OCTAVES + NOISE_LANES] = {  /* 2^k */
        1, 2, 4, 8, 16, 32, 64, 128, 256, 512, 1024, 2048, 4096, 8192, 16384, 32768};
    double sum = 0, amplitude = 1;
    uint32_t seeds[NOISE_LANES];
    float noise[NOISE_LANES];
    int k, l;
    for (k = 0; k < octaves; k += NOISE_LANES) {
        for (l = 0; l < NOISE_LANES; l++) seeds[l] = seed + (uint32_t)(k + l);
        gradient_noise_lanes(memo, p, frequency + k, seeds, noise);
        for (l = 0; l < NOISE_LANES && k + l < octaves; l++, amplitude *= 0.5) sum += amplitude * noise[l];
    }
    return sum / (2 - 2 * amplitude);  /* sum_{k < octaves} 2^-k = 2 - 2^(1 - octaves) */
}
#else
struct noise_memos { int unused; };  /* the plain noise keeps no memo */
#endif  /* VR_PLAIN_NOISE */

/* The hook of >>density's fBm: the lanes where the context has a memo
   (a render's threads), fbm() itself without one (the tests pass a
   context of NULL) or when built with -DVR_PLAIN_NOISE. The lanes equal
   fbm() bit for bit (lanes_should_equal_the_plain_noise). */
static double fbm_of(render_context *ctx, vr_vec3 p, int octaves, uint32_t seed)
{
#ifndef VR_PLAIN_NOISE
    if (ctx && ctx->memo) return fbm_lanes(ctx->memo, p, octaves, seed);
#else
    (void)ctx;
#endif
    return fbm(p, octaves, seed);
}

/* A fresh render_context for one thread: memo (NULL, or the thread's
   own) is emptied. */
static render_context context_of(const vr_scene *s, const struct vr_cache *cache, struct noise_memos *memo)
{
    render_context ctx;
    memset(&ctx, 0, sizeof ctx);
    if (memo) memset(memo, 0, sizeof *memo);
    ctx.scene = s;
    ctx.cache = cache;
    ctx.memo = memo;
    roulette_weight(&ctx, 0);  /* a render's pixels set their own */
    return ctx;
}

/* ======================================================================
   >>cache  The light cache (march light_cache RES; docs/performance.md).
   Marching a shadow ray at every camera step costs O(N M) per camera ray.
   The cache marches them once: for each medium object and each light, the
   optical depth tau of the media from the nodes of a RES^3 grid over the
   object's bounding box to the light (with xi = 0.5, so the grid is
   smooth), and in-scattering then reads tau by trilinear interpolation:
   O(N) per camera ray. Surfaces are not in the grid: the light's
   visibility is tested exactly at every lookup (a nearest-hit test, no
   march), so an opaque object's shadow keeps its edge, which a grid of
   nodes would blur and grow by a cell. tau is smoother than exp(-tau), so
   it interpolates better; where it has a kink, at the medium's boundary,
   the nodes outside hold tau continued from inside (node_tau). A cell
   that still cannot hold tau, where the light grazes a dense medium's
   boundary or a fine density varies across it, is marked, and a lookup
   there marches its shadow ray as without the cache (error control).
   ====================================================================== */

#define CACHE_FLOATS 3  /* a node's floats: tau R, G, B */

/* A cell is marched where the transmittance exp(-tau) it interpolates at
   its centre misses the marched one by more than this, a fraction of the
   light unshadowed; or where the medium's boundary crosses it with a kink
   in tau that could cost as much (kinked). At 0.003 a dense lit ball's
   image stays within 1% of marched shadows
   (light_cache_should_match_exact_shadows_at_a_dense_lit_boundary), with
   a few cells marched where a noise is finer than a cell. */
#define CACHE_TOLERANCE 0.003

typedef struct {
    vr_vec3 lo, hi;  /* the box the nodes span, scene units */
    vr_vec3 cells;   /* cells per scene unit along each axis, (res - 1) / (hi - lo) */
    int     res;     /* nodes per axis, corners included; 0 = no grid */
    float  *node;    /* res^3 nodes of CACHE_FLOATS floats, x fastest */
    unsigned char *marched;  /* (res - 1)^3 cells, x fastest: 1 = march its shadow rays */
} cache_grid;

struct vr_cache {
    int         n_lights;  /* grids per object */
    cache_grid *grid;      /* [object * n_lights + light] */
};

/* 1 when x lies in object o's shape (on its boundary included). */
static int inside_object(const vr_object *o, vr_vec3 x)
{
    if (o->shape == VR_SPHERE) return dot(sub(x, o->center), sub(x, o->center)) <= o->radius * o->radius;
    return x.x >= o->min.x && x.x <= o->max.x && x.y >= o->min.y && x.y <= o->max.y &&
           x.z >= o->min.z && x.z <= o->max.z;
}

/* The optical depth of the media from x to the light, marched plainly
   (xi = 0.5, no roulette), surfaces ignored. */
static vr_vec3 tau_to_light(render_context *ctx, vr_vec3 x, vr_vec3 light)
{
    vr_vec3 to = sub(light, x);
    double dist = length(to);
    ray r;
    if (dist == 0) return v3s(0);
    r.origin = x;
    r.dir = scale(to, 1 / dist);
    return optical_depth(ctx, r, 0, dist, ctx->scene->march.shadow_step, 0.5);
}

/* What the node at x of object o's grid stores: tau_to_light(x) where x
   is in the object. Outside it, inside its box, tau has a kink at the
   boundary (0 beyond the lit side, while it grows with sigma_t inside), and
   trilinear interpolation across the boundary cell would overestimate tau
   there by up to sigma_t h / 4 (h the cell): a dense medium's lit rim
   would come out dark. So a node outside holds tau continued from inside:
   with b the object's point nearest x on the line through x towards the
   light, at t_b along it (t_b < 0: b lies away from the light),
     tau(x) = tau(b) + sigma_t(b) t_b,
   the first-order continuation across the boundary, which may be
   negative; cached_transmittance clamps what it interpolates to tau >= 0.
   A node whose line misses the object holds its plain tau. */
static vr_vec3 node_tau(render_context *ctx, const vr_object *o, vr_vec3 x, vr_vec3 light)
{
    const vr_medium *m = &ctx->scene->media[o->medium];
    vr_vec3 to = sub(light, x), b;
    double dist = length(to), t0, t1, t_b;
    ray line;
    if (inside_object(o, x) || dist == 0) return tau_to_light(ctx, x, light);
    line.origin = x;
    line.dir = scale(to, 1 / dist);
    if (!ray_object(o, line, &t0, &t1)) return tau_to_light(ctx, x, light);
    t_b = t1 < 0 ? t1 : t0;  /* the object lies behind x (lit side) or ahead of it */
    b = ray_at(line, t_b);
    return add(tau_to_light(ctx, b, light), scale(add(m->sigma_a, m->sigma_s), density_at(ctx, m, o, b) * t_b));
}

/* Camera steps lie inside the object, and a step reads the 8 nodes of its
   cell, all within one cell diagonal of it: no step reads a node farther
   than the sphere's radius plus a diagonal from its centre, so those are
   not marched: the corners of a sphere's box. INFINITY for a box,
   which needs them all. */
static double node_reach(const vr_object *o, int res)
{
    return o->shape == VR_SPHERE ? o->radius + length(sub(o->max, o->min)) / (res - 1) : INFINITY;
}

static void cache_free(struct vr_cache *cache, int n_objects)
{
    int i;
    if (!cache) return;
    for (i = 0; cache->grid && i < n_objects * cache->n_lights; i++) {
        free(cache->grid[i].node);
        free(cache->grid[i].marched);
    }
    free(cache->grid);
    free(cache);
}

/* The cell of x (clamped to the box), its index into g->marched, and tau
   there interpolated trilinearly from its 8 nodes, clamped to tau >= 0
   (the nodes outside the medium may hold negative values, node_tau): for
   each of a node's floats, 4 lerps along x, 2 along y and 1 along z. */
static size_t interpolated_tau(const cache_grid *g, vr_vec3 x, float tau[CACHE_FLOATS])
{
    const float *corner[8];
    float u[3];
    size_t base = 0, cell_index = 0, step[3], cell_step = 1;
    int a, i, k;
    step[0] = CACHE_FLOATS;
    step[1] = CACHE_FLOATS * (size_t)g->res;
    step[2] = step[1] * (size_t)g->res;
    for (a = 0; a < 3; a++) {
        double f = (axis(x, a) - axis(g->lo, a)) * axis(g->cells, a);
        int cell;
        f = f < 0 ? 0 : f > g->res - 1 ? g->res - 1 : f;
        cell = f >= g->res - 1 ? g->res - 2 : (int)f;
        u[a] = (float)(f - cell);
        base += (size_t)cell * step[a];
        cell_index += (size_t)cell * cell_step;
        cell_step *= (size_t)(g->res - 1);
    }
    for (k = 0; k < 8; k++)  /* corner k is +1 along axis a where bit a of k is set */
        corner[k] = g->node + base + (k & 1 ? step[0] : 0) + (k & 2 ? step[1] : 0) + (k & 4 ? step[2] : 0);
    for (i = 0; i < CACHE_FLOATS; i++) {  /* along x, then y, then z */
        float y0z0 = lerpf(corner[0][i], corner[1][i], u[0]), y1z0 = lerpf(corner[2][i], corner[3][i], u[0]);
        float y0z1 = lerpf(corner[4][i], corner[5][i], u[0]), y1z1 = lerpf(corner[6][i], corner[7][i], u[0]);
        float t = lerpf(lerpf(y0z0, y1z0, u[1]), lerpf(y0z1, y1z1, u[1]), u[2]);
        tau[i] = t > 0 ? t : 0;
    }
    return cell_index;
}

/* 1 when the medium's boundary crosses the cell around centre (half_cell
   its half extents: some corners are inside object o, some outside) where
   tau's kink there could cost more than CACHE_TOLERANCE of the light: T
   (the transmittance at the centre) times sigma_t at an inside corner times
   the cell's diagonal. (A density that fades to 0 at the boundary, as the
   puff does, has no kink.) */
static int kinked(render_context *ctx, const vr_object *o, vr_vec3 centre, vr_vec3 half_cell, double T)
{
    const vr_medium *m = &ctx->scene->media[o->medium];
    double sigma_t = 0, diagonal = 2 * length(half_cell);
    int k, inside = 0;
    for (k = 0; k < 8; k++) {
        vr_vec3 corner = add(centre, v3(k & 1 ? half_cell.x : -half_cell.x, k & 2 ? half_cell.y : -half_cell.y,
                                        k & 4 ? half_cell.z : -half_cell.z));
        if (!inside_object(o, corner)) continue;
        inside++;
        sigma_t = max2(sigma_t, max3(add(m->sigma_a, m->sigma_s)) * density_at(ctx, m, o, corner));
    }
    return inside > 0 && inside < 8 && T * sigma_t * diagonal > CACHE_TOLERANCE;
}

/* 1 when the transmittance that the cell interpolates at its centre is
   within CACHE_TOLERANCE of exp(-tau) marched there (clamped as a lookup
   clamps). */
static int cell_holds_tau(const cache_grid *g, vr_vec3 centre, vr_vec3 marched)
{
    float tau[CACHE_FLOATS];
    int i;
    interpolated_tau(g, centre, tau);
    for (i = 0; i < CACHE_FLOATS; i++) {
        double exact = max2(axis(marched, i), 0);
        if (fabs(exp(-tau[i]) - exp(-exact)) > CACHE_TOLERANCE) return 0;
    }
    return 1;
}

/* The media's transmittance exp(-tau) at x from the grid into *T; 0 (and
   *T untouched) where x's cell is marked to be marched instead. */
static int cached_transmittance(const cache_grid *g, vr_vec3 x, vr_vec3 *T)
{
    float tau[CACHE_FLOATS];
    size_t cell = interpolated_tau(g, x, tau);
    if (g->marched && g->marched[cell]) return 0;
    *T = vexp(v3(-tau[0], -tau[1], -tau[2]));
    return 1;
}

/* The media's transmittance from x (in object o, whose grid g is) to the
   light at distance dist along w_light. Where x's cell holds tau, that is the
   lookup; in a marked cell the shadow ray is marched from x, as without the
   cache, but only until a step ends in a cell of o that holds tau: the
   grid's tau there is the rest of the way. */
static vr_vec3 cache_transmittance(render_context *ctx, const cache_grid *g, const vr_object *o, vr_vec3 x,
                                   vr_vec3 w_light, double dist, rng *rnd)
{
    const vr_scene *s = ctx->scene;
    march m;
    ray r;
    vr_vec3 T = v3s(1), tau;  /* T: the grid's part, 1 if the march gets to the light */
    double xi, t_end = dist, tau_free;
    if (cached_transmittance(g, x, &T)) return T;
    ctx->stats.shadow_rays++;
    r.origin = x;
    r.dir = w_light;
    xi = march_offset(s, rnd);
    /* the steps of the shadow ray's march up to the first that ends in a
       cell of o holding tau (no density is looked up here)... */
    march_begin(&m, ctx, r, 0, dist, s->march.shadow_step, xi, 1);
    while (march_next(&m)) {
        double end = m.z + (1 - m.xi) * m.dz;
        if (inside_object(o, ray_at(r, end)) && cached_transmittance(g, ray_at(r, end), &T)) {
            t_end = end;
            break;
        }
    }
    /* ...marched by optical_depth(), the same steps, without the roulette
       (tau_survives: a tau_free of infinity lets every step survive), which
       would make the light that the grid's nodes hold noisy */
    tau_free = ctx->tau_free;
    ctx->tau_free = INFINITY;
    tau = optical_depth(ctx, r, 0, t_end, s->march.shadow_step, xi);
    ctx->tau_free = tau_free;
    return mul(vexp(scale(tau, -1)), T);
}

/* The hook of next_light(): where the render has a light cache, T_shadow
   from x in object o to light number light is 0 where a surface blocks the
   light, else the media's transmittance from o's grid; without a cache
   the shadow ray is traced (returns 0). */
static int cached_light(render_context *ctx, const vr_object *o, int light, vr_vec3 x, vr_vec3 w_light,
                        double dist, vr_vec3 *T)
{
    const vr_scene *s = ctx->scene;
    ray r;
    if (!ctx->cache) return 0;
    r.origin = x;
    r.dir = w_light;
    if (nearest_surface(s, r, hit_epsilon(x), dist, NULL)) *T = v3s(0);
    else *T = cache_transmittance(ctx, &ctx->cache->grid[(o - s->objects) * ctx->cache->n_lights + light], o, x,
                                  w_light, dist, ctx->rnd);
    return 1;
}

/* Builds the grids of every medium object and light; NULL when out of memory. */
static struct vr_cache *cache_build(const vr_scene *s, int threads)
{
    struct vr_cache *cache = alloc_zeroed(1, sizeof *cache);
    int i, l, res = s->march.light_cache;
    size_t nodes = (size_t)res * (size_t)res * (size_t)res, cells = (size_t)(res - 1) * (res - 1) * (res - 1);
    (void)threads;  /* read only by OpenMP */
    if (!cache) return NULL;
    cache->n_lights = s->n_lights;
    cache->grid = alloc_zeroed((size_t)s->n_objects * (size_t)s->n_lights + 1, sizeof *cache->grid);
    if (!cache->grid) goto fail;
    for (i = 0; i < s->n_objects; i++) {
        if (s->objects[i].medium < 0) continue;
        for (l = 0; l < s->n_lights; l++) {
            cache_grid *g = &cache->grid[i * s->n_lights + l];
            double reach = node_reach(&s->objects[i], res);
            vr_vec3 half_cell = scale(sub(s->objects[i].max, s->objects[i].min), 0.5 / (res - 1));
            double half_diagonal = length(half_cell);
            long k;
            g->lo = s->objects[i].min;
            g->hi = s->objects[i].max;
            g->cells = v3((res - 1) / (g->hi.x - g->lo.x), (res - 1) / (g->hi.y - g->lo.y), (res - 1) / (g->hi.z - g->lo.z));
            g->res = res;
            g->node = alloc(nodes * CACHE_FLOATS * sizeof *g->node);
            g->marched = alloc(cells);
            if (!g->node || !g->marched) goto fail;
#pragma omp parallel num_threads(threads)
            {
                struct noise_memos memo;
                render_context ctx;
                ctx = context_of(s, NULL, &memo);
#pragma omp for schedule(dynamic, 64)
                for (k = 0; k < (long)nodes; k++) {
                    vr_vec3 f = v3((double)(k % res), (double)(k / res % res), (double)(k / res / res));
                    vr_vec3 x = add(g->lo, mul(sub(g->hi, g->lo), scale(f, 1.0 / (res - 1))));
                    vr_vec3 tau = v3s(0);
                    if (length(sub(x, s->objects[i].center)) <= reach)
                        tau = node_tau(&ctx, &s->objects[i], x, s->lights[l].position);
                    g->node[CACHE_FLOATS * k] = (float)tau.x;
                    g->node[CACHE_FLOATS * k + 1] = (float)tau.y;
                    g->node[CACHE_FLOATS * k + 2] = (float)tau.z;
                }
#pragma omp for schedule(dynamic, 64)
                for (k = 0; k < (long)cells; k++) {  /* the nodes are all written: check each cell */
                    long n = res - 1;
                    vr_vec3 f = v3(k % n + 0.5, k / n % n + 0.5, k / n / n + 0.5);
                    vr_vec3 centre = add(g->lo, mul(sub(g->hi, g->lo), scale(f, 1.0 / n)));
                    vr_vec3 tau;
                    g->marched[k] = 0;
                    if (length(sub(centre, s->objects[i].center)) > reach - half_diagonal) continue;  /* never read */
                    tau = node_tau(&ctx, &s->objects[i], centre, s->lights[l].position);
                    g->marched[k] = kinked(&ctx, &s->objects[i], centre, half_cell, exp(-max2(min3(tau), 0))) ||
                                    !cell_holds_tau(g, centre, tau);
                }
            }
        }
    }
    return cache;
fail:
    cache_free(cache, s->n_objects);
    return NULL;
}

/* ======================================================================
   >>path  The volumetric path tracer (integrator path; docs/theory.md,
   "12. Multiple scattering: the path tracer"), beside the lecture's
   march: light that scattered up to max_depth times, in media and on
   surfaces, where the march has light that scattered once.
     free flights: delta tracking against the majorant grid (track(),
       >>majorant, over the spans of Part I's march_span);
     chromatic media: spectral tracking (Kutz et al. 2017);
     directions: Henyey-Greenstein and the cosine, each by exact inversion;
     next-event estimation to every point light at every vertex, shadow
       rays by ratio tracking (>>ratio) and exact visibility through surfaces;
     Russian roulette on the path throughput (>>roulette).
   Hooked in at one place: render_pixel (Part III) takes path_terms where
   the scene says 'integrator path', radiance_terms (Part I) otherwise.
   ====================================================================== */

/* Two unit vectors u, v that make (u, v, n) a right-handed orthonormal
   frame around the unit vector n (Duff et al. 2017, "Building an
   orthonormal basis, revisited"): no division by a small number, and
   continuous everywhere but where n.z changes sign. */
static void frame_of(vr_vec3 n, vr_vec3 *u, vr_vec3 *v)
{
    double sign = n.z >= 0 ? 1.0 : -1.0;
    double a = -1.0 / (sign + n.z), b = n.x * n.y * a;
    *u = v3(1 + sign * n.x * n.x * a, sign * b, -sign * n.x);
    *v = v3(b, sign + n.y * n.y * a, -n.y);
}

/* The unit direction at angle theta from the unit vector n and at
   azimuth phi around it:  cos_theta n + sin_theta (cos phi u + sin phi v). */
static vr_vec3 direction_around(vr_vec3 n, double cos_theta, double phi)
{
    vr_vec3 u, v;
    double sin_theta = sqrt(max2(0, 1 - cos_theta * cos_theta));  /* rounding can give |cos| > 1 */
    frame_of(n, &u, &v);
    return add(scale(n, cos_theta), add(scale(u, sin_theta * cos(phi)), scale(v, sin_theta * sin(phi))));
}

/* Henyey-Greenstein by exact inversion (docs/theory.md, "Sampling
   Henyey-Greenstein"). The cosine mu of the deflection angle (mu = 1:
   straight on; mu = -cos_theta of >>phase) has the density and distribution
     p(mu) = (1 - g^2) / (2 (1 + g^2 - 2 g mu)^(3/2))
     P(mu) = (1 - g^2) / (2 g) (1 / sqrt(1 + g^2 - 2 g mu) - 1 / (1 + g))
   and P(mu) = xi solves to
     mu = (1 + g^2 - ((1 - g^2) / (1 - g + 2 g xi))^2) / (2 g)
   Multiplied out with c = 2 xi - 1 and a = 1 + g c, the same is
     mu = (2 c (1 + g^2) + g (3 + c^2) + g^3 (c^2 - 1)) / (2 a^2)
   which needs no division by g: at g = 0 it is mu = c, uniform (isotropic). */
static double hg_sample_mu(double g, double xi)
{
    /* SOLUTION BEGIN hg_sampling */
    double c = 2 * xi - 1, a = 1 + g * c;
    double mu = (2 * c * (1 + g * g) + g * (3 + c * c) + g * g * g * (c * c - 1)) / (2 * a * a);
    return mu < -1 ? -1 : mu > 1 ? 1 : mu;
    /* SOLUTION END */
}

/* A direction w_light for the light that scatters towards w_camera at a
   medium vertex, drawn with the density f_p(w_camera, w_light) of
   Henyey-Greenstein: the deflection mu from hg_sample_mu about the
   direction of travel -w_camera, the azimuth phi = 2 pi xi2 uniform. */
static vr_vec3 hg_sample(double g, vr_vec3 w_camera, double xi1, double xi2)
{
    return direction_around(scale(w_camera, -1), hg_sample_mu(g, xi1), 2 * PI * xi2);
}

/* What the path tracer weights a sampled direction by, f_p, and the
   density it draws it with, pdf: both phase_hg, so f_p / pdf = 1 and a
   medium vertex leaves the throughput as it is
   (hg_sampling_should_follow_its_pdf checks the draws against hg_pdf). */
static double hg_eval(double g, vr_vec3 w_camera, vr_vec3 w_light) { return phase_hg(g, dot(w_camera, w_light)); }
static double hg_pdf(double g, vr_vec3 w_camera, vr_vec3 w_light) { return phase_hg(g, dot(w_camera, w_light)); }

/* Cosine-weighted directions about the unit normal n (docs/theory.md,
   "Lambertian bounces"): pdf = cos_theta / pi, whose distribution in theta
   is sin^2 theta, so cos_theta = sqrt(1 - xi1), phi = 2 pi xi2. The
   Lambertian BRDF albedo / pi times cos_theta over the pdf is the albedo. */
static vr_vec3 cosine_sample(vr_vec3 n, double xi1, double xi2)
{
    return direction_around(n, sqrt(1 - xi1), 2 * PI * xi2);
}

/* What a tentative collision turns out to be: medium k >= 0 scatters, or these. */
#define COLLISION_NULL     (-1)  /* nothing there: the flight goes on */
#define COLLISION_ABSORBED (-2)  /* the path ends */

/* The collision decision of delta tracking at a tentative collision x
   (docs/theory.md, "Delta tracking"), for chromatic media by spectral
   tracking (Kutz et al. 2017) with its history-aware probabilities: with
   sigma_n = sigma_bar - sigma_t the null coefficient,
     P_a ~ max(beta sigma_a),  P_s,k ~ max(beta d_k sigma_s,k),  P_n ~ max(beta sigma_n)
   normalized to sum 1 (max over the channels); event e happens with P_e,
   and then beta *= sigma_e / (sigma_bar P_e), channel by channel, which
   keeps every channel's estimate unbiased. In grey media (and for a grey
   beta) P_e = sigma_e / sigma_bar and the weight is 1: plain delta
   tracking. Absorption ends the path: nothing it carries is lost, as
   emission is counted at every tentative collision before this decision.
   xi is uniform in [0, 1); d holds the span's densities at x. */
static int collision_event(const march *m, const double *d, vr_vec3 sigma_t, double sigma_bar,
                           vr_vec3 *beta, double xi)
{
    /* SOLUTION BEGIN delta_tracking */
    vr_vec3 sigma_a = v3s(0), sigma_n;
    double P_s[VR_MAX_OBJECTS], P_a, P_n, total;
    int k;
    for (k = 0; k < m->n; k++) sigma_a = add(sigma_a, scale(m->medium[k]->sigma_a, d[k]));
    sigma_n = sub(v3s(sigma_bar), sigma_t);
    sigma_n = v3(max2(sigma_n.x, 0), max2(sigma_n.y, 0), max2(sigma_n.z, 0));  /* rounding; sigma_bar >= sigma_t */
    P_a = max3(mul(*beta, sigma_a));
    P_n = max3(mul(*beta, sigma_n));
    total = P_a + P_n;
    for (k = 0; k < m->n; k++) total += P_s[k] = d[k] * max3(mul(*beta, m->medium[k]->sigma_s));
    if (!(total > 0)) return COLLISION_ABSORBED;  /* beta = 0: the path carries nothing */
    xi *= total;
    if (xi < P_a) return COLLISION_ABSORBED;
    xi -= P_a;
    for (k = 0; k < m->n; k++) {
        if (xi < P_s[k]) {
            *beta = scale(mul(*beta, scale(m->medium[k]->sigma_s, d[k])), total / (sigma_bar * P_s[k]));
            return k;
        }
        xi -= P_s[k];
    }
    if (!(P_n > 0)) return COLLISION_ABSORBED;  /* xi past the sum by rounding, with no null part */
    *beta = scale(mul(*beta, sigma_n), total / (sigma_bar * P_n));
    return COLLISION_NULL;
    /* SOLUTION END */
}

/* How a free flight ends. */
enum { FLIGHT_LEAVES, FLIGHT_SCATTERS, FLIGHT_ABSORBED };

/* Next-event estimation at a medium vertex x (docs/theory.md, "Next-event
   estimation"): the light that the point lights send straight to x and
   that x scatters towards w_camera (next_light, Part I),
     L_direct = sum_lights f_p(w_camera, w_light) I T_shadow / r^2
   (the vertex's sigma_s / sigma_bar is in the path's throughput already).
   Its shadow rays take ratio tracking (shadow_tracked): unbiased. */
static vr_vec3 light_at_medium(render_context *ctx, vr_vec3 x, vr_vec3 w_camera, double g)
{
    vr_vec3 sum = v3s(0);
    light_loop l = {.ctx = ctx, .x = x};
    while (next_light(&l)) sum = add(sum, scale(l.L, hg_eval(g, w_camera, l.w_light)));
    return sum;
}

/* A free flight's state, for track() (>>majorant). */
typedef struct {
    render_context *ctx;
    rng            *rnd;
    vr_vec3        *beta;               /* the path throughput, updated at each collision */
    vr_vec3        *L_e;                /* the emission gathered, times beta */
    long           *collisions;         /* counts the tentative collisions */
    int             event;              /* collision_event of the last collision */
    double          t_hit;              /* its ray parameter */
    double          g;                  /* the scattering medium's g, where it scattered */
    double          d[VR_MAX_OBJECTS];  /* each of the span's media's density at a collision */
    vr_vec3         e_span;             /* the emission of the constant span flown through, per scene unit (else 0) */
    double          t_from, t_end;      /* ray parameters: where its track since the last collision starts, its end */
} flight;

/* The emission of a constant span along the flight's track from t_from
   to t, times beta (the track-length estimator: see flight_enter_span). */
static void flight_track_emission(flight *f, double t)
{
    *f->L_e = add(*f->L_e, mul(*f->beta, scale(f->e_span, t - f->t_from)));
    f->t_from = t;
}

/* A flight enters a span (track()'s enter_span, before the span's
   collisions): it closes the track of the constant span before, if any,
   and returns the least rate of its tentative collisions here.
   A span of constant media counts its emission along the flight's track
   (flight_track_emission, at each collision and where the span or the
   flight ends): beta is constant between collisions and e is constant, so
   the integral of beta(t) e over the track is exact, and since the
   flight reaches t with E[beta(t)] = T(0, t) in every channel (what makes
   delta and spectral tracking unbiased), its expectation is
   integral T(0, t) e dt, as the collision estimator's; it needs no
   collisions of its own. Elsewhere emission is counted at the tentative
   collisions (flight_collide), so a span that emits but hardly attenuates
   would show few, each one bright; where its media are, the rate is at
   least PATH_EMISSION_COLLISIONS along the span. Any rate >= sigma_t is a
   majorant; the extra collisions are null. */
#define PATH_EMISSION_COLLISIONS 4
static double flight_enter_span(void *est, const march *m)
{
    flight *f = est;
    int k, emits = 0;
    flight_track_emission(f, f->t_end);  /* the rest of the constant span before, if any */
    f->e_span = v3s(0);
    for (k = 0; k < m->n; k++) emits |= max3(m->medium[k]->emission) > 0;
    if (emits && m->homogeneous) {
        for (k = 0; k < m->n; k++) f->d[k] = 1;  /* a constant density is 1 (density_at) */
        f->e_span = emission_at(m, f->d);
        f->t_from = m->a;
        f->t_end = m->end;
        return 0;
    }
    return emits ? PATH_EMISSION_COLLISIONS / (m->end - m->a) : 0;
}

/* A tentative collision of a free flight under sigma_bar: the emission
   e(x) / sigma_bar, times beta, counted whatever the collision turns out
   to be (in expectation integral T(0, t) e(t) dt along the flight), or in
   a constant span its track up to here (flight_enter_span), then delta
   tracking's decision; a null collision goes on (returns 1). */
static int flight_collide(void *est, const march *m, double t, const majorant *maj)
{
    flight *f = est;
    vr_vec3 sigma_t = extinction_at(m, ray_at(m->r, t), f->d);
    check_majorant(f->ctx, m, f->d, maj);
    f->ctx->stats.flight_collisions++;
    (*f->collisions)++;
    if (m->homogeneous)
        flight_track_emission(f, t);
    else
        *f->L_e = add(*f->L_e, mul(*f->beta, scale(emission_at(m, f->d), 1 / maj->sigma_bar)));
    f->event = collision_event(m, f->d, sigma_t, maj->sigma_bar, f->beta, rng_uniform(f->rnd));
    if (f->event == COLLISION_NULL) {
        f->ctx->stats.null_collisions++;
        return 1;
    }
    f->t_hit = t;
    if (f->event >= 0) f->g = m->medium[f->event]->g;
    return 0;
}

/* A free flight along r from 0 to t_max (a surface, or infinity) by delta
   tracking (Woodcock et al. 1965; docs/theory.md, "Delta tracking"): the
   tentative collisions of track() (>>majorant), decided by
   collision_event (flight_collide). The first real collision is
   distributed as sigma_t(t) T(0, t), as if sampled from the transmittance
   itself. The emission on the way goes to *L_e, times beta. Returns how
   the flight ended; a collision's ray parameter goes to *t_hit and a
   scattering medium's g to *g; *collisions counts the tentative ones. */
static int free_flight(render_context *ctx, ray r, double t_max, vr_vec3 *beta, vr_vec3 *L_e,
                       rng *rnd, double *t_hit, double *g, long *collisions)
{
    flight f;
    tracker tr;
    f.ctx = ctx;
    f.rnd = rnd;
    f.beta = beta;
    f.L_e = L_e;
    f.collisions = collisions;
    f.event = COLLISION_NULL;
    f.t_hit = f.g = 0;
    f.e_span = v3s(0);
    f.t_from = f.t_end = 0;
    tr.collide = flight_collide;
    tr.whole = NULL;
    tr.enter_span = flight_enter_span;
    tr.est = &f;
    if (track(ctx, r, 0, t_max, rnd, &tr)) {
        flight_track_emission(&f, f.t_end);  /* the rest of the last constant span */
        return FLIGHT_LEAVES;
    }
    *t_hit = f.t_hit;
    if (f.event == COLLISION_ABSORBED) return FLIGHT_ABSORBED;
    *g = f.g;
    return FLIGHT_SCATTERS;
}

/* One path from the camera along r (docs/theory.md, "12. Multiple
   scattering"): with beta the path throughput (1 at the camera),
     L = sum over flights of beta e(x) / sigma_bar at each tentative collision
         (in constant spans, beta e along the track: flight_enter_span)
       + sum over scattering vertices of beta L_direct (next-event estimation)
       + beta background, where the path leaves the scene,
   for up to max_depth scattering vertices, medium or surface. max_depth
   bounds the interactions of light on its way from its source to the
   camera: each vertex is one, and so is the point of a medium that emits
   it (pbrt-v4 gates medium emission by depth < maxDepth). So after the
   last vertex the path flies once more for the background alone, and the
   emission of that flight, light that would scatter max_depth times after
   being emitted, is not counted; at max_depth 1 the path holds what the
   march holds, but for the background that it also scatters. Escaped
   rays see the background, so here it also lights the scene: a uniform
   environment (the march lights with the point lights alone). Returns L;
   *t receives its terms as ray_terms: emission and background seen before
   any scattering; scattering or surface, all that scattered first in a
   medium or on a surface; T_camera, the throughput with which the camera
   ray left or reached a surface (delta tracking's estimate of its
   transmittance, 0 after a collision); tau 0; steps, the path's tentative
   collisions. */
static vr_vec3 path_terms(render_context *ctx, ray r, ray_terms *t)
{
    const vr_scene *s = ctx->scene;
    rng *rnd = ctx->rnd;
    vr_vec3 beta = v3s(1), *after_first = NULL;  /* the term that the light after the first vertex goes to */
    roulette rr = roulette_of(rnd, 1);
    long collisions = 0;
    int depth = 0;  /* scattering vertices so far */
    t->surface = t->background = t->emission = t->scattering = t->tau = t->T_camera = v3s(0);
    for (;;) {
        hit h = {0};  /* set on a hit; zeroed so no compiler thinks it is read unset */
        int on_surface = nearest_surface(s, r, hit_epsilon(r.origin), INFINITY, &h), end;
        vr_vec3 L_e = v3s(0), w_camera = scale(r.dir, -1), x;
        double t_hit = 0, g = 0;
        end = free_flight(ctx, r, on_surface ? h.t : INFINITY, &beta, &L_e, rnd, &t_hit, &g, &collisions);
        if (depth == s->integrator.max_depth) L_e = v3s(0);  /* no interaction left for an emitting point */
        if (depth == 0) {
            t->emission = L_e;
            if (end == FLIGHT_LEAVES) t->T_camera = beta;
        } else {
            *after_first = add(*after_first, L_e);
        }
        if (end == FLIGHT_ABSORBED) break;
        if (end == FLIGHT_LEAVES && !on_surface) {
            vr_vec3 *into = depth == 0 ? &t->background : after_first;
            *into = add(*into, mul(beta, s->background));
            break;
        }
        if (depth == s->integrator.max_depth) break;  /* no more scattering events */
        depth++;
        ctx->stats.path_vertices++;
        roulette_weight(ctx, min2(1, max3(beta)));  /* what a shadow ray's light counts for */
        if (end == FLIGHT_SCATTERS) {
            if (!after_first) after_first = &t->scattering;
            x = ray_at(r, t_hit);
            *after_first = add(*after_first, mul(beta, light_at_medium(ctx, x, w_camera, g)));
            r.dir = hg_sample(g, w_camera, rng_uniform(rnd), rng_uniform(rnd));
            beta = scale(beta, hg_eval(g, w_camera, r.dir) / hg_pdf(g, w_camera, r.dir));  /* f_p / pdf: 1 exactly */
        } else {
            vr_vec3 albedo = s->materials[s->objects[h.object].material].albedo;
            if (!after_first) after_first = &t->surface;
            x = h.point;
            *after_first = add(*after_first, mul(beta, shade_surface(ctx, &h)));  /* as the march shades it */
            r.dir = cosine_sample(h.normal, rng_uniform(rnd), rng_uniform(rnd));
            beta = mul(beta, albedo);  /* albedo / pi cos_theta / pdf */
        }
        if (!survives_roulette(&beta, &rr)) break;
        r.origin = x;
    }
    t->steps = (double)collisions;
    return add(add(t->surface, t->background), add(t->emission, t->scattering));
}

/* ######################################################################
   Part III: the framework. Errors, the render loop, the scene parser,
   image and grid files, and the command line.
   ###################################################################### */

/* ======================================================================
   >>errors  Messages and allocations: every call that fails fills
   the caller's vr_error through these.
   ====================================================================== */

#if defined(__GNUC__)
#define VR_PRINTF(fmt, args) __attribute__((format(printf, fmt, args)))
#else
#define VR_PRINTF(fmt, args)
#endif

/* The value of macro x as a string literal, for a limit in constant text. */
#define STRINGIFY(x) #x
#define STRING_OF(x) STRINGIFY(x)

/* Errors: every call that fails fills the caller's vr_error through these;
   and allocations, which the tests can make fail. */

/* Bytes of one piece of quoted input in a message, "..." and NUL included:
   a whole name (VR_MAX_NAME characters) fits, and two quotes leave room in
   vr_error's message for the rest, the hint that says how to fix it. */
#define QUOTE_SIZE 96

/* Bytes a message shows for input byte c: itself, or 4 for \xNN. */
static size_t shown_width(unsigned char c) { return c >= 0x20 && c <= 0x7e ? 1 : 4; }

/* Input text as a message shows it: printable ASCII (0x20..0x7e) as it is,
   any other byte as \xNN, so that a scene or an argument of binary garbage
   cannot send control bytes or terminal escape sequences to the terminal
   that shows the message. The result fits in size (>= 4) bytes: text that
   does not fit is cut and ends in "...", so that a long token cannot crowd
   the rest out of the message. Writes to buf and returns it. */
static const char *printable(const char *text, char *buf, size_t size)
{
    static const char hex[] = "0123456789abcdef";
    const unsigned char *c;
    size_t n = 0, shown = 0, room;
    for (c = (const unsigned char *)text; *c; c++) shown += shown_width(*c);
    room = shown < size ? size - 1 : size - 4;  /* cut: room for "..." */
    for (c = (const unsigned char *)text; *c && n + shown_width(*c) <= room; c++) {
        if (shown_width(*c) == 1) {
            buf[n++] = (char)*c;
        } else {
            buf[n++] = '\\';
            buf[n++] = 'x';
            buf[n++] = hex[*c >> 4];
            buf[n++] = hex[*c & 15];
        }
    }
    if (*c) {
        memcpy(buf + n, "...", 3);
        n += 3;
    }
    buf[n] = '\0';
    return buf;
}

/* Fills err (NULL: nothing to fill); the file name is shown printable. The
   callers quote input text through printable(), so all of it is. */
static void set_error(vr_error *err, const char *file, int line, const char *fmt, va_list ap)
{
    if (!err) return;
    printable(file ? file : "", err->file, sizeof err->file);
    err->line = line;
    vsnprintf(err->message, sizeof err->message, fmt, ap);
}

/* An error about a whole file, or about no file (file NULL), with no line:
   fills err, returns status. */
static vr_status file_error(vr_status status, vr_error *err, const char *file, const char *fmt, ...)
    VR_PRINTF(4, 5);
static vr_status file_error(vr_status status, vr_error *err, const char *file, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    set_error(err, file, 0, fmt, ap);
    va_end(ap);
    return status;
}

/* Every allocation of this file goes through alloc() or alloc_zeroed():
   malloc and calloc, unless built with VR_TEST_ALLOC (tests/test_volren.c
   defines it). Then, while alloc_countdown > 0, the allocation that counts
   it down to 0 fails as malloc would, so that the suite can reach every
   VR_ERR_NOMEM path. (volren allocates outside its parallel loops only.) */
#ifdef VR_TEST_ALLOC
static long alloc_countdown;  /* 0: none fails; n: the n-th allocation from now fails */
static int alloc_fails(void)
{
    if (alloc_countdown <= 0 || --alloc_countdown > 0) return 0;
    errno = ENOMEM;
    return 1;
}
#else
#define alloc_fails() 0
#endif
static void *alloc(size_t size) { return alloc_fails() ? NULL : malloc(size); }
static void *alloc_zeroed(size_t n, size_t size) { return alloc_fails() ? NULL : calloc(n, size); }

/* ======================================================================
   >>camera  Pixels to camera rays: a pinhole camera.
   ====================================================================== */

typedef struct {
    vr_vec3 eye, forward, right, up;  /* orthonormal frame; right-handed */
    double  tan_half;                 /* tan(fov / 2) */
    double  aspect;                   /* width / height */
    int     width, height;            /* pixels */
} camera_frame;

/* right = normalize(cross(forward, up)), up' = cross(right, forward). */
static camera_frame camera_frame_of(const vr_scene *s)
{
    camera_frame c;
    c.eye = s->camera.eye;
    c.forward = normalize(sub(s->camera.target, s->camera.eye));
    c.right = normalize(cross(c.forward, s->camera.up));
    c.up = cross(c.right, c.forward);
    c.tan_half = tan(0.5 * s->camera.fov * PI / 180.0);
    c.width = s->width;
    c.height = s->height;
    c.aspect = (double)s->width / s->height;
    return c;
}

/* The ray through image position (px, py), pixel (0, 0) top-left:
     dir = forward + (2 px / W - 1) tan(fov/2) (W/H) right + (1 - 2 py / H) tan(fov/2) up' */
static ray camera_ray(const camera_frame *c, double px, double py)
{
    ray r;
    double sx = (2 * px / c->width - 1) * c->tan_half * c->aspect;
    double sy = (1 - 2 * py / c->height) * c->tan_half;
    r.origin = c->eye;
    r.dir = normalize(add(c->forward, add(scale(c->right, sx), scale(c->up, sy))));
    return r;
}

/* ======================================================================
   >>render  The parallel render loop: each thread owns a
   render_context, rows are handed out one at a time.
   ====================================================================== */

/* The mean of spp samples at jittered positions inside pixel (x, y): a box
   filter. aov (NULL, or VR_AOV_CHANNELS floats) receives the mean of each term. */
static vr_vec3 render_pixel(render_context *ctx, const camera_frame *c, int x, int y,
                            int spp, uint64_t seed, float *aov)
{
    vr_vec3 (*radiance_of)(render_context *, ray, ray_terms *) =
        ctx->scene->integrator.path ? path_terms : radiance_terms;  /* >>path, or the lecture's integrator */
    rng rnd = rng_for_pixel(seed, (uint64_t)y * (uint64_t)c->width + (uint64_t)x);
    vr_vec3 sum = v3s(0), layer[6];
    double steps = 0;
    int i, k;
    for (k = 0; k < 6; k++) layer[k] = v3s(0);
    ctx->rnd = &rnd;
    for (i = 0; i < spp; i++) {
        double u = rng_uniform(&rnd), v = rng_uniform(&rnd);
        ray_terms t;
        roulette_weight(ctx, 1);  /* a camera ray's light counts fully */
        sum = add(sum, radiance_of(ctx, camera_ray(c, x + u, y + v), &t));
        layer[0] = add(layer[0], t.surface);
        layer[1] = add(layer[1], t.background);
        layer[2] = add(layer[2], t.emission);
        layer[3] = add(layer[3], t.scattering);
        layer[4] = add(layer[4], t.T_camera);
        layer[5] = add(layer[5], t.tau);
        steps += t.steps;
        ctx->stats.camera_steps += (uint64_t)t.steps;  /* a march's steps, a path's tentative collisions */
    }
    for (k = 0; aov && k < 6; k++) {
        aov[3 * k] = (float)(layer[k].x / spp);
        aov[3 * k + 1] = (float)(layer[k].y / spp);
        aov[3 * k + 2] = (float)(layer[k].z / spp);
    }
    if (aov) aov[18] = (float)(steps / spp);
    return scale(sum, 1.0 / spp);
}

/* Adds the work counters of part to total: the one place a render's
   statistics are summed, over its threads (vr_render) and over the
   renders of vr_render_runs. */
static void stats_add(vr_stats *total, const vr_stats *part)
{
    int k;
    total->samples += part->samples;
    total->camera_steps += part->camera_steps;
    total->shadow_rays += part->shadow_rays;
    total->shadow_steps += part->shadow_steps;
    total->density_lookups += part->density_lookups;
    total->path_vertices += part->path_vertices;
    total->flight_collisions += part->flight_collisions;
    total->null_collisions += part->null_collisions;
    for (k = 0; k < VR_MAX_NAMED; k++) total->majorant_exceeded[k] += part->majorant_exceeded[k];
}

vr_status vr_render(const vr_scene *s, const vr_options *opt, float *rgb, vr_error *err)
{
    vr_options defaults;
    vr_stats total;
    camera_frame cam;
    struct vr_cache *cache = NULL;  /* the light cache, when the scene asks for one */
    int spp, threads = 1, rows_done = 0;
    memset(&defaults, 0, sizeof defaults);
    memset(&total, 0, sizeof total);
    if (!opt) opt = &defaults;
    spp = opt->spp > 0 ? opt->spp : s->spp;
    if (spp < 1 || spp > VR_MAX_SPP)
        return file_error(VR_ERR_USAGE, err, NULL, "spp %d is out of range: 1..%d samples per pixel", spp, VR_MAX_SPP);
#ifdef _OPENMP
    threads = opt->threads > 0 ? opt->threads : omp_get_max_threads();
#endif
    if (s->march.light_cache > 0 && s->n_lights > 0 && !s->integrator.path && !(cache = cache_build(s, threads)))
        return file_error(VR_ERR_NOMEM, err, NULL, "no memory for the light cache (%d nodes per axis, "
                          "for each medium object and light); try a smaller 'march light_cache'",
                          s->march.light_cache);
    cam = camera_frame_of(s);
#pragma omp parallel num_threads(threads)
    {
        struct noise_memos memo;
        render_context ctx;
        int y;
        ctx = context_of(s, cache, &memo);
#pragma omp for schedule(dynamic, 1)
        for (y = 0; y < s->height; y++) {
            int x;
            if (opt->cancel && *opt->cancel) continue;
            for (x = 0; x < s->width && !(opt->cancel && *opt->cancel); x++) {
                size_t pixel = (size_t)y * (size_t)s->width + (size_t)x;
                vr_vec3 L = render_pixel(&ctx, &cam, x, y, spp, opt->seed,
                                         opt->aov ? opt->aov + VR_AOV_CHANNELS * pixel : NULL);
                float *px = rgb + 3 * pixel;
                px[0] = (float)L.x;
                px[1] = (float)L.y;
                px[2] = (float)L.z;
                ctx.stats.samples += (uint64_t)spp;
            }
#pragma omp critical(vr_progress)
            {
                rows_done++;
                if (opt->progress) opt->progress(opt->progress_user, rows_done, s->height);
            }
        }
#pragma omp critical(vr_stats)
        stats_add(&total, &ctx.stats);
    }
    if (opt->stats) *opt->stats = total;
    cache_free(cache, s->n_objects);
    if (opt->cancel && *opt->cancel)
        return file_error(VR_ERR_CANCEL, err, NULL, "render interrupted; the image is incomplete");
    return VR_OK;
}

/* A reference with its noise (volren --runs): runs renders with seeds
   seed, seed + 1, ..., summed per value in double by Welford's update
     mean_k = mean_{k-1} + (x_k - mean_{k-1}) / k
     M2_k   = M2_{k-1} + (x_k - mean_{k-1}) (x_k - mean_k)
   which keeps the variance accurate where it is small against the mean.
   A hand-in x is another render, so x - mean has the variance
   sigma^2 (1 + 1/runs), its own noise and the mean's, with sigma^2
   estimated by M2 / (runs - 1) (docs/testing.md, "Grading hand-ins"). */
vr_status vr_render_runs(const vr_scene *s, const vr_options *opt, int runs, float *mean, float *sd,
                         vr_error *err)
{
    size_t i, n = (size_t)s->width * (size_t)s->height * 3;
    vr_options one;
    vr_stats stats, total;
    vr_status st = VR_OK;
    double *running_mean, *m2;
    float *rgb;
    int k;
    if (runs < 2 || runs > VR_MAX_RUNS)
        return file_error(VR_ERR_USAGE, err, NULL, "%d runs is out of range: 2..%d renders", runs, VR_MAX_RUNS);
    memset(&one, 0, sizeof one);
    if (opt) one = *opt;
    one.progress = NULL;  /* the progress is over the runs, below */
    one.aov = NULL;
    one.stats = &stats;
    memset(&total, 0, sizeof total);
    running_mean = alloc_zeroed(n, sizeof *running_mean);
    m2 = alloc_zeroed(n, sizeof *m2);
    rgb = alloc(n * sizeof *rgb);
    if (!running_mean || !m2 || !rgb) {
        st = file_error(VR_ERR_NOMEM, err, NULL, "no memory for the sums of %d runs of %dx%d pixels", runs, s->width,
                        s->height);
        goto done;
    }
    for (k = 0; k < runs; k++) {
        one.seed = (opt ? opt->seed : 0) + (uint64_t)k;  /* unsigned: wraps past UINT64_MAX */
        if ((st = vr_render(s, &one, rgb, err))) goto done;
        for (i = 0; i < n; i++) {
            double x = rgb[i], delta = x - running_mean[i];
            running_mean[i] += delta / (k + 1);
            m2[i] += delta * (x - running_mean[i]);
        }
        stats_add(&total, &stats);
        if (opt && opt->progress) opt->progress(opt->progress_user, k + 1, runs);
    }
    for (i = 0; i < n; i++) {
        mean[i] = (float)running_mean[i];
        sd[i] = (float)sqrt(m2[i] / (runs - 1) * (1 + 1.0 / runs));
    }
    if (opt && opt->stats) *opt->stats = total;
done:
    free(running_mean);
    free(m2);
    free(rgb);
    return st;
}

/* ======================================================================
   >>parser  One statement a line: a keyword, maybe positional values,
   then attributes "name value..." in any order, each at most once. Every
   check happens here, so the renderer can trust the scene.
   ====================================================================== */

#define MAX_TOKENS 64  /* words on one line; the longest statement needs 28 */

typedef struct {
    const char *file;  /* for messages */
    int         line;  /* current line, 1-based */
    vr_error   *err;
} parser;

static vr_status fail(parser *p, const char *fmt, ...) VR_PRINTF(2, 3);
static vr_status fail(parser *p, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    set_error(p->err, p->file, p->line, fmt, ap);
    va_end(ap);
    return VR_ERR_SCENE;
}

/* Levenshtein distance of two short words, for "did you mean" hints. */
static int edit_distance(const char *a, const char *b)
{
    int row[VR_MAX_NAME + 2], i, j, la = (int)strlen(a), lb = (int)strlen(b);
    if (la > VR_MAX_NAME || lb > VR_MAX_NAME) return 99;
    for (j = 0; j <= lb; j++) row[j] = j;
    for (i = 1; i <= la; i++) {
        int diag = row[0];
        row[0] = i;
        for (j = 1; j <= lb; j++) {
            int up = row[j], best = diag + (a[i - 1] != b[j - 1]);
            if (up + 1 < best) best = up + 1;
            if (row[j - 1] + 1 < best) best = row[j - 1] + 1;
            diag = up;
            row[j] = best;
        }
    }
    return row[lb];
}

/* " (did you mean 'x'?)" for the closest of n words within 2 edits, else "". */
static const char *suggest(const char *word, const char *const *words, int n, char *buf, size_t size)
{
    int i, best = 3;
    buf[0] = '\0';
    for (i = 0; i < n; i++) {
        int dist = edit_distance(word, words[i]);
        if (dist < best) {
            best = dist;
            snprintf(buf, size, " (did you mean '%s'?)", words[i]);
        }
    }
    return buf;
}

/* A decimal number filling the whole token: NUMBER_OK, NOT_A_NUMBER, or
   TOO_LARGE beyond +-VR_MAX_MAGNITUDE (that keeps every distance, square
   and sum of the renderer finite). */
enum { NUMBER_OK, NOT_A_NUMBER, TOO_LARGE };

static int parse_number(const char *tok, double *out)
{
    char *end;
    double value;
    errno = 0;
    value = strtod(tok, &end);
    if (end == tok || *end != '\0' || isnan(value) || (isinf(value) && errno != ERANGE) ||
        strpbrk(tok, "xX"))
        return NOT_A_NUMBER;  /* also "nan", "inf" and strtod's hexadecimal "0x1p3" */
    if (!(fabs(value) <= VR_MAX_MAGNITUDE)) return TOO_LARGE;  /* also 1e999, which overflows */
    *out = value;
    return NUMBER_OK;
}

/* The message for a token parse_number refused. */
static const char *number_problem(int code)
{
    return code == TOO_LARGE ? "is too large (scene numbers lie within +-" STRING_OF(VR_MAX_MAGNITUDE) ")"
                             : "is not a finite number";
}

typedef enum { NUMBERS, INTEGER, WORD } value_kind;

typedef struct {
    const char *name;
    value_kind  kind;
    int         count;  /* values after the name: 1 or 3 */
    const char *hint;   /* what the values mean, for messages */
} attr_spec;

typedef struct {
    int         seen;
    double      num[3];
    const char *word;
    const char *file;  /* "density grid FILE": the word after "grid" */
} attr_value;

/* A token that is a word (an attribute name, say), not a number; strtod's
   special numbers ("nan", "Inf", "infinity") are numbers here, so they get
   the "not a finite number" message. */
static int is_word(const char *tok)
{
    char *end;
    (void)strtod(tok, &end);
    return (isalpha((unsigned char)tok[0]) || tok[0] == '_') && end == tok;
}

/* The index of the attribute named word in spec, or -1. */
static int attr_index(const attr_spec *spec, int nspec, const char *word)
{
    int k;
    for (k = 0; k < nspec; k++)
        if (strcmp(word, spec[k].name) == 0) return k;
    return -1;
}

/* Reads "name value..." pairs from tok[first..ntok) against the specs of
   statement stmt. On success val[i] holds what was given for spec[i]. */
static vr_status parse_attrs(parser *p, const char *stmt, char **tok, int first, int ntok,
                             const attr_spec *spec, int nspec, attr_value *val)
{
    const char *names[16];
    const attr_spec *last = NULL;  /* the attribute read before, for "extra value" */
    char hint[96], q[QUOTE_SIZE];
    int i = first, k, v, code;
    for (k = 0; k < nspec; k++) {
        names[k] = spec[k].name;
        val[k].seen = 0;
        val[k].word = val[k].file = NULL;
    }
    while (i < ntok) {
        const attr_spec *a;
        double number;
        k = attr_index(spec, nspec, tok[i]);
        a = k >= 0 ? &spec[k] : NULL;
        if (!a && last && parse_number(tok[i], &number) == NUMBER_OK)
            return fail(p, "extra value '%s': '%s' takes %s", printable(tok[i], q, sizeof q), last->name,
                        last->hint);
        if (!a) {
            char list[256] = "";
            for (k = 0; k < nspec; k++) {
                strcat(list, " ");
                strcat(list, spec[k].name);
            }
            return fail(p, "unknown attribute '%s' for '%s'%s; it takes:%s", printable(tok[i], q, sizeof q), stmt,
                        suggest(tok[i], names, nspec, hint, sizeof hint), list);
        }
        if (val[k].seen)
            return fail(p, "'%s' given twice on one line (give each attribute once)", a->name);
        val[k].seen = 1;
        last = a;
        i++;
        for (v = 0; v < a->count; v++, i++) {
            if (i >= ntok || (a->kind != WORD && v > 0 && is_word(tok[i])))
                return fail(p, "'%s' needs %s, got %d value%s", a->name, a->hint, v, v == 1 ? "" : "s");
            if (a->kind == WORD) {
                val[k].word = tok[i];
                if (strcmp(a->name, "density") == 0 && strcmp(tok[i], "grid") == 0) {  /* the one two-word value */
                    if (i + 1 >= ntok) return fail(p, "'density grid' needs a file name: 'density grid FILE.vol'");
                    if (attr_index(spec, nspec, tok[i + 1]) >= 0)  /* the next word is an attribute, not a file */
                        return fail(p, "'density grid' needs a file name before '%s': 'density grid FILE.vol' "
                                       "(a file of that name: ./%s)", tok[i + 1], tok[i + 1]);
                    val[k].file = tok[++i];
                }
            } else if ((code = parse_number(tok[i], &val[k].num[v])) != NUMBER_OK) {
                return fail(p, "'%s' needs %s: '%s' %s", a->name, a->hint, printable(tok[i], q, sizeof q),
                            number_problem(code));
            } else if (a->kind == INTEGER && val[k].num[v] != floor(val[k].num[v])) {
                return fail(p, "'%s' needs %s: '%s' is not a whole number", a->name, a->hint,
                            printable(tok[i], q, sizeof q));
            }
        }
    }
    return VR_OK;
}

/* Positional numbers right after the keyword: "image W H", "spp N". */
static vr_status parse_positional(parser *p, char **tok, int ntok, int count, int integer,
                                  const char *usage, double *out)
{
    char q[QUOTE_SIZE];
    int v, code;
    if (ntok - 1 != count)
        return fail(p, "'%s' takes %d value%s: %s", tok[0], count, count == 1 ? "" : "s", usage);
    for (v = 0; v < count; v++) {
        if ((code = parse_number(tok[1 + v], &out[v])) != NUMBER_OK)
            return fail(p, "'%s' %s (%s)", printable(tok[1 + v], q, sizeof q), number_problem(code), usage);
        if (integer && out[v] != floor(out[v]))
            return fail(p, "'%s' is not a whole number (%s)", printable(tok[1 + v], q, sizeof q), usage);
    }
    return VR_OK;
}

static vr_vec3 vec_of(const attr_value *v) { return v3(v->num[0], v->num[1], v->num[2]); }
static int negative(vr_vec3 v) { return v.x < 0 || v.y < 0 || v.z < 0; }

static vr_status valid_name(parser *p, const char *stmt, const char *name)
{
    size_t i, n = strlen(name);
    char q[QUOTE_SIZE], bad[2], shown[8];
    if (n == 0 || n > VR_MAX_NAME || !(isalpha((unsigned char)name[0]) || name[0] == '_'))
        return fail(p, "'%s' needs a name first: a letter or '_', then letters, digits, '_' or '-' "
                       "(at most %d characters)", stmt, VR_MAX_NAME);
    for (i = 1; i < n; i++)
        if (!(isalnum((unsigned char)name[i]) || name[i] == '_' || name[i] == '-')) {
            bad[0] = name[i];
            bad[1] = '\0';
            return fail(p, "name '%s' has the character '%s'; use letters, digits, '_' or '-'",
                        printable(name, q, sizeof q), printable(bad, shown, sizeof shown));
        }
    return VR_OK;
}

/* Index of a material (media = 0) or medium (media = 1) named name, or -1. */
static int find_named(const vr_scene *s, int media, const char *name)
{
    int i, n = media ? s->n_media : s->n_materials;
    for (i = 0; i < n; i++)
        if (strcmp(media ? s->media[i].name : s->materials[i].name, name) == 0) return i;
    return -1;
}

static const attr_spec camera_spec[] = {
    {"eye", NUMBERS, 3, "X Y Z"}, {"target", NUMBERS, 3, "X Y Z"},
    {"up", NUMBERS, 3, "X Y Z"}, {"fov", NUMBERS, 1, "an angle in degrees"}};
static const attr_spec march_spec[] = {
    {"step", NUMBERS, 1, "a length"}, {"shadow_step", NUMBERS, 1, "a length"},
    {"jitter", WORD, 1, "on or off"}, {"light_cache", INTEGER, 1, "nodes per axis (0 = off)"},
    {"transmittance", WORD, 1, "quadrature or ratio"}};
static const attr_spec light_spec[] = {
    {"position", NUMBERS, 3, "X Y Z"}, {"intensity", NUMBERS, 3, "R G B"}};
static const attr_spec material_spec[] = {{"diffuse", NUMBERS, 3, "R G B"}};
enum { M_SIGMA_A, M_SIGMA_S, M_EMISSION, M_G, M_DENSITY, M_SCALE, M_OCTAVES, M_SEED, M_AMPLITUDE, M_FADE };
static const attr_spec medium_spec[] = {
    {"sigma_a", NUMBERS, 3, "R G B"}, {"sigma_s", NUMBERS, 3, "R G B"},
    {"emission", NUMBERS, 3, "R G B"}, {"g", NUMBERS, 1, "a number in (-1, 1)"},
    {"density", WORD, 1, "constant, puff, noise, plume or grid FILE"}, {"scale", NUMBERS, 1, "a number"},
    {"octaves", INTEGER, 1, "a whole number"}, {"seed", INTEGER, 1, "a whole number"},
    {"amplitude", NUMBERS, 1, "a number"}, {"fade", WORD, 1, "on or off"}};
static const attr_spec sphere_spec[] = {
    {"center", NUMBERS, 3, "X Y Z"}, {"radius", NUMBERS, 1, "a length"},
    {"material", WORD, 1, "a material's name"}, {"medium", WORD, 1, "a medium's name"}};
static const attr_spec box_spec[] = {
    {"min", NUMBERS, 3, "X Y Z"}, {"max", NUMBERS, 3, "X Y Z"},
    {"material", WORD, 1, "a material's name"}, {"medium", WORD, 1, "a medium's name"}};

#define COUNT(a) ((int)(sizeof(a) / sizeof((a)[0])))

static vr_status on_off(parser *p, const char *attr, const char *word, int *out)
{
    char q[QUOTE_SIZE];
    if (strcmp(word, "on") == 0) { *out = 1; return VR_OK; }
    if (strcmp(word, "off") == 0) { *out = 0; return VR_OK; }
    return fail(p, "'%s' is 'on' or 'off', not '%s'", attr, printable(word, q, sizeof q));
}

static vr_status parse_camera(parser *p, vr_scene *s, char **tok, int ntok)
{
    attr_value v[4];
    vr_camera cam;
    vr_status st = parse_attrs(p, "camera", tok, 1, ntok, camera_spec, COUNT(camera_spec), v);
    if (st) return st;
    if (!v[0].seen || !v[1].seen)
        return fail(p, "'camera' needs 'eye X Y Z' and 'target X Y Z'");
    cam.eye = vec_of(&v[0]);
    cam.target = vec_of(&v[1]);
    cam.up = v[2].seen ? vec_of(&v[2]) : v3(0, VR_DEFAULT_UP_Y, 0);
    cam.fov = v[3].seen ? v[3].num[0] : VR_DEFAULT_FOV;
    if (!(length(sub(cam.target, cam.eye)) > 0))
        return fail(p, "camera 'eye' and 'target' are the same point; the camera must look somewhere");
    if (!(length(cam.up) > 0) ||
        !(length(cross(normalize(sub(cam.target, cam.eye)), normalize(cam.up))) > PARALLEL_EPSILON))
        return fail(p, "camera 'up' is zero or parallel to the view direction; try 'up 0 1 0' or 'up 0 0 1'");
    if (!(cam.fov > 0 && cam.fov < 180))
        return fail(p, "camera 'fov' is %g degrees; it must be between 0 and 180 (exclusive)", cam.fov);
    s->camera = cam;
    return VR_OK;
}

static vr_status parse_march(parser *p, vr_scene *s, char **tok, int ntok)
{
    attr_value v[COUNT(march_spec)];
    char q[QUOTE_SIZE];
    vr_status st = parse_attrs(p, "march", tok, 1, ntok, march_spec, COUNT(march_spec), v);
    if (st) return st;
    if (v[3].seen && !(v[3].num[0] == 0 || (v[3].num[0] >= 2 && v[3].num[0] <= VR_MAX_CACHE_RES)))
        return fail(p, "march 'light_cache' is 0 (off) or from 2 to %d nodes per axis", VR_MAX_CACHE_RES);
    if (v[3].seen) s->march.light_cache = (int)v[3].num[0];
    if (v[0].seen) s->march.step = v[0].num[0];
    if (v[1].seen) s->march.shadow_step = v[1].num[0];
    if (v[2].seen && (st = on_off(p, "jitter", v[2].word, &s->march.jitter))) return st;
    if (v[4].seen) {
        if (strcmp(v[4].word, "ratio") == 0) s->march.ratio = 1;
        else if (strcmp(v[4].word, "quadrature") == 0) s->march.ratio = 0;
        else return fail(p, "march 'transmittance' is 'quadrature' or 'ratio', not '%s'",
                         printable(v[4].word, q, sizeof q));
    }
    if (!(s->march.step > 0) || !(s->march.shadow_step > 0))
        return fail(p, "march 'step' and 'shadow_step' must be greater than 0 (defaults %g and %g)",
                    VR_DEFAULT_STEP, VR_DEFAULT_SHADOW_STEP);
    return VR_OK;
}

static const attr_spec integrator_spec[] = {{"max_depth", INTEGER, 1, "a whole number of scattering events"}};

/* "integrator march" or "integrator path [max_depth N]". */
static vr_status parse_integrator(parser *p, vr_scene *s, char **tok, int ntok)
{
    static const char *const kinds[] = {"march", "path"};
    attr_value v[COUNT(integrator_spec)];
    char hint[96], q[QUOTE_SIZE];
    vr_status st;
    if (ntok < 2)
        return fail(p, "'integrator' needs a kind: 'integrator march' (single scattering, the default) "
                       "or 'integrator path [max_depth N]' (multiple scattering)");
    if (strcmp(tok[1], "march") != 0 && strcmp(tok[1], "path") != 0)
        return fail(p, "unknown integrator '%s'%s; use 'march' (single scattering, the default) or "
                       "'path [max_depth N]' (multiple scattering)",
                    printable(tok[1], q, sizeof q), suggest(tok[1], kinds, COUNT(kinds), hint, sizeof hint));
    if ((st = parse_attrs(p, tok[1][0] == 'p' ? "integrator path" : "integrator march", tok, 2, ntok,
                          integrator_spec, COUNT(integrator_spec), v)))
        return st;
    s->integrator.path = tok[1][0] == 'p';
    if (v[0].seen && !s->integrator.path)
        return fail(p, "'max_depth' belongs to 'integrator path'; the march scatters once");
    if (v[0].seen && !(v[0].num[0] >= 0 && v[0].num[0] <= VR_MAX_DEPTH))
        return fail(p, "integrator 'max_depth' must be from 0 to %d scattering events", VR_MAX_DEPTH);
    if (v[0].seen) s->integrator.max_depth = (int)v[0].num[0];  /* in range: the cast is exact */
    return VR_OK;
}

static vr_status parse_light(parser *p, vr_scene *s, char **tok, int ntok)
{
    attr_value v[2];
    vr_light *light;
    vr_status st;
    if (ntok < 2 || strcmp(tok[1], "point") != 0)
        return fail(p, "lights are written 'light point position X Y Z intensity R G B'%s",
                    ntok >= 2 ? " (volren has point lights only)" : "");
    if ((st = parse_attrs(p, "light point", tok, 2, ntok, light_spec, COUNT(light_spec), v))) return st;
    if (!v[0].seen || !v[1].seen)
        return fail(p, "'light point' needs 'position X Y Z' and 'intensity R G B'");
    if (negative(vec_of(&v[1])))
        return fail(p, "light 'intensity' must not be negative");
    if (s->n_lights == VR_MAX_LIGHTS)
        return fail(p, "too many lights (at most %d)", VR_MAX_LIGHTS);
    light = &s->lights[s->n_lights++];
    light->position = vec_of(&v[0]);
    light->intensity = vec_of(&v[1]);
    return VR_OK;
}

/* "material NAME ..." and "medium NAME ...": checks the name and returns
   its slot through *index. */
static vr_status new_named(parser *p, vr_scene *s, char **tok, int ntok, int media, int *index)
{
    vr_status st;
    int n = media ? s->n_media : s->n_materials;
    if (ntok < 2) return fail(p, "'%s' needs a name: '%s NAME ...'", tok[0], tok[0]);
    if ((st = valid_name(p, tok[0], tok[1]))) return st;
    if (find_named(s, media, tok[1]) >= 0)
        return fail(p, "%s '%s' is defined twice; give each a name of its own", tok[0], tok[1]);
    if (n == VR_MAX_NAMED) return fail(p, "too many %s (at most %d)", media ? "media" : "materials", VR_MAX_NAMED);
    *index = n;
    return VR_OK;
}

static vr_status parse_material(parser *p, vr_scene *s, char **tok, int ntok)
{
    attr_value v[1];
    vr_vec3 albedo;
    int index;
    vr_status st;
    if ((st = new_named(p, s, tok, ntok, 0, &index))) return st;
    if ((st = parse_attrs(p, "material", tok, 2, ntok, material_spec, 1, v))) return st;
    if (!v[0].seen) return fail(p, "material '%s' needs 'diffuse R G B' (the albedo, each in [0, 1])", tok[1]);
    albedo = vec_of(&v[0]);
    if (negative(albedo) || max3(albedo) > 1)
        return fail(p, "'diffuse' values must lie in [0, 1]: a surface cannot reflect more light than it gets");
    snprintf(s->materials[index].name, sizeof s->materials[index].name, "%s", tok[1]);
    s->materials[index].albedo = albedo;
    s->n_materials++;
    return VR_OK;
}

/* Reads "density grid FILE" for the medium on this line; a relative FILE
   is found next to the scene file. */
static vr_status load_grid(parser *p, const char *file, vr_density *d)
{
    char path[4096], q[QUOTE_SIZE];
    const char *slash = strrchr(p->file, '/');
    vr_error err;
    vr_status st;
    if (file[0] == '/' || !slash) snprintf(path, sizeof path, "%s", file);
    else snprintf(path, sizeof path, "%.*s/%s", (int)(slash - p->file), p->file, file);
    st = vr_grid_read(path, d->grid_size, &d->grid, &err);
    if (!st) return VR_OK;
    fail(p, "grid %s: %s%s", printable(path, q, sizeof q), err.message,
         st == VR_ERR_IO ? " (the example grids are made by 'make scenes')" : "");
    return st == VR_ERR_NOMEM ? st : VR_ERR_SCENE;  /* a missing or bad grid file is a scene error */
}

static vr_status parse_medium(parser *p, vr_scene *s, char **tok, int ntok)
{
    attr_value v[COUNT(medium_spec)];
    vr_medium m;
    vr_density *d = &m.density;
    char q[QUOTE_SIZE];
    int index, k;
    vr_status st;
    if ((st = new_named(p, s, tok, ntok, 1, &index))) return st;
    if ((st = parse_attrs(p, "medium", tok, 2, ntok, medium_spec, COUNT(medium_spec), v))) return st;
    if (!v[M_SIGMA_A].seen || !v[M_SIGMA_S].seen)
        return fail(p, "medium '%s' needs 'sigma_a R G B' and 'sigma_s R G B' (0 0 0 is allowed)", tok[1]);
    memset(&m, 0, sizeof m);
    snprintf(m.name, sizeof m.name, "%s", tok[1]);
    m.sigma_a = vec_of(&v[M_SIGMA_A]);
    m.sigma_s = vec_of(&v[M_SIGMA_S]);
    m.emission = v[M_EMISSION].seen ? vec_of(&v[M_EMISSION]) : v3s(0);
    m.g = v[M_G].seen ? v[M_G].num[0] : VR_DEFAULT_G;
    if (negative(m.sigma_a) || negative(m.sigma_s) || negative(m.emission))
        return fail(p, "medium '%s': sigma_a, sigma_s and emission must not be negative", m.name);
    if (!(fabs(m.g) < 1))
        return fail(p, "medium '%s': g = %g, but Henyey-Greenstein needs -1 < g < 1", m.name, m.g);
    d->kind = VR_DENSITY_CONSTANT;
    d->scale = VR_DEFAULT_SCALE;
    d->octaves = VR_DEFAULT_OCTAVES;
    d->amplitude = VR_DEFAULT_AMPLITUDE;
    d->seed = VR_DEFAULT_SEED;
    if (v[M_DENSITY].seen) {
        const char *kind = v[M_DENSITY].word;
        if (strcmp(kind, "noise") == 0) d->kind = VR_DENSITY_NOISE;
        else if (strcmp(kind, "puff") == 0) d->kind = VR_DENSITY_PUFF;
        else if (strcmp(kind, "grid") == 0) d->kind = VR_DENSITY_GRID;
        else if (strcmp(kind, "plume") == 0) d->kind = VR_DENSITY_PLUME;
        else if (strcmp(kind, "constant") != 0)
            return fail(p, "unknown density '%s'; use constant, puff, noise, plume or grid FILE",
                        printable(kind, q, sizeof q));
    }
    for (k = M_SCALE; k <= M_FADE; k++)  /* noise takes them all, plume all but fade, grid a scale */
        if (v[k].seen && d->kind != VR_DENSITY_NOISE && !(d->kind == VR_DENSITY_PLUME && k != M_FADE) &&
            !(k == M_SCALE && d->kind == VR_DENSITY_GRID))
            return fail(p, "'%s' belongs to 'density noise'%s; add 'density noise' or remove it",
                        medium_spec[k].name, k == M_FADE ? "" : k == M_SCALE ? ", 'density plume' or 'density grid'"
                                                                           : " or 'density plume'");
    if (v[M_SCALE].seen) d->scale = v[M_SCALE].num[0];
    if (v[M_OCTAVES].seen && !(v[M_OCTAVES].num[0] >= 1 && v[M_OCTAVES].num[0] <= VR_MAX_OCTAVES))
        return fail(p, "%s 'octaves' must be from 1 to %d", v[M_DENSITY].word, VR_MAX_OCTAVES);
    if (v[M_OCTAVES].seen) d->octaves = (int)v[M_OCTAVES].num[0];  /* in range: the cast is exact */
    if (v[M_AMPLITUDE].seen) d->amplitude = v[M_AMPLITUDE].num[0];
    if (v[M_SEED].seen) {
        if (v[M_SEED].num[0] < 0 || v[M_SEED].num[0] > UINT32_MAX)
            return fail(p, "noise 'seed' must be a whole number from 0 to %lu", (unsigned long)UINT32_MAX);
        d->seed = (uint32_t)v[M_SEED].num[0];
    }
    if (v[M_FADE].seen && (st = on_off(p, "fade", v[M_FADE].word, &d->fade))) return st;
    if ((d->kind == VR_DENSITY_NOISE || d->kind == VR_DENSITY_PLUME) && !(d->scale > 0))
        return fail(p, "%s 'scale' must be greater than 0 (cells per scene unit)", v[M_DENSITY].word);
    if (d->kind == VR_DENSITY_GRID && d->scale < 0) return fail(p, "grid 'scale' must not be negative");
    if (d->amplitude < 0) return fail(p, "noise 'amplitude' must not be negative");
    if (d->kind == VR_DENSITY_GRID && (st = load_grid(p, v[M_DENSITY].file, d))) return st;  /* last: it allocates */
    d->bound = density_bound(d);
    s->media[index] = m;
    s->n_media++;
    return VR_OK;
}

/* "sphere ..." and "box ...": the shape's own attributes, then exactly one
   of material/medium (the last two specs of each table). */
static vr_status parse_object(parser *p, vr_scene *s, char **tok, int ntok)
{
    int is_sphere = strcmp(tok[0], "sphere") == 0;
    attr_value v[4];
    vr_object o;
    vr_status st;
    char q[QUOTE_SIZE];
    memset(&o, 0, sizeof o);
    if ((st = parse_attrs(p, tok[0], tok, 1, ntok, is_sphere ? sphere_spec : box_spec, 4, v))) return st;
    if (!v[0].seen || !v[1].seen)
        return fail(p, is_sphere ? "'sphere' needs 'center X Y Z' and 'radius R'"
                                 : "'box' needs 'min X Y Z' and 'max X Y Z'");
    if (v[2].seen && v[3].seen)
        return fail(p, "a %s is opaque ('material NAME') or holds a volume ('medium NAME'), not both", tok[0]);
    if (!v[2].seen && !v[3].seen)
        return fail(p, "a %s needs 'material NAME' (opaque) or 'medium NAME' (a volume)", tok[0]);
    o.shape = is_sphere ? VR_SPHERE : VR_BOX;
    o.line = p->line;
    if (is_sphere) {
        o.center = vec_of(&v[0]);
        o.radius = v[1].num[0];
        if (o.radius < 0) return fail(p, "sphere 'radius' must not be negative");
        o.min = sub(o.center, v3s(o.radius));
        o.max = add(o.center, v3s(o.radius));
    } else {
        o.min = vec_of(&v[0]);
        o.max = vec_of(&v[1]);
        if (!(o.min.x < o.max.x && o.min.y < o.max.y && o.min.z < o.max.z))
            return fail(p, "box 'min' must be smaller than 'max' on every axis");
        o.center = scale(add(o.min, o.max), 0.5);
    }
    o.material = v[2].seen ? find_named(s, 0, v[2].word) : -1;
    o.medium = v[3].seen ? find_named(s, 1, v[3].word) : -1;
    if (v[2].seen && o.material < 0)
        return fail(p, "undefined material '%s'; define it on a line above: 'material %s diffuse R G B'",
                    printable(v[2].word, q, sizeof q), q);
    if (v[3].seen && o.medium < 0)
        return fail(p, "undefined medium '%s'; define it on a line above: 'medium %s sigma_a ... sigma_s ...'",
                    printable(v[3].word, q, sizeof q), q);
    if (s->n_objects == VR_MAX_OBJECTS) return fail(p, "too many objects (at most %d)", VR_MAX_OBJECTS);
    s->objects[s->n_objects++] = o;
    return VR_OK;
}

/* Splits a line into words in place, dropping a '#' comment. */
static int tokenize(char *line, char **tok, int max)
{
    int n = 0;
    char *c = line;
    for (;;) {
        while (*c && isspace((unsigned char)*c)) c++;
        if (!*c || *c == '#') return n;
        if (n == max) return -1;
        tok[n++] = c;
        while (*c && !isspace((unsigned char)*c) && *c != '#') c++;
        if (*c == '#') { *c = '\0'; return n; }
        if (*c) *c++ = '\0';
    }
}

static const char *const keywords[] = {"image", "spp", "camera", "background", "march",
                                       "integrator", "light", "material", "medium", "sphere", "box"};
enum { K_IMAGE, K_SPP, K_CAMERA, K_BACKGROUND, K_MARCH, K_INTEGRATOR, K_LIGHT, K_MATERIAL, K_MEDIUM, K_SPHERE, K_BOX };

static vr_status parse_statement(parser *p, vr_scene *s, char **tok, int ntok, int *first_line)
{
    double num[3];
    char hint[96], q[QUOTE_SIZE];
    int k;
    vr_status st;
    for (k = 0; k < COUNT(keywords); k++)
        if (strcmp(tok[0], keywords[k]) == 0) break;
    if (k == COUNT(keywords))
        return fail(p, "unknown keyword '%s'%s; a line starts with one of: image spp camera "
                       "background march integrator light material medium sphere box",
                    printable(tok[0], q, sizeof q), suggest(tok[0], keywords, COUNT(keywords), hint, sizeof hint));
    if (k <= K_INTEGRATOR) {  /* these describe the whole scene: once each */
        if (first_line[k]) return fail(p, "second '%s' line (the first is line %d)", tok[0], first_line[k]);
        first_line[k] = p->line;
    }
    switch (k) {
    case K_IMAGE:
        if ((st = parse_positional(p, tok, ntok, 2, 1, "image WIDTH HEIGHT", num))) return st;
        if (num[0] < 1 || num[1] < 1 || num[0] > VR_MAX_SIDE || num[1] > VR_MAX_SIDE ||
            num[0] * num[1] > (double)VR_MAX_PIXELS)
            return fail(p, "image %gx%g is out of range: each side 1..%d, at most %ld pixels in all",
                        num[0], num[1], VR_MAX_SIDE, (long)VR_MAX_PIXELS);
        s->width = (int)num[0];
        s->height = (int)num[1];
        return VR_OK;
    case K_SPP:
        if ((st = parse_positional(p, tok, ntok, 1, 1, "spp N", num))) return st;
        if (num[0] < 1 || num[0] > VR_MAX_SPP)
            return fail(p, "spp %g is out of range: 1..%d samples per pixel", num[0], VR_MAX_SPP);
        s->spp = (int)num[0];
        return VR_OK;
    case K_BACKGROUND:
        if ((st = parse_positional(p, tok, ntok, 3, 0, "background R G B", num))) return st;
        s->background = v3(num[0], num[1], num[2]);
        if (negative(s->background)) return fail(p, "'background' radiance must not be negative");
        return VR_OK;
    case K_CAMERA: return parse_camera(p, s, tok, ntok);
    case K_MARCH: return parse_march(p, s, tok, ntok);
    case K_INTEGRATOR: return parse_integrator(p, s, tok, ntok);
    case K_LIGHT: return parse_light(p, s, tok, ntok);
    case K_MATERIAL: return parse_material(p, s, tok, ntok);
    case K_MEDIUM: return parse_medium(p, s, tok, ntok);
    default: return parse_object(p, s, tok, ntok);
    }
}

/* Checks that need the whole scene: a camera exists, no ray can take more
   than VR_MAX_STEPS steps through any medium object, and no camera sample
   more than VR_MAX_SAMPLE_STEPS: a camera ray crossing every medium takes
   N = sum chord / step steps, each with a shadow ray per light that marches
   M = sum chord / shadow_step steps through the varying media, N (1 + lights M)
   in all. */
static vr_status check_scene(parser *p, const vr_scene *s, const int *first_line)
{
    double camera_steps = 0, shadow_steps = 0, sample_steps;
    int i;
    if (!first_line[K_CAMERA]) {
        p->line = 0;
        return fail(p, "no 'camera' line; add one such as 'camera eye 0 1 5 target 0 1 0 fov 40'");
    }
    for (i = 0; i < s->n_objects; i++) {
        const vr_object *o = &s->objects[i];
        double across = o->shape == VR_SPHERE ? 2 * o->radius : length(sub(o->max, o->min));  /* longest chord */
        double step = s->march.step;
        if (o->medium < 0) continue;
        /* shadow rays march only varying densities (a constant span is one step: march_span) */
        camera_steps += across / s->march.step;
        if (s->media[o->medium].density.kind != VR_DENSITY_CONSTANT) {
            /* ratio tracking: about sigma_bar L tentative collisions, like steps of 1 / sigma_bar */
            double shadow_step = !s->march.ratio ? s->march.shadow_step : 1 / medium_majorant(&s->media[o->medium]);
            if (s->march.ratio && across / shadow_step > VR_MAX_STEPS) {
                p->line = first_line[K_MARCH];
                return fail(p, "ratio tracking would take %.3g collisions through the %s on line %d "
                               "(at most %ld); for media this dense use 'transmittance quadrature'",
                            across / shadow_step, o->shape == VR_SPHERE ? "sphere" : "box", o->line, VR_MAX_STEPS);
            }
            /* the path tracer: its flights and shadow rays take as many (>>path) */
            if (s->integrator.path && across * medium_majorant(&s->media[o->medium]) > VR_MAX_STEPS) {
                p->line = first_line[K_INTEGRATOR];
                return fail(p, "path tracing would take %.3g tentative collisions through the %s on line %d "
                               "(at most %ld); for media this dense use 'integrator march'",
                            across * medium_majorant(&s->media[o->medium]), o->shape == VR_SPHERE ? "sphere" : "box",
                            o->line, VR_MAX_STEPS);
            }
            step = fmin(step, shadow_step);
            shadow_steps += across / shadow_step;
        }
        if (!(across / step > VR_MAX_STEPS)) continue;
        p->line = first_line[K_MARCH] ? first_line[K_MARCH] : o->line;
        return fail(p, "march step %g would take %.3g steps through the %s on line %d (at most %ld); "
                       "use a step of at least %.3g",
                    step, across / step, o->shape == VR_SPHERE ? "sphere" : "box", o->line,
                    VR_MAX_STEPS, across / VR_MAX_STEPS);
    }
    if (s->march.light_cache) {  /* cache grids: one per medium object and light */
        double res = s->march.light_cache, grids = 0;
        for (i = 0; i < s->n_objects; i++) grids += s->objects[i].medium >= 0;
        if (grids * s->n_lights * res * res * res > (double)VR_MAX_CACHE_NODES) {
            p->line = first_line[K_MARCH];
            return fail(p, "light_cache %d needs %.3g nodes for %g media and %d lights (at most %ld); "
                           "use fewer nodes per axis", s->march.light_cache,
                        grids * s->n_lights * res * res * res, grids, s->n_lights, VR_MAX_CACHE_NODES);
        }
        shadow_steps = 0;  /* a sample reads the grids instead of marching */
    }
    sample_steps = camera_steps * (1 + s->n_lights * shadow_steps);
    if (sample_steps > VR_MAX_SAMPLE_STEPS) {
        p->line = first_line[K_MARCH];  /* else the line of the first object with a medium */
        for (i = 0; !p->line && i < s->n_objects; i++)
            if (s->objects[i].medium >= 0) p->line = s->objects[i].line;
        return fail(p, "one camera sample could take %.3g march steps (%.3g camera steps, each with "
                       "shadow rays of %.3g steps to %d light%s; at most %.0e): use a larger step or "
                       "shadow_step, or smaller media", sample_steps, camera_steps, shadow_steps,
                    s->n_lights, s->n_lights == 1 ? "" : "s", VR_MAX_SAMPLE_STEPS);
    }
    return VR_OK;
}

vr_status vr_scene_parse(const char *text, long len, const char *name, vr_scene **out, vr_error *err)
{
    parser p;
    vr_scene *s;
    char line[VR_MAX_LINE + 2], *tok[MAX_TOKENS];
    int first_line[K_INTEGRATOR + 1] = {0};
    long pos = 0;
    int i;
    vr_status st = VR_OK;
    p.file = name ? name : "<scene>";
    p.line = 0;
    p.err = err;
    if (len > VR_MAX_FILE)
        return fail(&p, "scene is %ld bytes; at most %ld are allowed", len, (long)VR_MAX_FILE);
    s = alloc_zeroed(1, sizeof *s);
    if (!s) return file_error(VR_ERR_NOMEM, err, p.file, "no memory for the scene (%zu bytes)", sizeof *s);
    s->width = VR_DEFAULT_WIDTH;
    s->height = VR_DEFAULT_HEIGHT;
    s->spp = VR_DEFAULT_SPP;
    s->march.step = VR_DEFAULT_STEP;
    s->march.shadow_step = VR_DEFAULT_SHADOW_STEP;
    s->march.jitter = 1;
    s->integrator.max_depth = VR_DEFAULT_MAX_DEPTH;
    while (pos < len && st == VR_OK) {
        long n = 0;
        int ntok;
        p.line++;
        while (pos < len && text[pos] != '\n') {
            if (text[pos] == '\0') { st = fail(&p, "the file holds a NUL byte: is it a text file?"); break; }
            if (n <= VR_MAX_LINE) line[n] = text[pos];
            n++;
            pos++;
        }
        pos++;  /* the newline */
        if (st) break;
        if (n > VR_MAX_LINE) { st = fail(&p, "line is %ld characters long; at most %d are allowed", n, VR_MAX_LINE); break; }
        line[n] = '\0';
        ntok = tokenize(line, tok, MAX_TOKENS);
        if (ntok < 0) st = fail(&p, "more than %d words on one line", MAX_TOKENS);
        else if (ntok > 0) st = parse_statement(&p, s, tok, ntok, first_line);
    }
    if (st == VR_OK) st = check_scene(&p, s, first_line);
    for (i = 0; st == VR_OK && i < s->n_objects; i++)  /* the majorant grids, once (>>majorant) */
        if (s->objects[i].medium >= 0 && !majorant_grid_build(&s->media[s->objects[i].medium], &s->objects[i]))
            st = file_error(VR_ERR_NOMEM, err, p.file, "no memory for the majorant grid of the object on line %d",
                            s->objects[i].line);
    if (st != VR_OK) {
        vr_scene_free(s);
        return st;
    }
    *out = s;
    return VR_OK;
}

vr_status vr_scene_load(const char *path, vr_scene **out, vr_error *err)
{
    FILE *f = fopen(path, "rb");
    char *text;
    size_t n;
    vr_status st;
    if (!f) return file_error(VR_ERR_IO, err, path, "cannot open the scene: %s", strerror(errno));
    text = alloc(VR_MAX_FILE + 1);
    if (!text) {
        fclose(f);
        return file_error(VR_ERR_NOMEM, err, path, "no memory to read the scene (%ld bytes)", (long)VR_MAX_FILE + 1);
    }
    n = fread(text, 1, VR_MAX_FILE + 1, f);
    if (ferror(f)) {
        st = file_error(VR_ERR_IO, err, path, "cannot read the scene: %s", strerror(errno));
    } else if (n > VR_MAX_FILE) {
        st = file_error(VR_ERR_SCENE, err, path, "the file is larger than %ld bytes; is it a scene?",
                        (long)VR_MAX_FILE);
    } else {
        st = vr_scene_parse(text, (long)n, path, out, err);
    }
    free(text);
    fclose(f);
    return st;
}

void vr_scene_free(vr_scene *scene)
{
    int i;
    if (!scene) return;
    for (i = 0; i < scene->n_media; i++) free(scene->media[i].density.grid);
    for (i = 0; i < scene->n_objects; i++) free(scene->objects[i].majorant);
    free(scene);
}

/* ======================================================================
   >>output
   ====================================================================== */

/* Linear radiance to an 8-bit sRGB value: clamp to [0, 1], then the sRGB
   transfer curve (linear below 0.0031308, a 1/2.4 power above). NaN is 0. */
static unsigned char srgb_byte(float linear)
{
    double c = linear > 0 ? (linear < 1 ? linear : 1) : 0;
    c = c <= 0.0031308 ? 12.92 * c : 1.055 * pow(c, 1 / 2.4) - 0.055;
    return (unsigned char)(c * 255 + 0.5);
}

static void write_to_file(void *file, void *data, int size)
{
    fwrite(data, 1, (size_t)size, (FILE *)file);  /* errors are caught by ferror */
}

/* The image as 8-bit sRGB, for a PNG; NULL when out of memory. */
static unsigned char *srgb_bytes(int width, int height, const float *rgb)
{
    size_t i, n = (size_t)width * (size_t)height * 3;
    unsigned char *bytes = alloc(n);
    for (i = 0; bytes && i < n; i++) bytes[i] = srgb_byte(rgb[i]);
    return bytes;
}

static int write_png(FILE *f, int width, int height, const unsigned char *bytes)
{
    return stbi_write_png_to_func(write_to_file, f, width, height, 3, bytes, width * 3) && !ferror(f);
}

static void exr_quiet(exr_const_context_t ctx, exr_result_t code, const char *msg)
{
    (void)ctx; (void)code; (void)msg;  /* volren reports its own errors */
}

/* 0, 1, 2 for the channel LAYER.R, LAYER.G, LAYER.B (R, G, B when layer
   is ""), else -1. */
static int channel_offset(const char *name, const char *layer)
{
    size_t n = strlen(layer);
    if (n) {
        if (strncmp(name, layer, n) != 0 || name[n] != '.') return -1;
        name += n + 1;
    }
    return strcmp(name, "R") == 0 ? 0 : strcmp(name, "G") == 0 ? 1 : strcmp(name, "B") == 0 ? 2 : -1;
}

/* OpenEXR's ZIP encoder (the 3.1 of Debian 12, and others) keeps the zlib
   output of a chunk whose zlib output is exactly as long as the raw chunk,
   and every reader takes a chunk of that length for raw data: one chunk of
   the image reads back as garbage. A noisy render hits it often (44 of
   1000 seeds of scenes/handin/plume.scene). The file format asks for the
   raw chunk there, so zip_chunk stores it after the library's compressor
   (*compress, through encoding_user_data) has run. */
typedef struct { exr_result_t (*compress)(exr_encode_pipeline_t *enc); } exr_compressor;

static exr_result_t zip_chunk(exr_encode_pipeline_t *enc)
{
    const exr_compressor *zip = enc->encoding_user_data;
    exr_result_t rv = zip->compress(enc);
    if (rv == EXR_ERR_SUCCESS && enc->compressed_bytes == enc->packed_bytes &&
        enc->compressed_buffer != enc->packed_buffer && enc->compressed_alloc_size >= enc->packed_bytes)
        memcpy(enc->compressed_buffer, enc->packed_buffer, enc->packed_bytes);
    return rv;
}

/* Scanline EXR of n float32 channels named names[], ZIP compression;
   data holds n interleaved floats a pixel, rows top to bottom. */
static exr_result_t write_exr(const char *path, int width, int height, int n,
                              const char *const *names, const float *data)
{
    exr_context_t ctx;
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    exr_encode_pipeline_t enc = EXR_ENCODE_PIPELINE_INITIALIZER;
    exr_compressor zip;
    exr_result_t rv;
    int part, y, c, started = 0;
    int32_t lines;
    init.error_handler_fn = exr_quiet;
    if ((rv = exr_start_write(&ctx, path, EXR_WRITE_FILE_DIRECTLY, &init))) return rv;
    if ((rv = exr_add_part(ctx, "beauty", EXR_STORAGE_SCANLINE, &part))) goto done;
    if ((rv = exr_initialize_required_attr_simple(ctx, part, width, height, EXR_COMPRESSION_ZIP))) goto done;
    for (c = 0; c < n; c++)
        if ((rv = exr_add_channel(ctx, part, names[c], EXR_PIXEL_FLOAT, EXR_PERCEPTUALLY_LINEAR, 1, 1))) goto done;
    if ((rv = exr_write_header(ctx))) goto done;
    if ((rv = exr_get_scanlines_per_chunk(ctx, part, &lines))) goto done;
    for (y = 0; y < height; y += lines) {
        exr_chunk_info_t chunk;
        if ((rv = exr_write_scanline_chunk_info(ctx, part, y, &chunk))) goto done;
        rv = started ? exr_encoding_update(ctx, part, &chunk, &enc)
                     : exr_encoding_initialize(ctx, part, &chunk, &enc);
        if (rv) goto done;
        for (c = 0; c < enc.channel_count; c++) {  /* the file orders channels by name */
            exr_coding_channel_info_t *ch = &enc.channels[c];
            int k = 0;
            while (k < n - 1 && strcmp(names[k], ch->channel_name) != 0) k++;
            ch->user_pixel_stride = n * (int32_t)sizeof(float);
            ch->user_line_stride = width * n * (int32_t)sizeof(float);
            ch->user_bytes_per_element = sizeof(float);
            ch->user_data_type = EXR_PIXEL_FLOAT;
            ch->encode_from_ptr = (const uint8_t *)(data + (size_t)chunk.start_y * (size_t)width * (size_t)n + k);
        }
        if (!started) {
            if ((rv = exr_encoding_choose_default_routines(ctx, part, &enc))) goto done;
            zip.compress = enc.compress_fn;
            if (zip.compress) {
                enc.compress_fn = zip_chunk;
                enc.encoding_user_data = &zip;
            }
        }
        started = 1;
        if ((rv = exr_encoding_run(ctx, part, &enc))) goto done;
    }
done:
    if (started) exr_encoding_destroy(ctx, &enc);
    {
        exr_result_t finish = exr_finish(&ctx);
        return rv ? rv : finish;
    }
}

/* Reads the channels LAYER.R, LAYER.G, LAYER.B (R, G, B when layer is "")
   of a scanline EXR as floats. */
static exr_result_t read_exr(exr_context_t ctx, const char *layer, int *width, int *height, float **out)
{
    exr_attr_box2i_t window;
    exr_storage_t storage;
    exr_decode_pipeline_t dec = EXR_DECODE_PIPELINE_INITIALIZER;
    exr_result_t rv;
    int32_t lines;
    int w, h, y, c, started = 0, found = 0;
    float *rgb = NULL;
    if ((rv = exr_get_storage(ctx, 0, &storage))) return rv;
    if (storage != EXR_STORAGE_SCANLINE) return EXR_ERR_FEATURE_NOT_IMPLEMENTED;
    if ((rv = exr_get_data_window(ctx, 0, &window))) return rv;
    if ((rv = exr_get_scanlines_per_chunk(ctx, 0, &lines))) return rv;
    w = window.max.x - window.min.x + 1;
    h = window.max.y - window.min.y + 1;
    if (w < 1 || h < 1 || w > VR_MAX_SIDE || h > VR_MAX_SIDE || (long)w * h > VR_MAX_PIXELS)
        return EXR_ERR_INVALID_ATTR;
    rgb = alloc_zeroed((size_t)w * (size_t)h * 3, sizeof *rgb);
    if (!rgb) return EXR_ERR_OUT_OF_MEMORY;
    for (y = window.min.y; y <= window.max.y; y += lines) {
        exr_chunk_info_t chunk;
        if ((rv = exr_read_scanline_chunk_info(ctx, 0, y, &chunk))) goto done;
        rv = started ? exr_decoding_update(ctx, 0, &chunk, &dec)
                     : exr_decoding_initialize(ctx, 0, &chunk, &dec);
        if (rv) goto done;
        started = 1;
        found = 0;
        for (c = 0; c < dec.channel_count; c++) {
            exr_coding_channel_info_t *ch = &dec.channels[c];
            int offset = channel_offset(ch->channel_name, layer);
            if (offset < 0) { ch->decode_to_ptr = NULL; continue; }  /* other layers: skipped */
            found++;
            ch->user_pixel_stride = 3 * (int32_t)sizeof(float);
            ch->user_line_stride = w * 3 * (int32_t)sizeof(float);
            ch->user_bytes_per_element = sizeof(float);
            ch->user_data_type = EXR_PIXEL_FLOAT;
            ch->decode_to_ptr = (uint8_t *)(rgb + (size_t)(chunk.start_y - window.min.y) * (size_t)w * 3 + offset);
        }
        if (found != 3) { rv = EXR_ERR_INVALID_ARGUMENT; goto done; }
        if ((rv = exr_decoding_choose_default_routines(ctx, 0, &dec))) goto done;
        if ((rv = exr_decoding_run(ctx, 0, &dec))) goto done;
    }
done:
    if (started) exr_decoding_destroy(ctx, &dec);
    if (rv) { free(rgb); return rv; }
    *width = w;
    *height = h;
    *out = rgb;
    return EXR_ERR_SUCCESS;
}

vr_status vr_read_exr_layer(const char *path, const char *layer, int *width, int *height, float **rgb,
                            vr_error *err)
{
    exr_context_t ctx;
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    exr_result_t rv;
    char q[QUOTE_SIZE];
    if (!layer) layer = "";
    init.error_handler_fn = exr_quiet;
    rv = exr_start_read(&ctx, path, &init);
    if (rv == EXR_ERR_SUCCESS) {
        rv = read_exr(ctx, layer, width, height, rgb);
        exr_finish(&ctx);
    }
    if (rv == EXR_ERR_SUCCESS) return VR_OK;
    if (rv == EXR_ERR_OUT_OF_MEMORY) return file_error(VR_ERR_NOMEM, err, path, "no memory to read it");
    if (rv == EXR_ERR_INVALID_ARGUMENT && layer[0]) {
        printable(layer, q, sizeof q);
        return file_error(VR_ERR_USAGE, err, path, "it has no layer '%s' (channels %s.R, %s.G and %s.B)", q, q, q, q);
    }
    return file_error(VR_ERR_IO, err, path, "cannot read it as an RGB scanline EXR: %s%s", exr_get_error_code_as_string(rv),
                    rv == EXR_ERR_INVALID_ARGUMENT ? " (it has no R, G and B channels)" : "");
}

vr_status vr_read_exr(const char *path, int *width, int *height, float **rgb, vr_error *err)
{
    return vr_read_exr_layer(path, "", width, height, rgb, err);
}

static int ends_with(const char *s, const char *suffix)
{
    size_t n = strlen(s), m = strlen(suffix), i;
    if (n < m) return 0;
    for (i = 0; i < m; i++)
        if (tolower((unsigned char)s[n - m + i]) != suffix[i]) return 0;
    return 1;
}

int vr_image_format_known(const char *path) { return ends_with(path, ".png") || ends_with(path, ".exr"); }

/* Every file volren writes goes to a temporary file next to path, renamed
   over path only when complete: open_temp creates it (mode 0666 & ~umask,
   not mkstemp's 0600) and returns its descriptor, or -1 with err filled. */
static int open_temp(const char *path, char *tmp, size_t size, vr_error *err)
{
    int fd;
    mode_t mask;
    if ((size_t)snprintf(tmp, size, "%s.tmp-XXXXXX", path) >= size) {
        file_error(VR_ERR_IO, err, path, "path is too long");
        return -1;
    }
    fd = mkstemp(tmp);
    if (fd < 0) {
        file_error(VR_ERR_IO, err, path, "cannot create a file next to it: %s", strerror(errno));
        return -1;
    }
    mask = umask(0);
    umask(mask);
    fchmod(fd, 0666 & ~mask);
    return fd;
}

/* Renames the finished temporary file over path, or removes it. */
static vr_status finish_temp(const char *path, const char *tmp, int ok, vr_error *err)
{
    if (ok && rename(tmp, path) == 0) return VR_OK;
    file_error(VR_ERR_IO, err, path, "cannot write it: %s", strerror(errno ? errno : EIO));
    unlink(tmp);
    return VR_ERR_IO;
}

vr_status vr_write_image(const char *path, int width, int height, const float *rgb, vr_error *err)
{
    char tmp[4096];
    unsigned char *bytes = NULL;  /* a PNG's 8-bit sRGB, made before the file is */
    int fd, ok, png = ends_with(path, ".png");
    if (!vr_image_format_known(path))
        return file_error(VR_ERR_USAGE, err, path, "unknown image format: name it .png or .exr");
    if (png && !(bytes = srgb_bytes(width, height, rgb)))
        return file_error(VR_ERR_NOMEM, err, path, "no memory for the 8-bit copy of %dx%d pixels", width, height);
    if ((fd = open_temp(path, tmp, sizeof tmp, err)) < 0) {
        free(bytes);
        return VR_ERR_IO;
    }
    errno = 0;
    if (png) {
        FILE *f = fdopen(fd, "wb");
        ok = f && write_png(f, width, height, bytes);
        if (f) ok = (fclose(f) == 0) && ok;
        else close(fd);
    } else {
        static const char *const rgb_names[3] = {"R", "G", "B"};
        close(fd);
        ok = write_exr(tmp, width, height, 3, rgb_names, rgb) == EXR_ERR_SUCCESS;
    }
    free(bytes);
    return finish_temp(path, tmp, ok, err);
}

/* The EXR channel of each AOV layer, in the order of VR_AOV_CHANNELS. */
static const char *const aov_names[3 + VR_AOV_CHANNELS] = {
    "R", "G", "B",
    "surface.R", "surface.G", "surface.B", "background.R", "background.G", "background.B",
    "emission.R", "emission.G", "emission.B", "scattering.R", "scattering.G", "scattering.B",
    "transmittance.R", "transmittance.G", "transmittance.B",
    "optical_depth.R", "optical_depth.G", "optical_depth.B", "steps.Y"};

/* An EXR of n channels (write_exr) through a temporary file renamed over
   path when complete; data is the caller's. */
static vr_status write_exr_file(const char *path, int width, int height, int n, const char *const *names,
                                const float *data, vr_error *err)
{
    char tmp[4096];
    int fd, ok;
    if ((fd = open_temp(path, tmp, sizeof tmp, err)) < 0) return VR_ERR_IO;
    close(fd);
    errno = 0;
    ok = write_exr(tmp, width, height, n, names, data) == EXR_ERR_SUCCESS;
    return finish_temp(path, tmp, ok, err);
}

/* The channels of two images side by side, a pixel's na values of a then
   its nb of b, in a new buffer (NULL when out of memory). */
static float *interleaved(const float *a, int na, const float *b, int nb, size_t pixels)
{
    size_t i, n = (size_t)(na + nb);
    float *data = alloc(pixels * n * sizeof *data);
    int c;
    if (data)
        for (i = 0; i < pixels; i++) {
            for (c = 0; c < na; c++) data[n * i + c] = a[(size_t)na * i + c];
            for (c = 0; c < nb; c++) data[n * i + na + c] = b[(size_t)nb * i + c];
        }
    return data;
}

vr_status vr_write_aov(const char *path, int width, int height, const float *rgb, const float *aov,
                       vr_error *err)
{
    enum { N = 3 + VR_AOV_CHANNELS };
    float *data;
    vr_status st;
    if (!ends_with(path, ".exr"))
        return file_error(VR_ERR_USAGE, err, path, "AOV layers need an EXR file: name it .exr");
    data = interleaved(rgb, 3, aov, VR_AOV_CHANNELS, (size_t)width * (size_t)height);
    if (!data)
        return file_error(VR_ERR_NOMEM, err, path, "no memory for the %d layers of %dx%d pixels", N, width, height);
    st = write_exr_file(path, width, height, N, aov_names, data, err);
    free(data);
    return st;
}

vr_status vr_write_mean_sd(const char *path, int width, int height, const float *mean, const float *sd,
                           vr_error *err)
{
    static const char *const names[6] = {"R", "G", "B", "sd.R", "sd.G", "sd.B"};
    float *data;
    vr_status st;
    if (!ends_with(path, ".exr"))
        return file_error(VR_ERR_USAGE, err, path, "a mean with its sd layer needs an EXR file: name it .exr");
    data = interleaved(mean, 3, sd, 3, (size_t)width * (size_t)height);
    if (!data)
        return file_error(VR_ERR_NOMEM, err, path, "no memory for the mean and sd of %dx%d pixels", width, height);
    st = write_exr_file(path, width, height, 6, names, data, err);
    free(data);
    return st;
}

/* >>grid files: Mitsuba 3's grid volume, little-endian whatever the machine. */
#define GRID_HEADER 48  /* "VOL", version, encoding, 3 sizes, channels, 6 floats */

static uint32_t get_u32(const unsigned char *b)
{
    return (uint32_t)b[0] | (uint32_t)b[1] << 8 | (uint32_t)b[2] << 16 | (uint32_t)b[3] << 24;
}

static void put_u32(unsigned char *b, uint32_t v)
{
    b[0] = (unsigned char)v; b[1] = (unsigned char)(v >> 8);
    b[2] = (unsigned char)(v >> 16); b[3] = (unsigned char)(v >> 24);
}

static float get_f32(const unsigned char *b)
{
    uint32_t u = get_u32(b);
    float f;
    memcpy(&f, &u, sizeof f);
    return f;
}

static void put_f32(unsigned char *b, float f)
{
    uint32_t u;
    memcpy(&u, &f, sizeof u);
    put_u32(b, u);
}

/* Reads a grid volume from an open stream; path names it in messages. */
static vr_status grid_parse(FILE *f, const char *path, int size[3], float **values, vr_error *err)
{
    unsigned char head[GRID_HEADER], extra;
    float *v = NULL;
    double voxels;
    size_t i, n, got;
    int a, dims[3];
    vr_status st = VR_OK;
    got = fread(head, 1, GRID_HEADER, f);
    if (got < 4 || memcmp(head, "VOL", 3) != 0) {
        st = file_error(VR_ERR_SCENE, err, path, "not a grid volume: it does not start with 'VOL'");
        goto done;
    }
    if (head[3] != 3) { st = file_error(VR_ERR_SCENE, err, path, "version %d; volren reads version 3", head[3]); goto done; }
    if (got < GRID_HEADER) {
        st = file_error(VR_ERR_SCENE, err, path, "truncated: the header needs %d bytes, the file has %zu", GRID_HEADER, got);
        goto done;
    }
    if (get_u32(head + 4) != 1) {
        st = file_error(VR_ERR_SCENE, err, path, "encoding %u; volren reads encoding 1 (float32)", get_u32(head + 4));
        goto done;
    }
    if (get_u32(head + 20) != 1) {
        st = file_error(VR_ERR_SCENE, err, path, "%u channels; a density grid has 1", get_u32(head + 20));
        goto done;
    }
    for (a = 0, voxels = 1; a < 3; a++) {
        int32_t d = (int32_t)get_u32(head + 8 + 4 * a);
        if (d < 1) { st = file_error(VR_ERR_SCENE, err, path, "size %d along %c; sizes must be at least 1", d, "xyz"[a]); goto done; }
        dims[a] = d;
        voxels *= d;  /* in double: the product of three int32 cannot overflow it */
    }
    if (voxels > (double)VR_MAX_GRID_VOXELS) {
        st = file_error(VR_ERR_SCENE, err, path, "%dx%dx%d = %.3g voxels; at most %ld", dims[0], dims[1], dims[2], voxels,
                        (long)VR_MAX_GRID_VOXELS);
        goto done;
    }
    n = (size_t)voxels;
    {  /* the file's length, where the stream can tell it, before allocating */
        long here = ftell(f), end = -1;
        if (here >= 0 && fseek(f, 0, SEEK_END) == 0) end = ftell(f);
        if (here < 0 || fseek(f, here, SEEK_SET) != 0) end = -1;
        if (end >= 0 && (size_t)end < GRID_HEADER + 4 * n) {
            st = file_error(VR_ERR_SCENE, err, path, "truncated: %dx%dx%d voxels need %zu bytes, the file has %ld",
                            dims[0], dims[1], dims[2], GRID_HEADER + 4 * n, end);
            goto done;
        }
    }
    v = alloc(n * sizeof *v);
    if (!v) {
        st = file_error(VR_ERR_NOMEM, err, path, "no memory for %dx%dx%d voxels", dims[0], dims[1], dims[2]);
        goto done;
    }
    for (i = 0; i < n; i++) {
        unsigned char b[4];
        if (fread(b, 1, 4, f) != 4) {
            st = file_error(VR_ERR_SCENE, err, path, "truncated: %dx%dx%d voxels need %zu bytes, the file has %zu",
                            dims[0], dims[1], dims[2], GRID_HEADER + 4 * n, GRID_HEADER + 4 * i);
            goto done;
        }
        v[i] = get_f32(b);
        if (!(isfinite(v[i]) && v[i] >= 0)) {
            st = file_error(VR_ERR_SCENE, err, path, "voxel (%zu, %zu, %zu) is %g; densities are finite and >= 0",
                            i % (size_t)dims[0], i / (size_t)dims[0] % (size_t)dims[1],
                            i / (size_t)dims[0] / (size_t)dims[1], v[i]);
            goto done;
        }
    }
    if (fread(&extra, 1, 1, f) == 1) {
        st = file_error(VR_ERR_SCENE, err, path, "longer than its header says (%zu bytes): is the header right?", GRID_HEADER + 4 * n);
        goto done;
    }
done:
    if (st) { free(v); return st; }
    for (a = 0; a < 3; a++) size[a] = dims[a];
    *values = v;
    return VR_OK;
}

vr_status vr_grid_read(const char *path, int size[3], float **values, vr_error *err)
{
    FILE *f = fopen(path, "rb");
    vr_status st;
    if (!f) return file_error(VR_ERR_IO, err, path, "cannot open it: %s", strerror(errno));
    st = grid_parse(f, path, size, values, err);
    fclose(f);
    return st;
}

vr_status vr_grid_write(const char *path, const int size[3], const float *values,
                        vr_vec3 lo, vr_vec3 hi, vr_error *err)
{
    unsigned char head[GRID_HEADER];
    char tmp[4096];
    size_t i, n = (size_t)size[0] * (size_t)size[1] * (size_t)size[2];
    int fd, ok, a;
    FILE *f;
    memcpy(head, "VOL", 3);
    head[3] = 3;
    put_u32(head + 4, 1);
    for (a = 0; a < 3; a++) put_u32(head + 8 + 4 * a, (uint32_t)size[a]);
    put_u32(head + 20, 1);
    for (a = 0; a < 3; a++) {
        put_f32(head + 24 + 4 * a, (float)axis(lo, a));
        put_f32(head + 36 + 4 * a, (float)axis(hi, a));
    }
    if ((fd = open_temp(path, tmp, sizeof tmp, err)) < 0) return VR_ERR_IO;
    errno = 0;
    f = fdopen(fd, "wb");
    if (!f) { close(fd); return finish_temp(path, tmp, 0, err); }
    ok = fwrite(head, 1, GRID_HEADER, f) == GRID_HEADER;
    for (i = 0; ok && i < n; i++) {
        unsigned char b[4];
        put_f32(b, values[i]);
        ok = fwrite(b, 1, 4, f) == 4;
    }
    ok = (fclose(f) == 0) && ok;
    return finish_temp(path, tmp, ok, err);
}

/* ======================================================================
   >>cli
   ====================================================================== */

const char *vr_status_message(vr_status status)
{
#define VR_STATUS_MESSAGE(code, exit_status, message) case code: return message;
    switch (status) {
        VR_STATUS_LIST(VR_STATUS_MESSAGE)
    default: return "unknown status";
    }
#undef VR_STATUS_MESSAGE
}

int vr_status_exit_code(vr_status status)
{
#define VR_STATUS_EXIT(code, exit_status, message) case code: return exit_status;
    switch (status) {
        VR_STATUS_LIST(VR_STATUS_EXIT)
    default: return 1;
    }
#undef VR_STATUS_EXIT
}

void vr_error_print(const vr_error *err)
{
    if (err->line > 0) fprintf(stderr, "volren: %s:%d: %s\n", err->file, err->line, err->message);
    else if (err->file[0]) fprintf(stderr, "volren: %s: %s\n", err->file, err->message);
    else fprintf(stderr, "volren: %s\n", err->message);
}

/* The one error path of the command line: prints err as one line,
   "volren: FILE:LINE: message", and returns the exit status of status. */
static int cli_report(vr_status status, const vr_error *err)
{
    vr_error_print(err);
    return vr_status_exit_code(status);
}

/* A failure the command line finds itself, about file (NULL: none), through
   cli_report; the callers pass each argument they quote through
   printable(). A usage error about no file adds where the usage is. */
static int cli_fail(vr_status status, const char *file, const char *fmt, ...) VR_PRINTF(3, 4);
static int cli_fail(vr_status status, const char *file, const char *fmt, ...)
{
    vr_error err;
    va_list ap;
    size_t n;
    va_start(ap, fmt);
    set_error(&err, file, 0, fmt, ap);
    va_end(ap);
    n = strlen(err.message);
    if (status == VR_ERR_USAGE && !file) snprintf(err.message + n, sizeof err.message - n, " (see volren --help)");
    return cli_report(status, &err);
}

static const char usage_text[] =
    "usage: volren [options] SCENE\n"
    "       volren diff A.exr B.exr [-o heat.png]   (error of A against the reference B)\n"
    "       volren diff --z HANDIN.exr REF.exr      (grades a render against a --runs reference)\n"
    "       volren bake SCENE MEDIUM RES OUT.vol   (a medium's density as a RES^3 grid)\n"
    "Renders a scene of spheres, boxes, point lights and participating media.\n"
    "\n"
    "options:\n"
    "  -o FILE       output image: .png (8-bit sRGB) or .exr (32-bit float linear RGB);\n"
    "                default: the scene's name with .png, in the current folder\n"
    "  --spp N       samples per pixel (overrides the scene's 'spp'; 1.." STRING_OF(VR_MAX_SPP) ")\n"
    "  --width N     render N pixels wide; the height keeps the scene's aspect ratio\n"
    "  --threads N   OpenMP threads (default: all cores); the image does not change\n"
    "  --seed N      random seed (default 0); same seed and spp, same image\n"
    "  --runs N      EXR only: N renders (2.." STRING_OF(VR_MAX_RUNS) "), seeds --seed to --seed + N - 1; writes\n"
    "                their mean as R G B and one render's noise as the layer sd.R sd.G sd.B\n"
    "  -q, --quiet   no progress bar, no summary\n"
    "  --stats       also print the work done: march steps, shadow rays, density lookups\n"
    "                (integrator path: scattering events a sample, the null collisions' share)\n"
    "  --aov         EXR only: also write the integrator's terms as layers (surface,\n"
    "                background, emission, scattering: they add up to R G B), and\n"
    "                transmittance, optical_depth and steps\n"
    "  -h, --help    this text\n"
    "  --version     print the version\n"
    "\n"
    "A scene is a text file, one statement a line ('#' comments):\n"
    "  image 320 240\n"
    "  camera eye 0 1 5 target 0 1 0 fov 40\n"
    "  light point position 2 4 2 intensity 40 40 40\n"
    "  material floor diffuse 0.8 0.8 0.8\n"
    "  medium fog sigma_a 0.1 0.1 0.1 sigma_s 0.9 0.9 0.9 g 0.3\n"
    "  box min -4 -1 -4 max 4 0 4 material floor\n"
    "  sphere center 0 1 0 radius 1 medium fog\n"
    "and, optionally, how rays are marched (the defaults, and what to try):\n"
    "  march step 0.05 shadow_step 0.1      # jitter off | light_cache 64 | transmittance ratio\n"
    "or light scattered many times, by a path tracer (hundreds of spp to converge):\n"
    "  integrator path max_depth 64\n"
    "\n"
    "Exit status: 0 ok, 1 I/O or render failure, 2 bad usage or scene; diff --z:\n"
    "0 the hand-in passes, 1 it fails (or cannot be read), 2 bad usage.\n"
    "Docs: README.md, docs/scene-format.md (every keyword), docs/theory.md (the physics),\n"
    "docs/assignments.md (make assignment: the student tree).\n";

typedef struct {
    struct timespec start, last;  /* render start, last bar drawn */
} progress_bar;

static double seconds_since(const struct timespec *t0)
{
    struct timespec now;
    clock_gettime(CLOCK_MONOTONIC, &now);
    return (double)(now.tv_sec - t0->tv_sec) + 1e-9 * (double)(now.tv_nsec - t0->tv_nsec);
}

/* "[#########...........]  45%  1.2 s, 1.5 s left", at most 10 times a second. */
static void draw_progress(void *user, int done, int total)
{
    progress_bar *bar = user;
    double elapsed, left;
    char cells[41];
    int i, filled = (int)(40.0 * done / total);
    if (done < total && seconds_since(&bar->last) < 0.1) return;
    clock_gettime(CLOCK_MONOTONIC, &bar->last);
    elapsed = seconds_since(&bar->start);
    left = elapsed * (total - done) / done;
    for (i = 0; i < 40; i++) cells[i] = i < filled ? '#' : '.';
    cells[40] = '\0';
    fprintf(stderr, "\r[%s] %3d%%  %.1f s, %.1f s left ", cells, 100 * done / total, elapsed, left);
    if (done == total) fprintf(stderr, "\r%60s\r", "");
    fflush(stderr);
}

static volatile sig_atomic_t interrupted;
static void on_signal(int sig) { (void)sig; interrupted = 1; }

/* A whole number in [lo, hi] filling the whole argument. */
static int parse_count(const char *arg, long lo, long hi, long *out)
{
    char *end;
    long value;
    errno = 0;
    value = strtol(arg, &end, 10);
    if (end == arg || *end || errno || value < lo || value > hi) return 0;
    *out = value;
    return 1;
}

/* The default output: the scene's file name, .png instead of its extension. */
static void default_output(const char *scene, char *out, size_t size)
{
    const char *base = strrchr(scene, '/');
    const char *dot;
    base = base ? base + 1 : scene;
    dot = strrchr(base, '.');
    snprintf(out, size, "%.*s.png", dot && dot != base ? (int)(dot - base) : (int)strlen(base), base);
}

/* 1 when a file can be created in path's folder. */
static int folder_writable(const char *path)
{
    char dir[4096];
    const char *slash = strrchr(path, '/');
    if (!slash) return access(".", W_OK) == 0;
    snprintf(dir, sizeof dir, "%.*s", slash == path ? 1 : (int)(slash - path), path);
    return access(dir, W_OK) == 0;
}

/* A false-colour ramp for t in [0, 1]: black, purple, orange, white. */
static vr_vec3 heat_colour(double t)
{
    static const vr_vec3 stops[4] = {{0, 0, 0}, {0.25, 0.02, 0.35}, {0.95, 0.35, 0.02}, {1, 1, 0.9}};
    double f = fmin(fmax(t, 0), 1) * 3;
    int i = f >= 3 ? 2 : (int)f;
    return add(stops[i], scale(sub(stops[i + 1], stops[i]), f - i));
}

/* The heat image of |A - B| (mean over the channels), white at its maximum. */
static vr_status write_heat_image(const char *path, int w, int h, const float *a, const float *b, vr_error *err)
{
    size_t i, n = (size_t)w * (size_t)h;
    float *rgb = alloc(n * 3 * sizeof *rgb);
    double max_error = 0;
    char q[QUOTE_SIZE];
    vr_status st;
    if (!rgb) return file_error(VR_ERR_NOMEM, err, path, "no memory for the %dx%d heat image", w, h);
    for (i = 0; i < n; i++) {
        double e = (fabs((double)a[3 * i] - b[3 * i]) + fabs((double)a[3 * i + 1] - b[3 * i + 1]) +
                    fabs((double)a[3 * i + 2] - b[3 * i + 2])) / 3;
        rgb[3 * i] = (float)e;  /* the error for now, its colour below */
        /* not fmax(): gcc 12.2 for aarch64 crashes vectorizing a double
           fmax over float data. e >= 0, and a NaN is passed over either way. */
        if (e > max_error) max_error = e;
    }
    for (i = 0; i < n; i++) {
        vr_vec3 c = heat_colour(max_error > 0 ? rgb[3 * i] / max_error : 0);
        rgb[3 * i] = (float)c.x;
        rgb[3 * i + 1] = (float)c.y;
        rgb[3 * i + 2] = (float)c.z;
    }
    st = vr_write_image(path, w, h, rgb, err);
    if (!st)
        printf("heat image %s: black = 0, white = %.4g (mean absolute error over R, G, B)\n",
               printable(path, q, sizeof q), max_error);
    free(rgb);
    return st;
}

/* The errors of channel c of A against the reference B (n RGB pixels):
     rmse      sqrt(mean (A - B)^2)
     rel_rmse  rmse / mean(B)
     mean_abs  mean |A - B|,  max_abs  max |A - B|
     rel_mse   mean (A - B)^2 / (B^2 + 0.01), the relative MSE of the
               denoising literature (Rousselle et al. 2011): bright and dark
               pixels count alike, 0.01 keeps black ones finite
     bias      mean (A - B), signed: > 0 where A is too bright on average */
typedef struct { double rmse, rel_rmse, mean_abs, max_abs, rel_mse, bias; } channel_errors;

static channel_errors errors_of(const float *a, const float *b, size_t n, int c)
{
    channel_errors e = {0, 0, 0, 0, 0, 0};
    double se = 0, mean = 0;
    size_t i;
    for (i = 0; i < n; i++) {
        double ref = b[3 * i + c], d = (double)a[3 * i + c] - ref;
        se += d * d;
        e.mean_abs += fabs(d);
        e.max_abs = fmax(e.max_abs, fabs(d));
        e.rel_mse += d * d / (ref * ref + 0.01);
        e.bias += d;
        mean += ref;
    }
    if (n == 0) return e;
    e.rmse = sqrt(se / n);
    mean /= n;
    e.rel_rmse = mean > 0 ? e.rmse / mean : 0;
    e.mean_abs /= n;
    e.rel_mse /= n;
    e.bias /= n;
    return e;
}

/* volren diff A.exr B.exr [-o heat.png]: errors_of() per channel; with -o,
   a false-colour image of where the error is. */
static int diff_images(const char *a_path, const char *b_path, const char *heat_path)
{
    float *a = NULL, *b = NULL;
    int wa, ha, wb, hb, c, status;
    char qa[QUOTE_SIZE], qb[QUOTE_SIZE];
    vr_error err;
    vr_status st = vr_read_exr(a_path, &wa, &ha, &a, &err);
    if (!st) st = vr_read_exr(b_path, &wb, &hb, &b, &err);
    if (st) {
        status = cli_report(st, &err);
    } else if (wa != wb || ha != hb) {
        status = cli_fail(VR_ERR_USAGE, a_path, "%dx%d pixels, but %s has %dx%d; diff compares images of one size",
                          wa, ha, printable(b_path, qb, sizeof qb), wb, hb);
    } else {
        printf("channel  rmse        rel_rmse    mean_abs    max_abs     rel_mse     bias        (%s vs %s)\n",
               printable(a_path, qa, sizeof qa), printable(b_path, qb, sizeof qb));
        for (c = 0; c < 3; c++) {
            channel_errors e = errors_of(a, b, (size_t)wa * ha, c);
            printf("%c        %-11.4g %-11.4g %-11.4g %-11.4g %-11.4g %-11.4g\n", "RGB"[c], e.rmse, e.rel_rmse,
                   e.mean_abs, e.max_abs, e.rel_mse, e.bias);
        }
        status = 0;
        if (heat_path && (st = write_heat_image(heat_path, wa, ha, a, b, &err))) status = cli_report(st, &err);
    }
    free(a);
    free(b);
    return status;
}

/* The grading test of volren diff --z (docs/testing.md, "Grading hand-ins"):
   a hand-in passes when at least Z_PASS_FRACTION of its pixels have
   |z| < Z_PIXEL in R, G and B, and the image-wide z of each channel has
   |Z| < Z_IMAGE. Per value z = (handin - mean) / sd; a value whose sd is 0
   (no noise: the background, say) must match within Z_NOISELESS relative.
   The image-wide Z = sum(handin - mean) / sqrt(sum sd^2), over the values
   with sd > 0, sees a small change everywhere, which no single pixel's
   noise would reveal. */
#define Z_PIXEL         4.5
#define Z_PASS_FRACTION 0.995
#define Z_IMAGE         5.0
#define Z_NOISELESS     1e-5
#define Z_NOISELESS_MIN 1e-6  /* radiance: below it Z_NOISELESS counts as absolute, so 0 need not match 0 exactly */

/* volren diff --z HANDIN.exr REF.exr: one line, PASS or FAIL and why;
   returns 0 on pass, 1 on fail. */
static int diff_z(const char *handin_path, const char *ref_path)
{
    float *x = NULL, *mean = NULL, *sd = NULL;
    int wx, hx, wm, hm, ws, hs, c, status, passed = 0, worst = 0;
    double sum_d[3] = {0, 0, 0}, sum_var[3] = {0, 0, 0}, Z[3], fraction;
    char qh[QUOTE_SIZE], qr[QUOTE_SIZE], why[128];
    size_t i, pixels;
    vr_error err;
    vr_status st;
    printable(handin_path, qh, sizeof qh);
    printable(ref_path, qr, sizeof qr);
    /* a PNG's 8-bit sRGB is clamped and rounded: its z would measure the rounding */
    if (!ends_with(handin_path, ".exr") || !ends_with(ref_path, ".exr"))
        return cli_fail(VR_ERR_USAGE, NULL, "diff --z grades EXR files, not '%s': render the hand-in with "
                        "volren -o NAME.exr SCENE", ends_with(handin_path, ".exr") ? qr : qh);
    st = vr_read_exr(handin_path, &wx, &hx, &x, &err);
    if (!st) st = vr_read_exr(ref_path, &wm, &hm, &mean, &err);
    if (!st) st = vr_read_exr_layer(ref_path, "sd", &ws, &hs, &sd, &err);
    if (st == VR_ERR_USAGE) {
        status = cli_fail(st, ref_path, "no sd layer to grade against: a reference is made with "
                          "volren --runs 64 -o %s SCENE", qr);
        goto done;
    }
    if (st) {
        status = cli_report(st, &err);
        goto done;
    }
    if (wx != wm || hx != hm || ws != wm || hs != hm) {
        status = cli_fail(VR_ERR_USAGE, handin_path, "%dx%d pixels, but the reference %s has %dx%d; render the "
                          "hand-in at the scene's own size (no --width)", wx, hx, qr, wm, hm);
        goto done;
    }
    pixels = (size_t)wx * (size_t)hx;
    for (i = 0; i < pixels; i++) {
        int ok = 1;
        for (c = 0; c < 3; c++) {
            size_t v = 3 * i + (size_t)c;
            double d = (double)x[v] - mean[v], sigma = sd[v];
            if (sigma > 0) {
                ok &= fabs(d) < Z_PIXEL * sigma;
                sum_d[c] += d;
                sum_var[c] += sigma * sigma;
            } else {
                ok &= fabs(d) <= Z_NOISELESS * (fabs((double)mean[v]) + Z_NOISELESS_MIN);
            }
        }
        passed += ok;
    }
    fraction = (double)passed / (double)pixels;
    for (c = 0; c < 3; c++) {
        Z[c] = sum_var[c] > 0 ? sum_d[c] / sqrt(sum_var[c]) : 0;  /* no noise: the pixels' test alone */
        if (!(fabs(Z[c]) < fabs(Z[worst]))) worst = c;
    }
    status = fraction >= Z_PASS_FRACTION && fabs(Z[0]) < Z_IMAGE && fabs(Z[1]) < Z_IMAGE && fabs(Z[2]) < Z_IMAGE
           ? 0 : 1;
    if (status == 0) snprintf(why, sizeof why, "PASS");
    else if (fraction < Z_PASS_FRACTION && fabs(Z[worst]) < Z_IMAGE)
        snprintf(why, sizeof why, "FAIL (too few pixels within |z| < %.1f)", Z_PIXEL);
    else if (fraction < Z_PASS_FRACTION)
        snprintf(why, sizeof why, "FAIL (too few pixels within |z| < %.1f, and image z of %c is %.2f)", Z_PIXEL,
                 "RGB"[worst], Z[worst]);
    else snprintf(why, sizeof why, "FAIL (image z of %c is %.2f)", "RGB"[worst], Z[worst]);
    printf("%s: %s against %s: %.2f%% of %lu pixels have |z| < %.1f (%.1f%% needed), image z R %.2f G %.2f B %.2f "
           "(|z| < %.0f needed)\n", why, qh, qr, 100 * fraction, (unsigned long)pixels, Z_PIXEL,
           100 * Z_PASS_FRACTION, Z[0], Z[1], Z[2], Z_IMAGE);
done:
    free(x);
    free(mean);
    free(sd);
    return status;
}

/* The first object that holds the medium named name, or NULL. */
static const vr_object *holder_of(const vr_scene *s, const char *name)
{
    int i, m = find_named(s, 1, name);
    for (i = 0; m >= 0 && i < s->n_objects; i++)
        if (s->objects[i].medium == m) return &s->objects[i];
    return NULL;
}

/* volren bake SCENE MEDIUM RES OUT.vol: d(x) of MEDIUM at the voxel
   centres of a RES^3 grid over the bounding box of the first object that
   holds it, written as a grid volume that 'density grid' reads back. */
static int bake(const char *scene_path, const char *medium, const char *res_arg, const char *out)
{
    vr_scene *s = NULL;
    vr_error err;
    vr_status st;
    const vr_object *o;
    float *values;
    char q[QUOTE_SIZE], q_out[QUOTE_SIZE];
    long res;
    int i, size[3];
    if (!parse_count(res_arg, 1, VR_MAX_BAKE_RES, &res))
        return cli_fail(VR_ERR_USAGE, NULL, "bake: RES is a whole number from 1 to %d, not '%s'", VR_MAX_BAKE_RES,
                        printable(res_arg, q, sizeof q));
    if ((st = vr_scene_load(scene_path, &s, &err))) return cli_report(st, &err);
    if (!(o = holder_of(s, medium))) {
        vr_scene_free(s);
        return cli_fail(VR_ERR_USAGE, scene_path, "no object holds a medium named '%s'", printable(medium, q, sizeof q));
    }
    size[0] = size[1] = size[2] = (int)res;
    values = alloc((size_t)res * (size_t)res * (size_t)res * sizeof *values);
    if (!values) {
        vr_scene_free(s);
        return cli_fail(VR_ERR_NOMEM, out, "no memory for %ldx%ldx%ld voxels", res, res, res);
    }
#pragma omp parallel
    {
        struct noise_memos memo;
        render_context ctx;
        ctx = context_of(s, NULL, &memo);
#pragma omp for schedule(dynamic, 1)
        for (i = 0; i < (int)res; i++) {  /* one z slice each */
            long x, y;
            for (y = 0; y < res; y++)
                for (x = 0; x < res; x++) {
                    vr_vec3 f = scale(v3(x + 0.5, y + 0.5, i + 0.5), 1.0 / (double)res);
                    vr_vec3 p = add(o->min, mul(sub(o->max, o->min), f));
                    values[((size_t)i * (size_t)res + (size_t)y) * (size_t)res + (size_t)x] =
                        (float)density_at(&ctx, &s->media[o->medium], o, p);
                }
        }
    }
    st = vr_grid_write(out, size, values, o->min, o->max, &err);
    if (!st)
        fprintf(stderr, "volren: baked '%s' (line %d) into %s: %ldx%ldx%ld voxels\n", printable(medium, q, sizeof q),
                o->line, printable(out, q_out, sizeof q_out), res, res, res);
    free(values);
    vr_scene_free(s);
    return st ? cli_report(st, &err) : 0;
}

/* The tentative collisions of a render at which a medium's density was
   above its majorant (check_majorant): returns their total, and writes to
   out (NULL: nowhere) a warning for each medium that had any, naming it. */
static uint64_t report_majorants(FILE *out, const vr_scene *s, const vr_stats *stats)
{
    char q[QUOTE_SIZE];
    uint64_t total = 0;
    int k;
    for (k = 0; k < s->n_media; k++) {
        uint64_t n = stats->majorant_exceeded[k];
        total += n;
        if (n && out)
            fprintf(out, "volren: warning: medium '%s' had a density above its majorant at %llu tentative "
                    "collisions: delta tracking is biased there (a bound in density_bound() or cell_bound() is too low)\n",
                    printable(s->media[k].name, q, sizeof q), (unsigned long long)n);
    }
    return total;
}

/* volren diff A.exr B.exr [-o heat.png], or volren diff --z HANDIN.exr REF.exr */
static int cli_diff(int argc, char **argv)
{
    if (argc >= 3 && strcmp(argv[2], "--z") == 0) {
        if (argc != 5) return cli_fail(VR_ERR_USAGE, NULL, "usage: volren diff --z HANDIN.exr REF.exr");
        return diff_z(argv[3], argv[4]);
    }
    if (!(argc == 4 || (argc == 6 && strcmp(argv[4], "-o") == 0)))
        return cli_fail(VR_ERR_USAGE, NULL, "usage: volren diff A.exr B.exr [-o heat.png] "
                        "or volren diff --z HANDIN.exr REF.exr");
    return diff_images(argv[2], argv[3], argc == 6 ? argv[5] : NULL);
}

/* volren bake SCENE MEDIUM RES OUT.vol */
static int cli_bake(int argc, char **argv)
{
    if (argc != 6) return cli_fail(VR_ERR_USAGE, NULL, "usage: volren bake SCENE MEDIUM RES OUT.vol");
    return bake(argv[2], argv[3], argv[4], argv[5]);
}

/* What a render's command line asks for, besides its vr_options. */
typedef struct {
    const char *scene_path, *out_path;  /* out_path NULL: the scene's name with .png */
    int quiet, show_stats, aov;         /* -q, --stats, --aov: 0 or 1 */
    int runs;                           /* --runs N, 0 without */
    int width;                          /* --width W, 0 for the scene's own size */
} render_args;

/* parse_render_args() has answered the command line (--help, --version) */
#define CLI_DONE_OK (-1)

/* The options of a render into *opt and *args: 0, CLI_DONE_OK after
   --help or --version, or the exit status of a usage error (its message
   printed). */
static int parse_render_args(int argc, char **argv, vr_options *opt, render_args *args)
{
    char q[QUOTE_SIZE];
    long value;
    int i;
    memset(args, 0, sizeof *args);
    for (i = 1; i < argc; i++) {
        const char *a = argv[i];
        int has_value = i + 1 < argc;
        if (strcmp(a, "-h") == 0 || strcmp(a, "--help") == 0) {
            fputs(usage_text, stdout);
            return CLI_DONE_OK;
        } else if (strcmp(a, "--version") == 0) {
            printf("volren %s\n", VR_VERSION);
            return CLI_DONE_OK;
        } else if (strcmp(a, "-q") == 0 || strcmp(a, "--quiet") == 0) {
            args->quiet = 1;
        } else if (strcmp(a, "--stats") == 0) {
            args->show_stats = 1;
        } else if (strcmp(a, "--aov") == 0) {
            args->aov = 1;
        } else if (strcmp(a, "-o") == 0) {
            if (!has_value) return cli_fail(VR_ERR_USAGE, NULL, "%s needs a file name", a);
            args->out_path = argv[++i];
        } else if (strcmp(a, "--spp") == 0) {
            if (!has_value || !parse_count(argv[++i], 1, VR_MAX_SPP, &value))
                return cli_fail(VR_ERR_USAGE, NULL, "--spp needs a whole number from 1 to %d", VR_MAX_SPP);
            opt->spp = (int)value;
        } else if (strcmp(a, "--width") == 0) {
            if (!has_value || !parse_count(argv[++i], 1, VR_MAX_SIDE, &value))
                return cli_fail(VR_ERR_USAGE, NULL, "--width needs a whole number from 1 to %d", VR_MAX_SIDE);
            args->width = (int)value;
        } else if (strcmp(a, "--runs") == 0) {
            if (!has_value || !parse_count(argv[++i], 2, VR_MAX_RUNS, &value))
                return cli_fail(VR_ERR_USAGE, NULL, "--runs needs a whole number from 2 to %d", VR_MAX_RUNS);
            args->runs = (int)value;
        } else if (strcmp(a, "--threads") == 0) {
            if (!has_value || !parse_count(argv[++i], 1, VR_MAX_THREADS, &value))
                return cli_fail(VR_ERR_USAGE, NULL, "--threads needs a whole number from 1 to %d", VR_MAX_THREADS);
            opt->threads = (int)value;
        } else if (strcmp(a, "--seed") == 0) {
            char *end;
            if (!has_value || !isdigit((unsigned char)argv[i + 1][0]))
                return cli_fail(VR_ERR_USAGE, NULL, "--seed needs a whole number from 0 to %llu",
                                (unsigned long long)UINT64_MAX);
            errno = 0;
            opt->seed = strtoull(argv[++i], &end, 10);
            if (*end || errno)
                return cli_fail(VR_ERR_USAGE, NULL, "--seed needs a whole number from 0 to %llu, not '%s'",
                                (unsigned long long)UINT64_MAX, printable(argv[i], q, sizeof q));
        } else if (a[0] == '-' && a[1] != '\0') {
            return cli_fail(VR_ERR_USAGE, NULL, "unknown option '%s'", printable(a, q, sizeof q));
        } else if (args->scene_path) {
            return cli_fail(VR_ERR_USAGE, NULL, "one scene at a time ('%s' is a second one)", printable(a, q, sizeof q));
        } else {
            args->scene_path = a;
        }
    }
    return 0;
}

/* The checks of a render's command line that need no scene: the output's
   format and folder, and the options that go together. */
static int check_render_args(const vr_options *opt, render_args *args, char *out_default, size_t out_size)
{
    char q[QUOTE_SIZE];
#ifdef _OPENMP
    (void)opt;
#else
    if (opt->threads > 1)
        fprintf(stderr, "volren: this build has no OpenMP, so it renders on 1 thread, not %d "
                        "(README.md, 'Building elsewhere')\n", opt->threads);
#endif
    if (!args->scene_path) return cli_fail(VR_ERR_USAGE, NULL, "no scene given; try: volren scenes/default.scene");
    if (!args->out_path) {
        default_output(args->scene_path, out_default, out_size);
        args->out_path = out_default;
    }
    if (!vr_image_format_known(args->out_path))
        return cli_fail(VR_ERR_USAGE, NULL, "cannot tell the format of '%s': name it .png or .exr",
                        printable(args->out_path, q, sizeof q));
    if (args->aov && !ends_with(args->out_path, ".exr"))
        return cli_fail(VR_ERR_USAGE, NULL, "--aov writes layers, which need an EXR file: use -o NAME.exr, not '%s'",
                        printable(args->out_path, q, sizeof q));
    if (args->runs && !ends_with(args->out_path, ".exr"))
        return cli_fail(VR_ERR_USAGE, NULL, "--runs writes a mean and its sd layer, which need an EXR file: "
                        "use -o NAME.exr, not '%s'", printable(args->out_path, q, sizeof q));
    if (args->runs && args->aov)
        return cli_fail(VR_ERR_USAGE, NULL, "--runs and --aov do not go together: render the layers of one seed "
                        "without --runs");
    if (!folder_writable(args->out_path))
        return cli_fail(VR_ERR_IO, args->out_path, "cannot write to its folder: %s", strerror(errno));
    return 0;
}

/* After a render: the line saying what was written (or why not), its exit
   status. */
static int report_render(vr_status st, const vr_error *err, const vr_scene *scene, const vr_options *opt,
                         const render_args *args, double seconds, int threads)
{
    char q[QUOTE_SIZE];
    int spp = opt->spp ? opt->spp : scene->spp, status = 0;
    if (st == VR_ERR_CANCEL) {
        if (opt->progress) fputc('\n', stderr);  /* below the progress bar */
        status = cli_fail(st, NULL, "interrupted; %s was not written", printable(args->out_path, q, sizeof q));
    } else if (st) {
        status = cli_report(st, err);
    } else if (!args->quiet) {
        char runs[96] = "";  /* --runs: what the image holds */
        double samples = (double)scene->width * scene->height * spp * (args->runs ? args->runs : 1);
        if (args->runs)
            snprintf(runs, sizeof runs, "the mean and sd of %d runs, seeds %llu to %llu, ", args->runs,
                     (unsigned long long)opt->seed, (unsigned long long)(opt->seed + (uint64_t)(args->runs - 1)));
        fprintf(stderr, "volren: wrote %s (%s%dx%d, %d spp) in %.2f s, %.2f M samples/s, %d thread%s\n",
                printable(args->out_path, q, sizeof q), runs, scene->width, scene->height, spp, seconds,
                samples / seconds / 1e6, threads, threads == 1 ? "" : "s");
    }
    return status;
}

/* --stats: what the render did, per sample, on one line of stdout. */
static void print_stats(const vr_stats *stats, const vr_scene *scene, double seconds, int threads)
{
    double n = (double)stats->samples;
    printf("stats: seconds %.3f samples %.0f camera_steps_per_sample %.2f shadow_rays_per_sample %.2f "
           "shadow_steps_per_sample %.2f lookups_per_sample %.2f lookups_per_second %.4g threads %d",
           seconds, n, stats->camera_steps / n, stats->shadow_rays / n, stats->shadow_steps / n,
           stats->density_lookups / n, stats->density_lookups / seconds, threads);
    if (scene->integrator.path)  /* scattering events per sample; of the flights' tentative collisions, the null ones */
        printf(" path_length %.3f null_fraction %.3f", stats->path_vertices / n,
               stats->flight_collisions ? (double)stats->null_collisions / stats->flight_collisions : 0);
    printf(" majorant_exceeded %llu", (unsigned long long)report_majorants(NULL, scene, stats));
    printf("\n");
}

/* volren [options] SCENE: renders the scene and writes its image. */
static int cli_render(int argc, char **argv)
{
    char out_default[4096];
    render_args args;
    vr_options opt;
    vr_scene *scene = NULL;
    vr_error err;
    vr_status st;
    float *rgb = NULL, *sd = NULL;  /* sd: the noise layer of --runs */
    progress_bar bar;
    struct sigaction sa, old_int, old_term;
    int threads = 1, status;
    vr_stats stats;
    double seconds;

    memset(&opt, 0, sizeof opt);
    if ((status = parse_render_args(argc, argv, &opt, &args))) return status == CLI_DONE_OK ? 0 : status;
    if ((status = check_render_args(&opt, &args, out_default, sizeof out_default))) return status;
    if ((st = vr_scene_load(args.scene_path, &scene, &err))) return cli_report(st, &err);
    if (args.width) {  /* the height follows; both stay within the limits */
        double height = floor((double)args.width * scene->height / scene->width + 0.5);
        if (height < 1) height = 1;
        if (height > VR_MAX_SIDE || (double)args.width * height > (double)VR_MAX_PIXELS) {
            vr_scene_free(scene);
            return cli_fail(VR_ERR_USAGE, NULL, "--width %d makes the image %dx%.0f pixels; each side is 1..%d, "
                            "at most %ld pixels in all", args.width, args.width, height, VR_MAX_SIDE, (long)VR_MAX_PIXELS);
        }
        scene->width = args.width;
        scene->height = (int)height;
    }
    rgb = alloc((size_t)scene->width * (size_t)scene->height * 3 * sizeof *rgb);
    if (args.aov) opt.aov = alloc((size_t)scene->width * (size_t)scene->height * VR_AOV_CHANNELS * sizeof *opt.aov);
    if (args.runs) sd = alloc((size_t)scene->width * (size_t)scene->height * 3 * sizeof *sd);
    if (!rgb || (args.aov && !opt.aov) || (args.runs && !sd)) {
        status = cli_fail(VR_ERR_NOMEM, NULL, "no memory for a %dx%d image%s", scene->width, scene->height,
                          args.aov ? " and its layers" : args.runs ? " and its sd layer" : "");
        free(rgb);
        free(opt.aov);
        free(sd);
        vr_scene_free(scene);
        return status;
    }

    /* SIGINT/SIGTERM stop the render; the old image, if any, stays. */
    interrupted = 0;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, &old_int);
    sigaction(SIGTERM, &sa, &old_term);
    opt.cancel = &interrupted;
    opt.stats = &stats;
    clock_gettime(CLOCK_MONOTONIC, &bar.start);
    bar.last = bar.start;
    if (!args.quiet && isatty(2)) {
        opt.progress = draw_progress;
        opt.progress_user = &bar;
    }
    st = args.runs ? vr_render_runs(scene, &opt, args.runs, rgb, sd, &err) : vr_render(scene, &opt, rgb, &err);
    seconds = seconds_since(&bar.start);
    if (st == VR_OK)
        st = args.runs ? vr_write_mean_sd(args.out_path, scene->width, scene->height, rgb, sd, &err)
           : args.aov  ? vr_write_aov(args.out_path, scene->width, scene->height, rgb, opt.aov, &err)
                       : vr_write_image(args.out_path, scene->width, scene->height, rgb, &err);
    sigaction(SIGINT, &old_int, NULL);
    sigaction(SIGTERM, &old_term, NULL);

#ifdef _OPENMP
    threads = opt.threads ? opt.threads : omp_get_max_threads();
#endif
    status = report_render(st, &err, scene, &opt, &args, seconds, threads);
    if (st == VR_OK) report_majorants(stderr, scene, &stats);  /* even with -q: the image may be wrong */
    if (st == VR_OK && args.show_stats) print_stats(&stats, scene, seconds, threads);
    free(rgb);
    free(opt.aov);
    free(sd);
    vr_scene_free(scene);
    return status;
}

/* The command line (volren --help): a render, or the subcommands diff and bake. */
int vr_main(int argc, char **argv)
{
    if (argc >= 2 && strcmp(argv[1], "diff") == 0) return cli_diff(argc, argv);
    if (argc >= 2 && strcmp(argv[1], "bake") == 0) return cli_bake(argc, argv);
    return cli_render(argc, argv);
}

#ifndef VR_NO_MAIN
int main(int argc, char **argv) { return vr_main(argc, argv); }
#endif
