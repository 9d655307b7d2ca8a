/* Front vehicle: a longitudinal point mass whose acceleration is piecewise constant.
 *
 * Profiles (parameter `profile`):
 *   0  cruise at v0 forever (a = 0).
 *   1  random speed changes: at t = t_change, 2 t_change, ... a new target speed is drawn
 *      uniformly from [v_min, v_max]; the car accelerates at +-a_comf until it reaches the
 *      target exactly, then holds it. The initial target is v0.
 *   2  as 1 until t_brake, then a hard brake at -a_max to standstill, and it stays stopped
 *      (no more target draws). t_brake < 0 draws the brake time uniformly from
 *      [t_brake_min, t_brake_max] (first draw of the seed's stream, at initialisation).
 *   3  stop-and-go wave: hold v0 for a hold time, then decelerate at -a_wave to v_low, hold,
 *      accelerate at +a_wave to v_high, hold, decelerate to v_low, ... Every hold time is drawn
 *      uniformly from [t_hold_min, t_hold_max] when the hold begins (the first, of v0, at
 *      initialisation). After a hold at v_low the next target is v_high, after any other hold
 *      v_low. No hard brake, no random target draws.
 *
 * Lane (any profile): output in_lane is 1 from t_enter on and 0 before; t_enter < 0 means
 * always in the lane (1). It is a label for the scenario (a car in the adjacent lane that cuts
 * in at t_enter); the motion never depends on it. in_lane is read at communication points:
 * 1 at a point t >= t_enter.
 *
 * Exactness and determinism: every switch of the acceleration (target drawn, target reached,
 * brake start, standstill) is an event located at its exact time inside whatever step it
 * falls in, and the random draws happen at those event times in a fixed order from a
 * splitmix64 stream seeded with `seed`. So a given seed gives the same trajectory for any
 * communication step size, up to floating-point rounding of the position sums (~1e-12 m).
 * Output `a` is the acceleration that applies from the current time on (right limit). */
#include "fw.h"

#include <math.h>

static double draw(ModelData *m, double lo, double hi) { return lo + (hi - lo) * fw_rng_uniform(&m->rng); }

static int braking(const ModelData *m, double t) { return t >= m->t_brake_at; }

/* Magnitude of the acceleration towards the target: a_wave in the wave, else a_comf. */
static double speed_change_rate(const ModelData *m) { return m->profile == 3 ? m->a_wave : m->a_comf; }

static double current_accel(const ModelData *m, double t) {
    if (braking(m, t)) return m->v > 0.0 ? -m->a_max : 0.0;
    if (m->v < m->v_target) return speed_change_rate(m);
    if (m->v > m->v_target) return -speed_change_rate(m);
    return 0.0;
}

/* Target changes due at time t: random draws (profiles 1 and 2, before the brake), or the end
 * of a wave hold (profile 3: the other level becomes the target; no hold until it is reached). */
static void draw_due_targets(ModelData *m, double t) {
    if (m->profile == 3) {
        if (m->t_next_change <= t) {
            m->v_target = m->v_target == m->v_low ? m->v_high : m->v_low;
            m->t_next_change = INFINITY;
        }
        return;
    }
    while (m->profile >= 1 && m->t_next_change <= t && !braking(m, m->t_next_change)) {
        m->v_target = draw(m, m->v_min, m->v_max);
        m->t_next_change += m->t_change;
    }
}

static double lane_flag(const ModelData *m, double t) { return m->t_enter < 0.0 || t >= m->t_enter ? 1.0 : 0.0; }

