/* The compiled run of shad_blocks (shad_blocks.cgen.run): one sb_model per batch member.
 *
 * Appended to the generated model.c (with model.h inlined) to make one translation unit; the
 * model provides sb_model, sb_init, sb_configure, sb_outputs and sb_updates. Kept as a C file
 * (package data of shad_blocks.cgen) so that a compiler and a reader can open it. */
#include <stddef.h>
#include <stdlib.h>

#define SB_API __attribute__((visibility("default")))

SB_API void sb_run_layout(int64_t *out) {
    out[0] = (int64_t)sizeof(sb_model);
    out[1] = (int64_t)offsetof(sb_model, S);
    out[2] = (int64_t)offsetof(sb_model, X);
    out[3] = (int64_t)offsetof(sb_model, P);
    out[4] = (int64_t)offsetof(sb_model, K);
    out[5] = (int64_t)offsetof(sb_model, U);
    out[6] = (int64_t)offsetof(sb_model, msg);
    out[7] = (int64_t)offsetof(sb_model, tick);
    out[8] = SB_NS;
    out[9] = SB_NX;
    out[10] = SB_NP;
    out[11] = SB_NK;
    out[12] = SB_NU;
    out[13] = (int64_t)sizeof(((sb_model *)0)->msg);
    out[14] = (int64_t)offsetof(sb_model, XC);
    out[15] = (int64_t)offsetof(sb_model, solver);
    out[16] = SB_NXC;
    out[17] = (int64_t)offsetof(sb_model, sh);
    out[18] = SB_NSH;
}

SB_API void sb_run_init(sb_model *ms, int64_t n) {
    for (int64_t i = 0; i < n; i++) sb_init(ms + i);
}

/* constants from the parameters, initial states: -1, or the first member whose setup failed */
SB_API int64_t sb_run_configure(sb_model *ms, int64_t n) {
    for (int64_t i = 0; i < n; i++) {
        if (sb_configure(ms + i)) return i;
    }
    return -1;
}

/* Copy n doubles: the usual few inline (gcc makes a loop of unknown length a memcpy call, which costs
 * more than the copy for the one to four values of a signal, once per member and tick). */
static inline void sb_copy(double *restrict dst, const double *restrict src, int64_t n) {
    if (n == 1) { /* the usual case (a scalar signal): one compare instead of the switch's indirect jump */
        dst[0] = src[0];
        return;
    }
    switch (n) {
    case 4: dst[3] = src[3]; /* fall through */
    case 3: dst[2] = src[2]; /* fall through */
    case 2: dst[1] = src[1]; /* fall through */
    case 1: dst[0] = src[0]; /* fall through */
    case 0: return;
    default: memcpy(dst, src, (size_t)n * sizeof(double));
    }
}

/* Members run side by side in the loop of sb_run_ticks (lanes). */
#ifndef SB_LANES
#define SB_LANES 16
#endif

/* One tick k of member i (struct m): inputs (and the shared outputs of the tick, `row`, when not NULL),
 * outputs, log row li (none when li < 0), updates. Returns 1 when a block failed (message in m->msg). */
static inline int sb_member_tick(sb_model *m, int64_t i, int64_t k, int64_t k0, int64_t kup, int64_t li,
                                 int64_t n_in, const int64_t *in_desc, const double *const *in_ptr,
                                 int64_t n_log, const int64_t *log_desc, double *const *log_ptr, int64_t n_sh,
                                 const int64_t *sh_desc, const double *row) {
    m->tick = k;
    for (int64_t a = 0; a < n_in; a++) {
        const int64_t off = in_desc[3 * a], size = in_desc[3 * a + 1], rows = in_desc[3 * a + 2];
        sb_copy(m->S + off, in_ptr[a] + ((k - k0) * rows + (rows == 1 ? 0 : i)) * size, size);
    }
    for (int64_t r = 0; r < n_sh; r++) { /* the shared outputs of the tick (sb_outputs skips them) */
        const int64_t off = sh_desc[2 * r], size = sh_desc[2 * r + 1];
        sb_copy(m->S + off, row, size);
        row += size;
    }
    if (sb_outputs(m)) return 1;
    if (li >= 0) {
        for (int64_t l = 0; l < n_log; l++) {
            const int64_t off = log_desc[3 * l], size = log_desc[3 * l + 1];
            sb_copy(log_ptr[l] + (i * log_desc[3 * l + 2] + li) * size, m->S + off, size);
        }
    }
    if (k < kup) {
        sb_updates(m);
        m->started = 1;
    }
    return 0;
}

