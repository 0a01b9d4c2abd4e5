/* tcp-muscle FMI layer: the part of the variable access that is the same for every core (the
 * lookup of a value reference in the variable table, the FMU-state list and its serialized form,
 * the checks of the experiment and of a step). See tcpm_core.h. */
#include "tcpm_core.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "tcpm_config.h"
#include "tcpm_vars.h"

const int TCPM_NVARS = (int)(sizeof TCPM_VARS / sizeof TCPM_VARS[0]);

static const char *const TYPE_NAMES[] = {"Float64", "Int32", "Boolean", "String"};

const tcpm_var *core_var(unsigned vr, int type, const char *fn, char *msg, size_t n) {
    if (vr >= (unsigned)TCPM_NVARS) {
        snprintf(msg, n, "%s: value reference %u does not exist (the FMU has 0..%d)", fn, vr,
                 TCPM_NVARS - 1);
        return NULL;
    }
    const tcpm_var *v = &TCPM_VARS[vr];
    if (v->type != type) {
        snprintf(msg, n, "%s: value reference %u (%s) is a %s variable, not %s", fn, vr, v->name,
                 TYPE_NAMES[v->type], TYPE_NAMES[type]);
        return NULL;
    }
    return v;
}

/* ------------------------------------------------------------------ FMU states */

tcpm_snapshot *states_new(tcpm_state_list *l) {
    if (l->n == l->cap) {
        size_t cap = l->cap ? 2 * l->cap : 4;
        tcpm_snapshot **items = realloc(l->items, cap * sizeof *items);
        if (!items) return NULL;
        l->items = items;
        l->cap = cap;
    }
    tcpm_snapshot *q = calloc(1, sizeof *q);
    if (q) l->items[l->n++] = q;
    return q;
}

long states_find(const tcpm_state_list *l, const void *p) {
    if (!p) return -1;
    for (size_t i = 0; i < l->n; i++)
        if ((const void *)l->items[i] == p) return (long)i;
    return -1;
}

void states_remove(tcpm_state_list *l, long i) {
    if (i < 0 || (size_t)i >= l->n) return;
    free(l->items[i]);
    l->items[i] = l->items[--l->n];
}

void states_clear(tcpm_state_list *l) {
    for (size_t i = 0; i < l->n; i++) free(l->items[i]);
    free(l->items);
    l->items = NULL;
    l->n = l->cap = 0;
}

static const char SER_MAGIC[8] = {'T', 'C', 'P', 'M', 'S', 'T', '0', '1'};
#define SER_HEAD (sizeof SER_MAGIC + sizeof TCPM_TOKEN)
#define SER_SIZE (SER_HEAD + sizeof(tcpm_snapshot) + 8)

static unsigned long long fnv1a(const unsigned char *p, size_t len) {
    unsigned long long h = 1469598103934665603ULL;
    for (size_t i = 0; i < len; i++) {
        h ^= p[i];
        h *= 1099511628211ULL;
    }
    return h;
}

size_t core_serialized_size(void) { return SER_SIZE; }

void core_serialize(const tcpm_snapshot *q, unsigned char *out) {
    memset(out, 0, SER_SIZE);
    memcpy(out, SER_MAGIC, sizeof SER_MAGIC);
    memcpy(out + sizeof SER_MAGIC, TCPM_TOKEN, sizeof TCPM_TOKEN);
    memcpy(out + SER_HEAD, q, sizeof *q);
    unsigned long long h = fnv1a(out, SER_SIZE - 8);
    for (int i = 0; i < 8; i++) out[SER_SIZE - 8 + i] = (unsigned char)(h >> (8 * i));
}

#define BAD(...) do { snprintf(msg, n, __VA_ARGS__); return E_VALUE; } while (0)

#define BAD(...) do { snprintf(msg, n, __VA_ARGS__); return E_VALUE; } while (0)

int core_deserialize(tcpm_core *self, const unsigned char *in, size_t size, int me, int modes,
                     tcpm_snapshot *q, const char *fn, char *msg, size_t n) {
    if (size != SER_SIZE)
        BAD("%s: size = %zu, a serialized state of this FMU has %zu bytes", fn, size,
            (size_t)SER_SIZE);
    unsigned long long h = 0;
    for (int i = 0; i < 8; i++) h |= (unsigned long long)in[SER_SIZE - 8 + i] << (8 * i);
    if (h != fnv1a(in, SER_SIZE - 8))
        BAD("%s: the serialized state's checksum does not match its bytes (corrupted)", fn);
    if (memcmp(in, SER_MAGIC, sizeof SER_MAGIC) != 0
        || memcmp(in + sizeof SER_MAGIC, TCPM_TOKEN, sizeof TCPM_TOKEN) != 0)
        BAD("%s: not a serialized state of this FMU (%s)", fn, TCPM_TOKEN);
    tcpm_snapshot tmp;
    memcpy(&tmp, in + SER_HEAD, sizeof tmp);
    if (tmp.me != me)
        BAD("%s: the state comes from a %s instance, this one is %s", fn,
            tmp.me ? "Model Exchange" : "Co-Simulation", me ? "Model Exchange" : "Co-Simulation");
    int s = tmp.state;
    if (s <= 0 || (s & (s - 1)) != 0 || !(s & modes))
        BAD("%s: the serialized state's mode %d is not a mode of the FMU", fn, s);
    int e = core_check_state(self, &tmp.c, fn, msg, n);
    if (e) return e;
    *q = tmp;
    return 0;
}

