/* Helpers of the generated models of shad_blocks (pasted into every model.c by shad_blocks.cgen.model).
 * The same arithmetic as the Python blocks: numpy's NaN-propagating max/min, the counter-based noise of
 * shad_blocks/core/rng.py, numpy.searchsorted. */
#define SB_UNUSED __attribute__((unused))

/* numpy's maximum/minimum: NaN propagates from either side */
static inline SB_UNUSED double sb_npmax(double a, double b) { return (a >= b || a != a) ? a : b; }
static inline SB_UNUSED double sb_npmin(double a, double b) { return (a <= b || a != a) ? a : b; }

/* SplitMix64 finaliser and counter-based Box-Muller, as shad_blocks/core/rng.py */
static inline SB_UNUSED uint64_t sb_mix64(uint64_t z) {
    z = (z ^ (z >> 30)) * UINT64_C(0xBF58476D1CE4E5B9);
    z = (z ^ (z >> 27)) * UINT64_C(0x94D049BB133111EB);
    return z ^ (z >> 31);
}
/* Box-Muller pair p: samples 2p (r cos) and 2p + 1 (r sin) of the stream, from the counters 4p + 1, 4p + 2 */
static inline SB_UNUSED void sb_normal_pair(uint64_t key, uint64_t pair, double *c, double *s) {
    const uint64_t i = pair * UINT64_C(4);
    const uint64_t h1 = sb_mix64(key + (i + UINT64_C(1)) * UINT64_C(0x9E3779B97F4A7C15));
    const uint64_t h2 = sb_mix64(key + (i + UINT64_C(2)) * UINT64_C(0x9E3779B97F4A7C15));
    const double u1 = ((double)(h1 >> 11) + 1.0) * 0x1p-53;
    const double u2 = (double)(h2 >> 11) * 0x1p-53;
    const double r = sqrt(-2.0 * log(u1)), theta = 6.283185307179586 * u2;
    *c = r * cos(theta);
    *s = r * sin(theta);
}
/* one sample: the output of its pair that it is (half the trigonometry of a pair) */
static SB_UNUSED double sb_normal(uint64_t key, uint64_t index) {
    const uint64_t i = (index >> 1) * UINT64_C(4);
    const uint64_t h1 = sb_mix64(key + (i + UINT64_C(1)) * UINT64_C(0x9E3779B97F4A7C15));
    const uint64_t h2 = sb_mix64(key + (i + UINT64_C(2)) * UINT64_C(0x9E3779B97F4A7C15));
    const double u1 = ((double)(h1 >> 11) + 1.0) * 0x1p-53;
    const double u2 = (double)(h2 >> 11) * 0x1p-53;
    const double r = sqrt(-2.0 * log(u1)), theta = 6.283185307179586 * u2;
    return r * ((index & 1) ? sin(theta) : cos(theta));
}

/* numpy.searchsorted(a, v, side="right") */
static SB_UNUSED int64_t sb_search_right(const double *a, int64_t n, double v) {
    int64_t lo = 0, hi = n;
    while (lo < hi) {
        const int64_t mid = lo + (hi - lo) / 2;
        if (a[mid] <= v) lo = mid + 1; else hi = mid;
    }
    return lo;
}