#ifdef SB_LANE_MODEL
/* Lanes inner (shad_blocks.cgen.lanes): members ib..ie-1 as one sb_lanes group, each value a row of
 * SB_LANES members, so that every block's statements run as a loop over the members that gcc vectorises
 * (sb_run_ticks with lanes = 1; the caller decides). */

/* members ib..ie-1 into group g; the lanes past ie - ib repeat member ie - 1 (finite values, never read back) */
static void sb_lanes_gather(sb_lanes *g, sb_model *ms, int64_t ib, int64_t ie) {
    g->tick = ms[ib].tick;
    g->nl = ie - ib;
    g->started = ms[ib].started;
    memcpy(g->sh, ms[ib].sh, sizeof g->sh);
    for (int64_t l = 0; l < SB_LANES; l++) {
        sb_model *m = ms + (ib + l < ie ? ib + l : ie - 1);
        g->mem[l] = m;
        for (int64_t j = 0; j < SB_NS; j++) g->S[j][l] = m->S[j];
        for (int64_t j = 0; j < SB_NX; j++) g->X[j][l] = m->X[j];
        for (int64_t j = 0; j < SB_NP; j++) g->P[j][l] = m->P[j];
        for (int64_t j = 0; j < SB_NK; j++) g->K[j][l] = m->K[j];
        for (int64_t j = 0; j < SB_NU; j++) g->U[j][l] = m->U[j];
    }
}

/* the signals, states and tick of the ticks run back into the members (the parameters and run constants
 * are read-only in the lanes; blocks that run member by member keep theirs in the members' structs) */
static void sb_lanes_scatter(const sb_lanes *g) {
    for (int64_t l = 0; l < g->nl; l++) {
        sb_model *m = g->mem[l];
        for (int64_t j = 0; j < SB_NS; j++) m->S[j] = g->S[j][l];
        for (int64_t j = 0; j < SB_NX; j++) m->X[j] = g->X[j][l];
        m->tick = g->tick;
    }
}

/* One tick k of the nl members ib.. of group g, as sb_member_tick. Returns 1 when a member's code or a check
 * failed: the group has neither logged nor updated the tick (its states are those of the tick's start, some
 * of its outputs computed), so the tick can run again member by member. */
static inline int sb_lanes_tick(sb_lanes *g, int64_t ib, int64_t nl, int64_t k, int64_t k0, int64_t kup,
                                 int64_t li, int64_t n_in, const int64_t *in_desc, const double *const *in_ptr,
                                 int64_t n_log, const int64_t *log_desc, double *const *log_ptr, int64_t n_sh,
                                 const int64_t *sh_desc, const double *row) {
    g->tick = k;
    for (int64_t a = 0; a < n_in; a++) {
        const int64_t off = in_desc[3 * a], size = in_desc[3 * a + 1], rows = in_desc[3 * a + 2];
        const double *src = in_ptr[a] + (k - k0) * rows * size;
        if (rows == 1) {
            for (int64_t e = 0; e < size; e++)
                for (int64_t l = 0; l < SB_LANES; l++) g->S[off + e][l] = src[e];
        } else {
            for (int64_t l = 0; l < nl; l++)
                for (int64_t e = 0; e < size; e++) g->S[off + e][l] = src[(ib + l) * size + e];
        }
    }
    for (int64_t r = 0; r < n_sh; r++) {
        const int64_t off = sh_desc[2 * r], size = sh_desc[2 * r + 1];
        for (int64_t e = 0; e < size; e++)
            for (int64_t l = 0; l < SB_LANES; l++) g->S[off + e][l] = row[e];
        row += size;
    }
    if (sb_outputs_lanes(g)) return 1;
    if (li >= 0) {
        for (int64_t q = 0; q < n_log; q++) {
            const int64_t off = log_desc[3 * q], size = log_desc[3 * q + 1], rows = log_desc[3 * q + 2];
            for (int64_t l = 0; l < nl; l++) {
                double *dst = log_ptr[q] + ((ib + l) * rows + li) * size;
                for (int64_t e = 0; e < size; e++) dst[e] = g->S[off + e][l];
            }
        }
    }
    if (k < kup) {
        sb_updates_lanes(g);
        if (!g->started) { /* what the members' own code reads (member by member within the lanes) */
            for (int64_t l = 0; l < g->nl; l++) g->mem[l]->started = 1;
            g->started = 1;
        }
    }
    return 0;
}
#endif