/* ---- the calls both FMI layers make alike */

int core_log_category(const char *k) {
    return k && (!strcmp(k, "logEvents") || !strcmp(k, "logStatusWarning")
                 || !strcmp(k, "logStatusDiscard") || !strcmp(k, "logStatusError"));
}

int core_check_experiment(int tolerance_defined, double tolerance, double start,
                          int stop_defined, double stop, const char *fn, char *msg, size_t n) {
    if (!(!tolerance_defined || (isfinite(tolerance) && tolerance > 0.0)))
        BAD("%s: tolerance = %g is not a positive finite number", fn, tolerance);
    if (!isfinite(start)) BAD("%s: startTime = %g is not finite", fn, start);
    if (!(!stop_defined || (!isnan(stop) && stop >= start)))
        BAD("%s: stopTime = %g is before startTime = %g (or NaN)", fn, stop, start);
    return 0;
}

int core_check_step(double t, double point, double h, int stop_defined, double stop,
                    const char *fn, char *msg, size_t n) {
    if (!isfinite(point)) BAD("%s: currentCommunicationPoint = %g is not finite", fn, point);
    if (!(fabs(point - t) <= 1e-9 * fmax(1.0, fabs(t))))
        BAD("%s: currentCommunicationPoint = %.17g differs from the FMU's time %.17g", fn,
            point, t);
    if (!(isfinite(h) && h > 0.0 && isfinite(t + h) && t + h > t))
        BAD("%s: communicationStepSize = %g is not a positive finite step from time %.17g", fn,
            h, t);
    if (!(!stop_defined || t + h <= stop + 1e-9 * fmax(1.0, fabs(stop))))
        BAD("%s: the step from %.17g by %g ends after stopTime = %.17g", fn, t, h, stop);
    return 0;
}

long states_own(const tcpm_state_list *l, const void *p, const char *what, const char *fn,
                char *msg, size_t n) {
    long i = states_find(l, p);
    if (i < 0)
        snprintf(msg, n, "%s: %s %p is not a state of this instance (it holds %zu: a freed one, "
                 "another instance's, or not an FMU state)", fn, what, p, l->n);
    return i;
}

int states_capture(tcpm_state_list *l, void **slot, int me, int state, const tcpm_core *c,
                   const char *what, const char *fn, char *msg, size_t n) {
    tcpm_snapshot *q;
    if (*slot) {   /* overwrite a state of this instance, never one we do not know */
        long i = states_own(l, *slot, what, fn, msg, n);
        if (i < 0) return E_VALUE;
        q = l->items[i];
    } else if (!(q = states_new(l))) {
        BAD("%s: out of memory", fn);
    }
    memset(q, 0, sizeof *q);
    q->me = me;
    q->state = state;
    q->c = *c;
    *slot = q;
    return 0;
}

int states_restore(const tcpm_state_list *l, const void *p, tcpm_core *c, int *state,
                   const char *what, const char *fn, char *msg, size_t n) {
    long i = states_own(l, p, what, fn, msg, n);
    if (i < 0) return E_VALUE;
    const tcpm_snapshot *q = l->items[i];
    core_restore(c, &q->c);
    *state = q->state;
    return 0;
}

int states_release(tcpm_state_list *l, void **slot, const char *what, const char *fn,
                   char *msg, size_t n) {
    if (!*slot) return 0;
    long i = states_own(l, *slot, what, fn, msg, n);
    if (i < 0) return E_VALUE;
    states_remove(l, i);
    *slot = NULL;
    return 0;
}

int states_write(const tcpm_state_list *l, const void *p, unsigned char *out, size_t size,
                 const char *what, const char *size_fn, const char *fn, char *msg, size_t n) {
    long i = states_own(l, p, what, fn, msg, n);
    if (i < 0) return E_VALUE;
    if (size != SER_SIZE)
        BAD("%s: size = %zu, expected %zu (%s)", fn, size, (size_t)SER_SIZE, size_fn);
    core_serialize(l->items[i], out);
    return 0;
}

int states_read(tcpm_state_list *l, void **slot, tcpm_core *self, const unsigned char *in,
                size_t size, int me, int modes, const char *what, const char *fn, char *msg,
                size_t n) {
    long i = -1;
    if (*slot && (i = states_own(l, *slot, what, fn, msg, n)) < 0) return E_VALUE;
    tcpm_snapshot tmp;
    int e = core_deserialize(self, in, size, me, modes, &tmp, fn, msg, n);
    if (e) return e;
    tcpm_snapshot *q = i >= 0 ? l->items[i] : states_new(l);
    if (!q) BAD("%s: out of memory", fn);
    *q = tmp;
    *slot = q;
    return 0;
}
