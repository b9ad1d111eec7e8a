/* tests/scene_check.h - what any input to the parser must give, shared by
   the fuzz harness and the unit test that replays tests/fuzz-corpus and
   tests/fuzz-regressions, and the radiance() both call. Include after volren.c. */

/* The radiance along r by the scene's integrator, its terms thrown away. */
static vr_vec3 radiance(const vr_scene *s, ray r, rng *rnd)
{
    ray_terms t;
    render_context ctx = context_of(s, NULL, NULL);
    ctx.rnd = rnd;
    roulette_weight(&ctx, 1);  /* as a render's camera ray */
    return s->integrator.path ? path_terms(&ctx, r, &t) : radiance_terms(&ctx, r, &t);
}

/* 1 when text holds printable ASCII only (0x20..0x7e), as every message must. */
static int all_printable(const char *text)
{
    for (; *text; text++)
        if (!(*text >= 0x20 && *text <= 0x7e)) return 0;
    return 1;
}

/* 1 when bytes parse into a scene the renderer can trust (one sample of
   its centre pixel is finite and >= 0), or are refused as a scene error
   with a printable message and no scene; 0 for anything else (a parser bug). */
static int scene_input_ok(const char *bytes, size_t size)
{
    vr_scene *s = NULL;
    vr_error err;
    vr_status st;
    int ok = 1;
    err.message[0] = '\0';
    st = vr_scene_parse(bytes, (long)size, "fuzz.scene", &s, &err);
    if (st != VR_OK)
        return st == VR_ERR_SCENE && err.message[0] != '\0' && all_printable(err.message) && s == NULL;
    if (s->width < 1 || s->height < 1 || s->spp < 1 || !(s->march.step > 0) ||
        !(s->march.shadow_step > 0) || s->n_objects > VR_MAX_OBJECTS)
        ok = 0;
    if (ok && s->n_objects <= 8 && s->n_lights <= 4) {  /* keep each input cheap */
        camera_frame cam = camera_frame_of(s);
        rng rnd = rng_for_pixel(0, 0);
        vr_vec3 L = radiance(s, camera_ray(&cam, 0.5 * s->width, 0.5 * s->height), &rnd);
        ok = isfinite(L.x) && isfinite(L.y) && isfinite(L.z) && L.x >= 0 && L.y >= 0 && L.z >= 0;
    }
    vr_scene_free(s);
    return ok;
}
