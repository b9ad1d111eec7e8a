/* tests/bench_lookup.c - the cost of one density lookup, for make bench:
   d(x) of a medium at 2^20 random points inside its object, 20 passes.
   usage: tests/bench_lookup SCENE MEDIUM (the medium's first object) */
#include "../volren.c"

int main(int argc, char **argv)
{
    enum { POINTS = 1 << 20, PASSES = 20 };
    vr_scene *s = NULL;
    vr_error err;
    vr_vec3 *points;
    const vr_object *o;
    struct timespec t0;
    double sum = 0, seconds;
    rng rnd = rng_for_pixel(1, 2);
    struct noise_memos memo;  /* a render thread's: the fast noise, as a render computes it */
    render_context ctx;
    int i, k;
    if (argc != 3) { fprintf(stderr, "usage: %s SCENE MEDIUM\n", argv[0]); return 2; }
    if (vr_scene_load(argv[1], &s, &err)) { vr_error_print(&err); return 1; }
    o = holder_of(s, argv[2]);
    points = malloc(POINTS * sizeof *points);
    if (!o || !points) { fprintf(stderr, "%s: no object holds '%s'\n", argv[1], argv[2]); return 1; }
    for (i = 0; i < POINTS; i++)
        points[i] = add(o->min, mul(sub(o->max, o->min),
                                    v3(rng_uniform(&rnd), rng_uniform(&rnd), rng_uniform(&rnd))));
    ctx = context_of(s, NULL, &memo);
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (k = 0; k < PASSES; k++)
        for (i = 0; i < POINTS; i++) sum += density_at(&ctx, &s->media[o->medium], o, points[i]);
    seconds = seconds_since(&t0);
    printf("lookup_ns %.1f (checksum %g)\n", 1e9 * seconds / ((double)POINTS * PASSES), sum);
    free(points);
    vr_scene_free(s);
    return 0;
}