#ifdef SB_LANE_MODEL
/* The lane path stays out of sb_run_ticks (noinline): its flatten would inline every helper the members'
 * own code calls into it a second time, which tripled gcc's time on the Table III study's model (with
 * the lane code forced). */

/* members i0..i1-1 into their groups */
__attribute__((noinline)) static void sb_lanes_open(sb_lanes *groups, sb_model *ms, int64_t i0, int64_t i1) {
    for (int64_t ib = i0, gi = 0; ib < i1; ib += SB_LANES, gi++)
        sb_lanes_gather(groups + gi, ms, ib, (ib + SB_LANES < i1) ? ib + SB_LANES : i1);
}

__attribute__((noinline)) static void sb_lanes_close(const sb_lanes *groups, int64_t ngroups) {
    for (int64_t gi = 0; gi < ngroups; gi++) sb_lanes_scatter(groups + gi);
}

/* A member of group g failed at tick k: the tick again member by member from its start, so that the failure
 * reported is the one the member-by-member loop meets first (and its message). Returns the first failing
 * member (ib + nl: none). Out of line: the member code once more in sb_lanes_block would double gcc's time. */
__attribute__((noinline)) static int64_t sb_lanes_fallback(sb_lanes *g, sb_model *ms, int64_t ib, int64_t nl,
                                                         int64_t k, int64_t k0, int64_t kup, int64_t li,
                                                         int64_t n_in, const int64_t *in_desc,
                                                         const double *const *in_ptr, int64_t n_log,
                                                         const int64_t *log_desc, double *const *log_ptr,
                                                         int64_t n_sh, const int64_t *sh_desc, const double *row) {
    g->tick = k;
    sb_lanes_scatter(g);
    int64_t i = ib;
    for (; i < ib + nl; i++) {
        if (sb_member_tick(ms + i, i, k, k0, kup, li, n_in, in_desc, in_ptr, n_log, log_desc, log_ptr, n_sh,
                           sh_desc, row))
            break;
    }
    return i;
}

/* Ticks kb..ke-1 of every group (sb_run_ticks' arguments; shared: the table of this block of ticks).
 * one: the groups' structs are not kept between blocks of ticks (there is one block): groups[0] holds each
 * group in turn, gathered before its ticks and scattered after (the memory of one group, not of all).
 * Returns kstop: unchanged, or the tick of a failure (in fail). flatten: the lane code and the helpers it
 * calls inlined (two samples of one Box-Muller pair then share its log and sincos, as in the member loop). */
