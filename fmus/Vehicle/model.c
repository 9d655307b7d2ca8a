/* Ego vehicle: kinematic bicycle, rear-axle reference, first-order acceleration lag.
 *
 *   u      = clip(a_cmd, -a_max, a_accel_max),  delta = clip(steer_cmd, +-steer_max)
 *   a'     = (u - a) / tau_a            (a = u when tau_a = 0)
 *   v'     = a,  v >= 0                 (a stopped car stays at v = 0 while a <= 0)
 *   psi'   = v tan(delta) / wheelbase   (Rajamani, Vehicle Dynamics and Control, 2.2)
 *   x_ra'  = v cos(psi),  y_ra' = v sin(psi)   (rear axle)
 * Outputs x, y are the FRONT BUMPER: rear axle + (length - rear_overhang) along the heading.
 *
 * Inputs are constant over a communication step, so every sub-step is solved exactly:
 * a(t) = u + (a0 - u) e^(-t/tau), v and the travelled distance s(t) are its integrals in
 * closed form, and with delta constant the path is a circular arc in s (a line when
 * delta = 0), whatever v(t) is. The stop (v reaching 0) is located inside the sub-step: in
 * closed form without lag, by a bracketed Newton iteration to machine precision with lag;
 * the car never reverses. */
#include "fw.h"

#include <math.h>

typedef struct {
    double a, v, s; /* lag state, speed, distance travelled after time t */
} Motion;

static double clip(double value, double lo, double hi) { return value < lo ? lo : (value > hi ? hi : value); }

/* Exact solution of a' = (u - a)/tau, v' = a from (a0, v0) after time t. */
static Motion motion(double a0, double v0, double u, double tau, double t) {
    Motion m;
    if (tau <= 0.0) {
        m.a = u;
        m.v = v0 + u * t;
        m.s = v0 * t + 0.5 * u * t * t;
    } else {
        double e = expm1(-t / tau); /* e^(-t/tau) - 1, accurate for small t */
        double c = a0 - u;
        m.a = u + c * (1.0 + e);
        m.v = v0 + u * t - c * tau * e;
        m.s = v0 * t + 0.5 * u * t * t + c * tau * (t + tau * e);
    }
    return m;
}

/* First t in (0, t_end] with v(t) = 0, given v(0) >= 0 > v(t_end) and v monotone on the part
 * where the root lies (a(t) is monotone, so v is convex or concave). */
static double stop_time(double a0, double v0, double u, double tau, double t_end) {
    double lo = 0.0, hi = t_end, t;
    int i;
    if (tau <= 0.0) return -v0 / u;
    t = 0.5 * t_end;
    for (i = 0; i < 200 && hi - lo > 4e-16 * hi; i++) {
        Motion m = motion(a0, v0, u, tau, t);
        double next;
        if (m.v == 0.0) return t;
        if (m.v > 0.0) lo = t; else hi = t;
        next = m.a != 0.0 ? t - m.v / m.a : 0.5 * (lo + hi);
        t = (next > lo && next < hi) ? next : 0.5 * (lo + hi); /* Newton, bisection if it leaves the bracket */
    }
    return hi; /* v(hi) <= 0: clamping to 0 there moves the car by at most ~1e-16 s of travel */
}

static void move(ModelData *m, double s, double k) {
    double half = 0.5 * k * s;
    double sinc = fabs(half) < 1e-4 ? 1.0 - half * half / 6.0 : sin(half) / half;
    double mid = m->psi + half; /* chord of the arc: direction psi + k s / 2, length s sinc(k s / 2) */
    m->x_ra += s * sinc * cos(mid);
    m->y_ra += s * sinc * sin(mid);
    m->psi += k * s;
}

static void update_outputs(ModelData *m) {
    double d = m->length - m->rear_overhang;
    m->x = m->x_ra + d * cos(m->psi);
    m->y = m->y_ra + d * sin(m->psi);
    m->lat_offset = m->y - m->lane_center_y;
    m->a = (m->v <= 0.0 && m->a_lag <= 0.0) ? 0.0 : m->a_lag;
}

/* v >= 0 on every interval advanced over, so s >= 0: the clamp only removes rounding (a
 * near-zero speed gives s ~ -1e-35 from cancellation), so that the car never moves backwards. */