/* Advance from t to t_end, one constant-acceleration segment per event interval. */
static void drive(ModelData *m, double t, double t_end) {
    for (;;) {
        double a, t_next = t_end, dt;
        int snap_target = 0, snap_stop = 0;
        draw_due_targets(m, t);
        a = current_accel(m, t);
        m->a = a;
        if (t >= t_end) return;
        if (braking(m, t)) {
            if (a < 0.0 && t + m->v / m->a_max <= t_next) t_next = t + m->v / m->a_max, snap_stop = 1;
        } else {
            double rate = speed_change_rate(m);
            if (a != 0.0 && t + fabs(m->v_target - m->v) / rate <= t_next)
                t_next = t + fabs(m->v_target - m->v) / rate, snap_target = 1;
            if (m->t_brake_at < t_next) t_next = m->t_brake_at, snap_target = 0;
            if (m->profile >= 1 && m->t_next_change < t_next) t_next = m->t_next_change, snap_target = 0;
        }
        dt = t_next - t;
        m->x += m->v * dt + 0.5 * a * dt * dt;
        m->v += a * dt;
        if (snap_target) m->v = m->v_target; /* remove rounding: the event is "target reached" */
        if (snap_target && m->profile == 3) m->t_next_change = t_next + draw(m, m->t_hold_min, m->t_hold_max);
        if (snap_stop || m->v < 0.0) m->v = 0.0;
        t = t_next;
    }
}

FwStatus model_initialize(FwInstance *inst, ModelData *m) {
    int ok = fw_param_ok(inst, m->profile >= 0 && m->profile <= 3, "profile", m->profile,
                         "0 (cruise), 1 (random speed changes), 2 (changes + hard brake) or 3 (stop-and-go wave)") &
             fw_param_ok(inst, m->v0 >= 0.0, "v0", m->v0, ">= 0") &
             fw_param_ok(inst, m->length > 0.0, "length", m->length, "> 0") &
             fw_param_ok(inst, m->a_max > 0.0, "a_max", m->a_max, "> 0 (a braking magnitude)") &
             fw_param_ok(inst, m->a_comf > 0.0, "a_comf", m->a_comf, "> 0") &
             fw_param_ok(inst, m->v_min >= 0.0, "v_min", m->v_min, ">= 0") &
             fw_param_ok(inst, m->v_max >= m->v_min, "v_max", m->v_max, ">= v_min") &
             fw_param_ok(inst, m->t_change > 0.0, "t_change", m->t_change, "> 0") &
             fw_param_ok(inst, m->t_brake_min >= 0.0, "t_brake_min", m->t_brake_min, ">= 0") &
             fw_param_ok(inst, m->t_brake_max >= m->t_brake_min, "t_brake_max", m->t_brake_max, ">= t_brake_min") &
             fw_param_ok(inst, m->max_substep > 0.0, "max_substep", m->max_substep, "> 0") &
             fw_param_ok(inst, m->a_wave > 0.0, "a_wave", m->a_wave, "> 0") &
             fw_param_ok(inst, m->v_low >= 0.0, "v_low", m->v_low, ">= 0") &
             fw_param_ok(inst, m->v_high > m->v_low, "v_high", m->v_high, "> v_low") &
             fw_param_ok(inst, m->t_hold_min >= 0.0, "t_hold_min", m->t_hold_min, ">= 0") &
             fw_param_ok(inst, m->t_hold_max >= m->t_hold_min, "t_hold_max", m->t_hold_max, ">= t_hold_min");
    if (!ok) return FW_ERROR;
    m->rng = (uint64_t)(uint32_t)m->seed;
    m->t_brake_at = INFINITY;
    if (m->profile == 2) m->t_brake_at = m->t_brake >= 0.0 ? m->t_brake : draw(m, m->t_brake_min, m->t_brake_max);
    m->v_target = m->v0;
    m->t_next_change = m->t_change;
    if (m->profile == 3) m->t_next_change = inst->time + draw(m, m->t_hold_min, m->t_hold_max);
    m->x = m->x0;
    m->v = m->v0;
    m->a = current_accel(m, inst->time);
    m->in_lane = lane_flag(m, inst->time);
    return FW_OK;
}

FwStatus model_do_step(FwInstance *inst, ModelData *m, double t, double h) {
    size_t i, n = fw_substeps(h, m->max_substep);
    (void)inst;
    for (i = 0; i < n; i++) {
        double end = i + 1 == n ? t + h : t + h * (double)(i + 1) / (double)n;
        drive(m, t + h * (double)i / (double)n, end);
    }
    m->in_lane = lane_flag(m, t + h);
    return FW_OK;
}
