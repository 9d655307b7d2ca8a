/* The pSTL robustness kernel: a small register machine stepping N monitors at once.
 *
 * monitor/program.py lowers a formula to instructions over slots (one double per
 * subformula and monitor); this file executes them. Every temporal operator is O(1)
 * amortised per step whatever its window: once/historically keep a monotonic deque
 * (Lemire 2006, "Streaming maximum-minimum filter using no more than three comparisons
 * per element"), since keeps a deque of candidate robustness values that is clamped from
 * the front (see since_w_update). Arithmetic is plain IEEE double (compile with
 * -ffp-contract=off so that no fused multiply-add changes a result against numpy).
 *
 * Layout: code is n_code rows of 7 int64 (op, dst, x, y, p, doff, ioff); per monitor m
 * slots[m*n_slots ..], dstate[m*n_dstate ..], istate[m*n_istate ..], inputs[m*n_inputs ..].
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

enum {
    OP_CONST, OP_LOAD, OP_ADD, OP_SUB, OP_MUL, OP_DIV, OP_NEG, OP_CHECK,
    OP_MIN, OP_MAX, OP_DELAY, OP_ONCE_W, OP_HIST_W, OP_ONCE_U, OP_HIST_U,
    OP_SINCE_W, OP_SINCE_U
};

typedef struct {
    int64_t n_code, n_pre, n_mon, n_slots, n_inputs, n_dstate, n_istate, root;
    const int64_t *code;
    const double *consts;
    const double *inputs;
    double *slots;
    double *dstate;
    int64_t *istate;
    int64_t *err; /* kind (1 = NaN input, 2 = NaN atom), monitor, index */
    int64_t count; /* single-monitor bookkeeping of kernel_module.c's update: steps taken */
    double last;   /* and the robustness they ended with */
} pstl_ctx;

/* Deque header in istate: [counter, head, size, idx[w]]; values in dstate (w doubles).
 * The element that leaves the window is dropped before the new one enters, so w fits. */
#define COUNTER(is) ((is)[0])
#define HEAD(is) ((is)[1])
#define SIZE(is) ((is)[2])
#define IDX(is) ((is) + 3)

static inline int64_t wrap(int64_t i, int64_t cap) { return i >= cap ? i - cap : i; }

/* Sliding max (sign = 1) or min (sign = -1) over the last w samples, truncated at t = 0. */
static inline double window_update(double x, int64_t w, double *val, int64_t *is, int sign) {
    int64_t k = COUNTER(is)++, head = HEAD(is), size = SIZE(is), *idx = IDX(is);
    if (size > 0 && idx[head] <= k - w) { head = wrap(head + 1, w); size--; }
    while (size > 0) {
        double back = val[wrap(head + size - 1, w)];
        if (sign > 0 ? back <= x : back >= x) size--; else break;
    }
    int64_t pos = wrap(head + size, w);
    val[pos] = x; idx[pos] = k; size++;
    HEAD(is) = head; SIZE(is) = size;
    return val[head];
}

/* phi since[0, w-1] psi. Candidates t' carry c(t', t) = min(psi(t'), phi(t'+1..t)), kept in
 * decreasing order from the front. A new phi clamps every candidate above it to phi: those
 * form a prefix, replaced by its newest member with value phi (same value, lives longest). */
static inline double since_w_update(double phi, double psi, int64_t w, double *val, int64_t *is) {
    int64_t cap = w, k = COUNTER(is)++, head = HEAD(is), size = SIZE(is), *idx = IDX(is);
    int64_t newest = -1;
    if (size > 0 && idx[head] <= k - w) { head = wrap(head + 1, cap); size--; }
    while (size > 0 && val[head] > phi) { newest = idx[head]; head = wrap(head + 1, cap); size--; }
    if (newest >= 0) {
        head = head == 0 ? cap - 1 : head - 1;
        val[head] = phi; idx[head] = newest; size++;
    }
    while (size > 0 && val[wrap(head + size - 1, cap)] <= psi) size--;
    int64_t pos = wrap(head + size, cap);
    val[pos] = psi; idx[pos] = k; size++;
    HEAD(is) = head; SIZE(is) = size;
    return val[head];
}

static inline double dmin(double a, double b) { return b < a ? b : a; }
static inline double dmax(double a, double b) { return b > a ? b : a; }

/* Run instructions [begin, end) for every monitor. The loop over monitors is inside each
 * instruction so that one switch dispatch serves the whole batch. Returns 0 or an error
 * kind (then err holds kind, monitor, index). */