static void advance(ModelData *m, Motion to, double k) {
    move(m, fmax(to.s, 0.0), k);
    m->v = to.v;
    m->a_lag = to.a;
}

/* One sub-step of length h with command u and curvature k: at most one stop and one start. */
static void substep(ModelData *m, double u, double k, double h) {
    double tau = m->tau_a, t_min = h;
    if (tau <= 0.0) m->a_lag = u;
    if (m->v > 0.0 || m->a_lag > 0.0) {
        /* moving: v is smallest at the end or where a(t) crosses 0 upwards (a(t) is monotone) */
        Motion lowest;
        double t_stop;
        if (tau > 0.0 && m->a_lag < 0.0 && u > 0.0) t_min = fmin(h, tau * log((u - m->a_lag) / u));
        lowest = motion(m->a_lag, m->v, u, tau, t_min);
        if (lowest.v >= 0.0) {
            advance(m, t_min == h ? lowest : motion(m->a_lag, m->v, u, tau, h), k);
            return;
        }
        t_stop = stop_time(m->a_lag, m->v, u, tau, t_min);
        advance(m, motion(m->a_lag, m->v, u, tau, t_stop), k);
        m->a_lag = fmin(m->a_lag, 0.0);
        h -= t_stop;
    }
    /* standing: the brake holds the car while the (lagged) acceleration is <= 0 */
    m->v = 0.0;
    if (u <= 0.0) {
        m->a_lag = motion(m->a_lag, 0.0, u, tau, h).a;
        return;
    } else {
        /* only with lag (without, a_lag = u > 0 is not standing): start when a(t) reaches 0 */
        double t_go = tau * log((u - m->a_lag) / u);
        if (t_go >= h) {
            m->a_lag = motion(m->a_lag, 0.0, u, tau, h).a;
            return;
        }
        advance(m, motion(0.0, 0.0, u, tau, h - t_go), k);
    }
}

FwStatus model_initialize(FwInstance *inst, ModelData *m) {
    double d = m->length - m->rear_overhang;
    int ok = fw_param_ok(inst, m->length > 0.0, "length", m->length, "> 0") &
             fw_param_ok(inst, m->wheelbase > 0.0, "wheelbase", m->wheelbase, "> 0") &
             fw_param_ok(inst, m->rear_overhang >= 0.0 && m->rear_overhang < m->length, "rear_overhang",
                         m->rear_overhang, "in [0, length)") &
             fw_param_ok(inst, m->tau_a >= 0.0, "tau_a", m->tau_a, ">= 0 (0 disables the lag)") &
             fw_param_ok(inst, m->a_max > 0.0, "a_max", m->a_max, "> 0 (a braking magnitude)") &
             fw_param_ok(inst, m->a_accel_max >= 0.0, "a_accel_max", m->a_accel_max, ">= 0") &
             fw_param_ok(inst, m->steer_max > 0.0 && m->steer_max < 1.5707963267948966, "steer_max",
                         m->steer_max, "in (0, pi/2)") &
             fw_param_ok(inst, m->v0 >= 0.0, "v0", m->v0, ">= 0 (the car never reverses)") &
             fw_param_ok(inst, m->max_substep > 0.0, "max_substep", m->max_substep, "> 0");
    if (!ok) return FW_ERROR;
    m->psi = m->psi0;
    m->v = m->v0;
    m->x_ra = m->x0 - d * cos(m->psi0);
    m->y_ra = m->y0 - d * sin(m->psi0);
    m->a_lag = m->tau_a > 0.0 ? 0.0 : clip(m->a_cmd, -m->a_max, m->a_accel_max);
    update_outputs(m);
    return FW_OK;
}

FwStatus model_do_step(FwInstance *inst, ModelData *m, double t, double h) {
    double u = clip(m->a_cmd, -m->a_max, m->a_accel_max);
    double k = tan(clip(m->steer_cmd, -m->steer_max, m->steer_max)) / m->wheelbase;
    size_t i, n = fw_substeps(h, m->max_substep);
    (void)inst;
    (void)t;
    for (i = 0; i < n; i++) substep(m, u, k, h / (double)n);
    update_outputs(m);
    return FW_OK;
}
