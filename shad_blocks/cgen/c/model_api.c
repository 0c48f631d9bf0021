/* The entry points every generated model.c ends with (shad_blocks.cgen.model): initialise, bring the
 * constants and the initial state up to date, the outputs at the current tick, n ticks with the inputs
 * held. The model-specific parts (sb_setup, sb_reset_states, sb_outputs, sb_updates) come before. */
void sb_init(sb_model *m) {
    memset(m, 0, sizeof *m);
    memcpy(m->P, SB_P0, sizeof m->P);
    m->solver = SB_SOLVER;
    m->kdirty = m->xdirty = m->dirty = 1;
}

int sb_configure(sb_model *m) {
    if (m->kdirty) {
        if (sb_setup(m)) return 1;
        m->kdirty = 0;
        m->dirty = 1;
    }
    if (m->xdirty) {
        if (!m->started) sb_reset_states(m);
        m->xdirty = 0;
        m->dirty = 1;
    }
    return 0;
}

int sb_prepare(sb_model *m) {
    if (sb_configure(m)) return 1;
    if (m->dirty) {
        if (sb_outputs(m)) return 1;
        m->dirty = 0;
    }
    return 0;
}

int sb_advance(sb_model *m, int64_t n) {
    if (sb_prepare(m)) return 1;
    for (int64_t i = 0; i < n; i++) {
        sb_updates(m);
        m->tick++;
        m->started = 1;
        if (sb_outputs(m)) {
            m->dirty = 1;
            return 1;
        }
    }
    return 0;
}