__attribute__((flatten, noinline)) static int64_t sb_lanes_block(sb_lanes *groups, sb_model *ms, int64_t i0, int64_t i1,
                                                      int64_t kb, int64_t ke, int64_t k0, int64_t kup, int64_t dec,
                                                      int64_t row0, int64_t n_in, const int64_t *in_desc,
                                                      const double *const *in_ptr, int64_t n_log,
                                                      const int64_t *log_desc, double *const *log_ptr,
                                                      const double *shared, int64_t nshared, int64_t n_sh,
                                                      const int64_t *sh_desc, int64_t *fail, int64_t kstop,
                                                      int one) {
    for (int64_t ib = i0, gj = 0; ib < i1; ib += SB_LANES, gj++) {
        const int64_t nl = (ib + SB_LANES < i1) ? SB_LANES : i1 - ib;
        const int64_t gi = one ? 0 : gj;
        if (ke > kstop) ke = kstop; /* a failure in an earlier group: no need to run past it */
        if (one) sb_lanes_gather(groups, ms, ib, ib + nl);
        for (int64_t k = kb; k < ke; k++) {
            const double *row = shared ? shared + (k - kb) * nshared : NULL;
            const int64_t li = (n_log && k % dec == 0) ? row0 + k / dec : -1;
            if (!sb_lanes_tick(groups + gi, ib, nl, k, k0, kup, li, n_in, in_desc, in_ptr, n_log, log_desc,
                               log_ptr, n_sh, sh_desc, row))
                continue;
            const int64_t i = sb_lanes_fallback(groups + gi, ms, ib, nl, k, k0, kup, li, n_in, in_desc, in_ptr,
                                                n_log, log_desc, log_ptr, n_sh, sh_desc, row);
            if (i < ib + nl) {
                fail[0] = i;
                fail[1] = k;
                kstop = k;
                groups[gi].nl = 0; /* the members hold the state of the run from here on */
                break;
            }
            sb_lanes_gather(groups + gi, ms, ib, ib + nl); /* (the same code cannot pass now) */
        }
        if (one) sb_lanes_scatter(groups);
    }
    return kstop;
}
#endif

/* Ticks k0..k1-1 of members i0..i1-1 of n: inputs, outputs, log row (k % dec == 0), updates (k < kup).
 * Blocks of `blk` ticks, SB_LANES members at a time within a block (members are independent; a block's
 * input rows stay in the cache while every member reads them).
 * in_desc: (offset in S, size, rows B) per input, table (k1-k0, B, size) at in_ptr;
 * log_desc: (offset in S, size, rows) per logged signal, buffer (n, rows, size) at log_ptr, member-major
 * so that each member writes one sequential stream; the row of tick k is li0 + k / dec - ceil(k0 / dec).
 * lanes: run the members in lane groups (a model with SB_LANE_MODEL; otherwise ignored).
 * Returns the next log row, or -1 with fail = {member, tick} of the earliest failure. */
/* flatten: the model's sb_outputs and sb_updates inlined into the loop (gcc keeps a model function called
 * from four places out of line; the call per member and tick costs as much as a small diagram's blocks) */