static int run(const pstl_ctx *c, int64_t begin, int64_t end) {
    const int64_t S = c->n_slots, D = c->n_dstate, I = c->n_istate, N = c->n_mon;
    for (int64_t i = begin; i < end; i++) {
        const int64_t *op = c->code + 7 * i;
        const int64_t dst = op[1], x = op[2], y = op[3], p = op[4];
        double *s = c->slots;
        double *dv = c->dstate + op[5];
        int64_t *iv = c->istate + op[6];
#define EACH(body) for (int64_t m = 0; m < N; m++) { body; }
        switch (op[0]) {
        case OP_CONST: EACH(s[m * S + dst] = c->consts[p]) break;
        case OP_LOAD:
            EACH(
                double v = c->inputs[m * c->n_inputs + p];
                if (isnan(v)) { c->err[0] = 1; c->err[1] = m; c->err[2] = p; return 1; }
                s[m * S + dst] = v)
            break;
        case OP_ADD: EACH(s[m * S + dst] = s[m * S + x] + s[m * S + y]) break;
        case OP_SUB: EACH(s[m * S + dst] = s[m * S + x] - s[m * S + y]) break;
        case OP_MUL: EACH(s[m * S + dst] = s[m * S + x] * s[m * S + y]) break;
        case OP_DIV: EACH(s[m * S + dst] = s[m * S + x] / s[m * S + y]) break;
        case OP_NEG: EACH(s[m * S + dst] = -s[m * S + x]) break;
        case OP_CHECK:
            EACH(if (isnan(s[m * S + x])) { c->err[0] = 2; c->err[1] = m; c->err[2] = p; return 2; })
            break;
        case OP_MIN: EACH(s[m * S + dst] = dmin(s[m * S + x], s[m * S + y])) break;
        case OP_MAX: EACH(s[m * S + dst] = dmax(s[m * S + x], s[m * S + y])) break;
        case OP_DELAY:
            EACH(
                double *ring = dv + m * D; int64_t *pos = iv + m * I;
                s[m * S + dst] = ring[*pos]; ring[*pos] = s[m * S + x]; *pos = wrap(*pos + 1, p))
            break;
        case OP_ONCE_W: EACH(s[m * S + dst] = window_update(s[m * S + x], p, dv + m * D, iv + m * I, 1)) break;
        case OP_HIST_W: EACH(s[m * S + dst] = window_update(s[m * S + x], p, dv + m * D, iv + m * I, -1)) break;
        case OP_ONCE_U: EACH(dv[m * D] = dmax(dv[m * D], s[m * S + x]); s[m * S + dst] = dv[m * D]) break;
        case OP_HIST_U: EACH(dv[m * D] = dmin(dv[m * D], s[m * S + x]); s[m * S + dst] = dv[m * D]) break;
        case OP_SINCE_W:
            EACH(s[m * S + dst] = since_w_update(s[m * S + x], s[m * S + y], p, dv + m * D, iv + m * I))
            break;
        case OP_SINCE_U:
            EACH(dv[m * D] = dmax(s[m * S + y], dmin(s[m * S + x], dv[m * D])); s[m * S + dst] = dv[m * D])
            break;
        }
#undef EACH
    }
    return 0;
}

/* One step of every monitor. Inputs and atoms are checked for all monitors before any
 * temporal state changes, so a NaN leaves the whole batch as it was. Returns the root
 * robustness of monitor 0, or NaN with err filled in. */
double pstl_step(const pstl_ctx *c) {
    if (run(c, 0, c->n_pre)) return NAN;
    run(c, c->n_pre, c->n_code);
    return c->slots[c->root];
}

/* Offline since over whole arrays (numpy cannot vectorise the candidate deque):
 * w > 0 is phi since[0, w-1] psi, w == 0 is unbounded. Returns -1 if out of memory. */
int pstl_since_trace(const double *phi, const double *psi, int64_t n, int64_t w, double *out) {
    if (w == 0) {
        double state = -INFINITY;
        for (int64_t t = 0; t < n; t++) out[t] = state = dmax(psi[t], dmin(phi[t], state));
        return 0;
    }
    double *val = malloc(sizeof(double) * (size_t)w);
    int64_t *is = calloc((size_t)(w + 3), sizeof(int64_t));
    if (!val || !is) { free(val); free(is); return -1; }
    for (int64_t t = 0; t < n; t++) out[t] = since_w_update(phi[t], psi[t], w, val, is);
    free(val); free(is);
    return 0;
}
