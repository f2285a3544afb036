/* The shared words of the native FMUs (hosmc_text.h). */
#include "hosmc_text.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "hosmc_params.h"

void hosmc_repr(double v, char *out, size_t size) {
    if (isnan(v)) {
        snprintf(out, size, "nan");
        return;
    }
    if (isinf(v)) {
        snprintf(out, size, v > 0 ? "inf" : "-inf");
        return;
    }
    char sci[40];
    int digits = 1;
    for (; digits < 17; digits++) { /* the shortest digits that read back as v, as Python's repr */
        snprintf(sci, sizeof sci, "%.*e", digits - 1, v);
        if (strtod(sci, NULL) == v) break;
    }
    snprintf(sci, sizeof sci, "%.*e", digits - 1, v);
    char *mark = strchr(sci, 'e');
    int exponent = atoi(mark + 1);
    *mark = '\0';
    char mantissa[24];
    size_t k = 0;
    for (const char *c = sci; *c; c++)
        if (*c >= '0' && *c <= '9') mantissa[k++] = *c;
    mantissa[k] = '\0';
    const char *minus = v < 0 || (v == 0 && signbit(v)) ? "-" : "";
    if (exponent < -4 || exponent >= 16) { /* d.ddde+XX */
        snprintf(out, size, "%s%c%s%s%se%c%02d", minus, mantissa[0], k > 1 ? "." : "", mantissa + 1, "",
                 exponent < 0 ? '-' : '+', abs(exponent));
    } else if (exponent < 0) { /* 0.000ddd */
        snprintf(out, size, "%s0.%0*d%s", minus, -exponent - 1, 0, mantissa);
        if (exponent == -1) snprintf(out, size, "%s0.%s", minus, mantissa);
    } else if ((int)k <= exponent + 1) { /* ddd00.0 */
        snprintf(out, size, "%s%s%0*d.0", minus, mantissa, exponent + 1 - (int)k, 0);
        if ((int)k == exponent + 1) snprintf(out, size, "%s%s.0", minus, mantissa);
    } else { /* ddd.ddd */
        snprintf(out, size, "%s%.*s.%s", minus, exponent + 1, mantissa, mantissa + exponent + 1);
    }
}

/* a value as Python shows it: an integer parameter's value is an int */
void hosmc_shown(int index, double v, char *out, size_t size) {
    if ((hosmc_param_flags[index] & 1) && isfinite(v) && v == floor(v) && fabs(v) < 1e18)
        snprintf(out, size, "%lld", (long long)v);
    else
        hosmc_repr(v, out, size);
}

void hosmc_problem(HosmcProblems *pr, int index, const double *p, const char *format, ...) {
    char value[48], reason[HOSMC_WHY_SIZE];
    va_list args;
    va_start(args, format);
    vsnprintf(reason, sizeof reason, format, args);
    va_end(args);
    hosmc_shown(index, p[index], value, sizeof value);
    if (pr->count == 0 && pr->first) {
        pr->first->index = index;
        snprintf(pr->first->value, sizeof pr->first->value, "%s", value);
        snprintf(pr->first->reason, sizeof pr->first->reason, "%s", reason);
    }
    if (pr->used < pr->size) {
        int k = snprintf(pr->text + pr->used, pr->size - pr->used, "%sparameter %s = %s is invalid: %s",
                         pr->count ? "; " : "", hosmc_param_names[index], value, reason);
        pr->used += k > 0 ? (size_t)k : 0;
        if (pr->used > pr->size) pr->used = pr->size;
    }
    pr->count++;
}

/* check_values for one parameter */
void hosmc_check_one(HosmcProblems *pr, const double *p, int i) {
    double v = p[i], lo = hosmc_param_min[i], hi = hosmc_param_max[i];
    int flags = hosmc_param_flags[i];
    if (!isfinite(v)) {
        hosmc_problem(pr, i, p, "not finite");
        return;
    }
    if ((flags & 1) && v != floor(v)) {
        hosmc_problem(pr, i, p, "not an integer");
        return;
    }
    if (isfinite(lo) && (v < lo || ((flags & 2) && v == lo))) hosmc_problem(pr, i, p, "must be %s %g", flags & 2 ? ">" : ">=", lo);
    if (isfinite(hi) && v > hi) hosmc_problem(pr, i, p, "must be <= %g", hi);
}

int hosmc_check_value(int index, double value, char *why, size_t size) {
    double p[HOSMC_NPARAMS];
    memcpy(p, hosmc_param_defaults, sizeof p);
    p[index] = value;
    HosmcProblems pr = {why, size, 0, 0, NULL};
    why[0] = '\0';
    hosmc_check_one(&pr, p, index);
    return pr.count;
}

int hosmc_check_all(HosmcProblems *pr, const double *p) {
    int before = pr->count;
    for (int i = 0; i < HOSMC_NPARAMS; i++) hosmc_check_one(pr, p, i);
    return pr->count - before;
}