__attribute__((flatten)) SB_API int64_t sb_run_ticks(sb_model *ms, int64_t i0, int64_t i1, int64_t n, int64_t k0, int64_t k1, int64_t kup,
                            int64_t dec, int64_t li0, int64_t n_in, const int64_t *in_desc,
                            const double *const *in_ptr, int64_t n_log, const int64_t *log_desc,
                            double *const *log_ptr, int64_t blk, int64_t n_sh, const int64_t *sh_desc,
                            int64_t lanes, int64_t *fail) {
    int64_t kstop = k1;
    (void)lanes;
    const int64_t row0 = li0 - (k0 + dec - 1) / dec;
    fail[0] = -1;
    fail[1] = -1;
    if (blk < 1) blk = 1;
    /* A batch: the outputs no member parameter touches (n_sh ranges of S, flagged in every member's m->sh)
     * are computed once per tick, on the first member's struct, into a table of the block of ticks that
     * every member copies from. */
    int64_t nshared = 0;
    for (int64_t r = 0; r < n_sh; r++) nshared += sh_desc[2 * r + 1];
    double *shared = NULL;
    if (nshared > 0) {
        const int64_t span = (blk < k1 - k0) ? blk : k1 - k0;
        shared = malloc((size_t)(span > 0 ? span : 1) * (size_t)nshared * sizeof(double));
        if (!shared) {
            fail[0] = i0;
            fail[1] = k0;
            snprintf(ms[i0].msg, sizeof ms[i0].msg, "compiled run: out of memory for the shared outputs");
            return -1;
        }
    }
#ifdef SB_LANE_MODEL
    /* one block of ticks (no exported inputs): one group's struct at a time; else every group's, kept from
     * block to block. Without the memory for them, member by member (the same results). */
    sb_lanes *groups = NULL;
    const int one = blk >= k1 - k0;
    const int64_t ngroups = one ? 1 : (i1 - i0 + SB_LANES - 1) / SB_LANES;
    if (lanes) {
        groups = aligned_alloc(64, ((size_t)ngroups * sizeof(sb_lanes) + 63) / 64 * 64);
        if (groups && !one) sb_lanes_open(groups, ms, i0, i1);
    }
#endif
    for (int64_t kb = k0; kb < kstop; kb += blk) {
        int64_t kblk = (kb + blk < kstop) ? kb + blk : kstop;
        if (shared) {
            sb_model *m = ms + i0;
            for (int64_t k = kb; k < kblk; k++) {
                m->tick = k;
                if (sb_outputs_shared(m)) {
                    fail[0] = i0;
                    fail[1] = k;
                    kstop = kblk = k; /* the members run the ticks before the failure */
                    break;
                }
                double *row = shared + (k - kb) * nshared;
                for (int64_t r = 0; r < n_sh; r++) {
                    const int64_t off = sh_desc[2 * r], size = sh_desc[2 * r + 1];
                    sb_copy(row, m->S + off, size);
                    row += size;
                }
            }
        }
#ifdef SB_LANE_MODEL
        if (groups) {
            kstop = sb_lanes_block(groups, ms, i0, i1, kb, (kblk < kstop) ? kblk : kstop, k0, kup, dec, row0,
                                   n_in, in_desc, in_ptr, n_log, log_desc, log_ptr, shared, nshared,
                                   shared ? n_sh : 0, sh_desc, fail, kstop, one);
            continue;
        }
#endif
        /* SB_LANES members side by side, tick by tick: their dependency chains are independent, so the
         * CPU overlaps them (one member alone waits on the latency of its own chain every tick) */
        for (int64_t ib = i0; ib < i1; ib += SB_LANES) {
            const int64_t ie = (ib + SB_LANES < i1) ? ib + SB_LANES : i1;
            const int64_t ke = (kblk < kstop) ? kblk : kstop;
            for (int64_t k = kb; k < ke; k++) {
                const double *row = shared ? shared + (k - kb) * nshared : NULL;
                const int64_t li = (n_log && k % dec == 0) ? row0 + k / dec : -1; /* once per tick, not member */
                int64_t i = ib;
                for (; i < ie; i++) {
                    if (sb_member_tick(ms + i, i, k, k0, kup, li, n_in, in_desc, in_ptr, n_log, log_desc,
                                       log_ptr, shared ? n_sh : 0, sh_desc, row))
                        break;
                }
                if (i < ie) {
                    fail[0] = i;
                    fail[1] = k;
                    kstop = k; /* the other members need not run past the earliest failure */
                    break;
                }
            }
        }
    }
#ifdef SB_LANE_MODEL
    if (groups) {
        if (!one) sb_lanes_close(groups, ngroups);
        free(groups);
    }
#endif
    free(shared);
    if (fail[0] >= 0) return -1;
    return k1 > k0 ? row0 + (k1 - 1) / dec + 1 : li0;
}

/* One tick of one member with its inputs already written into m->S: the outputs at m->tick, every
 * state update, then m->tick + 1 (what a per-tick stepper runs: the live loop, co-simulation).
 * Returns 0, or -1 with the message in m->msg. */
SB_API int64_t sb_run_step(sb_model *m) {
    if (sb_outputs(m)) return -1;
    sb_updates(m);
    m->started = 1;
    m->tick += 1;
    return 0;
}

/* After parameters changed in m->P (and Python's run constants in m->K, m->U): recompute the
 * constants C derives from them, once. Returns -1, or the first member whose setup failed. */
SB_API int64_t sb_run_retune(sb_model *ms, int64_t n) {
    for (int64_t i = 0; i < n; i++) {
        ms[i].kdirty = 1;
        if (sb_configure(ms + i)) return i;
    }
    return -1;
}
